"""benchmarks/marl_benchmark.py on a tiny protocol: it trains, evaluates, aggregates, resumes from
what it stored, and refuses a directory of another protocol."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("benchmarl", reason="benchmarl is not installed (the marl extra)")
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning")

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "marl_benchmark.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("marl_benchmark", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # BenchMARL pickles its callbacks by module name
    spec.loader.exec_module(module)
    return module


def tiny(bench) -> dict:
    return {**bench.SMOKE, "algorithms": ["mappo_continuous"], "cases": [3], "seeds": [0, 1], "frames": 20,
            "batch_frames": 10,
            "max_cycles": 10, "evaluation": {"world_seed": 100, "reps": 2, "steps": 20}}


def test_runs_aggregates_and_resumes(bench, tmp_path, monkeypatch):
    p = tiny(bench)
    text = bench.run(tmp_path, p)
    result = json.loads((tmp_path / "results.json").read_text())
    assert [(r["algorithm"], r["case"], r["seed"], r["frames"]) for r in result["runs"]] == \
        [("mappo_continuous", 3, 0, 20), ("mappo_continuous", 3, 1, 20)]
    assert [len(r["curve"]) for r in result["runs"]] == [2, 2]
    for score, summary in result["aggregates"]["mappo_continuous"].items():
        lo, hi = summary["iqm_ci"]
        assert lo <= summary["iqm"] <= hi and 0 <= summary["probability_of_improvement"] <= 1, score
    assert set(result["baselines"]) == {"sm-case3", "crw-case3", "potential-case3", "dqn-case3"}
    assert "| MAPPO, continuous (BenchMARL, MLP) |" in text and "| SM |" in text

    # a rerun trains and simulates nothing and reports the same; a lost run is redone alone
    def refuse(*args):
        raise AssertionError("a rerun recomputed stored results")

    trained = []
    original = bench.train_and_evaluate
    monkeypatch.setattr(bench, "baseline_scores", refuse)
    monkeypatch.setattr(bench, "train_and_evaluate", refuse)
    assert bench.run(tmp_path, p) == text
    (tmp_path / "runs" / "mappo_continuous-case3-seed1" / "scores.json").unlink()
    monkeypatch.setattr(bench, "train_and_evaluate", lambda *a: trained.append(a[1:4]) or original(*a))
    bench.run(tmp_path, p)
    assert trained == [("mappo_continuous", 3, 1)]
    with pytest.raises(SystemExit, match="another protocol"):
        bench.run(tmp_path, {**p, "frames": 30})


def test_the_greedy_evaluation_sees_the_baselines_replications(bench):
    """A constant mode through the evaluation loop scores as the same policy in ``simulation.Session``."""
    from swarmwall.simulation import Session

    p = tiny(bench)
    got = bench.greedy_rollout(p, 3, lambda obs: np.full(obs.shape[:2], 2))
    cfg = bench.eval_config(p, 3).replace(**{"controller.name": "rl"})
    roll = Session(cfg, bench.rep_ids(p), lambda t, m: np.full(t.shape[:-2], 2), extra=False).run()
    assert got == bench.rollout_scores(cfg, roll)


def test_the_continuous_evaluation_runs_the_actions_it_is_given(bench):
    """Standing still (speed 0) everywhere through the continuous evaluation loop scores as the
    ``continuous`` controller outside an env, whose robots all stand."""
    from swarmwall.simulation import Session

    p = tiny(bench)
    got = bench.greedy_rollout(p, 3, lambda obs: np.zeros((*obs.shape[:2], 2)), "continuous")
    cfg = bench.eval_config(p, 3).replace(**{"controller.name": "continuous"})
    assert got == bench.rollout_scores(cfg, Session(cfg, bench.rep_ids(p), extra=False).run())


def test_one_policy_per_swarm(bench, tmp_path):
    """``--group-map swarm``: BenchMARL's groups "a" and "b", each robot acting by its group's policy."""
    p = {**tiny(bench), "seeds": [0], "group_map": "swarm"}
    bench.run(tmp_path, p)
    (run,) = json.loads((tmp_path / "results.json").read_text())["runs"]
    assert run["frames"] == 20 and len(run["curve"]) == 2 and np.isfinite([pt["reward"] for pt in run["curve"]]).all()
    assert 0 <= run["scores"]["mixing"] <= 1
    with pytest.raises(SystemExit, match="another protocol"):  # the one-group protocol is another
        bench.run(tmp_path, {**p, "group_map": "agents"})
