"""``swarmwall.robot``: one robot's controller, replayed robot by robot against the batched
simulator (every decision, timer, moving bit and heading of every robot at every step), its
numba-free generator against ``swarmwall.rng``, and its import without numba or torch."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import fields

import numpy as np
import pytest

from swarmwall import rng as sim_rng
from swarmwall.config import load_config
from swarmwall.controllers import rl, rl_seek, sm
from swarmwall.robot import RL_MODES, RL_SEEK_MODES, SM_STATES, OnnxPolicy, RLController, RobotParams, SMController
from swarmwall.robot import controllers as robot_ctrl
from swarmwall.robot import rng as robot_rng
from swarmwall.robot.behaviours import wrap_angle
from swarmwall.simulation import Session
from swarmwall.world.params import kernel_params


def test_counter_generator_is_the_simulators_bit_for_bit():
    gen = np.random.default_rng(1)
    fields_ = gen.integers(0, 2**62, (4000, 6))
    fields_[:2000, 1:] %= 5000  # small keys, as real replications, steps and robots are
    for f in fields_.tolist():
        h = robot_rng.key(*f)
        assert h == int(sim_rng.key(*f))
        assert robot_rng.to_unit(h) == sim_rng.to_unit(np.uint64(h))
        assert robot_rng.normal(*f) == sim_rng.normal(*f)
    # the tails of the inverse normal CDF (p < 0.02425 or > 1 - 0.02425) are hit too
    assert sum(abs(robot_rng.normal(*f)) > 1.97 for f in fields_.tolist()) > 100
    assert robot_rng.CRW == sim_rng.CRW


def test_codes_and_params_match_the_simulator(tmp_path):
    assert SM_STATES == sm.STATES and RL_MODES == rl.MODES and RL_SEEK_MODES == rl_seek.MODES
    assert robot_ctrl.SEEK_NESTMATE == rl_seek.SEEK_NESTMATE
    assert (robot_ctrl.SM_MOVING, robot_ctrl.SM_WALLING, robot_ctrl.SM_AVOIDING) == (sm.MOVING, sm.WALLING,
                                                                                     sm.AVOIDING)
    assert (robot_ctrl.AVOID_NESTMATE, robot_ctrl.AVOID_NON_NESTMATE, robot_ctrl.STANDSTILL,
            robot_ctrl.RANDOM_WALK) == (rl.AVOID_NESTMATE, rl.AVOID_NON_NESTMATE, rl.STANDSTILL, rl.RANDOM_WALK)
    cfg = load_config(None, ["controller.timer_s=2.0"])
    p = RobotParams.from_config(cfg)
    kp = kernel_params(cfg)
    assert all(getattr(p, f.name) == getattr(kp, f.name) for f in fields(p)) and p.timer_steps == 20
    p.save(tmp_path / "p.json")
    assert RobotParams.load(tmp_path / "p.json") == p
    older = {k: v for k, v in json.loads((tmp_path / "p.json").read_text()).items() if k != "nestmate_reset"}
    (tmp_path / "older.json").write_text(json.dumps(older))  # written before the field existed
    assert RobotParams.load(tmp_path / "older.json") == p
    off = RobotParams.from_config(load_config(None, ["controller.nestmate_reset=false"]))
    off.save(tmp_path / "off.json")
    assert RobotParams.load(tmp_path / "off.json").nestmate_reset is False
    (tmp_path / "bad.json").write_text('{"dt": 0.1}')
    with pytest.raises(ValueError, match="lack"):
        RobotParams.load(tmp_path / "bad.json")


def record(cfg, rep: int, steps: int, policy=None) -> list[dict]:
    """Every robot's readings and heading before each step, and its state after it."""
    s = Session(cfg, np.array([rep]), policy, extra=False)
    frames = []
    for _ in range(steps):
        r, st = s.readings, s.state
        before = {"dist": r.dist[0].copy(), "aoa": r.aoa[0].copy(), "same": r.same[0].copy(),
                  "moving": r.moving[0].copy(), "valid": r.valid[0].copy(), "heading": st.heading[0].copy()}
        s.step()
        st = s.state
        frames.append({**before, "ctrl": st.ctrl[0].copy(), "timer": st.timer[0].copy(),
                       "bit": st.moving[0].copy(), "after": st.heading[0].copy(), "vel": st.vel[0].copy(),
                       "pos": st.pos[0].copy()})
    return frames


def replay(frames, controllers, cfg) -> dict[str, int]:
    """Feed every robot its recorded readings and heading; compare each decision with the
    simulator's. Returns counts of what was seen, so that a test can require variety."""
    lo, hi = cfg.world.radius, cfg.world.arena - cfg.world.radius
    seen = {"decisions": 0, "reflected": 0, "modes": set(), "timer_resets": 0}
    for t, f in enumerate(frames):
        for i, ctrl in enumerate(controllers):
            n = int(f["valid"][i].sum())
            readings = list(zip(f["dist"][i, :n].tolist(), f["aoa"][i, :n].tolist(), f["same"][i, :n].tolist(),
                                f["moving"][i, :n].tolist(), strict=True))
            old_timer = ctrl.timer
            d = ctrl.step(readings, float(f["heading"][i]))
            where = f"step {t}, robot {i}"
            assert d.mode == f["ctrl"][i], where
            assert d.timer == f["timer"][i], where
            assert d.moving == f["bit"][i], where
            h = d.heading
            x, y = f["pos"][i]
            at_wall = x in (lo, hi) or y in (lo, hi)
            # walls reflect the decided heading (pi - h and/or -h) of a robot that ran into them
            reflections = {wrap_angle(math.pi - h), wrap_angle(-h), wrap_angle(-(math.pi - h))}
            allowed = {h} | (reflections if at_wall else set())
            assert f["after"][i] in allowed, (where, h, f["after"][i])
            vx, vy = abs(d.speed * math.cos(h)), abs(d.speed * math.sin(h))
            assert (abs(f["vel"][i, 0]), abs(f["vel"][i, 1])) == (vx, vy), where
            seen["decisions"] += 1
            seen["reflected"] += int(f["after"][i] != h)
            seen["modes"].add(d.name)
            seen["timer_resets"] += int(old_timer > 0 and d.timer >= old_timer)
    return seen


@pytest.mark.parametrize(("case", "timer", "reset"), [(3, 3.0, True), (4, 3.0, True), (5, 0.0, True),
                                                     (3, 3.0, False)])
def test_sm_replay_robot_by_robot(case, timer, reset):
    cfg = load_config(None, [f"run.case={case}", 'controller.name="sm"', f"controller.timer_s={timer}",
                             "run.seed=5", f"controller.nestmate_reset={str(reset).lower()}"])
    frames = record(cfg, rep=2, steps=250)
    params = RobotParams.from_config(cfg)
    ctrls = [SMController(params, robot=i, seed=5, rep=2) for i in range(cfg.n_robots)]
    seen = replay(frames, ctrls, cfg)
    assert seen["decisions"] == 250 * cfg.n_robots
    assert seen["modes"] == set(SM_STATES) and seen["reflected"] > 0  # the wall path was exercised too
    if timer > 0:  # moving nestmates did reset walling timers, unless told not to
        assert (seen["timer_resets"] > 0) == reset


def test_rl_replay_robot_by_robot_with_the_onnx_policy(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (the onnx extra)")
    from swarmwall.rl.export import export
    from swarmwall.rl.policy import load_policy

    export(None, tmp_path / "policy.onnx")
    policy = OnnxPolicy(tmp_path / "policy.onnx")
    cfg = load_config(None, ["run.case=3", 'controller.name="rl"', "run.seed=5"])
    params = RobotParams.from_config(cfg)
    assert (policy.k, policy.uwb_range, policy.modes) == (params.k, params.uwb_range, RL_MODES)
    frames = record(cfg, rep=1, steps=200, policy=load_policy(None, precision="fp32"))  # the exact fp32 torch path
    ctrls = [RLController(params, policy, robot=i, seed=5, rep=1) for i in range(cfg.n_robots)]
    seen = replay(frames, ctrls, cfg)  # the robots run onnxruntime
    assert seen["decisions"] == 200 * cfg.n_robots
    assert {"standstill", "avoid_non_nestmate"} <= seen["modes"]


def seek_standin(tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """A deterministic five-mode policy: seek the nestmates when no non-nestmate is sensed, else
    walls or avoids as ``helpers.standin_policy``; alone, seek too (the random walk then)."""
    other = mask & (tokens[..., 2] < 0.5)
    near = (other & (tokens[..., 0] < 0.3)).any(axis=-1)
    act = np.where(other.any(axis=-1), rl.AVOID_NON_NESTMATE, rl_seek.SEEK_NESTMATE)
    return np.where(near, rl.STANDSTILL, act).astype(np.int8)


def test_rl_seek_replay_robot_by_robot():
    cfg = load_config(None, ["run.case=3", 'controller.name="rl_seek"', "run.seed=5", 'rl.controller="rl_seek"'])
    frames = record(cfg, rep=0, steps=120, policy=seek_standin)
    params = RobotParams.from_config(cfg)
    one = lambda tokens, mask: int(seek_standin(tokens, mask)[0])  # noqa: E731
    ctrls = [RLController(params, one, robot=i, seed=5, rep=0, modes=RL_SEEK_MODES) for i in range(cfg.n_robots)]
    seen = replay(frames, ctrls, cfg)
    assert seen["decisions"] == 120 * cfg.n_robots
    assert {"seek_nestmate", "standstill", "avoid_non_nestmate"} <= seen["modes"]
    with pytest.raises(ValueError, match=r"not a mode 0\.\.3"):  # the paper's four: mode 4 is refused
        RLController(params, lambda t, m: 4).step([], 0.0)
    with pytest.raises(robot_ctrl.ConfigError, match="not avoid_nestmate, walk"):
        RLController(params, one, modes=("avoid_nestmate", "walk"))


def test_rl_controller_rules():
    params = RobotParams.from_config(load_config(None, ["controller.timer_s=0.5"]))
    asked = []

    def policy(tokens, mask):
        asked.append((tokens.copy(), mask.copy()))
        return rl.STANDSTILL

    c = RLController(params, policy, robot=3)
    d = c.step([(1.5, 0.5, 1, 1), (2.4, -3.0, 0, 0)], heading=0.2)
    assert (d.name, d.speed, d.moving, d.timer, d.heading) == ("standstill", 0.0, 0, 4, 0.2)
    tok, mask = asked[0]
    assert tok.dtype == np.float32 and tok.shape == (1, 7, 3) and mask.tolist() == [[1, 1, 0, 0, 0, 0, 0]]
    np.testing.assert_array_equal(tok[0, 1], np.float32([2.4 / 3.0, -3.0 / np.pi, 0.0]))
    for left in (3, 2, 1, 0):  # committed: the policy is not asked
        assert c.step([], 0.2).timer == left
    assert len(asked) == 1
    c.step([], 0.2)
    assert len(asked) == 2
    c.step([(0.5, 0.0, 1, 1)], 0.2)  # a moving nestmate within r_enc holds the standstill
    assert c.timer == 4
    c2 = RLController(params, lambda t, m: 7)
    with pytest.raises(ValueError, match=r"not a mode 0\.\.3"):
        c2.step([], 0.0)
    many = [(d, 0.0, 1, 1) for d in (2.9, 2.8, 0.4, 1.0, 2.5, 2.0, 1.5, 2.2, 0.9)]
    c3 = RLController(params, policy)
    c3.step(many, 0.0)  # more than K: the K nearest, nearest first
    np.testing.assert_allclose(asked[-1][0][0, :, 0] * 3.0, [0.4, 0.9, 1.0, 1.5, 2.0, 2.2, 2.5], rtol=1e-6)


def test_imports_with_numpy_alone():
    code = ("import sys\n"
            "for m in ('numba', 'torch', 'pydantic', 'onnxruntime', 'llvmlite'): sys.modules[m] = None\n"
            "from swarmwall.robot import RobotParams, SMController\n"
            "p = RobotParams(dt=0.1, speed=0.2, crw_sigma=0.2, k=7, uwb_range=3.0, r_enc=1.0, safe_dist=1.5,\n"
            "                r_avoid=0.3, timer_steps=30)\n"
            "d = SMController(p, robot=1).step([(0.8, 0.3, 0, 1)], 0.0)\n"
            "print(d.name, d.timer)\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["walling", "30"]
