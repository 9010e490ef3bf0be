"""More than two swarms (``world.swarm_sizes``): config, layouts, the generalised metrics, the SM
against every other swarm, the reward, the CLI."""

import numpy as np
import pytest
from typer.testing import CliRunner

from helpers import hand_state, noiseless_params
from swarmwall import config as config_mod
from swarmwall.cli import build_app
from swarmwall.config import ConfigError, load_config
from swarmwall.controllers.sm import AVOIDING, MOVING, WALLING
from swarmwall.errors import LayoutError
from swarmwall.kernel.columns import metric_columns
from swarmwall.kernel.measure import state_metrics
from swarmwall.kernel.rollout import step
from swarmwall.metrics.hull import (
    make_pair_scratch,
    make_scratch,
    mixing_summary,
    swarm_hull_metrics,
    swarm_pair_metrics,
)
from swarmwall.simulation import Session, make_state, run
from swarmwall.world import state as state_mod
from swarmwall.world.layouts import initial_state
from swarmwall.world.params import kernel_params

A, B, C = 0, 1, 2


def three(*sets, sizes="[6, 6, 6]"):
    return load_config(None, [f"world.swarm_sizes={sizes}", *sets])


# --- config ------------------------------------------------------------------------------------

def test_swarm_sizes_define_the_swarms():
    cfg = three(sizes="[30, 20, 10]")
    assert cfg.swarm_sizes == (30, 20, 10) and cfg.n_swarms == 3 and cfg.n_robots == 60
    assert load_config().swarm_sizes == (30, 30) and load_config().n_swarms == 2
    assert three("world.robots_a=30", "world.robots_b=20", sizes="[30, 20, 10]").n_robots == 60  # agreeing
    assert config_mod.MAX_SWARMS == state_mod.MAX_SWARMS == len(state_mod.SWARM_LETTERS)
    # two swarms dump as before the field (manifests, plan digests, checkpoint fingerprints unchanged)
    assert "swarm_sizes" not in load_config().to_dict()["world"]
    assert cfg.to_dict()["world"]["swarm_sizes"] == [30, 20, 10] and cfg.replace().swarm_sizes == (30, 20, 10)


@pytest.mark.parametrize("sets, message", [
    (["world.swarm_sizes=[30]"], "2 to 4 swarms"),
    (["world.swarm_sizes=[1, 1, 1, 1, 1]"], "world.swarm_sizes"),
    (["world.swarm_sizes=[30, 0, 0]"], "at least two non-empty"),
    (["world.swarm_sizes=[30, -1, 5]"], "world.swarm_sizes.1"),
    (["world.swarm_sizes=[30, 30, 30]", "world.robots_b=12"], "robots_b = 12 disagrees"),
    (['world.swarm_sizes="many"'], "world.swarm_sizes"),
])
def test_bad_swarm_sizes_are_one_line_errors(sets, message):
    with pytest.raises(ConfigError, match=message) as err:
        load_config(None, sets)
    assert "\n" not in str(err.value)


def test_bad_swarm_sizes_from_the_cli_exit_2(tmp_path):
    res = CliRunner().invoke(build_app(), ["simulate", "--out", str(tmp_path / "x"), "--steps", "2",
                                           "--set", "world.swarm_sizes=[5]"])
    assert res.exit_code == 2 and res.output.strip().count("\n") == 0 and "swarm_sizes" in res.output


# --- layouts -----------------------------------------------------------------------------------

def test_layouts_for_three_swarms():
    with pytest.raises(LayoutError, match="places 2 swarms, not 3") as err:
        make_state(three("run.case=1"), 1)
    assert "31=three-strips" in str(err.value) and "\n" not in str(err.value)
    uni = make_state(three("run.case=3"), 1)  # the same region for every swarm
    assert list(uni.swarm) == [A] * 6 + [B] * 6 + [C] * 6
    s = make_state(three("run.case=31", sizes="[5, 6, 7]"), 2)
    x = s.pos[..., 0]
    assert (x[:, :5] <= 1.0).all() and (x[:, 5:11] >= 9.0).all() and ((x[:, 11:] >= 4.55) & (x[:, 11:] <= 5.45)).all()
    four = make_state(three("run.case=32", sizes="[4, 4, 4, 4]"), 1).pos[0]
    assert (four[:4] < 2.6).all() and (four[4:8] > 7.4).all()
    assert (four[8:12, 0] < 2.6).all() and (four[8:12, 1] > 7.4).all()
    # two swarms on the three-swarm layout are case 1; an empty trailing swarm needs no region
    case1 = initial_state(1, 6, 6, 10.0, 0.1, 0, 3).pos
    np.testing.assert_array_equal(initial_state(31, 6, 6, 10.0, 0.1, 0, 3).pos, case1)
    np.testing.assert_array_equal(initial_state(1, 6, 6, 10.0, 0.1, 0, 3, more=[0]).pos,
                                  initial_state(1, 6, 6, 10.0, 0.1, 0, 3).pos)


# --- metrics -----------------------------------------------------------------------------------

def test_pair_metrics_with_an_absent_swarm_equal_the_two_swarm_metrics():
    pos = np.random.default_rng(1).uniform(0, 10, (40, 2))
    swarm = np.repeat(np.array([A, B], np.int8), 20)
    ca, cb, mx = swarm_hull_metrics(pos, swarm, 100.0, make_scratch(40))
    cov, mix = np.empty(3), np.empty((3, 3))
    swarm_pair_metrics(pos, swarm, 3, 100.0, make_pair_scratch(40, 3), cov, mix)
    assert (cov[0], cov[1], cov[2]) == (ca, cb, 0.0) and mix[0, 1] == mx and mix[0, 2] == mix[1, 2] == -1
    assert mixing_summary(mix, 3) == (mx, mx) and mx > 0


def test_three_swarm_mixing_is_the_mean_and_max_over_pairs():
    pos = np.random.default_rng(2).uniform(0, 10, (45, 2))
    swarm = np.repeat(np.array([A, B, C], np.int8), 15)
    cov, mix = np.empty(3), np.empty((3, 3))
    swarm_pair_metrics(pos, swarm, 3, 100.0, make_pair_scratch(45, 3), cov, mix)
    pairs = []
    for s, t in ((A, B), (A, C), (B, C)):
        keep = (swarm == s) | (swarm == t)
        two = np.where(swarm[keep] == s, 0, 1).astype(np.int8)
        cs, ct, m = swarm_hull_metrics(np.ascontiguousarray(pos[keep]), two, 100.0, make_scratch(int(keep.sum())))
        assert (cov[s], cov[t], mix[s, t]) == (cs, ct, m)
        pairs.append(m)
    mean, top = mixing_summary(mix, 3)
    assert mean == pytest.approx(np.mean(pairs), abs=1e-15) and top == max(pairs)


def test_a_three_swarm_world_with_an_empty_third_swarm_is_the_two_swarm_world():
    two = load_config(None, ["world.robots_a=6", "world.robots_b=6", "run.case=3", "run.steps=30"])
    three_ = three("run.case=3", "run.steps=30", sizes="[6, 6, 0]")
    r2, r3 = run(two, reps=2), run(three_, reps=2)
    assert r3.names == r2.names + ["coverage_c", "mixing_max"]
    for name in r2.names:
        np.testing.assert_array_equal(r3.metric(name), r2.metric(name), err_msg=name)
    assert (r3.metric("coverage_c") == 0).all()
    np.testing.assert_array_equal(r3.metric("mixing_max"), r2.metric("mixing"))
    assert r2.metric("mixing").max() > 0
    np.testing.assert_array_equal(r3.final.pos, r2.final.pos)


@pytest.mark.parametrize("grid_min", [1, 10**6])  # cell-list and all-pairs paths of the extra metrics
def test_three_swarm_extra_metrics_against_brute_force(grid_min):
    cfg = three(f"world.grid_min={grid_min}", "run.case=3", sizes="[20, 15, 10]")
    s = make_state(cfg, 2)
    m = state_metrics(s, kernel_params(cfg))
    cols = dict(metric_columns("sm", n_swarms=3))
    for b in range(2):
        d = np.linalg.norm(s.pos[b][:, None] - s.pos[b][None], axis=-1)
        other = s.swarm[:, None] != s.swarm[None]
        row = {name: m[b, j] for name, j in cols.items()}
        assert row["gap"] == pytest.approx(d[other].min(), abs=1e-12)
        assert row["n_contacts"] == int(((d < 2 * 0.1 + 0.01) & other).sum() // 2)


# --- controllers -------------------------------------------------------------------------------

@pytest.mark.parametrize("me, other", [(A, B), (A, C), (B, C), (C, A)])
def test_the_sm_walls_against_every_other_swarm(me, other):
    p = noiseless_params(world__swarm_sizes="[1, 1, 1]")
    s = hand_state([[5.0, 5.0], [5.8, 5.0]], [me, other], headings=[np.pi / 2, np.pi / 2])
    s1, _ = step(s, p, "sm")
    assert list(s1.ctrl[0]) == [WALLING, WALLING]
    mates = hand_state([[5.0, 5.0], [5.8, 5.0]], [other, other], headings=[np.pi / 2, np.pi / 2])
    assert list(step(mates, p, "sm")[0].ctrl[0]) == [MOVING, MOVING]


@pytest.mark.parametrize("controller", ["sm", "potential", "minimal", "crw"])
def test_every_controller_treats_every_other_swarm_alike(controller):

    p = noiseless_params(world__swarm_sizes="[2, 2, 2]")
    cid = controller
    pos = [[5.0, 5.0], [5.6, 5.3], [4.5, 5.9], [6.0, 4.2], [3.0, 3.0], [7.0, 7.5]]
    heads = [0.3, 2.0, -1.0, 1.5, 0.0, -2.5]
    runs = []
    for swarm in ([A, B, B, A, C, C], [A, C, C, A, B, B], [B, A, A, B, C, C]):  # relabel the swarms
        s = hand_state(pos, swarm, headings=heads)
        for _ in range(5):
            s, _ = step(s, p, cid)
        runs.append(s)
    for s in runs[1:]:
        np.testing.assert_array_equal(s.pos, runs[0].pos)
        np.testing.assert_array_equal(s.ctrl, runs[0].ctrl)


def test_the_sm_avoids_both_other_swarms_at_once():
    p = noiseless_params(world__swarm_sizes="[1, 1, 1]")
    # robot 0 (A) stops walling; B 1.2 m to its right and C 1.2 m above it keep walling
    s = hand_state([[5.0, 5.0], [6.2, 5.0], [5.0, 6.2]], [A, B, C], ctrl=[WALLING, WALLING, WALLING],
                   timer=[1, 10_000, 10_000], moving=[0, 0, 0])
    s1, _ = step(s, p, "sm")
    assert s1.ctrl[0, 0] == AVOIDING
    d = s1.pos[0, 0] - s.pos[0, 0]
    np.testing.assert_allclose(d / np.linalg.norm(d), [-np.sqrt(0.5), -np.sqrt(0.5)], atol=1e-9)


def test_reward_uses_each_robots_own_swarm_coverage_and_the_mean_mixing():
    from swarmwall.world.reward import reward

    cfg = three(sizes="[6, 6, 6]")
    session = Session(cfg.replace(**{"run.case": 3}), 1, extra=False)
    res = session.reset()
    r = reward(cfg, res.metrics, res.readings, res.state)
    m = res.metrics
    w = cfg.rl.reward
    cov = np.array([m["coverage_a"][0], m["coverage_b"][0], m["coverage_c"][0]])[res.state.swarm]
    other = ((res.readings.valid == 1) & (res.readings.same == 0) & (res.readings.dist < cfg.sensing.safe_dist))
    expect = w.w_coverage * cov - w.w_mixing * m["mixing"][0] - w.w_proximity * other[0].any(-1)
    np.testing.assert_allclose(r[0], expect, rtol=1e-6)


# --- command line ------------------------------------------------------------------------------

def test_simulate_three_swarms_from_the_cli(tmp_path):
    import pyarrow.parquet as pq

    out = tmp_path / "three"
    res = CliRunner().invoke(build_app(), ["simulate", "--case", "31", "--reps", "2", "--steps", "20", "--out",
                                           str(out), "--set", "world.swarm_sizes=[6, 6, 6]"])
    assert res.exit_code == 0, res.output
    assert "coverage C %" in res.output and "mixing max %" in res.output
    cols = pq.read_table(out / "metrics.parquet").column_names
    assert {"coverage_a", "coverage_b", "coverage_c", "mixing", "mixing_max"} <= set(cols)
    assert "coverage_d" not in cols


def test_reproduce_refuses_more_than_two_swarms(tmp_path):
    res = CliRunner().invoke(build_app(), ["reproduce", "--quick", "--out", str(tmp_path / "r"), "--set",
                                           "world.swarm_sizes=[6, 6, 6]"])
    assert res.exit_code == 2 and "two-swarm" in res.output


def test_the_viewer_draws_every_swarm_in_its_own_colour(tmp_path):
    pytest.importorskip("pygame")
    from swarmwall.viz.scene import SWARM_RGB
    from swarmwall.viz.viewer import Viewer
    from test_viewer import count_robots

    cfg = three('controller.name="sm"', "run.case=32", sizes="[5, 6, 7, 4]")
    v = Viewer(cfg, size=480, panel=220, max_fps=0, shots_dir=tmp_path)
    try:
        v.tick()
        frame = v.frame_array()
        rect = tuple(v.scene.arena_rect)
        assert [count_robots(frame, rect, SWARM_RGB[s]) for s in range(4)] == [5, 6, 7, 4]
    finally:
        v.close()


def test_the_parallel_env_names_the_agents_of_every_swarm():
    pytest.importorskip("pettingzoo")
    from swarmwall.env.parallel import SwarmWallParallelEnv

    env = SwarmWallParallelEnv(three("run.case=3", sizes="[2, 2, 1]"), max_cycles=2)
    assert env.possible_agents == ["a_0", "a_1", "b_0", "b_1", "c_0"]
    obs, infos = env.reset()
    assert set(obs) == set(env.possible_agents)
    assert {"coverage_c", "mixing_max"} <= set(env.world_metrics())
