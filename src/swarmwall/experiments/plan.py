"""The paper's evaluation as a plan of cells, each split into chunks of replications.

A *cell* is one setting (kind, controller, case, timer, swarm sizes) simulated for ``reps``
replications of ``steps`` steps under ``seed``; its config is the base config with those fields
overridden. Because replication r's trajectory depends only on (seed, r) (MODEL.md,
"Randomness"), a cell can be cut into *chunks* of consecutive replications that are simulated
independently -- in any order, process or machine -- and still give exactly the rows of the
uncut cell. Chunks are the unit of atomic writing, of resuming and of Ray tasks.

Every cell of a plan shares the master seed, so replication r starts from the same layout in
every cell of the same case and swarm sizes: comparisons between controllers and timers are
paired (common random numbers), which the report's paired bootstrap uses.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarmwall.config import Config
from swarmwall.errors import ExperimentError
from swarmwall.world.layouts import get_layout

GRID = "grid"
SWEEP = "sweep"

PAPER_CASES = (1, 2, 3, 4, 5)
PAPER_TIMERS = (0.0, 3.0)
BASELINE = "crw"
DEFAULT_CONTROLLERS = ("sm", "rl", "crw")
SWEEP_CASE = 1
SWEEP_REPS = 2
SNAPSHOT_STEP = 1000


@dataclass(frozen=True)
class Cell:
    """One setting of the evaluation.

    ``timer_s`` is meaningless for ``crw`` (it never walls) but kept as the base value so every
    cell carries the same label columns.
    """

    kind: str
    controller: str
    case: int
    timer_s: float
    robots_a: int
    robots_b: int
    reps: int
    steps: int
    seed: int

    @property
    def id(self) -> str:
        """Stable, file-name-safe identifier (unique within a plan)."""
        return (f"{self.kind}-{self.controller}-case{self.case}-t{self.timer_s:g}"
                f"-a{self.robots_a}-b{self.robots_b}")

    def config(self, base: Config) -> Config:
        """``base`` with this cell's fields overridden (validated like any config)."""
        return base.replace(**{
            "controller.name": self.controller, "controller.timer_s": float(self.timer_s),
            "run.case": self.case, "run.reps": self.reps, "run.steps": self.steps, "run.seed": self.seed,
            "world.robots_a": self.robots_a, "world.robots_b": self.robots_b})

    def labels(self) -> dict[str, Any]:
        """The label columns stored with every row of this cell."""
        return {"cell": self.id, "kind": self.kind, "controller": self.controller, "case": self.case,
                "timer_s": float(self.timer_s), "robots_a": self.robots_a, "robots_b": self.robots_b}

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Chunk:
    """Replications ``start .. stop - 1`` of ``cell``."""

    cell: Cell
    start: int
    stop: int

    @property
    def id(self) -> str:
        return f"r{self.start:05d}-{self.stop:05d}"

    @property
    def rep_ids(self) -> np.ndarray:
        """(stop - start,) int64 global replication indices."""
        return np.arange(self.start, self.stop, dtype=np.int64)

    @property
    def has_snapshot(self) -> bool:
        """The chunk that holds replication 0 of a grid cell also stores its position snapshots."""
        return self.cell.kind == GRID and self.start == 0


@dataclass(frozen=True)
class Plan:
    base: Config
    cells: tuple[Cell, ...]
    chunk_reps: int
    snapshot_steps: tuple[int, ...] = field(default=(0, 1, SNAPSHOT_STEP))

    def __post_init__(self) -> None:
        ids = [c.id for c in self.cells]
        if len(set(ids)) != len(ids):
            raise ExperimentError("the plan has duplicate cells")
        if self.chunk_reps < 1:
            raise ExperimentError("--chunk-reps must be >= 1")

    def chunks(self, cell: Cell) -> list[Chunk]:
        return [Chunk(cell, s, min(s + self.chunk_reps, cell.reps)) for s in range(0, cell.reps, self.chunk_reps)]

    def all_chunks(self) -> list[Chunk]:
        return [ch for cell in self.cells for ch in self.chunks(cell)]

    def snapshot_frames(self, steps: int) -> tuple[int, ...]:
        """The snapshot steps of a cell of ``steps`` steps (a later one than the run is clipped)."""
        return tuple(sorted({min(s, steps) for s in self.snapshot_steps}))

    @property
    def needs_policy(self) -> bool:
        from swarmwall.controllers import get_controller

        return any(get_controller(c.controller).needs_policy for c in self.cells)

    def to_dict(self) -> dict[str, Any]:
        return {"chunk_reps": self.chunk_reps, "snapshot_steps": list(self.snapshot_steps),
                "cells": [c.to_dict() for c in self.cells]}


MAX_CHUNKS = 100_000


def sweep_sizes(step: int = 10, lo: int = 10, hi: int = 100) -> tuple[int, ...]:
    """Robots per swarm of the sweep: ``lo, lo + step, ...`` up to ``hi``."""
    if step < 1:
        raise ExperimentError("--sweep-step must be >= 1")
    return tuple(range(lo, hi + 1, step))


def build_plan(base: Config, *, controllers: tuple[str, ...] = DEFAULT_CONTROLLERS,
               cases: tuple[int, ...] = PAPER_CASES, timers: tuple[float, ...] = PAPER_TIMERS,
               n_reps: int | None = None, steps: int | None = None, sweep: tuple[int, ...] | None = None,
               n_sweep_reps: int = SWEEP_REPS, chunk_reps: int = 25) -> Plan:
    """The paper's evaluation (MODEL.md, "Experiments of the paper") on top of ``base``.

    Grid: ``cases`` x walling controllers (sm, rl among ``controllers``) x ``timers`` with the base
    swarm sizes, plus the ``crw`` baseline per case when listed. Sweep (``sweep`` = robots per
    swarm, None for none): case 1, every (robots A, robots B) pair, ``n_sweep_reps`` runs, the walling
    controllers, timer = the base config's.
    """
    from swarmwall.controllers import get_controller

    for name in controllers:
        get_controller(name)
    if not controllers:
        raise ExperimentError("no controllers selected")
    n_reps = base.run.reps if n_reps is None else n_reps
    steps = base.run.steps if steps is None else steps
    if n_reps < 1 or steps < 1:
        raise ExperimentError("--reps and --steps must be >= 1")
    seed = base.run.seed
    if base.n_swarms != 2:
        raise ExperimentError(f"reproduce runs the paper's two-swarm experiments; world.swarm_sizes "
                              f"{list(base.swarm_sizes)} has {base.n_swarms} swarms (use simulate for more)")
    na, nb = base.swarm_sizes
    cells: list[Cell] = []
    walling = [c for c in controllers if c != BASELINE]
    for case in cases:
        for ctrl in walling:
            for timer in timers:
                cells.append(Cell(GRID, ctrl, case, float(timer), na, nb, n_reps, steps, seed))
        if BASELINE in controllers:
            cells.append(Cell(GRID, BASELINE, case, float(base.controller.timer_s), na, nb, n_reps, steps, seed))
    if sweep:
        for ctrl in walling:
            for a in sweep:
                for b in sweep:
                    cells.append(Cell(SWEEP, ctrl, SWEEP_CASE, float(base.controller.timer_s), a, b,
                                      n_sweep_reps, steps, seed))
    return check_budget(Plan(base, tuple(cells), chunk_reps))


def check_budget(plan: Plan) -> Plan:
    """Validate every cell's config and layout (fail now, before the output directory holds a
    manifest, not after an hour) and refuse a plan whose chunk memory or total work is over the
    limits of ``swarmwall.budget``."""
    from swarmwall import budget

    chunk_bytes = 0.0
    for cell in plan.cells:
        get_layout(cell.case)
        chunk_bytes = max(chunk_bytes, budget.run_bytes(cell.config(plan.base), min(plan.chunk_reps, cell.reps)))
    work = float(sum(c.reps * c.steps * (c.robots_a + c.robots_b) for c in plan.cells))
    budget.check("this plan", chunk_bytes, work)
    n_chunks = sum(-(-c.reps // plan.chunk_reps) for c in plan.cells)
    if n_chunks > MAX_CHUNKS:
        raise ExperimentError(f"this plan has {n_chunks} chunks (files), more than {MAX_CHUNKS}: raise --chunk-reps")
    return plan


MODEL_REVISION = 1
"""The revision of the model's arithmetic that a chunk's rows come from. A change that alters
trajectories (the golden tests fail) raises it, so stored chunks of the old arithmetic are recomputed
instead of being mixed with new ones; a chunk stored without it is of revision 1."""


def _sha(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def plan_digest_of(config: dict[str, Any], plan: dict[str, Any], policy_fingerprint: str | None) -> str:
    """The digest of a plan given as the dumps a manifest stores (its ``config`` and ``plan``)."""
    return _sha({"config": config, "plan": plan, "policy": policy_fingerprint})


def plan_digest(plan: Plan, policy_fingerprint: str | None) -> str:
    """Digest of everything that determines the results of ``plan`` (config, cells, chunking, policy)."""
    return plan_digest_of(plan.base.to_dict(), plan.to_dict(), policy_fingerprint)


def chunk_identity(plan: Plan, chunk: Chunk, policy_fingerprint: str | None) -> dict[str, Any]:
    """What determines one chunk's rows (stored in its meta; a stored chunk is reused only when
    :func:`identity_difference` finds none): the cell's config (the seed is ``run.seed``), the
    replications, the policy's fingerprint where the controller needs one, the snapshot frames
    where the chunk stores them, and the model revision. The policy's path is left out of the
    config (the fingerprint is what identifies a policy, and a chunk of the SM is the same with any):
    adding ``--policy`` to a run reuses its SM and CRW chunks."""
    from swarmwall.controllers import get_controller

    fp = policy_fingerprint if get_controller(chunk.cell.controller).needs_policy else None
    snap = list(plan.snapshot_frames(chunk.cell.steps)) if chunk.has_snapshot else None
    cfg = chunk.cell.config(plan.base)
    identity = {"config": _without_policy_path(cfg.to_dict()), "reps": [chunk.start, chunk.stop], "policy": fp,
                "snapshot": snap}
    if MODEL_REVISION != 1:  # left out at 1, so the digests of chunks stored before it stay
        identity["model"] = MODEL_REVISION
    plugin = plugin_identity(cfg, chunk.cell.controller)
    if plugin is not None:
        identity["controller"] = plugin
    metrics = metric_identity(cfg)
    if metrics:
        identity["metrics"] = metrics
    layout = layout_identity(chunk.cell.case)
    if layout is not None:
        identity["layout"] = layout
    return identity


def _without_policy_path(config: dict[str, Any]) -> dict[str, Any]:
    """A config dump with ``controller.policy`` at its default, None (a dump without it is unchanged,
    so is one that has it at None: the identity, and the digest, of every chunk of a run without
    ``--policy`` stay as they were)."""
    controller = config.get("controller")
    if not isinstance(controller, dict) or controller.get("policy") is None:
        return config
    return {**config, "controller": {**controller, "policy": None}}


def code_hash(fn: Any) -> str:
    """A hash of the source file that defines ``fn`` (a numba or plain function), or of its bytecode."""
    import inspect

    fn = getattr(fn, "py_func", fn)
    try:
        return hashlib.sha256(Path(inspect.getsourcefile(fn)).read_bytes()).hexdigest()[:16]
    except (OSError, TypeError):
        return hashlib.sha256(fn.__code__.co_code).hexdigest()[:16]


def metric_identity(cfg: Config) -> list[dict[str, Any]]:
    """What makes the plug-in metrics' columns (``metrics.plugins``) beyond the config's dump: per
    metric, its name, the distribution it came from, a hash of the file that defines its
    ``measure`` and its record of numbers as resolved (defaults included). Empty without any."""
    from swarmwall.metrics import metric_params, plugin_metrics, section_of

    out = []
    for spec in plugin_metrics(cfg):
        section = section_of(spec, cfg)
        params = section.model_dump(mode="json") if section is not None else None
        out.append({"name": spec.name, "source": spec.source, "code": code_hash(spec.measure), "params": params,
                    "record": [repr(v) for v in metric_params(spec, cfg)]})
    return out


def layout_identity(case: int) -> dict[str, Any] | None:
    """What makes a plug-in layout's start positions beyond its number: the distribution it came
    from and a hash of the file that defines it. None for the built-in layouts, whose code the
    model revision covers."""
    lay = get_layout(case)
    if lay.source == "swarmwall":
        return None
    return {"name": lay.name, "source": lay.source,
            "code": code_hash(lay.generate if lay.generate is not None else lay.regions)}


def plugin_identity(cfg: Config, name: str) -> dict[str, Any] | None:
    """What makes a plug-in controller's rows beyond the config's dump: the distribution it came
    from, a hash of the file that defines its decision, and its config section as resolved (its
    defaults included, which a dump of a config that leaves the section out does not hold). None
    for the built-in controllers, whose code the model revision covers."""
    from swarmwall.controllers import get_controller

    spec = get_controller(name)
    if spec.source == "swarmwall":
        return None
    code = code_hash(spec.decide if spec.decide is not None else spec.python)
    section = cfg.section(spec.section) if spec.section else None
    if section is None and spec.config is not None:
        section = spec.config()
    params = section.model_dump(mode="json") if hasattr(section, "model_dump") else section
    return {"source": spec.source, "code": code, "params": params}


def chunk_digest(plan: Plan, chunk: Chunk, policy_fingerprint: str | None) -> str:
    return _sha(chunk_identity(plan, chunk, policy_fingerprint))


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (lists and scalars are leaves)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def config_diff(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Keys whose setting differs between a stored config dump and the current one, compared as
    complete, resolved configs.

    A dump leaves some fields out at their default (``config._Section._omit_at_default``), and a
    dump stored before a field existed lacks it; either way the field held its default, so a key
    missing from one side reads as the default, and a key set to something else on the other side
    is a difference (a run with ``controller.nestmate_reset=false`` differs from one without). Keys
    outside the built-in schema (plug-in controllers' sections) are compared as given. (Code
    changes themselves are not visible here: ``MODEL_REVISION`` and the commit in the manifest are.)
    """
    defaults = flatten(Config().complete_dict())
    fo, fn = flatten(old), flatten(new)
    diff = [k for k in defaults if fo.get(k, defaults[k]) != fn.get(k, defaults[k])]
    # keys outside the built-in schema (a plug-in controller's section, or a key an older schema
    # had): their defaults are not known here, so one present on one side only is a difference
    missing = object()
    others = sorted((fo.keys() | fn.keys()) - defaults.keys())
    return diff + [k for k in others if fo.get(k, missing) != fn.get(k, missing)]


def identity_difference(old: Any, new: dict[str, Any]) -> str | None:
    """What differs between a stored chunk identity (a typed ``ChunkIdentity``, a dict, or None)
    and the one this plan expects, as text (None: nothing, the chunk is this plan's)."""
    if old is None:
        return "its meta records no identity"
    old = old.model_dump() if hasattr(old, "model_dump") else old
    if not isinstance(old, dict) or not isinstance(old.get("config"), dict):
        return "its meta records no valid identity"
    for key, what in (("reps", "replications"), ("policy", "RL policy"), ("snapshot", "snapshot steps"),
                      ("controller", "plug-in controller code or section"),
                      ("metrics", "plug-in metric code or parameters"), ("layout", "plug-in layout code")):
        if _norm(old.get(key)) != _norm(new.get(key)):
            return f"other {what}"
    if (old.get("model") or 1) != new.get("model", 1):
        return f"model revision {old.get('model') or 1}, not {new.get('model', 1)}"
    # a chunk stored before the policy's path left the identity still records it
    diff = config_diff(_without_policy_path(old["config"]), new["config"])
    if diff:
        return "config differs in " + ", ".join(diff[:4]) + (" ..." if len(diff) > 4 else "")
    return None


def _norm(value: Any) -> Any:
    return list(value) if isinstance(value, tuple | list) else value
