"""Checkpoints and policy files: tensors and plain values only, written atomically.

Both are ``torch.save`` archives of a dict with a ``format`` tag and a ``version``; they are read
with ``torch.load(weights_only=True)``, which refuses anything but tensors and plain containers, so
a file with a pickled object (or a foreign or damaged file) gives a one-line error, never code
execution.

- training checkpoint (``checkpoint.pt`` in a run directory): everything ``train --resume`` needs
  to continue exactly (networks, optimizer, replay contents, RNG states, world state, counters,
  learning curve, config).
- policy file (``policy.pt``): the online network's weights and its shape; what ``load_policy``
  and the shipped policy use.
"""

from __future__ import annotations

import io
import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

from swarmwall.errors import CheckpointError
from swarmwall.io import atomic_write_bytes

CHECKPOINT_FORMAT = "swarmwall-dqn-checkpoint"
POLICY_FORMAT = "swarmwall-dqn-policy"
VERSION = 1
CHECKPOINT_NAME = "checkpoint.pt"
POLICY_NAME = "policy.pt"


def save(path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` (with its ``format``/``version``) to ``path`` atomically."""
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write_bytes(Path(path), buf.getvalue())


def load(path: str | Path, expect: str | tuple[str, ...]) -> dict[str, Any]:
    """Read a file written by :func:`save` whose format is ``expect`` (one or several)."""
    path = Path(path)
    expect = (expect,) if isinstance(expect, str) else expect
    if not path.is_file():
        raise CheckpointError(f"no such checkpoint file: {path}")
    if not zipfile.is_zipfile(path):  # torch.save archives are zip files
        raise CheckpointError(f"{path} is not a readable checkpoint (damaged or foreign file: not a "
                              f"torch.save archive)")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        lines = [ln.strip() for ln in str(err).splitlines() if "Unsupported" in ln] or [type(err).__name__]
        raise CheckpointError(f"{path} holds objects other than tensors and plain values; refusing to "
                              f"load it ({lines[0][:160]})") from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, ValueError, OSError) as err:
        raise CheckpointError(f"{path} is not a readable checkpoint (damaged or foreign file: "
                              f"{type(err).__name__})") from None
    if not isinstance(data, dict) or data.get("format") not in expect:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise CheckpointError(f"{path} is not a swarmwall {' or '.join(expect)} file (format {got!r})")
    if data.get("version") != VERSION:
        raise CheckpointError(f"{path} has format version {data.get('version')!r}; this swarmwall reads "
                              f"version {VERSION}")
    return data


def stored_config(data: dict[str, Any], source: str | Path) -> dict[str, Any]:
    """The config a checkpoint or policy file stores (a JSON object in a string), as a dict."""
    raw = data.get("config")
    try:
        cfg = json.loads(raw) if isinstance(raw, str) else None
    except ValueError:
        cfg = None
    if not isinstance(cfg, dict):
        raise CheckpointError(f"{source}: its config is not a JSON object (damaged or foreign file)")
    return cfg


def valid_config(stored: dict[str, Any], source: str | Path, defaults: dict[str, dict] | None = None):
    """A config read from a checkpoint or policy file (``stored_config``), validated by the config
    model (its types and ranges), with ``defaults`` (section -> key -> value) filled in where the
    file predates a key."""
    from swarmwall.config import ConfigError, validate

    for section, values in (defaults or {}).items():
        if isinstance(stored.get(section), dict):
            stored = {**stored, section: {**values, **stored[section]}}
    try:
        return validate(stored)
    except ConfigError as err:
        raise CheckpointError(f"{source}: its stored config is not valid: {err}") from None


def stored_count(data: dict[str, Any], key: str, source: str | Path, section: str | None = None) -> int:
    """A non-negative integer entry (``data[section][key]``, or ``data[key]``) of a checkpoint."""
    node = data.get(section) if section else data
    value = node.get(key) if isinstance(node, dict) else None
    if isinstance(value, torch.Tensor) and value.numel() == 1 and not value.is_floating_point():
        value = int(value.item())
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        where = f"{section}.{key}" if section else key
        raise CheckpointError(f"{source}: {where} is {value!r}, not a count (damaged or foreign file)")
    return value
