"""The SM controller's transitions on hand-built configurations (noise off)."""

import numpy as np
import pytest

from helpers import hand_state, noiseless_params
from swarmwall.controllers.sm import AVOIDING, MOVING, WALLING
from swarmwall.kernel.rollout import step
from swarmwall.kernel.sense import sense

A, B = 0, 1


def test_meeting_a_non_nestmate_walls_both():
    p = noiseless_params()
    s = hand_state([[5.0, 5.0], [5.8, 5.0]], [A, B])
    s1, _ = step(s, p, "sm")
    assert list(s1.ctrl[0]) == [WALLING, WALLING]
    assert list(s1.timer[0]) == [p.timer_steps, p.timer_steps] == [30, 30]
    np.testing.assert_array_equal(s1.pos, s.pos)  # walls stand still
    assert list(s1.moving[0]) == [0, 0]


def test_nestmate_does_not_trigger_walling():
    p = noiseless_params()
    s = hand_state([[5.0, 5.0], [5.8, 5.0]], [A, A], headings=[np.pi / 2, np.pi / 2])
    s1, _ = step(s, p, "sm")
    assert list(s1.ctrl[0]) == [MOVING, MOVING]
    assert np.allclose(s1.pos[0, :, 1], 5.0 + p.speed * p.dt)


def test_beyond_encounter_distance_keeps_moving():
    p = noiseless_params()
    s = hand_state([[5.0, 5.0], [6.05, 5.0]], [A, B], headings=[np.pi / 2, np.pi / 2])
    s1, _ = step(s, p, "sm")
    assert list(s1.ctrl[0]) == [MOVING, MOVING]


@pytest.mark.parametrize("nestmate_moving, reset, expected", [(1, True, 30), (0, True, 9), (1, False, 9)])
def test_moving_nestmate_resets_the_timer(nestmate_moving, reset, expected):
    p = noiseless_params()._replace(nestmate_reset=reset)  # False: controller.nestmate_reset = false
    # robot 0 (A) walls with 10 steps left; robot 1 is a nestmate 0.5 m away; robot 2 (B) is far
    # enough not to matter but keeps robot 0 from being alone.
    s = hand_state([[5.0, 5.0], [5.5, 5.0], [2.0, 2.0]], [A, A, B], ctrl=[WALLING, MOVING, MOVING],
                   timer=[10, 0, 0], moving=[0, nestmate_moving, 1])
    s1, _ = step(s, p, "sm")
    assert s1.ctrl[0, 0] == WALLING
    assert s1.timer[0, 0] == expected


def test_expiry_leads_to_avoiding_until_beyond_safedist_then_moving():
    p = noiseless_params()
    # robot 0 (A) is about to finish walling; robot 1 (B) 1.21 m to its right walls for a long time
    s = hand_state([[5.0, 5.0], [6.21, 5.0]], [A, B], ctrl=[WALLING, WALLING], timer=[1, 10_000], moving=[0, 0])
    s, _ = step(s, p, "sm")
    assert s.ctrl[0, 0] == AVOIDING
    assert s.pos[0, 0, 0] == pytest.approx(5.0 - p.speed * p.dt)  # straight away from the B robot
    assert s.pos[0, 0, 1] == pytest.approx(5.0)
    states = [s.ctrl[0, 0]]
    for _ in range(30):
        s, _ = step(s, p, "sm")
        states.append(s.ctrl[0, 0])
    gap = 6.21 - s.pos[0, 0, 0]
    assert gap > p.safe_dist
    first_moving = states.index(MOVING)
    assert all(st == AVOIDING for st in states[:first_moving])
    # it switched on the first step its reading showed the B robot beyond SafeDist (1.5 m)
    assert first_moving == int(np.ceil((p.safe_dist - 1.21) / (p.speed * p.dt)))
    np.testing.assert_allclose(s.pos[0, 1], [6.21, 5.0])  # the walling B robot never moved


def test_timer_zero_stands_still_exactly_one_step():
    p = noiseless_params(controller__timer_s=0)
    assert p.timer_steps == 0
    s = hand_state([[5.0, 5.0], [5.8, 5.0]], [A, B])
    s1, _ = step(s, p, "sm")
    assert list(s1.ctrl[0]) == [WALLING, WALLING]
    np.testing.assert_array_equal(s1.pos, s.pos)
    s2, _ = step(s1, p, "sm")
    assert list(s2.ctrl[0]) == [AVOIDING, AVOIDING]
    assert s2.pos[0, 0, 0] < 5.0 and s2.pos[0, 1, 0] > 5.8


def test_three_second_timer_holds_for_thirty_steps():
    p = noiseless_params()
    s = hand_state([[5.0, 5.0], [5.8, 5.0]], [A, B])
    still = 0
    for _ in range(40):
        s, _ = step(s, p, "sm")
        if s.ctrl[0, 0] == WALLING:
            still += 1
    assert still == 30


def test_collision_avoidance_turns_away_from_a_robot_in_front():
    p = noiseless_params()
    # nestmate 0.25 m straight ahead of robot 0 (heading 0): robot 0 turns to face pi
    s = hand_state([[5.0, 5.0], [5.25, 5.0]], [A, A], headings=[0.0, np.pi / 2])
    for cid in ("sm", "crw"):
        s1, _ = step(s, p, cid)
        assert abs(abs(s1.heading[0, 0]) - np.pi) < 1e-9
        assert s1.pos[0, 0, 0] < 5.0


def test_readings_are_sorted_masked_and_limited_to_k_within_range():
    p = noiseless_params()
    xs = [5.0 + 0.3 * i for i in range(12)]  # robot 0 at 5.0, others every 0.3 m up to 8.3 m
    s = hand_state([[x, 5.0] for x in xs], [A] * 6 + [B] * 6)
    r = sense(s, p)
    d = r.dist[0, 0]
    assert r.valid[0, 0].sum() == 7  # K = 7 of the 10 robots within 3 m
    np.testing.assert_allclose(d, 0.3 * np.arange(1, 8))
    assert list(r.nbr[0, 0]) == list(range(1, 8))
    assert list(r.same[0, 0]) == [1, 1, 1, 1, 1, 0, 0]
    np.testing.assert_allclose(r.aoa[0, 0], 0.0, atol=1e-12)
    # the last robot sees only those within 3 m: robots at 5.3..8.0 (10 of them), K caps at 7
    assert r.valid[0, 11].sum() == 7 and r.nbr[0, 11, 0] == 10
    far = hand_state([[1.0, 1.0], [9.0, 9.0]], [A, B])
    r2 = sense(far, p)
    assert r2.valid.sum() == 0 and (r2.nbr == -1).all()


def test_packet_loss_drops_without_refilling():
    p_all = noiseless_params(sensing__p_loss=1.0)
    s = hand_state([[5.0, 5.0], [5.5, 5.0], [6.0, 5.0]], [A, A, B])
    assert sense(s, p_all).valid.sum() == 0
    p_half = noiseless_params(sensing__p_loss=0.5)
    xs = [[1.0 + 0.25 * (i % 8), 1.0 + 0.25 * (i // 8)] for i in range(64)]
    r = sense(hand_state(xs, [A] * 32 + [B] * 32), p_half)
    frac = r.valid.mean()
    assert 0.4 < frac < 0.6
    # surviving readings are packed to the front, still ordered by distance
    v = r.valid[0]
    assert ((v[:, 1:] <= v[:, :-1]) | (v[:, 1:] == 0)).all()
