"""The world's numbers flattened into the plain record the numba kernels take (no defaults of its
own: every value comes from the :class:`~swarmwall.config.Config`). A controller's own numbers are
not here: each controller has its own record (``ControllerSpec.params``)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from swarmwall.config import Config
from swarmwall.errors import ConfigError
from swarmwall.world import obstacles
from swarmwall.world.layouts import PAPER_ARENA, get_layout, obstacle_polygons

TASK_NONE = 0
TASK_FORAGE = 1


class KernelParams(NamedTuple):
    """The numbers of the world, its sensing, physics, metrics and task that the kernels use, in SI
    units (angles in radians, timers in steps)."""

    arena: float
    dt: float
    radius: float
    speed: float
    crw_sigma: float
    overlap_iters: int
    k: int
    uwb_range: float
    sigma_d: float
    sigma_aoa: float
    p_loss: float
    r_enc: float
    safe_dist: float
    r_avoid: float
    timer_steps: int
    nestmate_reset: bool  # sm: moving nestmates reset the walling timer (the paper's rule)
    # cell lists and metrics
    grid_min: int
    cluster_dist: float
    knn: int
    contact_tol: float
    stationary_frac: float
    # swarms in the world (2..4): the hull metrics of more than two swarms
    n_swarms: int
    # obstacles (world/obstacles.py): the layout's own then world.obstacles, M = 0 when none
    obstacles: np.ndarray  # (M, V, 2) float64 counter-clockwise vertices, m
    obstacle_sides: np.ndarray  # (M,) int64 vertices used of each polygon
    line_of_sight: bool
    # the task (docs/tasks.md); task_kind TASK_NONE leaves every other number's meaning unchanged
    task_kind: int
    task_nest: np.ndarray  # (S, 2) float64, nest centre of each swarm, m
    task_food: np.ndarray  # (S, 2) float64, food-site centre of each swarm, m
    task_radius: float
    task_gain: float
    task_pot_gain: float


def task_sites(cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """(nests, foods), each (S, 2) float64 in metres of the configured arena (S swarms):
    ``task.nests`` / ``task.foods`` when given, else the layout's; zeros without a task.
    ``ConfigError`` when the forage task has no sites for every swarm."""
    n_swarms = cfg.n_swarms
    t = cfg.task
    if t.kind == "crw":
        return np.zeros((n_swarms, 2)), np.zeros((n_swarms, 2))
    if t.nests is not None:
        nests, foods = t.nests, t.foods
    else:
        lay = get_layout(cfg.run.case)
        if lay.task_sites is None:
            raise ConfigError(f"task.kind = forage: layout {lay.number} ({lay.name}) has no nest and food sites; "
                              "use a task layout (11-13) or set task.nests and task.foods")
        nests = [s[0] for s in lay.task_sites]
        foods = [s[1] for s in lay.task_sites]
    if len(nests) != n_swarms:
        raise ConfigError(f"task: {len(nests)} nest/food pairs for {n_swarms} swarms")
    scale = cfg.world.arena / PAPER_ARENA
    return np.array(nests, np.float64) * scale, np.array(foods, np.float64) * scale


def kernel_params(cfg: Config) -> KernelParams:
    w, s = cfg.world, cfg.sensing
    verts, sides = obstacles.pack(obstacle_polygons(cfg.run.case, w.arena, w.obstacles))
    nests, foods = task_sites(cfg)
    return KernelParams(
        arena=float(w.arena),
        dt=float(w.dt),
        radius=float(w.radius),
        speed=float(w.speed),
        crw_sigma=float(w.crw_sigma),
        overlap_iters=int(w.overlap_iters),
        k=int(s.k),
        uwb_range=float(s.uwb_range),
        sigma_d=float(s.sigma_d),
        sigma_aoa=float(cfg.sigma_aoa),
        p_loss=float(s.p_loss),
        r_enc=float(s.r_enc),
        safe_dist=float(s.safe_dist),
        r_avoid=float(s.r_avoid),
        timer_steps=int(cfg.timer_steps),
        nestmate_reset=bool(cfg.controller.nestmate_reset),
        grid_min=int(w.grid_min),
        cluster_dist=float(cfg.metrics.cluster_dist),
        knn=int(cfg.metrics.knn),
        contact_tol=float(cfg.metrics.contact_tol),
        stationary_frac=float(cfg.metrics.stationary_frac),
        n_swarms=int(cfg.n_swarms),
        obstacles=verts,
        obstacle_sides=sides,
        line_of_sight=bool(s.line_of_sight),
        task_kind=TASK_NONE if cfg.task.kind == "crw" else TASK_FORAGE,
        task_nest=nests,
        task_food=foods,
        task_radius=float(cfg.task.radius * w.arena / PAPER_ARENA),
        task_gain=float(cfg.task.gain),
        task_pot_gain=float(cfg.task.potential_gain),
    )
