"""Multi-seed evaluation (evaluate --policy DIR of a train --seeds directory) on fixed replications."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from helpers import tiny_config  # noqa: E402
from swarmwall.experiments.aggregate import iqm  # noqa: E402
from swarmwall.experiments.seed_eval import evaluate_seeds, rollout_scores  # noqa: E402
from swarmwall.rl.checkpoint import POLICY_NAME, save  # noqa: E402
from swarmwall.rl.policy import load_policy  # noqa: E402
from swarmwall.rl.train import init_network, policy_payload  # noqa: E402
from swarmwall.simulation import Session  # noqa: E402

SETS = ["rl.hidden=16", "controller.timer_s=0.5", "run.steps=40", 'controller.precision="fp32"']


@pytest.fixture(scope="module")
def seeds_dir(tmp_path_factory):
    """Two seeds' policies (their initial networks: different weights, fixed) in seed-N dirs."""
    root = tmp_path_factory.mktemp("seeds")
    for s in (0, 1):
        cfg = tiny_config(*SETS, f"run.seed={s}")
        (root / f"seed-{s}").mkdir()
        save(root / f"seed-{s}" / POLICY_NAME, policy_payload(cfg, init_network(cfg), 0))
    return root


def test_every_seed_on_the_same_replications(seeds_dir):
    cfg = tiny_config(*SETS)
    reps = np.array([5, 6, 7])
    res = evaluate_seeds(cfg, {0: seeds_dir / "seed-0", 1: seeds_dir / "seed-1"}, (1, 3), reps, n_boot=200)
    assert res["protocol"]["rep_ids"] == [5, 6, 7] and res["protocol"]["cases"] == [1, 3]
    assert res["protocol"]["timer_s"] == 0.5 and res["protocol"]["steps"] == 40
    # each seed's scores are its own policy's rollout on exactly these replications
    for s in (0, 1):
        c = cfg.replace(**{"run.case": 3, "controller.name": "rl"})
        want = rollout_scores(c, Session(c, reps, load_policy(seeds_dir / f"seed-{s}", "fp32"), extra=False).run())
        for k, v in want.items():
            assert res["seeds"][s][3][k] == v, (s, k)
    c = cfg.replace(**{"run.case": 1, "controller.name": "sm"})
    assert res["sm"][1] == rollout_scores(c, Session(c, reps, extra=False).run())
    assert res["seeds"][0][3] != res["seeds"][1][3]  # two different policies
    # the aggregates are those of the per-seed scores
    seeds = res["seeds"]
    red = [1 - seeds[s][3]["mixing_early"] / res["sm"][3]["mixing_early"] for s in (0, 1)]
    agg = res["aggregates"]
    assert agg["mixing_reduction_case3"]["iqm"] == pytest.approx(np.mean(red))
    assert agg["mixing_reduction_case3"]["probability_of_improvement"] == np.mean([r > 0 for r in red])
    cov = np.array([[seeds[s][c]["coverage"] for c in (1, 3)] for s in (0, 1)])
    assert agg["coverage"]["iqm"] == pytest.approx(iqm(cov)) and agg["coverage"]["cases"] == [1, 3]
    sm_cov = np.array([res["sm"][c]["coverage"] for c in (1, 3)])
    assert agg["coverage"]["probability_of_improvement"] == pytest.approx(np.mean(cov > sm_cov[None]))
    lo, hi = agg["coverage"]["iqm_ci"]
    assert cov.min() - 1e-12 <= lo <= hi <= cov.max() + 1e-12
    assert agg["settling_case1"]["cases"] == [1] and not agg["settling_case1"]["higher_is_better"]


def test_evaluate_command_on_a_seeds_dir(seeds_dir, tmp_path):
    from typer.testing import CliRunner

    from swarmwall.cli import build_app

    args = ["evaluate", "--policy", str(seeds_dir), "--cases", "3", "--reps", "2", "--rep-start", "4",
            "--out", str(tmp_path)]
    for s in ["world.robots_a=6", "world.robots_b=6", *SETS]:
        args += ["--set", s]
    r = CliRunner().invoke(build_app(), args)
    assert r.exit_code == 0, r.output
    assert "seed 0" in r.output and "seed 1" in r.output and "P(RL better)" in r.output
    out = json.loads((tmp_path / "evaluate_seeds.json").read_text())
    assert out["protocol"]["rep_ids"] == [4, 5] and out["protocol"]["cases"] == [3]
    assert sorted(out["seeds"]) == ["0", "1"] and "mixing_reduction_case3" in out["aggregates"]
    assert "settling_case1" not in out["aggregates"]  # case 1 was not evaluated
    assert (tmp_path / "evaluate_seeds.csv").read_text().startswith("controller,seed,case,score,value")
    r = CliRunner().invoke(build_app(), args + ["--case", "3"])
    assert r.exit_code == 2 and "--cases" in r.output


def test_seeds_trained_for_different_lengths_are_named(seeds_dir, tmp_path):
    """Aggregates over a half-trained seed and finished ones are not what they seem: say so."""
    import shutil

    from typer.testing import CliRunner

    from swarmwall.cli import build_app

    mixed = tmp_path / "mixed"
    shutil.copytree(seeds_dir, mixed)
    cfg = tiny_config(*SETS, "run.seed=1")
    save(mixed / "seed-1" / POLICY_NAME, policy_payload(cfg, init_network(cfg), 1500))
    args = ["evaluate", "--policy", str(mixed), "--cases", "3", "--reps", "1", "--out", str(tmp_path / "o")]
    for s in ["world.robots_a=6", "world.robots_b=6", *SETS]:
        args += ["--set", s]
    r = CliRunner().invoke(build_app(), args)
    assert r.exit_code == 0, r.output
    assert "different numbers of steps (seed 0: 0 steps, seed 1: 1,500 steps)" in " ".join(r.output.split())
    assert json.loads((tmp_path / "o" / "evaluate_seeds.json").read_text())["training_steps"] == {"0": 0, "1": 1500}
