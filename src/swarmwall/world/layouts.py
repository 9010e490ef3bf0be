"""Initial layouts (paper Fig. 3) as pluggable generators in a registry.

A layout names, for each swarm, a region its robots are placed in: a rectangle (uniform
placement) or a circle (robots evenly spaced on it, each angle jittered by up to a quarter of the
spacing). Coordinates are given for the paper's 10 m arena and scaled to the configured arena.
Robots are placed one by one with bounded rejection sampling so that bodies never overlap and
never touch an obstacle (the layout's own, in paper coordinates scaled like the regions, plus
``world.obstacles`` in metres); a layout that cannot fit its robots raises :class:`LayoutError`.

Add a layout with :func:`register_layout`; it is then usable everywhere by name or number.

More than two swarms (``world.swarm_sizes``): a layout's ``regions()`` may name any number of
regions, one per swarm in order A, B, C, D. A world of S swarms uses the first S; a layout with
fewer regions than swarms is usable only when all its regions are the same (``uniform``,
``centre-square``: every swarm then starts there), and is refused with a one-line error otherwise
(``strips``, ``offset-strips``, ``concentric`` place exactly two swarms); trailing empty swarms
(``swarm_sizes = [30, 30, 0]``) need no region. Layouts 31 and 32 are built for three and four swarms.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from swarmwall import rng
from swarmwall.config import MAX_OBSTACLES
from swarmwall.errors import ConfigError, LayoutError
from swarmwall.world import obstacles as obst
from swarmwall.world.state import SWARM_LETTERS, WorldState, swarm_ids

RECT = 0
CIRCLE = 1
PAPER_ARENA = 10.0
MAX_TRIES = 2000


@dataclass(frozen=True)
class Region:
    """Where one swarm starts, in paper coordinates (10 m arena).

    kind RECT: ``a = (x0, x1, y0, y1)``; kind CIRCLE: ``a = (cx, cy, radius, 0)``.
    """

    kind: int
    a: tuple[float, float, float, float]

    @staticmethod
    def rect(x0: float, x1: float, y0: float, y1: float) -> Region:
        return Region(RECT, (x0, x1, y0, y1))

    @staticmethod
    def circle(cx: float, cy: float, radius: float) -> Region:
        return Region(CIRCLE, (cx, cy, radius, 0.0))


Point = tuple[float, float]


@dataclass(frozen=True)
class Layout:
    """A registered layout. ``obstacles``: its convex polygons; ``task_sites``: for each swarm, its
    (nest, food) centres in paper coordinates, used by ``task.kind = "forage"`` unless the config
    gives its own; None = no sites."""

    number: int
    name: str
    description: str
    regions: Callable[[], tuple[Region, ...]]
    obstacles: tuple[tuple[tuple[float, float], ...], ...] = ()
    """Convex polygons, counter-clockwise [x, y] vertices in 10 m paper coordinates."""
    task_sites: tuple[tuple[Point, Point], ...] | None = None


LAYOUTS: dict[str, Layout] = {}


def register_layout(number: int, name: str, description: str, regions: Callable[[], tuple[Region, ...]],
                    obstacles: tuple[tuple[tuple[float, float], ...], ...] = (),
                    task_sites: tuple[tuple[Point, Point], ...] | None = None):
    """Add a layout; ``regions()`` returns the (A, B, ...) regions in 10 m paper coordinates, one per
    swarm (see the module docstring for worlds with more swarms than regions); ``obstacles`` its
    convex polygons (counter-clockwise vertices, paper coordinates); ``task_sites`` each swarm's
    (nest, food) centres (paper coordinates) for the forage task."""
    if name in LAYOUTS or any(lay.number == number for lay in LAYOUTS.values()):
        raise LayoutError(f"layout {number} / {name!r} is already registered")
    LAYOUTS[name] = Layout(number, name, description, regions, tuple(obstacles), task_sites)


def _box(x0: float, x1: float, y0: float, y1: float) -> tuple[tuple[float, float], ...]:
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


register_layout(1, "strips", "A in x 0.1-1.0, B in x 9.0-9.9 (separated at the walls)",
                lambda: (Region.rect(0.1, 1.0, 0.1, 9.9), Region.rect(9.0, 9.9, 0.1, 9.9)))
register_layout(2, "offset-strips", "A in x 0.75-1.75, B in x 9.0-9.9 (separated, A off the wall)",
                lambda: (Region.rect(0.75, 1.75, 0.1, 9.9), Region.rect(9.0, 9.9, 0.1, 9.9)))
register_layout(3, "uniform", "A and B uniform over the whole arena (fully mixed)",
                lambda: (Region.rect(0.0, 10.0, 0.0, 10.0), Region.rect(0.0, 10.0, 0.0, 10.0)))
register_layout(4, "concentric", "B on a circle of radius 1.5 m, A on one of 3.5 m, around the centre",
                lambda: (Region.circle(5.0, 5.0, 3.5), Region.circle(5.0, 5.0, 1.5)))
register_layout(5, "centre-square", "A and B uniform in the central square 3.5-6.5 m (mixed, crowded)",
                lambda: (Region.rect(3.5, 6.5, 3.5, 6.5), Region.rect(3.5, 6.5, 3.5, 6.5)))
# For three and four swarms (ours). With two swarms, 31 is case 1.
register_layout(31, "three-strips", "A in x 0.1-1.0, B in x 9.0-9.9, C in the central strip x 4.55-5.45",
                lambda: (Region.rect(0.1, 1.0, 0.1, 9.9), Region.rect(9.0, 9.9, 0.1, 9.9),
                         Region.rect(4.55, 5.45, 0.1, 9.9)))
register_layout(32, "corners", "A, B, C, D in the 2.5 m corner squares: bottom-left, top-right, top-left, "
                "bottom-right",
                lambda: (Region.rect(0.1, 2.6, 0.1, 2.6), Region.rect(7.4, 9.9, 7.4, 9.9),
                         Region.rect(0.1, 2.6, 7.4, 9.9), Region.rect(7.4, 9.9, 0.1, 2.6)))


# a wall across the arena at x = 5 m, 0.2 m thick, with a 1.5 m door in the middle
register_layout(21, "doorway", "two rooms joined by a 1.5 m door in a wall at x = 5 m; A in the left room, "
                "B in the right one",
                lambda: (Region.rect(0.1, 4.8, 0.1, 9.9), Region.rect(5.2, 9.9, 0.1, 9.9)),
                obstacles=(_box(4.9, 5.1, 0.0, 4.25), _box(4.9, 5.1, 5.75, 10.0)))


def obstacle_polygons(case: int | str, arena: float, extra: list | None = None) -> list[list[list[float]]]:
    """The obstacles of a world: layout ``case``'s own (scaled to ``arena``) then ``extra`` (metres,
    counter-clockwise, e.g. ``world.obstacles``). An unknown layout has none here (making its state
    reports it). ConfigError when there are more than ``MAX_OBSTACLES``."""
    try:
        own = get_layout(case).obstacles
    except LayoutError:
        own = ()
    scale = arena / PAPER_ARENA
    polys = [[[x * scale, y * scale] for x, y in poly] for poly in own] + [list(p) for p in extra or []]
    if len(polys) > MAX_OBSTACLES:
        raise ConfigError(f"invalid config: world.obstacles: layout {case} has {len(own)} obstacles of its own, "
                          f"with world.obstacles {len(polys)}; allowed: at most {MAX_OBSTACLES}")
    return polys


def _at_nest(x: float, y: float) -> Region:
    """A swarm's start: the 2.5 m x 2.5 m square centred on its nest (30 robots at 4.8 per m^2, less
    crowded than case 5's 6.7)."""
    return Region.rect(x - 1.25, x + 1.25, y - 1.25, y + 1.25)


# Task layouts (docs/tasks.md): every trail (nest centre to food centre) is 7 m long; robots start
# around their nests. Numbers 11-13 leave 6-10 to other layout families.
register_layout(11, "crossing-trails", "forage: A's trail x 1.5 -> 8.5 at y 5, B's y 1.5 -> 8.5 at x 5; "
                "they cross at the centre", lambda: (_at_nest(1.5, 5.0), _at_nest(5.0, 1.5)),
                task_sites=(((1.5, 5.0), (8.5, 5.0)), ((5.0, 1.5), (5.0, 8.5))))
register_layout(12, "parallel-trails", "forage: A's trail x 1.5 -> 8.5 at y 2.5, B's at y 7.5 (5 m apart, "
                "out of UWB range: the no-conflict control)", lambda: (_at_nest(1.5, 2.5), _at_nest(1.5, 7.5)),
                task_sites=(((1.5, 2.5), (8.5, 2.5)), ((1.5, 7.5), (8.5, 7.5))))
register_layout(13, "head-on", "forage: one corridor, A x 1.5 -> 8.5 at y 4.5, B x 8.5 -> 1.5 at y 5.5 "
                "(opposite directions, 1 m apart)", lambda: (_at_nest(1.5, 4.5), _at_nest(8.5, 5.5)),
                task_sites=(((1.5, 4.5), (8.5, 4.5)), ((8.5, 5.5), (1.5, 5.5))))


def get_layout(case: int | str) -> Layout:
    """A layout by number (1..5, 31, ...) or name."""
    for lay in LAYOUTS.values():
        if str(case) in (str(lay.number), lay.name):
            return lay
    known = ", ".join(f"{lay.number}={lay.name}" for lay in LAYOUTS.values())
    raise LayoutError(f"unknown layout {case!r} (known: {known})")


@njit(cache=True)
def _place_one(b, rep, seed, kinds, params, counts, first, swarm, pos, heading, arena, radius, verts, sides):
    """Place all robots of replication row ``b``; returns -1 or the index of a robot that did not fit.
    Per swarm s: ``kinds[s]``, ``params[s]`` (4,), ``counts[s]`` robots from index ``first[s]``;
    obstacles ``verts`` (M, V, 2), ``sides`` (M,) as in ``world.obstacles``."""
    n = swarm.shape[0]
    d2min = (2.0 * radius) ** 2
    lo = radius
    hi = arena - radius
    for i in range(n):
        s = swarm[i]
        k = i - first[s]
        placed = False
        for t in range(MAX_TRIES):
            ux = rng.uniform(seed, rep, t, i, rng.LAYOUT_X, 0)
            uy = rng.uniform(seed, rep, t, i, rng.LAYOUT_Y, 0)
            if kinds[s] == RECT:
                x0 = max(params[s, 0], lo)
                x1 = min(params[s, 1], hi)
                y0 = max(params[s, 2], lo)
                y1 = min(params[s, 3], hi)
                x = x0 + (x1 - x0) * ux
                y = y0 + (y1 - y0) * uy
            else:
                spacing = 2.0 * np.pi / counts[s]
                ang = k * spacing + (ux - 0.5) * 0.5 * spacing
                x = params[s, 0] + params[s, 2] * np.cos(ang)
                y = params[s, 1] + params[s, 2] * np.sin(ang)
                if x < lo or x > hi or y < lo or y > hi:
                    continue
            # clearance to the obstacles (none: inf) at least a body radius
            ok = sides.shape[0] == 0 or obst.clearance(x, y, verts, sides) >= radius
            for j in range(i if ok else 0):
                dx = pos[b, j, 0] - x
                dy = pos[b, j, 1] - y
                if dx * dx + dy * dy < d2min:
                    ok = False
                    break
            if ok:
                pos[b, i, 0] = x
                pos[b, i, 1] = y
                placed = True
                break
        if not placed:
            return i
        heading[b, i] = 2.0 * np.pi * rng.uniform(seed, rep, 0, i, rng.LAYOUT_HEADING, 0) - np.pi
    return -1


@njit(parallel=True, cache=True)
def _place_all(reps, seed, kinds, params, counts, first, swarm, pos, heading, arena, radius, verts, sides, failed):
    for b_ in prange(reps.shape[0]):
        b = np.int64(b_)  # prange's index is uint64: as int64, one compiled signature serves both loop kinds
        failed[b] = _place_one(b, reps[b], seed, kinds, params, counts, first, swarm, pos, heading, arena,
                               radius, verts, sides)


def swarm_regions(lay: Layout, sizes: Sequence[int]) -> tuple[Region, ...]:
    """The region of each swarm of ``sizes`` robots in ``lay`` (module docstring); trailing empty
    swarms need none. LayoutError when the layout cannot place that many swarms."""
    regions = tuple(lay.regions())
    need = max((s + 1 for s, n in enumerate(sizes) if n > 0), default=0)
    if len(regions) < need and any(r != regions[0] for r in regions):
        multi = ", ".join(f"{x.number}={x.name}" for x in LAYOUTS.values() if len(x.regions()) >= need)
        raise LayoutError(f"layout {lay.number} ({lay.name}) places {len(regions)} swarms, not {need} "
                          f"(layouts for {need} swarms: {multi}, or uniform / centre-square)")
    regions = regions + (regions[0],) * (len(sizes) - len(regions))
    return regions[:len(sizes)]


def generate(case: int | str, n_a: int, n_b: int, arena: float, radius: float, seed: int,
             reps: np.ndarray, more: Sequence[int] = (), obstacles: list | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Initial positions (B, N, 2) and headings (B, N) for the replications ``reps`` (B,);
    ``more`` holds the sizes of swarms C, D after A and B. Robots keep clear of the layout's
    obstacles and of ``obstacles`` (polygons in metres, as ``world.obstacles``)."""
    lay = get_layout(case)
    verts, sides = obst.pack(obstacle_polygons(case, arena, obstacles))
    sizes = (n_a, n_b, *more)
    regions = swarm_regions(lay, sizes)
    scale = arena / PAPER_ARENA
    kinds = np.array([r.kind for r in regions], np.int64)
    params = np.array([r.a for r in regions], np.float64) * scale
    params[:, 3] = np.where(kinds == CIRCLE, 0.0, params[:, 3])
    counts = np.array(sizes, np.int64)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    swarm = swarm_ids(*sizes)
    n = int(counts.sum())
    reps = np.asarray(reps, np.int64)
    pos = np.zeros((len(reps), n, 2))
    heading = np.zeros((len(reps), n))
    failed = np.full(len(reps), -1, np.int64)
    _place_all(reps, np.int64(seed), kinds, params, counts, first, swarm, pos, heading, float(arena),
               float(radius), verts, sides, failed)
    bad = failed[failed >= 0]
    if bad.size:
        i = int(bad[0])
        who = SWARM_LETTERS[swarm[i]].upper()
        raise LayoutError(
            f"layout {lay.number} ({lay.name}) cannot fit {counts[swarm[i]]} robots of swarm {who} "
            f"(radius {radius} m, arena {arena} m{', obstacles' if len(sides) else ''}) without overlap: "
            f"robot {i} found no free place "
            f"in {MAX_TRIES} tries")
    return pos, heading


def initial_state(case: int | str, n_a: int, n_b: int, arena: float, radius: float, seed: int,
                  reps: np.ndarray | int, initial_ctrl: int = 0, more: Sequence[int] = (),
                  obstacles: list | None = None) -> WorldState:
    """A fresh :class:`WorldState` for ``reps`` (an int B means replications 0..B-1); ``more``
    holds the sizes of swarms C, D after A and B; ``obstacles`` as in :func:`generate`."""
    reps = np.arange(reps, dtype=np.int64) if np.isscalar(reps) else np.asarray(reps, np.int64)
    pos, heading = generate(case, n_a, n_b, arena, radius, seed, reps, more, obstacles)
    b, n = heading.shape
    return WorldState(
        pos=pos,
        heading=heading,
        vel=np.zeros((b, n, 2)),
        ctrl=np.full((b, n), initial_ctrl, np.int8),
        timer=np.zeros((b, n), np.int32),
        moving=np.ones((b, n), np.uint8),
        still=np.zeros((b, n), np.int32),
        swarm=swarm_ids(n_a, n_b, *more),
        reps=reps,
        step=0,
        seed=int(seed),
    )
