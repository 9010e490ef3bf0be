"""The baseline controllers' defining behaviour on hand-built cases (noise off)."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import hand_state, noiseless_params
from swarmwall.config import ConfigError, load_config
from swarmwall.controllers import get_controller
from swarmwall.controllers.minimal import KIN, NON_KIN, NOTHING, read_sensor, wheel_speeds
from swarmwall.controllers.minimal import params as minimal_params
from swarmwall.kernel.rollout import step
from swarmwall.kernel.sense import sense
from swarmwall.simulation import run

A, B = 0, 1
POT = load_config().potential
MIN = load_config().minimal
MIN_P = minimal_params(None, MIN)


def _settle(positions, swarm, p, steps):
    s = hand_state(positions, swarm)
    for _ in range(steps):
        s, _ = step(s, p, "potential")
    return s


@pytest.mark.parametrize("kind, start", [("same", 1.4), ("same", 0.3), ("other", 0.6), ("other", 2.5)])
def test_potential_pair_settles_at_its_preferred_distance(kind, start):
    p = noiseless_params(controller__name='"potential"')
    swarm = [A, A] if kind == "same" else [A, B]
    want = POT.d_same if kind == "same" else POT.d_other
    s = _settle([[5.0 - start / 2, 5.0], [5.0 + start / 2, 5.0]], swarm, p, 600)
    d = np.linalg.norm(s.pos[0, 1] - s.pos[0, 0])
    assert d == pytest.approx(want, abs=0.01)
    assert np.abs(s.vel).max() < 1e-3  # at rest, not orbiting
    # symmetric forces: the pair's centre does not drift
    np.testing.assert_allclose(s.pos[0].mean(axis=0), [5.0, 5.0], atol=1e-9)


def test_potential_separates_mixed_robots_by_swarm():
    # two nestmate pairs interleaved on a line: A B A B; the potential should regroup them so that
    # nestmates end up closer to each other than to any non-nestmate
    p = noiseless_params(controller__name='"potential"')
    s = _settle([[3.5, 5.0], [4.5, 5.02], [5.5, 4.98], [6.5, 5.0]], [A, B, A, B], p, 1500)
    d = np.linalg.norm(s.pos[0, :, None] - s.pos[0, None], axis=-1)
    assert d[0, 2] == pytest.approx(POT.d_same, abs=0.05)
    assert d[1, 3] == pytest.approx(POT.d_same, abs=0.05)
    assert min(d[0, 1], d[0, 3], d[2, 1], d[2, 3]) > POT.d_same + 0.2


def test_potential_limits_speed_and_acceleration():
    p = noiseless_params(controller__name='"potential"')
    s = hand_state([[1.0, 5.0], [3.9, 5.0]], [A, A])  # far apart: a strong spring pull
    s1, _ = step(s, p, "potential")
    assert np.linalg.norm(s1.vel[0], axis=1).max() == pytest.approx(POT.accel_max * p.dt)
    for _ in range(20):
        s1, _ = step(s1, p, "potential")
        assert np.linalg.norm(s1.vel[0], axis=1).max() <= p.speed + 1e-12


def test_potential_uses_only_sensed_neighbours():
    # out of UWB range nothing is sensed, so nothing moves
    p = noiseless_params(controller__name='"potential"')
    s = hand_state([[1.0, 5.0], [1.0 + p.uwb_range + 0.5, 5.0]], [A, A])
    s1, _ = step(s, p, "potential")
    np.testing.assert_array_equal(s1.pos, s.pos)
    np.testing.assert_array_equal(s1.vel, 0.0)


def _readings(positions, swarm, headings):
    p = noiseless_params()
    return sense(hand_state(positions, swarm, headings=headings), p)


@pytest.mark.parametrize("target, heading, expected", [
    ((6.0, 5.0), 0.0, KIN),  # nestmate dead ahead
    ((6.0, 5.2), 0.0, KIN),  # 11.3 degrees off: inside the 15-degree half-beam
    ((6.0, 5.3), 0.0, NOTHING),  # 16.7 degrees off: outside
    ((6.0, 5.0), np.pi, NOTHING),  # behind
    ((9.5, 5.0), 0.0, NOTHING),  # 4.5 m: beyond the sensor range
])
def test_minimal_sensor_beam_and_range(target, heading, expected):
    p = noiseless_params(sensing__uwb_range=10.0)
    r = sense(hand_state([[5.0, 5.0], list(target)], [A, A], headings=[heading, 0.0]), p)
    got = read_sensor(0, 0, r.dist, r.aoa, r.same, r.valid, MIN_P.beam, MIN_P.sensor_range)
    assert got == expected


def test_minimal_sensor_reports_the_nearest_robot_in_the_beam():
    # a nestmate 2 m ahead, a non-nestmate 1 m ahead slightly off-axis, a closer one outside the beam
    pos = [[5.0, 5.0], [7.0, 5.0], [6.0, 5.1], [5.3, 5.5]]
    r = _readings(pos, [A, A, B, B], [0.0] * 4)
    assert read_sensor(0, 0, r.dist, r.aoa, r.same, r.valid, MIN_P.beam, MIN_P.sensor_range) == NON_KIN
    r = _readings([[5.0, 5.0], [7.0, 5.0], [8.0, 5.0]], [A, A, B], [0.0] * 3)
    assert read_sensor(0, 0, r.dist, r.aoa, r.same, r.valid, MIN_P.beam, MIN_P.sensor_range) == KIN


def test_minimal_wheel_speed_mapping_and_unicycle_conversion():
    p = noiseless_params()
    v = p.speed
    assert wheel_speeds(NOTHING, p.speed, MIN_P) == pytest.approx((-v, v / 3))
    assert wheel_speeds(KIN, p.speed, MIN_P) == pytest.approx((v / 3, v))
    assert wheel_speeds(NON_KIN, p.speed, MIN_P) == pytest.approx((-v, v))
    # one step of a lone robot (sees nothing): v = (vl + vr) / 2 backwards, omega = (vr - vl) / l
    s = hand_state([[5.0, 5.0], [1.0, 1.0]], [A, B], headings=[0.3, np.pi])
    s1, m = step(s, p, "minimal")
    omega = (v / 3 + v) / MIN.wheel_base
    h = 0.3 + omega * p.dt
    assert s1.heading[0, 0] == pytest.approx(h)
    speed = 0.5 * (-v + v / 3)
    np.testing.assert_allclose(s1.pos[0, 0], [5.0 + speed * p.dt * np.cos(h), 5.0 + speed * p.dt * np.sin(h)])
    assert s1.ctrl[0, 0] == NOTHING


def test_minimal_spins_in_place_when_it_sees_a_non_nestmate():
    p = noiseless_params()
    s = hand_state([[5.0, 5.0], [6.0, 5.0]], [A, B], headings=[0.0, np.pi])
    s1, _ = step(s, p, "minimal")
    np.testing.assert_array_equal(s1.pos, s.pos)  # v = 0: turn on the spot
    assert list(s1.ctrl[0]) == [NON_KIN, NON_KIN]
    assert s1.heading[0, 0] == pytest.approx(2 * p.speed / MIN.wheel_base * p.dt)


@pytest.mark.parametrize("name", ["potential", "minimal"])
def test_baselines_run_through_the_rollout_loop(name):
    cfg = load_config(None, [f'controller.name="{name}"', "run.reps=2", "run.steps=30", "run.case=3"])
    roll = run(cfg)
    assert roll.metrics.shape == (2, 31, len(roll.names))
    states = [c for c in roll.names if c.startswith("n_") and c[2:] in get_controller(name).states]
    np.testing.assert_array_equal(sum(roll.metric(c) for c in states), 60)


def test_potential_config_needs_ordered_distances():
    with pytest.raises(ConfigError, match="d_same"):
        load_config(None, ["potential.d_same=2.0", "potential.d_other=1.0"])
