"""Validated configuration: TOML files in ``configs/`` plus ``--set section.key=value`` overrides.

Every number of the model (``MODEL.md``) is a field here with its default; ``configs/paper.toml``
restates them and a test keeps the two equal. Models are frozen and forbid unknown keys, so a typo
is an error instead of a silently ignored setting.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import annotated_types
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializationInfo,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_serializer,
    model_validator,
)

from swarmwall.errors import ConfigError

# Documented physical ranges (docs/reliability.md). They are generous for the model (a 10 km arena,
# a million replications) yet keep every product the kernels form finite and every count an int64.
MAX_LENGTH = 1e4
"""Any length or distance, m."""
MAX_REPS = 10**6
MAX_STEPS = 10**8
MAX_WEIGHT = 1e6
"""Any reward weight, in absolute value."""
MAX_SWARMS = 4
"""Swarms in one world (A..D); equals ``world.state.MAX_SWARMS``, which this layer cannot import."""
MAX_SWARM_SIZE = 100_000
MAX_OBSTACLES = 64
"""Obstacles in the arena (``world.obstacles`` plus the layout's own)."""
MAX_VERTICES = 16
"""Vertices of one obstacle polygon."""


class _Section(BaseModel):
    # Every float must be finite: inf and nan are refused by the model, whatever the field.
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    # Fields added after configs were first stored: left out of a dump while at their default, so
    # that dumped configs, and with them manifests, plan digests and checkpoint fingerprints, stay
    # as they were before the field.
    _omit_at_default: ClassVar[tuple[str, ...]] = ()

    @model_serializer(mode="wrap")
    def _dump(self, handler: Any, info: SerializationInfo) -> dict[str, Any]:
        data = handler(self)
        if info.context and info.context.get("complete"):
            return data
        for name in self._omit_at_default:
            if getattr(self, name) == type(self).model_fields[name].get_default(call_default_factory=True):
                data.pop(name, None)
        return data


class WorldConfig(_Section):
    _omit_at_default = ("swarm_sizes", "obstacles")

    arena: float = Field(10.0, gt=0, le=MAX_LENGTH, description="side of the square arena, m")
    dt: float = Field(0.1, ge=1e-4, le=10, description="time step, s")
    robots_a: int = Field(30, ge=1, le=MAX_SWARM_SIZE, description="robots in swarm A (orange)")
    robots_b: int = Field(30, ge=1, le=MAX_SWARM_SIZE, description="robots in swarm B (black)")
    swarm_sizes: list[Annotated[int, Field(ge=0, le=MAX_SWARM_SIZE)]] = Field(
        default_factory=list, max_length=MAX_SWARMS,
        description="robots per swarm A, B, C, D (2..4 swarms, at least two non-empty; 0 = an empty "
        "swarm); empty = the two swarms robots_a, robots_b, which must otherwise be left at 30 or agree")
    radius: float = Field(0.1, gt=0, le=MAX_LENGTH, description="robot body radius, m")
    speed: float = Field(0.2, ge=0, le=100, description="speed when moving, m/s")
    crw_sigma: float = Field(0.2, ge=0, le=100, description="correlated random walk: heading += N(0, sigma) rad/step")
    overlap_iters: int = Field(8, ge=1, le=100, description="overlap-resolution sweeps per step")
    grid_min: int = Field(128, ge=1, le=10**9, description="use cell-list neighbour searches from this many robots "
                          "(numerical only: results are identical to the brute-force search)")
    obstacles: list[list[list[float]]] = Field(
        default_factory=list, max_length=MAX_OBSTACLES,
        description="static convex polygons, each a list of [x, y] vertices in metres (3 to 16, either "
        "orientation, stored counter-clockwise), inside [0, arena]^2; added to the layout's own (docs/model.md)")

    @model_validator(mode="after")
    def _fits(self) -> WorldConfig:
        if 2 * self.radius >= self.arena:
            raise ValueError(f"a robot of radius {self.radius} m does not fit in an arena of {self.arena} m")
        sizes = self.swarm_sizes
        if sizes:
            if len(sizes) < 2:
                raise ValueError(f"swarm_sizes needs 2 to {MAX_SWARMS} swarms, got {sizes}")
            if sum(1 for n in sizes if n > 0) < 2:
                raise ValueError(f"swarm_sizes needs at least two non-empty swarms, got {sizes}")
            default = WorldConfig.model_fields["robots_a"].default
            for j, name in enumerate(("robots_a", "robots_b")):
                n = getattr(self, name)
                if n not in (default, sizes[j]):
                    raise ValueError(f"{name} = {n} disagrees with swarm_sizes {sizes}: set only swarm_sizes")
        return self

    @property
    def sizes(self) -> tuple[int, ...]:
        """Robots per swarm, A first: ``swarm_sizes``, or (robots_a, robots_b) when it is empty."""
        return tuple(self.swarm_sizes) if self.swarm_sizes else (self.robots_a, self.robots_b)

    @field_validator("obstacles")
    @classmethod
    def _convex(cls, value: list[list[list[float]]], info: ValidationInfo) -> list[list[list[float]]]:
        arena = info.data.get("arena")
        if arena is None:  # the arena itself was refused; that error is reported
            return value
        return [convex_polygon(v, arena, f"obstacle {m}") for m, v in enumerate(value)]


def convex_polygon(vertices: list[list[float]], arena: float, what: str = "obstacle") -> list[list[float]]:
    """``vertices`` ([x, y] pairs) as a strictly convex counter-clockwise polygon inside [0, arena]^2;
    ValueError (one line, naming ``what``) for fewer than 3 or more than ``MAX_VERTICES`` vertices,
    a vertex that is not two finite numbers or lies outside the arena, collinear or repeated
    vertices, or a polygon that is not convex."""
    n = len(vertices)
    if not 3 <= n <= MAX_VERTICES:
        raise ValueError(f"{what} has {n} vertices; allowed: 3 to {MAX_VERTICES}")
    for v in vertices:
        if len(v) != 2 or not all(math.isfinite(c) for c in v):
            raise ValueError(f"{what}: vertex {v} is not an [x, y] pair of finite numbers")
        if not (0.0 <= v[0] <= arena and 0.0 <= v[1] <= arena):
            raise ValueError(f"{what}: vertex {v} lies outside the arena [0, {arena:g}]^2")
    pts = [(float(x), float(y)) for x, y in vertices]
    area2 = sum(pts[i][0] * pts[i - n + 1][1] - pts[i - n + 1][0] * pts[i][1] for i in range(n))
    if area2 < 0:
        pts.reverse()
    scale = max(1.0, max(abs(c) for v in pts for c in v)) ** 2
    for i in range(n):
        (ax, ay), (bx, by), (cx, cy) = pts[i - 2], pts[i - 1], pts[i]
        if (bx - ax) * (cy - by) - (by - ay) * (cx - bx) <= 1e-12 * scale:
            raise ValueError(f"{what} is not strictly convex (or has repeated or collinear vertices) "
                             f"at vertex {pts[i - 1]}")
    # all turns left can still wind around more than once (a star): the angles must sum to one turn
    turn = sum(math.atan2((bx - ax) * (cy - by) - (by - ay) * (cx - bx), (bx - ax) * (cx - bx) + (by - ay) * (cy - by))
               for (ax, ay), (bx, by), (cx, cy) in ((pts[i - 2], pts[i - 1], pts[i]) for i in range(n)))
    if abs(turn - 2.0 * math.pi) > 1e-6:
        raise ValueError(f"{what} is not convex (its edges wind {turn / (2 * math.pi):.0f} times)")
    return [list(v) for v in pts]


class SensingConfig(_Section):
    _omit_at_default = ("line_of_sight",)

    k: int = Field(7, ge=1, le=32, description="nearest neighbours sensed")
    uwb_range: float = Field(3.0, gt=0, le=MAX_LENGTH, description="UWB range, m")
    sigma_d: float = Field(0.05, ge=0, le=MAX_LENGTH, description="distance noise std, m")
    sigma_aoa_deg: float = Field(5.0, ge=0, le=360, description="angle-of-arrival noise std, degrees")
    p_loss: float = Field(0.0, ge=0, le=1, description="probability a reading is dropped")
    r_enc: float = Field(1.0, gt=0, le=MAX_LENGTH, description="encounter distance, m")
    safe_dist: float = Field(1.5, gt=0, le=MAX_LENGTH, description="SafeDist, m")
    r_avoid: float = Field(0.3, gt=0, le=MAX_LENGTH, description="collision-avoidance trigger distance, m")
    line_of_sight: bool = Field(False, description="obstacles block UWB readings: a robot senses the K nearest "
                                "robots in range whose centre-to-centre segment crosses no obstacle")



class ControllerConfig(_Section):
    _omit_at_default = ("nestmate_reset",)

    name: str = Field("sm", description="controller: sm, crw, rl, rl_seek, potential, minimal, continuous")
    # with dt >= 1e-4 s the timer is at most 3.6e7 steps, an int64 for the kernels
    timer_s: float = Field(3.0, ge=0, le=3600, description="walling timer, s")
    nestmate_reset: bool = Field(
        True, description="sm: a moving nestmate within r_enc resets a walling robot's timer (the paper's "
        "MovingNestmateEncounter); false: the timer only runs down, so every wall dissolves after it "
        "(an experiment beyond the paper, docs/tasks.md)")
    policy: str | None = Field(None, description="RL policy checkpoint; None = the shipped policy")
    precision: Literal["auto", "fp32", "bf16", "table"] = Field(
        "auto", description="RL policy arithmetic: auto = the fused kernels with a bfloat16 Q/K projection on "
        "CPUs with AMX, the table elsewhere; fp32 = the exact fp32 torch network; bf16 = fused, bfloat16 Q/K; "
        "table = fused fp32, the tokens' query, key and value terms from a piecewise-affine table (rl.fused_table)")


class RunConfig(_Section):
    case: int = Field(1, ge=1, le=10**6,
                      description="initial layout: its number, or its name in a file or --set (reference: layouts)")
    reps: int = Field(100, ge=1, le=MAX_REPS, description="replications")
    steps: int = Field(5000, ge=1, le=MAX_STEPS, description="steps per replication")
    seed: int = Field(0, ge=0, lt=2**63, description="master seed")


class RewardConfig(_Section):
    kind: Literal["model", "individual", "mixing_first", "graded", "task"] = Field(
        "model", description="reward formula (docs/rl.md, 'Reward variants'): model = MODEL.md's; individual = "
        "each robot's own sensed non-nestmate fraction instead of the shared mixing; mixing_first = mixing "
        "weighted mixing_over_coverage times; graded = a proximity penalty graded by distance, over every "
        "sensed non-nestmate within SafeDist; task = w_trip per task leg completed instead of the coverage "
        "term (needs task.kind = forage; docs/tasks.md)")
    w_coverage: float = Field(1.0, ge=-MAX_WEIGHT, le=MAX_WEIGHT)
    w_mixing: float = Field(1.0, ge=-MAX_WEIGHT, le=MAX_WEIGHT)
    w_proximity: float = Field(0.5, ge=-MAX_WEIGHT, le=MAX_WEIGHT)
    w_deadlock: float = Field(0.1, ge=-MAX_WEIGHT, le=MAX_WEIGHT)
    deadlock_steps: int = Field(50, ge=1, le=MAX_STEPS)
    mixing_over_coverage: float = Field(3.0, ge=0, le=MAX_WEIGHT, description="kind mixing_first: the mixing "
                                        "term's weight is this times w_mixing")
    w_trip: float = Field(1.0, ge=-MAX_WEIGHT, le=MAX_WEIGHT, description="kind task: reward of a robot for each "
                          "task leg it completes (reaching its food site, or its nest with food)")


class RLConfig(_Section):
    _omit_at_default = ("controller",)

    controller: Literal["rl", "rl_seek"] = Field(
        "rl", description="the mode set the network learns to pick from, i.e. the controller it drives in "
        "training and evaluation: rl = the paper's four modes; rl_seek = those plus seek_nestmate "
        "(docs/seek-modes.md); the network has one output per mode")
    total_steps: int = Field(500_000, ge=1, le=10**10)
    episode_steps: int = Field(1000, ge=1, le=MAX_STEPS)
    num_envs: int = Field(1, ge=1, le=4096, description="parallel training worlds (each 2 x 30 robots)")
    buffer_size: int = Field(100_000, ge=1, le=10**8)
    batch_size: int = Field(64, ge=1, le=65536)
    gamma: float = Field(0.99, ge=0, le=1)
    lr: float = Field(1e-3, gt=0, le=1)
    target_every: int = Field(1000, ge=1, le=10**10)
    eps_start: float = Field(1.0, ge=0, le=1)
    eps_end: float = Field(0.01, ge=0, le=1)
    eps_steps: int = Field(50_000, ge=1, le=10**10)
    learning_starts: int = Field(1000, ge=0, le=10**10)
    grad_clip: float = Field(10.0, gt=0, le=1e6)
    hidden: int = Field(128, ge=4, le=4096, description="attention width; a multiple of heads")
    heads: int = Field(4, ge=1, le=64)
    dropout: float = Field(0.2, ge=0, lt=1)
    cases: list[Annotated[int, Field(ge=1, le=10**6)]] = Field(default_factory=lambda: [1, 2, 3, 4, 5],
                                                             min_length=1, max_length=1000)
    eval_every: int = Field(50_000, ge=1, le=10**10)
    eval_reps: int = Field(4, ge=1, le=MAX_REPS)
    eval_steps: int = Field(1000, ge=1, le=MAX_STEPS)
    checkpoint_every: int = Field(25_000, ge=1, le=10**10)
    torch_threads: int = Field(1, ge=1, le=256, description="torch intra-op threads while training")
    update: Literal["simd", "fused", "autograd"] = Field(
        "simd", description="training's arithmetic: simd = gradients by hand (rl/fused_update.py), every fp32 "
        "GEMM of the update and of acting through rl/gemm.py (fixed rounding, the same on every CPU), the "
        "target's Q-values from the table of rl/fused_table.py; fused = gradients by hand with torch's GEMMs and "
        "the target through the fp32 fused kernels (what the shipped individual policy was trained with); "
        "autograd = torch autograd (the shipped paper policy's)")
    eval_precision: Literal["table", "fp32"] = Field(
        "table", description="the greedy policy of the periodic and final evaluations (load_policy's precision): "
        "table = the default inference path without AMX (rl/fused_table.py), fp32 = the folded fp32 torch network "
        "(what runs trained before this setting evaluated with); neither changes the training itself")
    reward: RewardConfig = RewardConfig()

    @model_validator(mode="after")
    def _heads_divide(self) -> RLConfig:
        if self.hidden % self.heads:
            raise ValueError(f"hidden ({self.hidden}) must be a multiple of heads ({self.heads})")
        return self


class MetricsConfig(_Section):
    _omit_at_default = ("plugins",)

    settle_tol: float = Field(0.02, gt=0, le=1, description="settling band, fraction (0.02 = 2 points)")
    settle_tail: float = Field(0.1, gt=0, le=1, description="tail fraction defining the final level")
    cluster_dist: float = Field(0.5, gt=0, le=MAX_LENGTH,
                                description="single-linkage distance for same-swarm clusters, m")
    knn: int = Field(7, ge=1, le=64, description="neighbours of the same-swarm-fraction metric (true positions)")
    contact_tol: float = Field(0.01, ge=0, le=MAX_LENGTH,
                               description="cross-swarm contact: centres closer than 2 radius + this, m")
    stationary_frac: float = Field(0.1, ge=0, le=1, description="stationary: moved less than this fraction "
                                   "of speed * dt in the step")
    plugins: list[Annotated[str, Field(min_length=1, max_length=64)]] = Field(
        default_factory=list, max_length=16,
        description="plug-in metrics to compute besides the built-in ones, by name (`swarmwall metrics`); "
        "each is a column of metrics.parquet")


class PotentialConfig(_Section):
    """Differential potentials (Santos et al. 2014; Kumar et al. 2010), see docs/baselines.md."""

    alpha: float = Field(1.0, gt=0, le=1e6, description="potential gain, 1/s^2")
    d_same: float = Field(0.5, gt=0, le=MAX_LENGTH, description="preferred distance between nestmates d_AA, m")
    d_other: float = Field(1.5, gt=0, le=MAX_LENGTH, description="preferred distance between non-nestmates d_AB, m")
    damping: float = Field(1.0, ge=0, le=1e6, description="gain of the relative-velocity (alignment) term, 1/s")
    accel_max: float = Field(1.0, gt=0, le=1e6, description="acceleration limit, m/s^2")

    @model_validator(mode="after")
    def _ordered(self) -> PotentialConfig:
        if self.d_same >= self.d_other:
            raise ValueError(f"d_same ({self.d_same}) must be smaller than d_other ({self.d_other})")
        return self


class MinimalConfig(_Section):
    """Minimalistic segregation (Mitrano et al. 2019), see docs/baselines.md."""

    beam_deg: float = Field(15.0, gt=0, le=180, description="half-angle of the line-of-sight beam, degrees")
    sensor_range: float = Field(3.0, gt=0, le=MAX_LENGTH, description="range of the line-of-sight sensor, m")
    wheel_base: float = Field(0.2, gt=0, le=MAX_LENGTH, description="distance between the wheels, m")
    wheels_nothing: list[float] = Field(default_factory=lambda: [-1.0, 1.0 / 3.0],
                                        description="(left, right) wheel speed, fraction of world.speed")
    wheels_kin: list[float] = Field(default_factory=lambda: [1.0 / 3.0, 1.0],
                                    description="(left, right) wheel speed when a nestmate is seen")
    wheels_other: list[float] = Field(default_factory=lambda: [-1.0, 1.0],
                                      description="(left, right) wheel speed when a non-nestmate is seen")

    @model_validator(mode="after")
    def _wheels(self) -> MinimalConfig:
        for name in ("wheels_nothing", "wheels_kin", "wheels_other"):
            v = getattr(self, name)
            if len(v) != 2 or not all(abs(x) <= 1.0 for x in v):
                raise ValueError(f"{name} must be two wheel speeds in [-1, 1], got {v}")
        return self


class ContinuousConfig(_Section):
    """Continuous control in the environments (``action_type="continuous"``, docs/env.md): each
    robot's action is a turn rate and a speed, clipped to these limits and ``world.speed``."""

    turn_rate_max: float = Field(2.0, gt=0, le=1e3, description="continuous control: the robots' top turn rate, "
                                 "rad/s, 0 < turn_rate_max <= 1000 (ours: a differential drive of wheel base "
                                 "0.2 m spinning in place at world.speed, 2 x 0.2 / 0.2; 0.2 rad per 0.1 s step)")
    hybrid: bool = Field(False, description="continuous control: a robot that stops (speed 0 after clipping) is "
                         "committed for max(1, round(timer_s / dt)) steps with the moving-nestmate reset, as the "
                         "RL controller's STANDSTILL; false: the policy decides every step")


_Point = Annotated[list[Annotated[float, Field(ge=0, le=10.0)]], Field(min_length=2, max_length=2)]


class TaskConfig(_Section):
    """What the robots do besides separating (docs/tasks.md). ``crw``: nothing (the paper's
    correlated random walk; every result bit-identical to a config without this section)."""

    kind: Literal["crw", "forage"] = Field("crw", description="crw = no task (the paper); forage = shuttle "
                                           "between the swarm's nest and food site")
    nests: list[_Point] | None = Field(None, min_length=1, max_length=4, description="nest centre (x, y) of "
                                       "each swarm in paper coordinates (10 m arena, scaled to world.arena); "
                                       "None = the layout's")
    foods: list[_Point] | None = Field(None, min_length=1, max_length=4, description="food-site centre (x, y) "
                                       "of each swarm, paper coordinates; None = the layout's")
    radius: float = Field(0.5, gt=0, le=5.0, description="radius of the nest and food discs, paper metres "
                          "(scaled like the positions)")
    gain: float = Field(0.2, gt=0, le=1, description="steering: a moving robot turns by gain x the sensed "
                        "beacon bearing each step (1 = face the beacon at once)")
    potential_gain: float = Field(0.5, gt=0, le=1e6, description="potential baseline: acceleration towards "
                                  "the beacon, m/s^2")
    window: int = Field(1000, ge=1, le=MAX_STEPS, description="throughput window, steps")

    @model_validator(mode="after")
    def _pairs(self) -> TaskConfig:
        if (self.nests is None) != (self.foods is None):
            raise ValueError("give both nests and foods, or neither (the layout's sites)")
        if self.nests is not None and len(self.nests) != len(self.foods):
            raise ValueError(f"{len(self.nests)} nests but {len(self.foods)} food sites: one of each per swarm")
        return self


# Config sections of controllers from other packages (docs/plugins.md): name -> pydantic model,
# registered by the controller registry (``swarmwall.controllers``) as it loads them.
_PLUGIN_SECTIONS: dict[str, type[BaseModel]] = {}
PLUGIN_GROUP = "swarmwall.controllers"
"""The entry-point group of controllers from other packages."""
METRIC_GROUP = "swarmwall.metrics"
"""The entry-point group of metrics from other packages."""
LAYOUT_GROUP = "swarmwall.layouts"
"""The entry-point group of layouts from other packages."""


def register_section(name: str, model: type[BaseModel]) -> None:
    """Accept a top-level config section ``name``, validated by ``model`` (a plug-in controller's or
    metric's own)."""
    _PLUGIN_SECTIONS[name] = model


def _plugin_section(name: str) -> bool:
    """Whether ``name`` is a registered plug-in section, or the name of an installed plug-in
    controller or metric not loaded yet (its section is then validated when it is loaded)."""
    if name in _PLUGIN_SECTIONS:
        return True
    from importlib.metadata import entry_points

    return any(ep.name == name for group in (PLUGIN_GROUP, METRIC_GROUP) for ep in entry_points(group=group))


class Config(_Section):
    world: WorldConfig = WorldConfig()
    sensing: SensingConfig = SensingConfig()
    controller: ControllerConfig = ControllerConfig()
    run: RunConfig = RunConfig()
    rl: RLConfig = RLConfig()
    metrics: MetricsConfig = MetricsConfig()
    potential: PotentialConfig = PotentialConfig()
    minimal: MinimalConfig = MinimalConfig()
    continuous: ContinuousConfig = ContinuousConfig()
    task: TaskConfig = TaskConfig()
    # the sections of plug-in controllers, written as top-level sections in files and dumps
    plugins: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="before")
    @classmethod
    def _gather_plugins(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        data = dict(data)
        plugins = dict(data.pop("plugins", None) or {})
        for key in [k for k in data if k not in cls.model_fields and _plugin_section(k)]:
            plugins[key] = data.pop(key)
        for key, value in plugins.items():
            model = _PLUGIN_SECTIONS.get(key)
            plugins[key] = validate_section(model, key, value) if model is not None else value
        if plugins:
            data["plugins"] = plugins
        return data

    @model_serializer(mode="wrap")
    def _dump(self, handler: Any, info: SerializationInfo) -> dict[str, Any]:
        data = handler(self)
        data.update(data.pop("plugins", None) or {})
        # sections added after configs were first stored: left out while at their defaults (as
        # ``_Section._omit_at_default``), so dumps, digests and fingerprints stay as they were
        if not (info.context and info.context.get("complete")) and self.continuous == ContinuousConfig():
            data.pop("continuous", None)
        return data

    def section(self, name: str) -> Any:
        """The config section ``name``: a built-in one, a plug-in controller's (a dict while that
        controller is not loaded), or None when a plug-in's section is not given."""
        if name in type(self).model_fields and name != "plugins":
            return getattr(self, name)
        return self.plugins.get(name)

    @model_validator(mode="after")
    def _task_fits(self) -> Config:
        if self.task.kind != "crw" and self.controller.name == "minimal":
            raise ValueError("task.kind = forage is not defined for the minimal controller (docs/tasks.md)")
        if self.rl.reward.kind == "task" and self.task.kind == "crw":
            raise ValueError("rl.reward.kind = task needs task.kind = forage")
        return self

    @property
    def n_robots(self) -> int:
        return sum(self.world.sizes)

    @property
    def swarm_sizes(self) -> tuple[int, ...]:
        """Robots per swarm, A first (``world.swarm_sizes`` or (robots_a, robots_b))."""
        return self.world.sizes

    @property
    def n_swarms(self) -> int:
        return len(self.world.sizes)

    @property
    def timer_steps(self) -> int:
        """The walling timer in whole steps, ``round(timer_s / dt)``."""
        return int(round(self.controller.timer_s / self.world.dt))

    @property
    def sigma_aoa(self) -> float:
        return math.radians(self.sensing.sigma_aoa_deg)

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    def complete_dict(self) -> dict[str, Any]:
        """Every field, those :meth:`to_dict` leaves out at their default included: the config as the
        code resolves it, for comparing two configs (never for digests, which use :meth:`to_dict`)."""
        return self.model_dump(mode="json", context={"complete": True})

    def replace(self, **changes: Any) -> Config:
        """A validated copy with dotted keys set, e.g. ``cfg.replace(**{"run.case": 3,
        "controller.name": "sm"})``: the one way to derive a config from another. An unknown key
        or a bad value is a :class:`ConfigError` naming the key."""
        data = self.to_dict()
        for path, value in changes.items():
            _set_path(data, path, value)
        return validate(data)

    def digest(self) -> str:
        """A stable text of the whole config, for comparing runs."""
        return json.dumps(self.to_dict(), sort_keys=True)


def _parse_value(text: str) -> Any:
    """Read an override value as TOML (numbers, booleans, lists, quoted strings), else a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _set_path(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``data[a][b]...[z] = value`` for ``path`` "a.b...z" of existing sections; ConfigError
    (naming the key) when a section is unknown or the path is malformed."""
    keys = [k.strip() for k in path.strip().split(".")]
    if len(keys) < 2 or not all(keys):
        raise ConfigError(f"invalid config key {path!r}: expected section.key")
    node = data
    for depth, k in enumerate(keys[:-1]):
        if k not in node:
            node[k] = {}  # left to validation, which names the unknown key
        node = node[k]
        if not isinstance(node, dict):
            raise ConfigError(f"invalid config: {'.'.join(keys[:depth + 1])} is not a section")
    node[keys[-1]] = value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``section.key=value`` overrides to a nested dict (a copy is returned)."""
    data = json.loads(json.dumps(data))
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set expects section.key=value, got {item!r}")
        path, _, raw = item.partition("=")
        _set_path(data, path, _parse_value(raw.strip()))
    return data


def field_range(loc: tuple[Any, ...]) -> str:
    """The documented range of the field at ``loc`` (e.g. ``("world", "dt")``) as ``lo <= x <= hi``,
    or "" when the field has no bounds."""
    model: Any = Config
    info = None
    for key in loc:
        fields = getattr(model, "model_fields", None)
        if fields is None or key not in fields:
            break
        info = fields[key]
        model = info.annotation
    if info is None:
        return ""
    lo, hi = field_bounds(info)
    left = f"{lo[1]:g} {lo[0]} " if lo else ""
    right = f" {hi[0]} {hi[1]:g}" if hi else ""
    return f"{left}{loc[-1]}{right}" if lo or hi else ""


def field_bounds(info: Any) -> tuple[tuple[str, float] | None, tuple[str, float] | None]:
    """(lower, upper) bound of a pydantic field as (operator, value), each None when absent:
    ``Field(gt=0, le=1)`` -> ``(("<", 0), ("<=", 1))``, read as ``0 < x <= 1``."""
    lo = hi = None
    for m in info.metadata:
        if isinstance(m, annotated_types.Gt):
            lo = ("<", m.gt)
        elif isinstance(m, annotated_types.Ge):
            lo = ("<=", m.ge)
        elif isinstance(m, annotated_types.Lt):
            hi = ("<", m.lt)
        elif isinstance(m, annotated_types.Le):
            hi = ("<=", m.le)
    return lo, hi


def validate_section(model: type[BaseModel], name: str, value: Any) -> BaseModel:
    """``value`` (a dict, or None for the defaults) as the section ``name`` of model ``model``;
    ConfigError (one line, naming ``name.key``) when it does not validate."""
    try:
        return model.model_validate(value or {})
    except ValidationError as err:
        raise ConfigError(_first_error(err, (name,))) from None


def _first_error(err: ValidationError, prefix: tuple[str, ...] = ()) -> str:
    e = err.errors()[0]
    if e["type"] == "value_error" and isinstance(e.get("ctx", {}).get("error"), ConfigError):
        return str(e["ctx"]["error"])  # a plug-in section's own message, already naming its key
    where = ".".join(str(p) for p in prefix + tuple(e["loc"])) or "config"
    if e["type"] == "extra_forbidden":
        return f"invalid config: {where}: unknown key"
    got = e.get("input")
    shown = "" if got is None or isinstance(got, dict) else f" (got {_short(got)})"
    allowed = field_range(tuple(e["loc"]))
    allowed = f"; allowed: {allowed}" if allowed else ""
    msg = e["msg"].removeprefix("Value error, ")
    return f"invalid config: {where}: {msg}{shown}{allowed}"


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def validate(data: dict[str, Any]) -> Config:
    try:
        return Config.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_first_error(err)) from None


def load_config(path: str | Path | None = None, overrides: list[str] | None = None,
                layout_number: Callable[[str], int] | None = None) -> Config:
    """Load a TOML config (defaults when ``path`` is None), apply overrides, validate.

    ``layout_number`` maps a layout's name to its number (the layouts are a higher layer, so the
    caller passes it in): with it, ``run.case`` and the items of ``rl.cases`` may name layouts, in the
    file or in an override (``--set run.case=crossing-trails``); the config holds their numbers."""
    data: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_bytes().decode("utf-8"))
        except UnicodeDecodeError as err:
            raise ConfigError(f"config file {p} is not UTF-8 text (byte {err.start})") from None
        except FileNotFoundError:
            raise ConfigError(f"config file not found: {p}") from None
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"config file {p} is not valid TOML: {' '.join(str(err).split())}") from None
        except OSError as err:
            raise ConfigError(f"cannot read config file {p}: {err.strerror}") from None
    data = apply_overrides(data, overrides or [])
    if layout_number is not None:
        _number_layouts(data, layout_number)
    return validate(data)


def _number_layouts(data: dict[str, Any], layout_number: Callable[[str], int]) -> None:
    """Layouts given by name in ``run.case`` / ``rl.cases`` of ``data`` as their numbers (in place)."""
    run, rl = data.get("run"), data.get("rl")
    if isinstance(run, dict) and isinstance(run.get("case"), str):
        run["case"] = layout_number(run["case"])
    if isinstance(rl, dict) and isinstance(rl.get("cases"), list):
        rl["cases"] = [layout_number(c) if isinstance(c, str) else c for c in rl["cases"]]

