"""A controller of another package (examples/controller-plugin), found through its entry point the
way an installed one is, runs through every front end on the path of the built-in controllers."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from helpers import hand_state, tiny_config
from swarmwall import config as config_module
from swarmwall import controllers as registry
from swarmwall.cli import build_app
from swarmwall.config import ConfigError, load_config
from swarmwall.errors import StateCodeError
from swarmwall.kernel.columns import N_METRICS
from swarmwall.kernel.rollout import advance, bind, run_block
from swarmwall.kernel.sense import sense
from swarmwall.simulation import Session, make_state
from swarmwall.world.params import kernel_params

PLUGIN = Path(__file__).resolve().parents[1] / "examples" / "controller-plugin"
runner = CliRunner()


def fake_install(site: Path) -> None:
    """What ``pip install`` of the example leaves for importlib.metadata: a dist-info directory with
    its entry point, on a path next to the module's."""
    info = site / "swarmwall_retreat-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: swarmwall-retreat\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text("[swarmwall.controllers]\nretreat = swarmwall_retreat\n")


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    site = tmp_path_factory.mktemp("site")
    fake_install(site)
    paths = [str(PLUGIN), str(site)]
    sys.path[:0] = paths
    registry._loaded_plugins = False
    try:
        yield os.pathsep.join(paths)
    finally:
        del sys.path[:2]
        registry.CONTROLLERS.pop("retreat", None)
        config_module._PLUGIN_SECTIONS.pop("retreat", None)
        registry._loaded_plugins = False
        sys.modules.pop("swarmwall_retreat", None)


def invoke(*args):
    res = runner.invoke(build_app(), [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


def test_listed_with_states_config_keys_and_origin(plugin):
    out = invoke("controllers").output
    block = out[out.index("retreat:"):]
    assert "states:  roaming, retreating" in block
    assert "retreat.flee_dist, retreat.speed_frac" in block
    assert "swarmwall-retreat 0.1.0 (entry point retreat = swarmwall_retreat)" in block
    for name in ("sm", "rl", "crw", "potential", "minimal"):
        assert f"\n{name}: " in "\n" + out and "from:    swarmwall" in out


def test_a_fresh_process_finds_it_through_the_entry_point(plugin):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([plugin, os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-m", "swarmwall.cli", "controllers"], env=env, capture_output=True,
                         text=True, check=True).stdout
    assert "retreat: move straight away" in out


def test_its_config_section_is_typed_and_range_checked(plugin):
    registry.get_controller("retreat")
    cfg = load_config(None, ['controller.name="retreat"', "retreat.flee_dist=0.7"])
    assert cfg.section("retreat").flee_dist == 0.7
    assert cfg.to_dict()["retreat"] == {"flee_dist": 0.7, "speed_frac": 1.0}
    assert load_config(None).digest() == load_config(None).replace(**{"run.seed": 0}).digest()
    assert "retreat" not in load_config(None).to_dict()  # a config that does not use it dumps as before
    with pytest.raises(ConfigError, match=r"retreat.flee_dist: Input should be greater than 0"):
        load_config(None, ["retreat.flee_dist=-1"])
    with pytest.raises(ConfigError, match=r"retreat.nope: unknown key"):
        load_config(None, ["retreat.nope=1"])


def test_it_retreats_from_a_non_nestmate(plugin):
    cfg = load_config(None, ['controller.name="retreat"', "sensing.sigma_d=0", "sensing.sigma_aoa_deg=0",
                             "world.crw_sigma=0"])
    p, ctl = kernel_params(cfg), bind("retreat", cfg)
    s = hand_state([[5.0, 5.0], [6.0, 5.0], [2.0, 2.0]], [0, 1, 0], headings=[0.0, 0.0, 0.0])
    s1, m = advance(s, sense(s, p), p, ctl)
    assert list(s1.ctrl[0]) == [1, 1, 0]  # the pair retreats; the lone robot roams
    assert s1.pos[0, 0, 0] < 5.0 and s1.pos[0, 1, 0] > 6.0  # straight away from each other
    np.testing.assert_allclose(np.linalg.norm(s1.vel[0], axis=1), p.speed)


def test_its_block_loop_equals_its_steps(plugin):
    cfg = tiny_config('controller.name="retreat"', "run.seed=3", "sensing.p_loss=0.1")
    p, ctl = kernel_params(cfg), bind("retreat", cfg)
    state = make_state(cfg, np.array([0, 5]))
    out = np.empty((2, 30, N_METRICS))
    block = run_block(state, p, ctl, 30, out)
    s = state
    for t in range(30):
        s, m = advance(s, sense(s, p), p, ctl)
        np.testing.assert_array_equal(m, out[:, t])
    for f in ("pos", "heading", "vel", "ctrl", "timer", "moving", "still"):
        np.testing.assert_array_equal(getattr(s, f), getattr(block, f))


def test_simulate(plugin, tmp_path):
    invoke("simulate", "--controller", "retreat", "--case", 5, "--reps", 2, "--steps", 40, "--out", tmp_path / "s",
           "--set", "world.robots_a=10", "--set", "world.robots_b=10", "--set", "retreat.flee_dist=1.0")
    t = pq.read_table(tmp_path / "s" / "metrics.parquet").to_pandas()
    assert {"n_roaming", "n_retreating", "mixing"} <= set(t.columns)
    assert (t["n_roaming"] + t["n_retreating"] == 20).all() and t["n_retreating"].max() > 0


def test_reproduce_has_it_beside_the_sm(plugin, tmp_path):
    invoke("reproduce", "--out", tmp_path / "r", "--controllers", "sm,retreat", "--cases", 1, "--timers", 3,
           "--reps", 2, "--steps", 40, "--sweep-step", 0, "--set", "world.robots_a=10", "--set",
           "world.robots_b=10")
    report = (tmp_path / "r" / "report.md").read_text()
    assert "retreat" in report and "sm" in report


def test_sweep(plugin, tmp_path):
    invoke("sweep", "--param", "retreat.flee_dist", "--values", "0.5,2", "--controllers", "retreat,crw",
           "--cases", 3, "--reps", 2, "--steps", 20, "--out", tmp_path / "w")
    assert "| retreat | 3 | 2 |" in (tmp_path / "w" / "summary.md").read_text()


def test_viewer_headless(plugin, tmp_path):
    pytest.importorskip("pygame")
    from swarmwall.viz.viewer import Viewer

    v = Viewer(load_config(None, ['controller.name="retreat"']), size=320, panel=200, max_fps=0, shots_dir=tmp_path)
    try:
        for _ in range(3):
            v.tick()
        assert v.world.step_index == 3
        frame = v.frame_array()
        assert frame.ndim == 3 and frame.std() > 0
    finally:
        v.close()


def test_pettingzoo_env(plugin):
    pytest.importorskip("pettingzoo")
    from swarmwall.env import parallel_env

    env = parallel_env(tiny_config(), controller="retreat", max_cycles=5)
    obs, infos = env.reset(seed=1)
    for _ in range(5):
        obs, rew, term, trunc, infos = env.step({a: 0 for a in env.agents})
    assert all(trunc.values()) and len(obs) == len(env.possible_agents) == 12


def test_an_entry_point_that_is_not_a_controller_is_one_line(plugin, tmp_path, monkeypatch):
    bad = tmp_path / "bad"
    info = bad / "broken-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[swarmwall.controllers]\nbroken = json\n")
    monkeypatch.syspath_prepend(str(bad))
    monkeypatch.setattr(registry, "_loaded_plugins", False)
    res = runner.invoke(build_app(), ["controllers"])
    assert res.exit_code == 2 and "is not a controller" in res.output and "broken 1.0" in res.output
    registry.CONTROLLERS.pop("broken", None)


def minimal_in_python(readings, state, wp, cp):
    """The ``minimal`` controller as a plain-Python vectorised prototype (``ControllerSpec.python``)."""
    from swarmwall.controllers.minimal import KIN, NON_KIN, NOTHING

    r = readings
    seen_by = (r.valid != 0) & (np.abs(r.aoa) <= cp.beam) & (r.dist <= cp.sensor_range)
    nearest = np.where(seen_by, r.dist, np.inf).argmin(axis=-1)
    same = np.take_along_axis(r.same, nearest[..., None], -1)[..., 0]
    seen = np.where(seen_by.any(axis=-1), np.where(same == 1, KIN, NON_KIN), NOTHING)
    left = np.array([cp.nothing_l, cp.kin_l, cp.other_l])[seen] * wp.speed
    right = np.array([cp.nothing_r, cp.kin_r, cp.other_r])[seen] * wp.speed
    v = 0.5 * (left + right)
    omega = (right - left) / cp.wheel_base
    return seen, 0, state.heading + omega * wp.dt, v, v != 0.0


def test_a_plain_python_controller_steps_like_its_kernel_twin():
    from swarmwall.config import MinimalConfig
    from swarmwall.controllers import minimal
    from swarmwall.controllers.api import EXTRA, ControllerSpec

    spec = ControllerSpec("minimal_py", minimal.STATES, EXTRA[:3], needs_policy=False, python=minimal_in_python,
                          params=minimal.params, section="minimal", config=MinimalConfig,
                          description="the minimal controller, in NumPy")
    registry.register(spec)
    try:
        cfg = tiny_config("run.seed=2", "run.case=3", "sensing.p_loss=0.1", "minimal.beam_deg=40")
        kernel = Session(cfg.replace(**{"controller.name": "minimal"}), 3).run(40)
        python = Session(cfg.replace(**{"controller.name": "minimal_py"}), 3).run(40)
        assert python.names == kernel.names
        np.testing.assert_array_equal(python.metrics, kernel.metrics)
        for f in ("pos", "heading", "vel", "ctrl", "moving", "still"):
            np.testing.assert_array_equal(getattr(python.final, f), getattr(kernel.final, f))
        # a state code out of range stops the run with the step it came at (the CLI: one line, exit 2)
        registry.register(replace(spec, name="bad_py", python=lambda r, s, wp, cp: (
            np.where(s.step >= 2, 3, 0), 0, s.heading, 0.0, 0)))
        with pytest.raises(StateCodeError, match=r"'bad_py': its python decisions .* outside 0\.\.2 at step 3 "
                                                 r"\(codes 3\)"):
            Session(cfg.replace(**{"controller.name": "bad_py"}), 3).run(5)
    finally:
        registry.CONTROLLERS.pop("minimal_py", None)
        registry.CONTROLLERS.pop("bad_py", None)


def test_a_plug_in_chunk_is_bound_to_its_code_and_resolved_section(plugin):
    """A plug-in's defaults are not in a dump that leaves its section out, and its code is not the
    package's: a stored chunk of it records both, so neither can change under stored results."""
    from swarmwall.experiments.plan import build_plan, chunk_identity, identity_difference

    plan = build_plan(tiny_config(), controllers=("sm", "retreat"), cases=(1,), timers=(3.0,), n_reps=2, steps=5)
    by_ctrl = {c.controller: c for c in plan.cells}
    sm = chunk_identity(plan, plan.chunks(by_ctrl["sm"])[0], None)
    ident = chunk_identity(plan, plan.chunks(by_ctrl["retreat"])[0], None)
    assert "controller" not in sm  # built-in digests unchanged
    rec = ident["controller"]
    assert rec["source"].startswith("swarmwall-retreat") and len(rec["code"]) == 16
    assert rec["params"] == registry.get_controller("retreat").config().model_dump(mode="json")
    assert identity_difference(ident, ident) is None
    for change in ({"code": "0" * 16}, {"params": {**rec["params"], "flee_dist": 99.0}}):
        other = {**ident, "controller": {**rec, **change}}
        assert "plug-in controller" in identity_difference(other, ident)
