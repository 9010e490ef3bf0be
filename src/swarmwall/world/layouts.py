"""Initial layouts (paper Fig. 3) as pluggable generators in a registry.

A layout names, for each swarm, a region its robots are placed in: a rectangle (uniform
placement) or a circle (robots evenly spaced on it, each angle jittered by up to a quarter of the
spacing). Coordinates are given for the paper's 10 m arena and scaled to the configured arena.
Robots are placed one by one with bounded rejection sampling so that bodies never overlap and
never touch an obstacle (the layout's own, in paper coordinates scaled like the regions, plus
``world.obstacles`` in metres); a layout that cannot fit its robots raises :class:`LayoutError`.

Every layout is a :class:`Layout` added by :func:`register` (the ones here through
:func:`register_layout`), and is then usable everywhere by name or number (``--case``,
``run.case``). Layouts of other packages are found through the entry-point group
``swarmwall.layouts`` (an entry point names a module with a ``SPEC``, or a ``Layout``;
docs/plugins.md) and registered by the same function. A layout either names regions (placed here)
or gives its own ``generate`` function of the seed and replications, which draws from
``swarmwall.rng`` (counter-keyed, so a replication depends only on (seed, replication)) and may
place robots with :func:`place_in_boxes`; swarmwall checks what it returns
(:func:`check_placement`).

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
from swarmwall.config import LAYOUT_GROUP, MAX_OBSTACLES
from swarmwall.errors import ConfigError, LayoutError
from swarmwall.plugins import add, load_once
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
    """A registered layout: its ``number`` and ``name`` (either selects it), and either
    ``regions`` (``regions()`` returns one :class:`Region` per swarm, placed by this module) or
    ``generate``::

        generate(seed, reps, swarm, arena, radius, obstacles) -> (pos (B, N, 2), heading (B, N))

    for the replications ``reps`` (B,) int64 of master seed ``seed``, robots labelled ``swarm``
    (N,) int8 (A first; the labels follow from the swarm sizes), in an arena of side ``arena`` m,
    bodies of ``radius`` m, clear of ``obstacles`` (polygons in metres: the layout's own, scaled,
    then ``world.obstacles``). It draws its randomness from ``swarmwall.rng`` keyed by (seed, rep,
    ...) alone. ``obstacles``: its convex polygons; ``task_sites``: for each swarm, its (nest,
    food) centres in paper coordinates, used by ``task.kind = "forage"`` unless the config gives
    its own; None = no sites. ``source``: "swarmwall" or the distribution and entry point that
    installed it."""

    number: int
    name: str
    description: str
    regions: Callable[[], tuple[Region, ...]] | None = None
    obstacles: tuple[tuple[tuple[float, float], ...], ...] = ()
    """Convex polygons, counter-clockwise [x, y] vertices in 10 m paper coordinates."""
    task_sites: tuple[tuple[Point, Point], ...] | None = None
    generate: Callable[..., tuple[np.ndarray, np.ndarray]] | None = None
    source: str = "swarmwall"

    def __post_init__(self) -> None:
        if (self.regions is None) == (self.generate is None):
            raise ValueError(f"layout {self.name}: give regions or generate (one of them)")
        if not isinstance(self.number, int) or not 1 <= self.number <= 10**6:
            raise ValueError(f"layout {self.name}: number must be an int in 1..1000000, got {self.number!r}")
        if not self.name or self.name.isdigit():
            raise ValueError(f"layout name {self.name!r} must be a non-numeric name")


LAYOUTS: dict[str, Layout] = {}
_loaded_plugins = False


def register(spec: Layout, source: str | None = None) -> Layout:
    """Add a layout (``source``: where it comes from, for ``swarmwall layouts``); a name or number
    already taken is refused."""
    for lay in LAYOUTS.values():
        if lay.name != spec.name and lay.number == spec.number:
            raise LayoutError(f"layout {spec.number} ({spec.name}) from {source or spec.source} clashes with "
                              f"layout {lay.number} ({lay.name}) from {lay.source}")
    return add(LAYOUTS, spec, source, "layout", LayoutError)


def register_layout(number: int, name: str, description: str, regions: Callable[[], tuple[Region, ...]],
                    obstacles: tuple[tuple[tuple[float, float], ...], ...] = (),
                    task_sites: tuple[tuple[Point, Point], ...] | None = None) -> Layout:
    """Add a layout of regions (:func:`register`); ``regions()`` returns the (A, B, ...) regions in
    10 m paper coordinates, one per swarm (see the module docstring for worlds with more swarms
    than regions); ``obstacles`` its convex polygons (counter-clockwise vertices, paper
    coordinates); ``task_sites`` each swarm's (nest, food) centres (paper coordinates) for the
    forage task."""
    if name in LAYOUTS or any(lay.number == number for lay in LAYOUTS.values()):
        raise LayoutError(f"layout {number} / {name!r} is already registered")
    return register(Layout(number, name, description, regions, tuple(obstacles), task_sites))


def all_layouts() -> dict[str, Layout]:
    """Every layout: the built-in ones, then those of the entry-point group ``swarmwall.layouts``
    (loaded the first time)."""
    load_once(globals(), LAYOUT_GROUP, Layout, "layout", register, LayoutError)
    return LAYOUTS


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
    for attempt in range(2):
        for lay in LAYOUTS.values():
            if str(case) in (str(lay.number), lay.name):
                return lay
        if attempt == 0:
            all_layouts()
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
        multi = ", ".join(f"{x.number}={x.name}" for x in LAYOUTS.values()
                          if x.regions is not None and len(x.regions()) >= need)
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
    polygons = obstacle_polygons(case, arena, obstacles)
    verts, sides = obst.pack(polygons)
    sizes = (n_a, n_b, *more)
    if lay.generate is not None:
        return _generated(lay, seed, np.asarray(reps, np.int64), swarm_ids(*sizes), float(arena), float(radius),
                          polygons)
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


def place_in_boxes(seed: int, reps: np.ndarray, boxes: np.ndarray, arena: float, radius: float,
                   obstacles: list | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """Robots placed one by one, robot ``i`` uniformly in its own box ``boxes[i]`` = (x0, x1, y0,
    y1) in metres (clipped to the walls), with the built-in layouts' bounded rejection sampling and
    counter-keyed draws: positions (B, N, 2) and headings (B, N) of the replications ``reps``
    (B,), bodies never overlapping nor touching ``obstacles`` (polygons in metres); None when a
    robot found no free place (the caller says which layout could not fit)."""
    boxes = np.ascontiguousarray(boxes, np.float64)
    n = boxes.shape[0]
    if boxes.shape != (n, 4):
        raise LayoutError(f"place_in_boxes: boxes must be (N, 4) = x0, x1, y0, y1 per robot, got {boxes.shape}")
    reps = np.asarray(reps, np.int64)
    verts, sides = obst.pack(list(obstacles or []))
    own = np.arange(n, dtype=np.int64)  # every robot its own "swarm": its box is its region
    pos = np.zeros((len(reps), n, 2))
    heading = np.zeros((len(reps), n))
    failed = np.full(len(reps), -1, np.int64)
    _place_all(reps, np.int64(seed), np.zeros(n, np.int64), boxes, np.ones(n, np.int64), own, own, pos, heading,
               float(arena), float(radius), verts, sides, failed)
    return None if (failed >= 0).any() else (pos, heading)


def check_placement(pos: np.ndarray, heading: np.ndarray, n_reps: int, n: int, arena: float, radius: float,
                    polygons: list, what: str) -> None:
    """LayoutError unless ``pos`` (B, N, 2) and ``heading`` (B, N) are finite, of those shapes, and
    every body lies inside the walls, apart from every other body and clear of the ``polygons``."""
    if pos.shape != (n_reps, n, 2) or heading.shape != (n_reps, n):
        raise LayoutError(f"{what} returned positions {pos.shape} and headings {heading.shape}, "
                          f"not {(n_reps, n, 2)} and {(n_reps, n)}")
    if not (np.isfinite(pos).all() and np.isfinite(heading).all()):
        raise LayoutError(f"{what} returned a position or heading that is not finite")
    tol = 1e-9
    if (pos < radius - tol).any() or (pos > arena - radius + tol).any():
        raise LayoutError(f"{what} placed a robot outside the walls ({radius} m from each side of {arena} m)")
    for b in range(n_reps):
        d2 = ((pos[b, :, None, :] - pos[b, None, :, :]) ** 2).sum(-1)
        np.fill_diagonal(d2, np.inf)
        if d2.min(initial=np.inf) < (2.0 * radius) ** 2 - tol:
            i, j = np.unravel_index(np.argmin(d2), d2.shape)
            raise LayoutError(f"{what} placed robots {i} and {j} of replication row {b} overlapping "
                              f"(closer than 2 radius = {2 * radius} m)")
    if polygons:
        verts, sides = obst.pack(polygons)
        for b in range(n_reps):
            for i in range(n):
                if obst.clearance(pos[b, i, 0], pos[b, i, 1], verts, sides) < radius - tol:
                    raise LayoutError(f"{what} placed robot {i} of replication row {b} on an obstacle")


def _generated(lay: Layout, seed: int, reps: np.ndarray, swarm: np.ndarray, arena: float, radius: float,
               polygons: list) -> tuple[np.ndarray, np.ndarray]:
    """The positions and headings of a layout with its own ``generate``, checked."""
    what = f"layout {lay.number} ({lay.name})"
    out = lay.generate(int(seed), reps.copy(), swarm.copy(), arena, radius, [list(p) for p in polygons])
    if out is None:
        raise LayoutError(f"{what} cannot fit its {swarm.shape[0]} robots (radius {radius} m, arena {arena} m"
                          f"{', obstacles' if polygons else ''}) without overlap")
    pos, heading = (np.ascontiguousarray(a, np.float64) for a in out)
    check_placement(pos, heading, len(reps), swarm.shape[0], arena, radius, polygons, what)
    return pos, heading
