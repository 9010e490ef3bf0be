"""``swarmwall sweep``: cells equal direct simulations, resume, summary, figure, one-line errors."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from swarmwall.cli import build_app
from swarmwall.config import load_config
from swarmwall.experiments.param_sweep import SUMMARY_METRICS, build_param_sweep_plan, parse_values
from swarmwall.experiments.plan import ExperimentError
from swarmwall.experiments.results import cell_array
from swarmwall.simulation import run

runner = CliRunner()
ARGS = ["sweep", "--param", "sensing.p_loss", "--values", "0,0.4", "--controllers", "crw,minimal",
        "--cases", "3", "--reps", "3", "--steps", "20", "--chunk-reps", "2"]


def invoke(*args):
    return runner.invoke(build_app(), list(args))


def test_sweep_cells_are_the_direct_simulations_and_resume(tmp_path):
    out = tmp_path / "sw"
    res = invoke(*ARGS, "--out", str(out))
    assert res.exit_code == 0, res.output
    plan = build_param_sweep_plan(load_config(), "sensing.p_loss", (0, 0.4), controllers=("crw", "minimal"),
                                  cases=(3,), n_reps=3, steps=20, chunk_reps=2)
    assert len(plan.cells) == 4
    for cell in plan.cells:
        cfg = load_config(None, [f'controller.name="{cell.controller}"', "run.case=3", "run.reps=3",
                                 "run.steps=20", f"sensing.p_loss={cell.value}"])
        roll = run(cfg)
        reps, vals = cell_array(out, cell.id, roll.names)
        np.testing.assert_array_equal(reps, [0, 1, 2])
        np.testing.assert_array_equal(vals, roll.metrics)
        labels = pq.read_table(next((out / "cells" / cell.id).glob("*.parquet")), columns=["param", "value"])
        assert set(labels.column("param").to_pylist()) == {"sensing.p_loss"}
        assert set(labels.column("value").to_pylist()) == {float(cell.value)}
    # packet loss changes what the robots do
    a, b = (cell_array(out, c.id, ["mixing"])[1] for c in plan.cells[2:])
    assert not np.array_equal(a, b)

    table = pq.read_table(out / "summary.parquet").to_pydict()
    assert len(table["metric"]) == 4 * len(SUMMARY_METRICS)
    i = next(k for k in range(len(table["metric"]))
             if table["metric"][k] == "mixing" and table["controller"][k] == "crw" and table["value"][k] == "0.4")
    _, mix = cell_array(out, plan.cells[1].id, ["mixing"])
    # the settled level: the last ceil(10% of the 20 steps) = 2 steps; step 0 (the layout) never counts
    per_rep = mix[:, 19:, 0].mean(axis=1)
    assert table["mean"][i] == pytest.approx(per_rep.mean())
    assert table["std"][i] == pytest.approx(per_rep.std(ddof=1))
    assert (out / "sweep.png").stat().st_size > 10_000 and "| crw | 3 | 0.4 |" in (out / "summary.md").read_text()

    # a rerun finds every chunk done and rewrites none
    files = {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*.parquet")}
    assert len(files) == 8  # 4 cells x 2 chunks
    (next(iter(files))).unlink()  # lose one chunk: only it is redone
    res = invoke(*ARGS, "--out", str(out))
    assert res.exit_code == 0, res.output
    redone = [p for p, t in files.items() if not p.exists() or p.stat().st_mtime_ns != t]
    assert redone == [next(iter(files))]
    assert next(iter(files)).exists()


def test_changed_sweep_is_refused_without_force(tmp_path):
    out = tmp_path / "sw"
    assert invoke(*ARGS, "--out", str(out)).exit_code == 0
    res = invoke(*ARGS[:4], "0,0.3", *ARGS[5:], "--out", str(out))
    assert res.exit_code == 2 and "different configuration" in res.output
    assert invoke(*ARGS[:4], "0,0.3", *ARGS[5:], "--out", str(out), "--force").exit_code == 0


@pytest.mark.parametrize("args, message", [
    (["--param", "sensing.nope", "--values", "1"], "sensing has no 'nope'"),
    (["--param", "sensing", "--values", "1"], "section.key"),
    (["--param", "world", "--values", "1"], "section.key"),
    (["--param", "sensing.sigma_d", "--values", "-1"], "greater than or equal to 0"),
    (["--param", "controller.name", "--values", "sm"], "axis of the sweep"),
    (["--param", "sensing.sigma_d", "--values", "0.1,0.1"], "twice"),
    (["--param", "sensing.sigma_d", "--values", "0.1", "--controllers", "nope"], "unknown controller"),
    (["--param", "sensing.sigma_d", "--values", "0.1", "--cases", "x"], "comma-separated"),
])
def test_bad_sweeps_fail_in_one_line(tmp_path, args, message):
    res = invoke("sweep", *args, "--out", str(tmp_path / "x"))
    assert res.exit_code == 2
    assert message in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1


def test_values_parse_as_toml():
    assert parse_values("0, 0.5,2") == (0, 0.5, 2)
    assert parse_values('"sm";"crw"') == ("sm", "crw")
    assert parse_values("[1, 2];[3, 4]") == ([1, 2], [3, 4])
    with pytest.raises(ExperimentError):
        parse_values(" , ")


def test_sweeping_swarm_sizes_labels_the_cells():
    plan = build_param_sweep_plan(load_config(), "world.robots_b", (10, 40), controllers=("sm",), cases=(1,),
                                  n_reps=1, steps=5)
    assert [c.robots_b for c in plan.cells] == [10, 40]
    assert [c.config(plan.base).world.robots_b for c in plan.cells] == [10, 40]
