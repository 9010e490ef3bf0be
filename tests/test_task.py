"""The forage task (docs/tasks.md): off it changes nothing; on it, a lone robot shuttles at the rate
its speed and trail predict; bad task settings are one-line errors."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from swarmwall.config import ConfigError, load_config
from swarmwall.simulation import run
from swarmwall.world.layouts import get_layout
from swarmwall.world.params import kernel_params

sys.path.insert(0, str(Path(__file__).resolve().parent / "golden"))
import record  # noqa: E402

GOLDEN = np.load(record.OUT)
LABELS = [case[0] for case in record.CASES]


@pytest.mark.parametrize("label", ["sm_c1", "rl_c3_timer0", "potential_c2"])
def test_task_crw_reproduces_the_recorded_trajectories(label):
    _, ctrl, case, timer, extra, reps, steps = record.CASES[LABELS.index(label)]
    cfg = load_config(None, [*record.sets_for(ctrl, case, timer, extra, steps), 'task.kind="crw"'])
    roll = run(cfg, reps=reps, policy=record.policy(cfg))
    for name in roll.names:
        np.testing.assert_array_equal(roll.metric(name), GOLDEN[f"{label}/metric/{name}"], err_msg=name)
    for field in ("pos", "heading", "vel", "ctrl", "timer", "moving", "still"):
        np.testing.assert_array_equal(getattr(roll.final, field), GOLDEN[f"{label}/final/{field}"], err_msg=field)
    assert not roll.final.trips.any() and "trips_a" not in roll.names


def _periods(noise: list[str]) -> np.ndarray:
    """Steps between consecutive round trips of the lone robots of parallel-trails (one per swarm,
    5 m apart: beyond UWB range, so each is alone), 2 replications x 4,000 steps."""
    cfg = load_config(None, ["run.case=12", "run.steps=4000", 'task.kind="forage"', "controller.name=crw",
                             "world.robots_a=1", "world.robots_b=1", *noise])
    roll = run(cfg, reps=2)
    out = []
    for name in ("trips_a", "trips_b"):
        for trips in roll.metric(name):
            done = np.flatnonzero(np.diff(trips) > 0) + 1
            assert len(done) >= 5 and (np.diff(trips) <= 1).all()
            out.append(np.diff(done))
    return np.concatenate(out)


def test_a_lone_robot_shuttles_at_the_rate_its_speed_and_trail_predict():
    cfg = load_config(None, ["run.case=12"])
    (nest, food), _ = get_layout(12).task_sites
    leg = np.hypot(food[0] - nest[0], food[1] - nest[1]) - 2 * cfg.task.radius  # disc edge to disc edge
    straight = 2 * leg / (cfg.world.speed * cfg.world.dt)  # steps per round trip on the straight line
    # noiseless: the straight line plus two turn-arounds at the discs, each a few steps of the
    # gain's geometric turn (0.8^k of pi left after k steps): at most 3% of a 600-step trip
    quiet = _periods(["world.crw_sigma=0", "sensing.sigma_aoa_deg=0"])
    assert straight <= quiet.mean() <= 1.03 * straight
    # with the default noise the heading error e follows e' = (1 - g) e + noise, stationary variance
    # v = (crw_sigma^2 + g^2 sigma_aoa^2) / (1 - (1 - g)^2); progress along the trail is speed x
    # E[cos e] = exp(-v / 2) of it. Same 3% for the turns.
    g = cfg.task.gain
    v = (cfg.world.crw_sigma ** 2 + (g * cfg.sigma_aoa) ** 2) / (1 - (1 - g) ** 2)
    noisy = _periods([])
    predicted = straight / np.exp(-v / 2)
    assert predicted <= noisy.mean() <= 1.03 * predicted


@pytest.mark.parametrize("sets, message", [
    (['task.kind="fly"'], "task.kind"),
    (['task.kind="forage"', "task.gain=0"], "task.gain"),
    (['task.kind="forage"', "task.gain=1.5"], "task.gain"),
    (['task.kind="forage"', "task.radius=-1"], "task.radius"),
    (['task.kind="forage"', "task.window=0"], "task.window"),
    (['task.kind="forage"', "task.nests=[[1, 1], [2, 2]]"], "both nests and foods"),
    (['task.kind="forage"', "task.nests=[[1, 1]]", "task.foods=[[2, 2], [3, 3]]"], "one of each per swarm"),
    (['task.kind="forage"', "task.nests=[[1, 11], [2, 2]]", "task.foods=[[2, 2], [3, 3]]"], "task.nests"),
    (['task.kind="forage"', "task.nests=[[1], [2, 2]]", "task.foods=[[2, 2], [3, 3]]"], "task.nests"),
    (['task.kind="forage"', "controller.name=minimal"], "minimal"),
    (['rl.reward.kind="task"'], "needs task.kind = forage"),
])
def test_bad_task_values_give_one_line_errors(sets, message):
    with pytest.raises(ConfigError) as err:
        load_config(None, sets)
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("sets, message", [
    (['task.kind="forage"', "run.case=1"], "has no nest and food sites"),
    (['task.kind="forage"', "task.nests=[[1, 1]]", "task.foods=[[2, 2]]"], "1 nest/food pairs for 2 swarms"),
])
def test_task_without_sites_for_every_swarm_is_refused(sets, message):
    with pytest.raises(ConfigError) as err:
        kernel_params(load_config(None, sets))
    assert message in str(err.value) and "\n" not in str(err.value)


def test_sites_come_from_the_layout_or_the_config_scaled_to_the_arena():
    p = kernel_params(load_config(None, ['task.kind="forage"', "run.case=11", "world.arena=20"]))
    np.testing.assert_allclose(p.task_nest, [[3.0, 10.0], [10.0, 3.0]])
    np.testing.assert_allclose(p.task_food, [[17.0, 10.0], [10.0, 17.0]])
    assert p.task_radius == pytest.approx(1.0)
    p = kernel_params(load_config(None, ['task.kind="forage"', "run.case=1", "task.nests=[[1, 1], [9, 9]]",
                                         "task.foods=[[9, 1], [1, 9]]"]))
    np.testing.assert_allclose(p.task_food, [[9.0, 1.0], [1.0, 9.0]])


def test_block_kernel_equals_stepping_with_the_task():
    from swarmwall.simulation import Session

    cfg = load_config(None, ['task.kind="forage"', "run.case=13", "world.robots_a=8", "world.robots_b=8",
                             "controller.name=sm", "run.steps=300"])
    roll = run(cfg, reps=2)
    s = Session(cfg, 2)
    for _ in range(300):
        res = s.step()
    for name in s.names:
        assert roll.metric(name)[:, -1].tolist() == res.metrics[name].tolist(), name
    np.testing.assert_array_equal(roll.final.trips, res.state.trips)
    np.testing.assert_array_equal(roll.final.target, res.state.target)


@pytest.mark.parametrize("controller", ["sm", "potential"])
def test_walling_and_potential_controllers_do_the_task(controller):
    # parallel trails: no conflict, every swarm works; crossing trails: the SM walls where they meet
    cfg = load_config(None, ['task.kind="forage"', "run.case=12", "world.robots_a=10", "world.robots_b=10",
                             f"controller.name={controller}", "run.steps=1500"])
    roll = run(cfg, reps=2)
    assert (roll.metric("trips_a")[:, -1] > 0).all() and (roll.metric("trips_b")[:, -1] > 0).all()
    assert (np.diff(roll.metric("trips_a"), axis=1) >= 0).all()
    np.testing.assert_allclose(roll.metric("throughput_a")[:, -1],
                               (roll.metric("trips_a")[:, -1] - roll.metric("trips_a")[:, -1001]) / 10 / 1000 * 1000)
    if controller == "sm":
        roll = run(cfg.replace(**{"run.case": 11, "run.steps": 600}), reps=2)
        assert roll.metric("stopped").max() > 0.2 and roll.metric("stop_starts").sum() > 0


def test_the_scene_draws_the_task_sites_and_keeps_the_robots_countable():
    pytest.importorskip("pygame")
    ndimage = pytest.importorskip("scipy.ndimage")
    from swarmwall.viz.scene import SWARM_RGB, DrawOptions, LiveWorld, Scene, surface_to_array

    cfg = load_config(None, ['task.kind="forage"', "run.case=11", "world.robots_a=5", "world.robots_b=5"])
    world, scene = LiveWorld(cfg), Scene(cfg, size=240, panel=120)
    surf = scene.new_surface()
    for _ in range(3):
        world.advance(20)
        scene.draw(surf, world.state, world.readings, world.metrics, DrawOptions(), world.history)
    frame = surface_to_array(surf)
    x, y = scene.to_px(scene.sites[0][0]).astype(int) + scene.arena_rect.topleft
    assert tuple(frame[y, x]) != (252, 252, 250)  # the nest is painted
    x0, y0, w, h = scene.arena_rect
    for s, rgb in enumerate(SWARM_RGB[:2]):  # the two swarms of the layout
        mask = np.all(frame[y0:y0 + h, x0:x0 + w] == np.array(rgb, np.uint8), axis=-1)
        assert ndimage.label(mask)[1] == 5, s


def test_task_reward_pays_each_completed_leg():
    from dataclasses import replace

    from helpers import hand_state
    from swarmwall.world.reward import reward
    from swarmwall.world.state import TO_NEST, Readings

    cfg = load_config(None, ['task.kind="forage"', "run.case=11", 'rl.reward.kind="task"', "rl.reward.w_trip=20"])
    prev = hand_state([[1, 1], [5, 5], [9, 9]], [0, 0, 1])
    target = prev.target.copy()
    target[0, 1] = TO_NEST  # robot 1 reached its food site in the step
    state = replace(prev, target=target)
    metrics = {"coverage_a": np.array([0.3]), "coverage_b": np.array([0.2]), "mixing": np.array([0.25])}
    r = reward(cfg, metrics, Readings.empty(1, 3, cfg.sensing.k), state, prev)
    np.testing.assert_allclose(r, [[-0.25, 20 - 0.25, -0.25]], rtol=1e-6)
    with pytest.raises(ValueError, match="prev"):
        reward(cfg, metrics, Readings.empty(1, 3, cfg.sensing.k), state)


def test_shipped_crossing_trails_policy_is_a_task_policy():
    # that it reproduces its recorded check: tests/test_rl_policy.py, for every shipped policy
    import json

    from swarmwall.config import validate
    from swarmwall.rl.policy import shipped_policies

    path = shipped_policies()["crossing-trails"]
    m = json.loads((path.parent / "manifest.json").read_text())
    cfg = validate(m["config"])
    assert cfg.task.kind == "forage" and cfg.rl.cases == [11] and cfg.rl.reward.kind == "task"
    assert m["check"]["case"] == 11 and "trips_a_final" in m["check"]


@pytest.mark.parametrize("controller", ["sm", "crw"])
def test_task_obstacles_and_three_swarms_compose(controller):
    """The three parts of issue 13 in one world: three swarms foraging around an obstacle with
    line-of-sight sensing. Every swarm gets its trips column, nobody ends inside the obstacle, and
    the trip counters only grow."""
    from swarmwall.world.obstacles import clearance, pack

    square = [[4.5, 4.5], [5.5, 4.5], [5.5, 5.5], [4.5, 5.5]]
    cfg = load_config(None, [f"controller.name={controller}", "run.case=31", "run.reps=2", "run.steps=300",
                             "world.swarm_sizes=[6,6,6]", f"world.obstacles=[{square}]",
                             "sensing.line_of_sight=true", 'task.kind="forage"',
                             "task.nests=[[1,5],[5,1],[9,5]]", "task.foods=[[9,5],[5,9],[1,5]]"])
    roll = run(cfg)
    assert {"trips_a", "trips_b", "trips_c", "coverage_c", "mixing_max"} <= set(roll.names)
    for name in ("trips_a", "trips_b", "trips_c"):
        assert (np.diff(roll.metric(name), axis=1) >= 0).all()
    verts, sides = pack([square])
    pos = roll.final.pos
    gaps = [clearance(x, y, verts, sides) for x, y in pos.reshape(-1, 2)]
    assert min(gaps) >= 0.0
    assert (roll.final.target >= 0).all() and roll.final.trips.shape == (2, 18)
