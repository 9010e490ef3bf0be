"""``swarmwall simulate`` end to end, and its one-line errors with exit code 2."""

import json
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from swarmwall.cli import build_app
from swarmwall.config import load_config
from swarmwall.simulation import run

runner = CliRunner()


def invoke(*args):
    return runner.invoke(build_app(), list(args))


def test_simulate_writes_metrics_manifest_positions_and_snapshot(tmp_path):
    out = tmp_path / "run"
    res = invoke("simulate", "--controller", "sm", "--case", "2", "--timer", "0", "--reps", "3", "--steps", "40",
                 "--seed", "4", "--out", str(out), "--save-positions", "--save-every", "10",
                 "--set", "world.robots_b=20")
    assert res.exit_code == 0, res.output
    table = pq.read_table(out / "metrics.parquet")
    cols = table.column_names
    for c in ("controller", "timer_s", "case", "rep", "step", "coverage_a", "coverage_b", "mixing",
              "n_moving", "n_walling", "n_avoiding"):
        assert c in cols
    assert table.num_rows == 3 * 41
    man = json.loads((out / "manifest.json").read_text())
    assert man["config"]["world"]["robots_b"] == 20 and man["config"]["controller"]["timer_s"] == 0
    assert man["wall_time_s"] > 0 and "numba" in man["versions"]
    pos = np.load(out / "positions.npz")
    assert pos["positions"].shape == (3, 5, 50, 2) and pos["positions"].dtype == np.float32
    assert list(pos["steps"]) == [0, 10, 20, 30, 40]
    assert list(pos["swarm"]).count(1) == 20
    assert (out / "snapshot.png").stat().st_size > 1000
    # the stored numbers are the simulator's
    cfg = load_config(None, ["run.case=2", "controller.timer_s=0", "run.steps=40", "run.seed=4", "world.robots_b=20"])
    roll = run(cfg, reps=3)
    mix = np.array(table.column("mixing").to_pylist()).reshape(3, 41)
    np.testing.assert_array_equal(mix, roll.metric("mixing"))
    walls = np.array(table.column("n_walling").to_pylist()).reshape(3, 41)
    np.testing.assert_array_equal(walls, roll.metric("n_walling"))


@pytest.mark.parametrize("args, message", [
    (["--set", "world.dt=-1"], "world.dt"),
    (["--set", "world.speeed=1"], "unknown key"),
    (["--controller", "nope"], "unknown controller"),
    (["--case", "4", "--set", "world.robots_b=200"], "cannot fit"),
    (["--case", "9"], "unknown layout"),
    (["--reps", "0"], "run.reps"),
    (["--config", "/nonexistent/x.toml"], "not found"),
])
def test_bad_input_one_line_exit_2(tmp_path, args, message):
    res = invoke("simulate", "--out", str(tmp_path / "o"), "--steps", "5", "--reps", "1", *args)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0], res.output


@pytest.mark.parametrize("argv", [
    ["simulate", "--case", "9", "--steps", "5", "--reps", "1"],
    ["reproduce", "--cases", "9", "--quick", "--controllers", "sm"],
    ["sweep", "--param", "sensing.sigma_d", "--values", "0", "--cases", "9", "--controllers", "sm"],
    ["train", "--set", "rl.cases=[9]", "--steps", "10"],
    ["train", "--seeds", "0-1", "--set", "rl.cases=[9]", "--steps", "10"],
])
def test_an_unknown_layout_fails_before_anything_is_written(tmp_path, argv):
    out = tmp_path / "o"
    res = invoke(*argv, "--out", str(out))
    assert res.exit_code == 2, res.output
    assert res.output.strip().startswith("error: unknown layout 9"), res.output
    # nothing a rerun with the right layout would have to overwrite (a manifest, a seed directory)
    assert not out.exists() or not any(out.rglob("*")), sorted(out.rglob("*"))


def test_the_viewer_refuses_an_unknown_layout_before_opening_a_window():
    res = invoke("view", "--case", "9")
    assert res.exit_code == 2 and res.output.strip().startswith("error: unknown layout 9"), res.output


def test_unwritable_output_is_a_one_line_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    res = invoke("simulate", "--out", str(blocker / "sub"), "--steps", "5", "--reps", "1")
    assert res.exit_code == 2
    assert res.output.strip().startswith("error: cannot write to output directory")


def test_console_script_exit_code():
    res = subprocess.run([sys.executable, "-m", "swarmwall.cli", "simulate", "--out", "/tmp/x", "--set",
                          "world.dt=0"], capture_output=True, text=True)
    assert res.returncode == 2 and res.stderr.strip().startswith("error:") and "Traceback" not in res.stderr


def test_results_are_readable_by_others(tmp_path):
    res = invoke("simulate", "--out", str(tmp_path / "o"), "--steps", "3", "--reps", "1")
    assert res.exit_code == 0, res.output
    for name in ("metrics.parquet", "manifest.json"):
        assert (tmp_path / "o" / name).stat().st_mode & 0o044 == 0o044, name
