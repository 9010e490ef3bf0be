"""The readings of claims 1 and 2 (experiments/readings.py) on tiny synthetic inputs with known
answers, end to end on a tiny run (the report's own readings come out as the report computes them),
and the calibration summary the claims report reads."""

from __future__ import annotations

import difflib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from helpers import standin_policy, tiny_config
from swarmwall.experiments import readings as rd
from swarmwall.experiments.executors import LocalExecutor
from swarmwall.experiments.plan import build_plan
from swarmwall.experiments.report import calibration_lines, compute, render_markdown, rerender
from swarmwall.experiments.runner import Runner


def curves(reps: int, steps: int, settle: int, before: float, after: float, knn: float = 0.5) -> np.ndarray:
    """(R, T + 1, 4) with every metric at ``before`` until step ``settle`` - 1, then ``after``."""
    v = np.full((reps, steps + 1, 4), after)
    v[:, :settle, :3] = before
    v[:, :, 3] = knn
    return v


def test_claim1_readings_find_the_settling_steps_and_the_rule():
    sm, rl = curves(4, 1000, 450, 0.5, 0.1), curves(4, 1000, 200, 0.5, 0.1)
    rows = rd.settling_readings(sm, rl, tol=0.02, tail=0.1, n_boot=50)
    assert {r["run_steps"] for r in rows} == {1000}  # no 5,000-step reading of a 1,000-step run
    system = next(r for r in rows if r["reading"] == "system@1000")
    assert system["sm"] == (450, 450, 450) and system["rl"] == (200, 200, 200)
    assert system["holds"]
    assert next(r for r in rows if r["reading"] == "neighbour@1000")["sm"][0] == 0  # flat: settled at once
    # coverage A late for the SM only: the system and coverage A readings move, mixing does not
    sm[:, :700, 0] = 0.9
    rows = {r["reading"]: r for r in rd.settling_readings(sm, rl, 0.02, 0.1, n_boot=50)}
    assert rows["system@1000"]["sm"][0] == 700 and not rows["system@1000"]["holds"]
    assert rows["coverage_a@1000"]["sm"][0] == 700 and rows["mixing@1000"]["holds"]


def test_claim1_settled_level_depends_on_the_run_length():
    """A slow drift after step 1,000: settled by the last 10% of 1,000 steps, not of 5,000."""
    sm = curves(3, 5000, 480, 0.6, 0.1)
    sm[:, 1001:, :3] += np.linspace(0, 0.2, 4000)[:, None]
    rl = curves(3, 5000, 100, 0.6, 0.1)
    rows = {r["reading"]: r for r in rd.settling_readings(sm, rl, 0.02, 0.1, n_boot=20)}
    assert rows["system@1000"]["sm"][0] == 480 and rows["system@1000"]["holds"]
    assert rows["system@5000"]["sm"][0] > 4000 and not rows["system@5000"]["holds"]


def test_claim2_readings_relative_points_hull_and_neighbour():
    sm, rl = curves(5, 300, 0, 0.7, 0.7, knn=0.5), curves(5, 300, 0, 0.7, 0.4, knn=0.9)
    rl[:, 300, 2] = 0.21  # at step 300: 70% lower than the SM's 0.7
    rows = {r["reading"]: r for r in rd.reduction_readings(sm, rl, n_boot=50)}
    mean_rel = (1 - (0.4 * 299 + 0.21) / 300 / 0.7)
    assert rows["hull:mean:relative"]["reduction"][0] == pytest.approx(mean_rel)
    assert rows["hull:mean:relative"]["holds"]  # 42.6%
    assert rows["hull:at:relative"]["reduction"][0] == pytest.approx(0.7) and not rows["hull:at:relative"]["holds"]
    assert rows["hull:at:points"]["reduction"][0] == pytest.approx(0.49) and rows["hull:at:points"]["holds"]
    assert not rows["hull:mean:points"]["holds"]  # 29.8 points
    # the neighbour measure: cross-swarm share 0.5 -> 0.1, an 80% reduction, 40 points
    assert rows["neighbour:mean:relative"]["reduction"][0] == pytest.approx(0.8)
    assert rows["neighbour:at:points"]["reduction"][0] == pytest.approx(0.4) and rows["neighbour:at:points"]["holds"]
    with pytest.raises(rd.ReadingsError):
        rd.reduction_readings(sm[:, :100], rl[:, :100])


def test_seed_readings_from_a_stored_evaluation(tmp_path):
    seeds = {str(s): {"3": {"mixing_early": e}} for s, e in enumerate((0.40, 0.35, 0.38))}
    ev = {"protocol": {"world_seed": 0, "steps": 1000, "early_steps": 300, "timer_s": 3.0, "rep_ids": [0, 1]},
          "sm": {"3": {"mixing_early": 0.8}}, "seeds": seeds,
          "aggregates": {"settling_case1": {"iqm": 200.0, "iqm_ci": [150.0, 240.0], "sm": 450.0},
                         "mixing_reduction_case3": {"iqm": 0.52, "iqm_ci": [0.5, 0.56]}}}
    p = tmp_path / "evaluate_seeds.json"
    p.write_text(json.dumps(ev))
    s = rd.seed_readings(p, n_boot=100)
    assert s["claim1"]["holds"]
    rel, pts = s["claim2"]
    assert rel["holds"] and rel["reduction"][0] == 0.52
    assert pts["reduction"][0] == pytest.approx(0.8 - (0.40 + 0.35 + 0.38) / 3) and pts["holds"]  # IQM of 3: the mean
    p.write_text("{}")
    with pytest.raises(rd.ReadingsError):
        rd.seed_readings(p)


@pytest.fixture(scope="module")
def tiny_world(tmp_path_factory):
    """A tiny reproduce directory with the SM and RL in cases 1 and 3, 1,000 steps."""
    d = tmp_path_factory.mktemp("readings")
    plan = build_plan(tiny_config(robots=6), controllers=("sm", "rl"), cases=(1, 3), timers=(3.0,), n_reps=3,
                      steps=1000, sweep=None, chunk_reps=3)
    Runner(d, plan, policy=standin_policy).run(LocalExecutor())
    return d


def test_the_reports_readings_come_out_as_the_report_computes_them(tiny_world, tmp_path):
    rep = compute(tiny_world, n_boot=1000)
    claims = {c["id"]: c for c in rep["claims"]}
    res = rd.world_readings(rd.World("tiny", [tiny_world]), n_boot=1000)
    system = next(r for r in res["claim1"] if r["reading"] == "system@1000")
    sm_settle = next(m for m in claims["settling"]["measured"] if m["label"] == "SM settling, timer 3 s")
    assert system["sm"] == (sm_settle["value"], sm_settle["lo"], sm_settle["hi"])
    red = next(r for r in res["claim2"] if r["reading"] == "hull:mean:relative")
    rep_red = claims["case3_mixing"]["measured"][0]
    assert [100 * x for x in red["reduction"]] == pytest.approx([rep_red["value"], rep_red["lo"], rep_red["hi"]])
    # the command: tables, a doc between markers, the summary and the report's lines from it
    doc = tmp_path / "page.md"
    doc.write_text(f"head\n{rd.BEGIN}\nOLD TABLE\n{rd.END}\nmid\n{rd.HOLD_BEGIN}\n{rd.HOLD_END}\ntail\n")
    (tmp_path / "report.json").write_text(json.dumps(rep))
    args = ["--world", f"default={tiny_world}", "--world", f"calibrated={tiny_world}", "--out", str(tmp_path / "o"),
            "--doc", str(doc), "--summary", str(tmp_path / "summary.json"), "--n-boot", "50",
            "--report", f"calibrated={tmp_path / 'report.json'}"]
    assert rd.main(args) == 0
    text = doc.read_text()
    assert text.startswith("head\n") and text.endswith("tail\n")
    assert "OLD TABLE" not in text and "### calibrated world" in text
    assert "| claim 1 (settling) |" in text.split("mid\n")[1]  # the short table between the other markers
    assert len((tmp_path / "o" / "readings.csv").read_text().splitlines()) == 1 + 2 * (6 + 8)
    lines = calibration_lines([c["id"] for c in rep["claims"]], tmp_path / "summary.json")
    assert len([x for x in lines if x[:2] in {f"{i}." for i in range(1, 6)}]) == 5
    assert f"**{claims['settling']['verdict']}**" in lines[4]
    assert calibration_lines(["settling"], tmp_path / "none.json") == []


def test_rerender_keeps_every_number_and_adds_only_the_summary_lines(tiny_world, tmp_path, monkeypatch):
    from swarmwall.experiments import report

    report.write_report(tiny_world, n_boot=50)
    before = (tiny_world / "report.md").read_text()
    assert rerender(tiny_world).read_text() == before  # from report.json and the manifest alone
    # the report finds the repository's calibration summary wherever it runs (make run's path)
    assert ("Beyond this world" in before) == (report._repo_root() / report.CALIBRATION_SUMMARY).is_file()
    rep = json.loads((tiny_world / "report.json").read_text())
    manifest = json.loads((tiny_world / "manifest.json").read_text())
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps({"lines": {"settling": "one line", "case3_mixing": "another"}}))
    old = report.calibration_lines
    monkeypatch.setattr(report, "calibration_lines", lambda ids, path=None: [])
    plain = render_markdown(rep, manifest, []).splitlines()
    monkeypatch.setattr(report, "calibration_lines", lambda ids, path=None: old(ids, summary))
    with_lines = render_markdown(rep, manifest, []).splitlines()
    ops = difflib.SequenceMatcher(a=plain, b=with_lines, autojunk=False).get_opcodes()
    assert {op for op, *_ in ops} == {"equal", "insert"}  # nothing of the report changes or goes
    added = [x for op, _, _, j1, j2 in ops if op == "insert" for x in with_lines[j1:j2]]
    assert "1. one line" in added and "2. another" in added
    assert len([x for x in added if x]) == 4  # the heading, its source, the two lines


def test_bad_input_is_one_line_exit_2(tmp_path, capsys):
    assert rd.main(["--world", "nope", "--out", str(tmp_path)]) == 2
    assert rd.main(["--world", f"a={tmp_path}", "--out", str(tmp_path)]) == 2
    assert rd.main(["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(e.startswith("error: ") for e in err)


@pytest.mark.parametrize("name", ["paper", "paper-calibrated"])
def test_each_published_report_is_current_with_the_shipped_summaries(name, tmp_path):
    # a published report's sections that read shipped summaries (the calibration, the seed study)
    # go stale when a summary changes and the report is not rendered again (`report.rerender`)
    src = Path(__file__).resolve().parents[1] / "docs" / "results" / name
    copy = tmp_path / name
    shutil.copytree(src, copy, ignore=shutil.ignore_patterns("train", "calibration-grid", "readings", "stage*"))
    assert rerender(copy).read_text() == (src / "report.md").read_text(), (
        f"docs/results/{name}/report.md is stale: python -m swarmwall.experiments.report rerender docs/results/{name}")
