"""Typed reads of the JSON files swarmwall writes and reads back (manifests, chunk metas, plans).

A file read back may have been damaged, edited or copied in from elsewhere, so its contents are
never trusted for their types or sizes: each kind of file has a pydantic model (a subclass of
:class:`Record`) whose fields carry the config's ranges, and :func:`parse` turns any mismatch into
one :class:`~swarmwall.errors.RecordError` line naming the file and the first wrong field, e.g.
``cells/x/r00000-00002.json: identity: Input should be a valid dictionary (got 'x')``. Code past the
parse works with typed values only, so a string where a mapping belongs, or ``reps: 1e12``, ends
as that line, never as an ``AttributeError`` or a hang.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from swarmwall.errors import RecordError

MAX_RECORD_BYTES = 64 << 20
"""The largest JSON file read back (a paper-scale manifest is ~100 kB)."""

Sha256 = Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
Name = Annotated[str, Field(min_length=1, max_length=256)]


class Record(BaseModel):
    """A JSON object read back: unknown keys are ignored (later versions may add some), every known
    key is type- and range-checked, floats must be finite."""

    model_config = ConfigDict(extra="ignore", frozen=True, allow_inf_nan=False)


R = TypeVar("R", bound=Record)


def _first_error(err: ValidationError) -> str:
    e = err.errors()[0]
    where = ".".join(str(p) for p in e["loc"]) or "the file"
    got = e.get("input")
    shown = "" if isinstance(got, dict) or e["type"] == "missing" else f" (got {_short(got)})"
    return f"{where}: {e['msg'].removeprefix('Value error, ')}{shown}"


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def parse(model: type[R], data: Any, where: str) -> R:
    """``data`` (parsed JSON) as a ``model``; :class:`RecordError` ``"<where>: <field>: <why>"``."""
    if not isinstance(data, dict):
        raise RecordError(f"{where}: not a JSON object")
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise RecordError(f"{where}: {_first_error(err)}") from None


def load_json(path: Path, where: str | None = None) -> Any:
    """The parsed JSON of ``path``; None when it does not exist. :class:`RecordError` naming
    ``where`` (default: the path) when it is a symbolic link, not a regular file, too large, not
    UTF-8 or not JSON."""
    path = Path(path)
    where = where or str(path)
    try:
        if path.is_symlink():
            raise RecordError(f"{where}: a symbolic link, not a file swarmwall wrote")
        if not path.exists():
            return None
        if not path.is_file():
            raise RecordError(f"{where}: not a regular file")
        if path.stat().st_size > MAX_RECORD_BYTES:
            raise RecordError(f"{where}: {path.stat().st_size} bytes, more than {MAX_RECORD_BYTES} for a record")
        text = path.read_bytes().decode("utf-8")
        return json.loads(text)
    except UnicodeDecodeError:
        raise RecordError(f"{where}: not UTF-8 text") from None
    except (ValueError, RecursionError):
        raise RecordError(f"{where}: not JSON") from None
    except OSError as err:
        raise RecordError(f"{where}: unreadable ({err.strerror or err})") from None


def read(model: type[R], path: Path, where: str | None = None) -> R | None:
    """:func:`load_json` then :func:`parse`; None when the file does not exist."""
    data = load_json(path, where)
    return None if data is None else parse(model, data, where or str(path))
