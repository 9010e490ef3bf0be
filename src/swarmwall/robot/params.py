"""The model numbers one robot's controller needs, as a small JSON-able record.

They are defined in the config (``swarmwall.config``); :meth:`RobotParams.from_config` takes them
from there on a development machine, and :meth:`save` / :meth:`load` carry them to a robot that
has neither pydantic nor the rest of the package's dependencies.
"""

from __future__ import annotations

import json
from dataclasses import MISSING, asdict, dataclass, fields
from pathlib import Path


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
        data = json.loads(Path(path).read_text())
        missing = [f.name for f in fields(cls) if f.name not in data and f.default is MISSING]
        if missing:
            raise ValueError(f"{path}: robot parameters lack {', '.join(missing)}")
        cast = {"int": int, "bool": bool}
        return cls(**{f.name: cast.get(f.type, float)(data[f.name]) for f in fields(cls) if f.name in data})
