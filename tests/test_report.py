"""Figures and the claims report of a tiny evaluation: every file present, and every number in the
report equal to the number recomputed here from the Parquet files alone."""

from __future__ import annotations

import json
import os
import re
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from helpers import standin_policy, tiny_config
from swarmwall.cli import build_app
from swarmwall.errors import ExperimentError
from swarmwall.experiments.executors import LocalExecutor
from swarmwall.experiments.plan import build_plan
from swarmwall.experiments.publish import publish
from swarmwall.experiments.report import fmt_ci, verdict, write_report
from swarmwall.experiments.runner import Runner
from swarmwall.metrics.settling import bootstrap_mean_ci, settling_time
from swarmwall.viz.figures import make_figures

STEPS = 40
REPS = 5



@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("repro")
    base = tiny_config(robots=8)
    plan = build_plan(base, controllers=("sm", "rl", "crw"), cases=(1, 2, 3), n_reps=REPS, steps=STEPS,
                      sweep=(5, 20), chunk_reps=3)
    Runner(d, plan, policy=standin_policy).run(LocalExecutor())
    make_figures(d)
    write_report(d, n_boot=200)
    return d


def raw(out, cell_id: str) -> pa.Table:
    """The cell's rows straight from its Parquet files."""
    files = sorted((out / "cells" / cell_id).glob("*.parquet"))
    return pa.concat_tables([pq.read_table(f) for f in files])


def per_rep(out, cell_id: str, metric: str) -> np.ndarray:
    """(R, T + 1) of one metric, rows ordered by rep."""
    t = raw(out, cell_id).sort_by([("rep", "ascending"), ("step", "ascending")])
    return t.column(metric).to_numpy().reshape(-1, STEPS + 1)


def test_every_file_is_present(out):
    figs = out / "figures"
    names = [f"panels_case{c}" for c in (1, 2, 3)] + ["snapshots", "baseline_mixing", "sweep_heatmaps"]
    for n in names:
        for ext in ("png", "pdf"):
            p = figs / f"{n}.{ext}"
            assert p.is_file() and p.stat().st_size > 1000, p
    for f in ("manifest.json", "report.md", "report.html", "report.json"):
        assert (out / f).is_file()
    assert not list(out.rglob(".*.tmp"))
    html = (out / "report.html").read_text()
    assert 'src="figures/' not in html  # self-contained
    assert html.count("data:image/png;base64,") == len(names)
    snaps = list((out / "cells").glob("grid-*/snapshot.npz"))
    assert len(snaps) == 3 * 5
    with np.load(snaps[0]) as z:
        assert list(z["steps"]) == [0, 1, STEPS] and z["positions"].shape == (3, 16, 2)


def test_summary_numbers_match_the_parquet(out):
    rep = json.loads((out / "report.json").read_text())
    md = (out / "report.md").read_text()
    assert rep["summary"]
    assert {r["step"] for r in rep["summary"]} == {STEPS}  # the run is shorter than 300 steps
    for row in rep["summary"]:
        t = raw(out, row["cell"]).filter(pc.equal(pc.field("step"), row["step"])).sort_by("rep")
        for name in ("coverage_a", "coverage_b", "mixing"):
            v = t.column(name).to_numpy()
            assert len(v) == REPS
            m, lo, hi = bootstrap_mean_ci(v, 200, 0)
            assert row[name] == pytest.approx([100 * m, 100 * lo, 100 * hi], abs=1e-9)
        cells = [fmt_ci(row[n]) for n in ("coverage_a", "coverage_b", "mixing")]
        assert f"| {row['step']} | {cells[0]} | {cells[1]} | {cells[2]} |" in md


def _measure(rep, claim_id, label):
    claim = next(c for c in rep["claims"] if c["id"] == claim_id)
    return next(m for m in claim["measured"] if m["label"] == label)


def test_claim_numbers_match_the_parquet(out):
    rep = json.loads((out / "report.json").read_text())
    assert [c["id"] for c in rep["claims"]] == ["settling", "case3_mixing", "small_swarm_spike", "timer_case2",
                                                "vs_no_walling"]
    assert all(c["verdict"] in ("reproduced", "partly", "not reproduced", "not measured") for c in rep["claims"])
    md = (out / "report.md").read_text()
    # 1. settling: the latest settling step of the three replication-mean curves
    for ctrl in ("sm", "rl"):
        cid = f"grid-{ctrl}-case1-t3-a8-b8"
        steps = max(settling_time(per_rep(out, cid, m).mean(axis=0), 0.02, 0.1)
                    for m in ("coverage_a", "coverage_b", "mixing"))
        assert _measure(rep, "settling", f"{ctrl.upper()} settling, timer 3 s")["value"] == steps
    # 2. case 3: 1 - RL/SM of the mixing averaged over steps 1..T (T < 300 here)
    for timer in (0, 3):
        sm = per_rep(out, f"grid-sm-case3-t{timer}-a8-b8", "mixing")[:, 1:].mean()
        rl = per_rep(out, f"grid-rl-case3-t{timer}-a8-b8", "mixing")[:, 1:].mean()
        m = _measure(rep, "case3_mixing", f"mixing reduction RL vs SM, steps 1-{STEPS}, timer {timer} s")
        assert m["value"] == pytest.approx(100 * (1 - rl / sm), abs=1e-9)
        assert m["lo"] <= m["hi"]
    # 4. case 2 imbalance: mean over steps 1..T of coverage A - coverage B
    for ctrl in ("sm", "rl"):
        imb = {t: (per_rep(out, f"grid-{ctrl}-case2-t{t}-a8-b8", "coverage_a")
                   - per_rep(out, f"grid-{ctrl}-case2-t{t}-a8-b8", "coverage_b"))[:, 1:].mean() for t in (0, 3)}
        got = _measure(rep, "timer_case2", f"{ctrl.upper()} reduction by the timer")["value"]
        assert got == pytest.approx(100 * (imb[0] - imb[3]), abs=1e-9)
    # 5. against CRW, every case and timer
    for row in rep["vs_crw"]:
        crw = per_rep(out, f"grid-crw-case{row['case']}-t3-a8-b8", "mixing")[:, 1:].mean()
        own = per_rep(out, f"grid-{row['controller']}-case{row['case']}-t{row['timer_s']:g}-a8-b8",
                      "mixing")[:, 1:].mean()
        assert row["diff"] == pytest.approx(100 * (crw - own), abs=1e-9)
        assert f"| {row['crw']:.1f} | {row['controller_mixing']:.1f} | {row['diff']:.1f} [" in md
    assert len(rep["vs_crw"]) == 2 * 3 * 2
    # 3. sweep: settled mixing (mean of the last 10% of the steps) of cells with a swarm < 15 robots
    small = [per_rep(out, f"sweep-rl-case1-t3-a{a}-b{b}", "mixing")[:, -4:].mean(axis=1)
             for a in (5, 20) for b in (5, 20) if min(a, b) < 15]
    m = _measure(rep, "small_swarm_spike", "RL settled mixing, a swarm < 15")
    assert m["value"] == pytest.approx(100 * np.concatenate(small).mean(), abs=1e-9)
    # every claim's verdict is in the markdown table
    for i, c in enumerate(rep["claims"], 1):
        assert re.search(rf"^\| {i} \| .*\| \*\*{c['verdict']}\*\* \|$", md, re.M), c["id"]


def test_verdict_rule():
    assert verdict([True, True]) == "reproduced"
    assert verdict([True, False]) == "partly"
    assert verdict([True, None]) == "partly"
    assert verdict([False, None]) == "not reproduced"
    assert verdict([False, False]) == "not reproduced"
    assert verdict([None]) == "not measured"


def test_no_simulation_guard_catches_every_stepper(no_simulation):
    from swarmwall.experiments.chunks import simulate_chunk
    from swarmwall.experiments.plan import Chunk, build_plan
    from swarmwall.simulation import run

    cfg = tiny_config("run.steps=3")
    with pytest.raises(AssertionError, match="never simulate"):
        run(cfg, reps=1)
    plan = build_plan(cfg, controllers=("sm",), cases=(1,), n_reps=1, steps=3, sweep=None)
    with pytest.raises(AssertionError, match="never simulate"):
        simulate_chunk(plan, Chunk(plan.cells[0], 0, 1), None)


def test_figures_never_simulate(out, no_simulation):
    res = CliRunner().invoke(build_app(), ["figures", str(out), "--band", "p5-95", "--format", "png",
                                           "--no-report"])
    assert res.exit_code == 0, res.output
    assert "6 figure files" in res.output


def test_report_never_simulates(out, no_simulation, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "report.json").unlink()
    write_report(copy, n_boot=50)
    assert (copy / "report.json").exists()


def test_figures_of_a_non_result_dir_is_one_line_error(tmp_path):
    res = CliRunner().invoke(build_app(), ["figures", str(tmp_path)])
    assert res.exit_code == 2 and res.output.startswith("error:") and len(res.output.strip().splitlines()) == 1
    res = CliRunner().invoke(build_app(), ["figures", str(tmp_path / "missing")])
    assert res.exit_code == 2


def test_manifest_and_report_record_cpu_time_per_part(out):
    m = json.loads((out / "manifest.json").read_text())
    assert m["parts"].keys() == m["wall_time_by_kind_controller_s"].keys() == {
        "grid/sm", "grid/rl", "grid/crw", "sweep/sm", "sweep/rl"}
    metas = [json.loads(p.read_text()) for p in (out / "cells").rglob("r*.json")]
    for key, part in m["parts"].items():
        kind, ctrl = key.split("/")
        mine = [x for x in metas if x["cell"].startswith(f"{kind}-{ctrl}-")]
        assert part["cells"] == len({x["cell"] for x in mine})
        assert part["wall_time_s"] == pytest.approx(sum(x["wall_time_s"] for x in mine), abs=1e-2)
        assert part["cpu_time_s"] == pytest.approx(sum(x["cpu_time_s"] for x in mine), abs=1e-2)
        assert part["cpu_utilisation"] == pytest.approx(part["cpu_time_s"] / part["wall_time_s"], rel=1e-2)
        assert 0 < part["cpu_utilisation"] <= os.cpu_count() + 0.5
    run = m["runs"][-1]
    assert run["wall_time_s"] >= sum(p["wall_time_s"] for p in m["parts"].values())
    assert 0 < run["cpu_utilisation"] <= os.cpu_count() + 0.5
    rep = json.loads((out / "report.json").read_text())
    assert rep["parts"] == m["parts"] and rep["runs"][-1]["cpu_time_s"] == run["cpu_time_s"]
    md = (out / "report.md").read_text()
    for key, part in m["parts"].items():
        assert (f"| {key} | {part['cells']} | {part['wall_time_s']:.1f} | {part['cpu_time_s']:.1f} | "
                f"{part['cpu_utilisation']:.2f} |") in md


def test_publish_copies_exactly_the_report_figures_and_manifest(out, tmp_path):
    dest = tmp_path / "docs" / "results" / "paper"
    first = publish(out, dest)
    (dest / "README.txt").write_text("kept")  # not a publication's: left alone
    (dest / "figures" / "my_plot.png").write_bytes(b"mine")  # the same
    (dest / "figures" / "old_figure.png").write_bytes(b"stale")  # of an earlier publication (recorded)
    index = json.loads((dest / "published.json").read_text())
    (dest / "published.json").write_text(json.dumps({"files": [*index["files"], "figures/old_figure.png"]}))
    written = publish(out, dest)
    pngs = sorted(p.name for p in (out / "figures").glob("*.png"))
    expected = {"report.md", "report.html", "report.json", "manifest.json", *(f"figures/{n}" for n in pngs)}
    assert {p.relative_to(dest).as_posix() for p in written} == expected == {p.relative_to(dest).as_posix()
                                                                              for p in first}
    on_disk = {p.relative_to(dest).as_posix() for p in dest.rglob("*") if p.is_file()}
    assert on_disk == expected | {"README.txt", "figures/my_plot.png", "published.json"}
    assert json.loads((dest / "published.json").read_text()) == {"files": sorted(expected)}
    for name in expected:
        assert (dest / name).read_bytes() == (out / name).read_bytes(), name
    assert len(pngs) == 6 and not list(dest.rglob("*.parquet")) and not list(dest.rglob("*.pdf"))


def test_publish_refuses_an_incomplete_or_stale_run(out, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    m = json.loads((copy / "manifest.json").read_text())
    full = json.loads(json.dumps(m))
    cell = next(iter(m["cells"]))
    # a run stopped before its last chunk: neither the chunk's files nor its listing are there
    last = sorted(m["cells"][cell]["chunks"])[-1]
    del m["cells"][cell]["chunks"][last]
    m["complete"], m["cells"][cell]["complete"] = False, False
    (copy / "manifest.json").write_text(json.dumps(m))
    for f in (copy / "cells" / cell).glob(f"{last}.*"):
        f.unlink()
    with pytest.raises(ExperimentError, match=r"incomplete \(\d+ of \d+ cells done\)"):
        publish(copy, tmp_path / "dest")
    shutil.rmtree(copy)
    shutil.copytree(out, copy)
    m = full
    m["updated"] = "9999-01-01T00:00:00+00:00"  # results newer than the report
    (copy / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ExperimentError, match="predates"):
        publish(copy, tmp_path / "dest")
    assert not (tmp_path / "dest").exists()
    res = CliRunner().invoke(build_app(), ["reproduce", "--out", str(tmp_path / "o"), "--no-figures",
                                           "--publish", str(tmp_path / "dest")])
    assert res.exit_code == 2 and res.output.startswith("error: --publish needs the figures")


def test_cpu_time_resolves_a_few_milliseconds():
    # os.times counts 10 ms clock ticks: a chunk of a small cell then recorded 0 s of CPU time
    from swarmwall.experiments.chunks import cpu_seconds

    # the first change of the clock seen while spinning is its resolution (a busy loop measured in
    # wall time fails on a loaded machine, where the process is descheduled within it)
    for _ in range(5):
        c0 = cpu_seconds()
        while (c1 := cpu_seconds()) == c0:
            pass
        assert 0.0 < c1 - c0 < 0.002
