"""The study driver (benchmarks/rl_study.py) end to end on its tiny --smoke configuration."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import pytest

pytest.importorskip("torch")

ROOT = Path(__file__).resolve().parents[1]


def load_driver():
    spec = importlib.util.spec_from_file_location("rl_study", ROOT / "benchmarks" / "rl_study.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_study_smoke_end_to_end_and_resumable(tmp_path):
    study = load_driver()
    doc = tmp_path / "rl-study.md"
    doc.write_text((ROOT / "docs" / "rl-study.md").read_text())
    out = tmp_path / "study"
    args = ["--smoke", "--out", str(out), "--doc", str(doc), "--jobs", "1"]
    study.main(args)
    plan = study.study_plan(True)
    # the paper config's runs were continued past the common budget, their policies there copied aside
    short = study.short_name(plan, "model")
    assert short != "model" and (out / "train" / short / "seed-1" / "policy.pt").is_file()
    m = json.loads((out / "train" / "model" / "seed-1" / "manifest.json").read_text())
    assert m["steps"] == plan["variants"]["model"][2] and m["finished"]
    selection = json.loads((out / "selection.json").read_text())
    assert selection["chosen"] in (short, "individual") and selection["rule"] == study.SELECTION_RULE
    validation = json.loads((out / "validation" / "individual.json").read_text())
    evaluation = json.loads((out / "evaluation" / "individual.json").read_text())
    v, e = validation["protocol"], evaluation["protocol"]
    assert set(v["rep_ids"]).isdisjoint(e["rep_ids"]) and v["world_seed"] != e["world_seed"]
    text = doc.read_text()
    results = text[text.index("## Results: validation"):]
    assert "(not run yet)" not in results
    for name in (short, "individual", "model"):
        assert f"| {name} |" in results and (out / "figures" / f"rl_vs_sm_{name}.png").stat().st_size > 0
    assert text[:text.index("## Results: validation")] == (ROOT / "docs" / "rl-study.md").read_text()[
        :text.index("## Results: validation")]
    # the compact summary the reproduce report shows: a row per evaluated variant, the numbers of the table
    from swarmwall.experiments.report import seed_study_lines

    summary = json.loads((out / "seed_study.json").read_text())
    assert summary["selected"] == selection["chosen"] and set(summary["variants"]) == {short, "individual", "model"}
    lines = seed_study_lines(out / "seed_study.json")
    assert lines[0] == "## RL across training seeds"
    red = evaluation["aggregates"]["mixing_reduction_case3"]
    row = next(line for line in lines if line.startswith("| individual |"))
    assert f"{100 * red['iqm']:.1f} [{100 * red['iqm_ci'][0]:.1f}, {100 * red['iqm_ci'][1]:.1f}]" in row
    assert seed_study_lines(tmp_path / "none.json") == []
    # publishing copies everything finished but the checkpoints
    pub = tmp_path / "pub"
    assert study.publish(out, pub) == 6  # model, model-0.2k and individual, two seeds each
    assert not list(pub.rglob("checkpoint.pt")) and (pub / "selection.json").is_file()
    assert (pub / "train" / "model" / "seed-1" / "policy.pt").read_bytes() == (
        out / "train" / "model" / "seed-1" / "policy.pt").read_bytes()
    # a finished run being extended (its checkpoints rewrite the policy, its manifest is still the
    # old one) is not published: the copy would pair a policy with another run's manifest
    run = out / "train" / "individual" / "seed-0"
    own = (run / "policy.pt").read_bytes()
    shutil.copy2(out / "train" / "model" / "seed-1" / "policy.pt", run / "policy.pt")
    assert study.publish(out, tmp_path / "pub2") == 5
    assert not (tmp_path / "pub2" / "train" / "individual" / "seed-0").exists()
    (run / "policy.pt").write_bytes(own)
    # a rerun recomputes nothing: same evaluation files, same selection, same tables
    before = {p: p.read_bytes() for p in (out / "evaluation").glob("*.json")}
    study.main(args)
    assert {p: p.read_bytes() for p in (out / "evaluation").glob("*.json")} == before
    assert json.loads((out / "selection.json").read_text()) == selection
    assert doc.read_text() == text
    # the selection rule on hand-made validation aggregates
    def agg(cov, red, settle):
        return {"aggregates": {"coverage": {"iqm": cov, "sm": 0.5}, "mixing_reduction_case3": {"iqm": red},
                               "settling_case1": {"iqm": settle}}}
    pick = study.select({"a": agg(0.40, 0.30, 100), "b": agg(0.46, 0.10, 200), "c": agg(0.47, 0.098, 150)})
    assert pick["coverage_kept"] == ["b", "c"] and pick["chosen"] == "c"  # a costs > 5 points; b, c tie
    assert study.select({"a": agg(0.1, 0.2, 0), "b": agg(0.1, 0.3, 0)})["chosen"] == "b"
