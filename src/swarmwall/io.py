"""Files written atomically, manifests, CSV tables and the provenance stored with every result.

Every writer writes to a temporary name in the target's directory and renames it into place, so a
crash leaves either the old file or the new one, never half of one. Nothing here knows what the
files hold; the results layout is ``experiments.store``.
"""

from __future__ import annotations

import functools
import json
import os
import platform
import subprocess
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from swarmwall import __version__
from swarmwall.errors import ExperimentError, UserError

MANIFEST = "manifest.json"
LOCK_NAME = ".lock"


def _publish(tmp: str, path: Path) -> None:
    """Give the temporary file ordinary permissions (mkstemp makes it 0600) and rename it."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    os.replace(tmp, path)


def _atomic(path: Path, write: Callable[[str], None], suffix: str = ".tmp") -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, fsync it and rename it to ``path``."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    except OSError as err:  # named by the file asked for, not by the temporary one
        raise OSError(err.errno, err.strerror, str(path)) from None
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        _publish(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: Path, data: bytes) -> None:
    _atomic(path, lambda tmp: Path(tmp).write_bytes(data))


@contextmanager
def dir_lock(path: Path, what: str) -> Iterator[None]:
    """Hold directory ``path``'s lock (its LOCK_NAME file) while the block runs: another process
    that asks for it gets a UserError at once, naming the holder's pid, instead of writing the same
    files. The lock is the kernel's (flock), so it dies with its holder however the holder dies;
    where flock is missing (Windows) nothing is locked."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        f = open(path / LOCK_NAME, "a+")  # noqa: SIM115 (closed below, after the block)
    except OSError as err:
        raise UserError(f"cannot write to {path}: {err.strerror or err}") from None
    with f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "?"
            raise UserError(f"{path} is in use: another process (pid {holder}) is {what} there; wait for it "
                            "or stop it, then rerun") from None
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def write_json(path: Path, obj: Any) -> None:
    """Indented, key-sorted JSON; NumPy scalars and arrays and paths are converted."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n")


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def write_table(path: Path, table) -> None:
    """A ``pyarrow.Table`` as zstd-compressed Parquet."""
    import pyarrow.parquet as pq

    _atomic(path, lambda tmp: pq.write_table(table, tmp, compression="zstd"))


def write_npz(path: Path, **arrays: np.ndarray) -> None:
    _atomic(path, lambda tmp: np.savez_compressed(tmp, **arrays), suffix=".npz")


def write_csv(path: Path, rows: Iterable[dict[str, Any]], columns: list[str] | None = None) -> None:
    """Rows of dicts as comma-separated text (a header of ``columns``, default the first row's keys;
    None is written as an empty field). Nothing is written for no rows."""
    rows = list(rows)
    if not rows:
        return
    cols = list(columns or rows[0])
    lines = [",".join(cols)] + [",".join("" if r[c] is None else str(r[c]) for c in cols) for r in rows]
    write_text(path, "\n".join(lines) + "\n")


def read_manifest(root: Path) -> dict[str, Any] | None:
    """The ``manifest.json`` of directory ``root``; None if there is none."""
    path = Path(root) / MANIFEST
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as err:
        raise ExperimentError(f"cannot read {path}: {err}") from None


def write_manifest(root: Path, manifest: dict[str, Any]) -> None:
    write_json(Path(root) / MANIFEST, manifest)


@functools.cache
def git_commit() -> str | None:
    """The commit of the source tree this package runs from, if it is a git checkout: the one of
    this process's first call, so that a manifest written at the end of an hours-long run names the
    code the run imported, not a commit made in the checkout while it ran."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                             timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return out + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def versions() -> dict[str, str]:
    """Versions of the packages a result depends on (torch only if installed)."""
    import numba
    import pyarrow as pa

    vers = {"swarmwall": __version__, "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "pyarrow": pa.__version__, "platform": platform.platform()}
    try:
        import torch

        vers["torch"] = torch.__version__
    except ImportError:
        pass
    return vers
