"""The nestmate-seeking mode set (controllers.rl_seek, rl.controller = "rl_seek"; docs/seek-modes.md)."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import hand_state, noiseless_params, tiny_config, tiny_rl
from swarmwall.controllers import get_controller, rl, rl_seek
from swarmwall.kernel.rollout import step

A, B = 0, 1
SEEK = rl_seek.SEEK_NESTMATE


def test_the_variant_is_the_four_modes_plus_seek():
    spec = get_controller("rl_seek")
    assert spec.needs_policy and spec.n_modes == 5 == len(spec.marks)
    assert spec.states[:4] == rl.MODES and spec.states[SEEK] == "seek_nestmate"
    assert get_controller("rl").n_modes == 4


def test_seek_moves_towards_the_sensed_nestmates():
    p = noiseless_params()
    # robot 0 (A) faces up; its nestmates are to its right (1 m) and above-right: the mean bearing
    # is 22.5 degrees above the x axis; robot 3 (B) is to its left and changes nothing
    pos = [[5.0, 5.0], [6.0, 5.0], [5.0 + 1 / np.sqrt(2), 5.0 + 1 / np.sqrt(2)], [3.5, 5.0]]
    s = hand_state(pos, [A, A, A, B], headings=[np.pi / 2] * 4)
    actions = np.array([[SEEK, 2, 2, 2]], np.int8)  # the others stand still
    s1, _ = step(s, p, "rl_seek", actions)
    assert s1.ctrl[0, 0] == SEEK and s1.moving[0, 0] == 1
    assert s1.heading[0, 0] == pytest.approx(np.pi / 8)
    d = s1.pos[0, 0] - s.pos[0, 0]
    assert np.hypot(*d) == pytest.approx(p.speed * p.dt)
    for j in (1, 2):  # nearer to both nestmates, farther from the non-nestmate
        assert np.hypot(*(s1.pos[0, 0] - s.pos[0, j])) < np.hypot(*(s.pos[0, 0] - s.pos[0, j]))
    assert np.hypot(*(s1.pos[0, 0] - s.pos[0, 3])) > 1.5
    # the same robot with AVOID_NESTMATE heads the opposite way
    s2, _ = step(s, p, "rl_seek", np.array([[rl.AVOID_NESTMATE, 2, 2, 2]], np.int8))
    assert s2.heading[0, 0] == pytest.approx(np.pi / 8 - np.pi)


def test_seek_with_no_nestmate_is_the_random_walk_and_collision_avoidance_overrides_it():
    p = noiseless_params(**{"world__crw_sigma": 0.3})
    # alone with a non-nestmate: the CRW draw of RANDOM_WALK, in state SEEK
    s = hand_state([[5.0, 5.0], [7.0, 5.0]], [A, B], headings=[0.3, 0.0])
    seek, _ = step(s, p, "rl_seek", np.array([[SEEK, 2]], np.int8))
    walk, _ = step(s, p, "rl_seek", np.array([[rl.RANDOM_WALK, 2]], np.int8))
    assert seek.ctrl[0, 0] == SEEK and walk.ctrl[0, 0] == rl.RANDOM_WALK
    assert seek.heading[0, 0] == walk.heading[0, 0] != 0.3
    np.testing.assert_array_equal(seek.pos[0, 0], walk.pos[0, 0])
    # a nestmate 0.25 m ahead (inside r_avoid): the safety layer turns the seeker straight away
    s = hand_state([[5.0, 5.0], [5.25, 5.0], [8.0, 8.0]], [A, A, B], headings=[0.0, 0.0, 0.0])
    s1, _ = step(s, p, "rl_seek", np.array([[SEEK, 2, 2]], np.int8))
    assert abs(s1.heading[0, 0]) == pytest.approx(np.pi)


def test_a_bad_mode_set_is_a_one_line_error(tmp_path):
    from typer.testing import CliRunner

    from swarmwall.cli import build_app

    res = CliRunner().invoke(build_app(), ["train", "--out", str(tmp_path / "t"), "--set", 'rl.controller="sm"'])
    assert res.exit_code == 2
    lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "rl.controller" in lines[0] and "rl_seek" in lines[0]


def test_the_mode_set_is_left_out_of_dumps_at_its_default():
    assert "controller" not in tiny_config().to_dict()["rl"]
    assert tiny_config('rl.controller="rl_seek"').to_dict()["rl"]["controller"] == "rl_seek"


def test_the_action_count_follows_the_controller():
    pytest.importorskip("torch")
    from swarmwall.env.spaces import check_actions
    from swarmwall.env.vector import VecEnv
    from swarmwall.rl.policy import make_policy
    from swarmwall.rl.train import explore, init_network
    from swarmwall.simulation import PolicyOutputError, Session

    four, five = tiny_config(), tiny_config('rl.controller="rl_seek"')
    assert init_network(four).head.out_features == 4 and init_network(five).head.out_features == 5
    # training's random actions are uniform over the controller's modes
    state = Session(five.replace(**{"controller.name": "rl_seek"}), 3, make_policy(init_network(five), "fp32")).state
    greedy = np.zeros((3, five.n_robots), np.int8)
    for n in (4, 5):
        drawn = explore(0, state, greedy, 1.0, n)
        assert set(np.unique(drawn)) == set(range(n))
    # the environments' action spaces and checks
    env = VecEnv(1, five, controller="rl_seek")
    assert env.n_actions == 5 and VecEnv(1, four).n_actions == 4
    assert check_actions([4], (1,), n_actions=5).tolist() == [4]
    with pytest.raises(ValueError, match=r"0\.\.3"):
        check_actions([4], (1,))
    # a network of another mode count than its controller is refused, in either direction
    with pytest.raises(PolicyOutputError, match="5 modes, controller 'rl' has 4"):
        Session(four.replace(**{"controller.name": "rl"}), 1, make_policy(init_network(five), "table"))
    with pytest.raises(PolicyOutputError, match="4 modes, controller 'rl_seek' has 5"):
        Session(five.replace(**{"controller.name": "rl_seek"}), 1, make_policy(init_network(four), "fp32"))


def test_the_five_mode_controller_trains_and_evaluates(tmp_path):
    pytest.importorskip("torch")
    from swarmwall.experiments.seed_eval import evaluate_seeds
    from swarmwall.experiments.seed_runs import train_seeds
    from swarmwall.rl.policy import load_network

    cfg = tiny_rl('rl.controller="rl_seek"', "rl.total_steps=150")
    done = train_seeds(cfg, (0,), tmp_path / "t", jobs=1)
    assert done[0]["finished"]
    net, meta = load_network(tmp_path / "t" / "seed-0")
    assert net.head.out_features == 5 and meta["config"]["rl"]["controller"] == "rl_seek"
    ev = cfg.replace(**{"run.steps": 30, "controller.precision": "fp32"})
    res = evaluate_seeds(ev, {0: tmp_path / "t" / "seed-0"}, (3,), np.arange(2), n_boot=50)
    scores = res["seeds"][0][3]
    shares = [scores[f"share_{m}"] for m in rl_seek.MODES]
    assert sum(shares) == pytest.approx(1.0) and all(0 <= x <= 1 for x in shares)
    assert "share_walling" in res["sm"][3] and "share_seek_nestmate" not in res["sm"][3]
    # evaluating it as the four-mode controller is a one-line error, not a silent run
    from swarmwall.simulation import PolicyOutputError

    with pytest.raises(PolicyOutputError):
        evaluate_seeds(ev.replace(**{"rl.controller": "rl"}), {0: tmp_path / "t" / "seed-0"}, (3,), np.arange(2))
    # exported, it carries its five modes to the robot-side controller
    pytest.importorskip("onnxruntime")
    from swarmwall.rl.export import export
    from swarmwall.robot import RL_SEEK_MODES, OnnxPolicy, RLController, RobotParams

    export(tmp_path / "t" / "seed-0", tmp_path / "seek.onnx")
    onnx_policy = OnnxPolicy(tmp_path / "seek.onnx")
    assert onnx_policy.modes == RL_SEEK_MODES
    robot = RLController(RobotParams.from_config(cfg), onnx_policy)
    assert robot.step([(1.0, 0.5, 1, 1)], 0.0).name in RL_SEEK_MODES
