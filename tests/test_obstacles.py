"""Obstacles: no robot centre inside one after any step, collisions reflect like the walls, line of
sight hides exactly the occluded neighbours (against a brute-force segment test) in the per-step
and the multi-step sensing, the doorway layout, and one-line errors for bad obstacles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from helpers import hand_state, noiseless_params, tiny_config
from swarmwall.cli import build_app
from swarmwall.config import ConfigError, load_config
from swarmwall.errors import LayoutError
from swarmwall.kernel.rollout import run_block, step
from swarmwall.kernel.sense import sense
from swarmwall.simulation import Session, make_state
from swarmwall.world.obstacles import clearance
from swarmwall.world.params import kernel_params
from swarmwall.world.sensing import sense_kernel, sense_kernel_wide
from swarmwall.world.state import Readings

ARENA = 4.0


@st.composite
def convex_polygon(draw, arena=ARENA):
    """A strictly convex counter-clockwise polygon: 3 to 7 points on a circle inside the arena."""
    n = draw(st.integers(3, 7))
    rad = draw(st.floats(0.2, 1.2))
    cx = draw(st.floats(rad, arena - rad))
    cy = draw(st.floats(rad, arena - rad))
    steps = draw(st.lists(st.floats(0.3, 1.0), min_size=n, max_size=n))
    a0 = draw(st.floats(0.0, 2 * math.pi))
    angles = a0 + 2 * math.pi * np.cumsum(steps) / sum(steps)
    return [[cx + rad * math.cos(a), cy + rad * math.sin(a)] for a in angles]


def polygon_arrays(p):
    return p.obstacles, p.obstacle_sides


# --- brute-force geometry, independent of world/obstacles.py ------------------------------------
def _cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def inside(pt, poly):
    """Strictly inside a counter-clockwise polygon: left of every edge."""
    return all(_cross(poly[e], poly[(e + 1) % len(poly)], pt) > 0 for e in range(len(poly)))


def segment_hits(a, b, poly):
    """The segment a-b crosses the polygon: an end strictly inside or a proper crossing of an edge."""
    if inside(a, poly) or inside(b, poly):
        return True
    for e in range(len(poly)):
        c, d = poly[e], poly[(e + 1) % len(poly)]
        if (_cross(a, b, c) * _cross(a, b, d) < 0) and (_cross(c, d, a) * _cross(c, d, b) < 0):
            return True
    return False


def brute_visible(pts, i, k, rng_m, polys):
    d2 = ((pts - pts[i]) ** 2).sum(axis=1)
    keep = [j for j in range(len(pts)) if j != i and d2[j] < rng_m ** 2
            and not any(segment_hits(pts[i], pts[j], poly) for poly in polys)]
    keep.sort(key=lambda j: (d2[j], j))
    return keep[:k]


def _sensed(readings, b, i):
    return [int(j) for j, v in zip(readings.nbr[b, i], readings.valid[b, i], strict=True) if v]


# --- physics ------------------------------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(st.lists(convex_polygon(), min_size=1, max_size=3), st.sampled_from(["crw", "sm", "potential"]),
       st.integers(0, 1000), st.booleans(), st.sampled_from([1, 128]))
def test_no_robot_centre_inside_an_obstacle_after_any_step(polys, controller, seed, los, grid_min):
    cfg = tiny_config(f"world.arena={ARENA}", "world.speed=0.6", "run.case=3", f"run.seed={seed}",
                      f"world.grid_min={grid_min}",
                      f'controller.name="{controller}"', f"sensing.line_of_sight={str(los).lower()}", robots=5)
    cfg = cfg.replace(**{"world.obstacles": polys})
    try:
        session = Session(cfg, 2)
    except LayoutError:
        assume(False)
    p = session.params
    assert (p.obstacle_sides == [len(q) for q in polys]).all()
    for _ in range(15):
        s = session.step().state
        for x, y in s.pos.reshape(-1, 2):
            assert not any(inside((x, y), q) for q in cfg.world.obstacles)
            assert clearance(x, y, p.obstacles, p.obstacle_sides) > 0.0
        assert (s.pos >= p.radius - 1e-9).all() and (s.pos <= p.arena - p.radius + 1e-9).all()
        assert (s.heading >= -np.pi).all() and (s.heading < np.pi).all()


def test_a_robot_hitting_an_obstacle_is_pushed_out_and_reflected():
    p = noiseless_params(world__obstacles="[[[5, 4], [6, 4], [6, 6], [5, 6]]]")
    # robot 0 runs into the left face, robot 1 into the top face at an angle
    s = hand_state([[4.89, 5.0], [5.5, 6.11], [1.0, 1.0]], [0, 1, 1], headings=[0.0, -np.pi / 4, 0.0])
    s1, _ = step(s, p, "crw")
    assert s1.pos[0, 0, 0] == pytest.approx(4.9) and s1.pos[0, 0, 1] == pytest.approx(5.0)
    assert abs(abs(s1.heading[0, 0]) - np.pi) < 1e-9
    assert s1.pos[0, 1, 1] == pytest.approx(6.1)
    assert s1.heading[0, 1] == pytest.approx(np.pi / 4)
    for x, y in s1.pos[0]:
        assert clearance(x, y, *polygon_arrays(p)) >= p.radius * (1 - 1e-9)


def test_crowded_robots_stay_clear_of_one_obstacle():
    """One obstacle, a crowd pushed against it: every body keeps clearance r after every step."""
    cfg = tiny_config("world.arena=6.0", "run.case=5", "world.speed=0.5", "controller.name=crw", robots=12)
    cfg = cfg.replace(**{"world.obstacles": [[[2.4, 2.4], [3.6, 2.6], [3.0, 3.5]]]})
    session = Session(cfg, 2)
    p = session.params
    for _ in range(60):
        pos = session.step().state.pos
        c = [clearance(x, y, p.obstacles, p.obstacle_sides) for x, y in pos.reshape(-1, 2)]
        assert min(c) >= p.radius * (1 - 1e-6)


# --- line of sight ------------------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(st.lists(convex_polygon(), min_size=1, max_size=3),
       st.lists(st.tuples(st.floats(0.1, ARENA - 0.1), st.floats(0.1, ARENA - 0.1)), min_size=2, max_size=40),
       st.sampled_from([2, 7, 32]), st.sampled_from([1.0, 2.5, 6.0]), st.sampled_from([1, 10_000]))
def test_line_of_sight_hides_exactly_the_occluded_neighbours(polys, pts, k, uwb, grid_min):
    pts = [q for q in pts if not any(inside(q, poly) for poly in polys)]
    assume(len(pts) >= 2)
    cfg = tiny_config(f"world.arena={ARENA}", "sensing.line_of_sight=true", f"sensing.k={k}",
                      f"sensing.uwb_range={uwb}", f"world.grid_min={grid_min}", "sensing.sigma_d=0")
    cfg = cfg.replace(**{"world.obstacles": polys})
    p = kernel_params(cfg)
    state = hand_state(pts, [j % 2 for j in range(len(pts))])
    arr = np.asarray(pts)
    for kernel in (sense_kernel, sense_kernel_wide):
        r = Readings.empty(1, len(pts), k)
        kernel(state.reps, np.int64(0), np.int64(0), state.pos, state.heading, state.swarm, state.moving, p,
               r.nbr, r.dist, r.aoa, r.same, r.moving, r.valid)
        for i in range(len(pts)):
            assert _sensed(r, 0, i) == brute_visible(arr, i, k, uwb, cfg.world.obstacles)


def test_line_of_sight_off_ignores_obstacles():
    p = noiseless_params(world__obstacles="[[[4.9, 0], [5.1, 0], [5.1, 10], [4.9, 10]]]")
    s = hand_state([[4.0, 5.0], [6.0, 5.0]], [0, 1])
    assert _sensed(sense(s, p), 0, 0) == [1]
    p_los = p._replace(line_of_sight=True)
    assert _sensed(sense(s, p_los), 0, 0) == []


@pytest.mark.parametrize("sets", [
    [],
    ["world.robots_a=90", "world.robots_b=90", "world.grid_min=64"],  # cell lists and the Verlet grid build
])
def test_rollout_with_line_of_sight_senses_the_visible_neighbours(sets):
    cfg = load_config(None, ["run.case=21", "sensing.line_of_sight=true", "controller.name=crw", *sets])
    p = kernel_params(cfg)
    start = make_state(cfg, np.array([0, 5]))
    readings = Readings.empty(2, start.n_robots, p.k)
    final = run_block(start, p, "crw", 30, readings_out=readings)
    polys = [q.tolist()[:n] for q, n in zip(p.obstacles, p.obstacle_sides, strict=True)]
    for b in range(2):
        pts = final.pos[b]
        for i in range(0, start.n_robots, 7):
            assert _sensed(readings, b, i) == brute_visible(pts, i, p.k, p.uwb_range, polys)


# --- layouts and config ---------------------------------------------------------------------------
def test_doorway_rooms_and_walls():
    cfg = load_config(None, ["run.case=21"])
    p = kernel_params(cfg)
    assert p.obstacle_sides.tolist() == [4, 4]
    pos = make_state(cfg, 10).pos
    assert (pos[:, :30, 0] < 4.9).all() and (pos[:, 30:, 0] > 5.1).all()
    for x, y in pos.reshape(-1, 2):
        assert clearance(x, y, p.obstacles, p.obstacle_sides) >= p.radius
    # scaled with the arena, like the regions
    big = kernel_params(load_config(None, ["run.case=21", "world.arena=20.0"]))
    np.testing.assert_allclose(big.obstacles, 2 * p.obstacles)


def test_no_obstacles_by_default_and_an_empty_array_types_in_the_kernels():
    p = kernel_params(load_config(None, []))
    assert p.obstacles.shape == (0, 3, 2) and p.obstacle_sides.shape == (0,) and p.line_of_sight is False


def test_obstacles_are_normalised_counter_clockwise():
    cw = [[1.0, 1.0], [1.0, 2.0], [2.0, 1.0]]
    cfg = load_config(None, [f"world.obstacles=[{cw}]"])
    assert cfg.world.obstacles == [cw[::-1]]


@pytest.mark.parametrize("polys, message", [
    ("[[[1, 1], [2, 1]]]", "3 to 16"),
    ("[[[1, 1], [2, 2], [3, 3]]]", "not strictly convex"),
    ("[[[0, 0], [2, 0], [0.5, 0.5], [0, 2]]]", "not strictly convex"),
    ("[[[1, 1], [12, 1], [2, 3]]]", "outside the arena"),
    ("[[[1, 1], [1, 1], [2, 3]]]", "not strictly convex"),
    ("[[[1, 1, 1], [2, 1], [2, 3]]]", "[x, y] pair"),
    ("[[[0, 0], [2, 0], [2, 2], [0, 2], [1, 3]]]", "not strictly convex"),
    ("3", "world.obstacles"),
])
def test_bad_obstacles_give_one_line_errors(polys, message):
    with pytest.raises(ConfigError) as err:
        load_config(None, [f"world.obstacles={polys}"])
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_star_polygon_is_refused():
    star = [[5 + 2 * math.cos(a), 5 + 2 * math.sin(a)] for a in np.arange(5) * 4 * math.pi / 5]
    with pytest.raises(ConfigError, match="not convex"):
        load_config(None, []).replace(**{"world.obstacles": [star]})


def test_too_many_obstacles_with_the_layouts_own():
    tri = [[1.0, 1.0], [2.0, 1.0], [1.0, 2.0]]
    cfg = load_config(None, ["run.case=21"]).replace(**{"world.obstacles": [tri] * 64})
    with pytest.raises(ConfigError, match="at most 64"):
        kernel_params(cfg)


@pytest.mark.parametrize("args, message", [
    (["--set", "world.obstacles=[[[1, 1], [2, 2], [3, 3]]]"], "not strictly convex"),
    (["--case", "21", "--set", "world.obstacles=[[[0, 0], [10, 0], [10, 10], [0, 10]]]"], "cannot fit"),
])
def test_cli_bad_obstacles_exit_2(tmp_path, args, message):
    res = CliRunner().invoke(build_app(), ["simulate", "--out", str(tmp_path / "o"), "--steps", "2", "--reps", "1",
                                           *args])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and message in lines[0], res.output


def test_scene_draws_the_obstacles():
    pytest.importorskip("pygame")
    from swarmwall.viz.scene import OBSTACLE, DrawOptions, LiveWorld, Scene, surface_to_array

    cfg = tiny_config("run.case=21", "controller.name=crw")
    world = LiveWorld(cfg)
    scene = Scene(cfg, size=240)
    surf = scene.new_surface()
    scene.draw(surf, world.state, world.readings, world.metrics, DrawOptions(hulls=False))
    img = surface_to_array(surf)

    def colour(x, y):
        px, py = scene.to_px(np.array([x, y])) + scene.arena_rect.topleft
        return tuple(int(c) for c in img[int(py), int(px)])

    assert colour(5.0, 2.0) == OBSTACLE and colour(5.0, 8.0) == OBSTACLE
    assert colour(5.0, 5.0) != OBSTACLE  # the door


def test_defaults_are_left_out_of_the_config_dump():
    from swarmwall.config import Config, validate

    d = Config().to_dict()
    assert "obstacles" not in d["world"] and "line_of_sight" not in d["sensing"]
    cfg = load_config(None, ["run.case=21", "sensing.line_of_sight=true", "world.obstacles=[[[1, 1], [2, 1], [1, 2]]]"])
    d = cfg.to_dict()
    assert d["sensing"]["line_of_sight"] is True and d["world"]["obstacles"] == [[[1, 1], [2, 1], [1, 2]]]
    assert validate(d) == cfg
