"""The model numbers one robot's controller needs, as a small JSON-able record.

They are defined in the config (``swarmwall.config``); :meth:`RobotParams.from_config` takes them
from there on a development machine, and :meth:`save` / :meth:`load` carry them to a robot that
has neither pydantic nor the rest of the package's dependencies.

Every record is checked when it is made (``load``, ``from_config`` or the constructor): each number
must be of its type, finite and inside the range of the config field it comes from (``RANGES``; a
test keeps them equal to the config's fields), so a damaged or hand-edited file is one line naming
it, never a controller that divides by zero or loops.
"""

from __future__ import annotations

import json
import math
from dataclasses import MISSING, asdict, dataclass, fields
from pathlib import Path

from swarmwall.errors import ConfigError

# field -> (the config field it comes from, lower bound, whether the bound is included, upper bound
# (included)): the config's ranges (``swarmwall.config``), which this pydantic-free module cannot
# import; ``tests/test_robot_inputs.py`` derives them from the config model and requires equality.
# ``timer_steps`` is round(controller.timer_s / world.dt): 0 up to the largest timer over the
# shortest step.
RANGES: dict[str, tuple[str, float, bool, float]] = {
    "dt": ("world.dt", 1e-4, True, 10.0),
    "speed": ("world.speed", 0.0, True, 100.0),
    "crw_sigma": ("world.crw_sigma", 0.0, True, 100.0),
    "k": ("sensing.k", 1, True, 32),
    "uwb_range": ("sensing.uwb_range", 0.0, False, 1e4),
    "r_enc": ("sensing.r_enc", 0.0, False, 1e4),
    "safe_dist": ("sensing.safe_dist", 0.0, False, 1e4),
    "r_avoid": ("sensing.r_avoid", 0.0, False, 1e4),
    "timer_steps": ("controller.timer_s / world.dt", 0, True, 36_000_000),
}


@dataclass(frozen=True)
class RobotParams:
    """SI units: metres, seconds, radians; ``timer_steps`` in control steps of ``dt`` seconds."""

    dt: float  # control period (0.1 s: 10 Hz)
    speed: float  # m/s when moving
    crw_sigma: float  # rad, heading noise of the correlated random walk per step
    k: int  # neighbour slots of the RL observation
    uwb_range: float  # m; RL tokens are d / uwb_range
    r_enc: float  # encounter distance
    safe_dist: float  # SafeDist
    r_avoid: float  # collision-avoidance trigger distance
    timer_steps: int  # walling timer, round(timer_s / dt)
    nestmate_reset: bool = True  # SM: moving nestmates reset the walling timer (the paper's rule)

    def __post_init__(self) -> None:
        problem = _problem(self)
        if problem:
            raise ConfigError(f"robot parameters: {problem}")
        for f in fields(self):  # a whole number given for a float field is that float
            if f.type == "float":
                object.__setattr__(self, f.name, float(getattr(self, f.name)))

    @classmethod
    def from_config(cls, cfg=None) -> RobotParams:
        """The numbers of a ``swarmwall.config.Config`` (default: the paper's)."""
        from swarmwall.config import load_config
        from swarmwall.world.params import kernel_params

        p = kernel_params(cfg if cfg is not None else load_config())
        return cls(**{f.name: getattr(p, f.name) for f in fields(cls)})

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(asdict(self), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> RobotParams:
        """The parameters in ``path`` (written by :meth:`save`); a ConfigError naming the file if it is
        not a JSON object of exactly these fields with valid values."""
        try:
            data = json.loads(Path(path).read_bytes().decode("utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as err:
            why = getattr(err, "strerror", None) or type(err).__name__
            raise ConfigError(f"{path}: not a readable robot parameter file ({why})") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: robot parameters must be a JSON object, not {type(data).__name__}")
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in data and cls.__dataclass_fields__[n].default is MISSING]
        unknown = sorted(set(data) - set(names))
        if missing or unknown:
            what = "; ".join(s for s in (missing and f"lack {', '.join(missing)}",
                                         unknown and f"have unknown keys {', '.join(map(str, unknown))}") if s)
            raise ConfigError(f"{path}: robot parameters {what}")
        try:
            return cls(**data)
        except ConfigError as err:
            raise ConfigError(f"{path}: {err}") from None


def _problem(p: RobotParams) -> str | None:
    """What is wrong with ``p`` (its first bad field), or None."""
    for f in fields(p):
        v = getattr(p, f.name)
        if f.name == "nestmate_reset":
            if not isinstance(v, bool):
                return f"nestmate_reset must be true or false, got {v!r}"
        elif problem := value_problem(f.name, v, integral=f.type == "int"):
            return problem
    return None


def value_problem(name: str, v, integral: bool) -> str | None:
    """What is wrong with ``v`` as the value of ``name`` (a key of RANGES), or None."""
    src, lo, lo_in, hi = RANGES[name]
    if isinstance(v, bool) or not isinstance(v, int | float) or (integral and not isinstance(v, int)):
        return f"{name} must be {'an integer' if integral else 'a number'}, got {v!r}"
    if not math.isfinite(v) or not (lo <= v if lo_in else lo < v) or not v <= hi:
        return f"{name} = {v!r} is outside {src}'s range {lo:g} {'<=' if lo_in else '<'} {name} <= {hi:g}"
    return None
