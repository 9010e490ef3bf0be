"""Files written atomically, manifests, CSV tables and the provenance stored with every result.

Every writer writes to a temporary name in the target's directory and renames it into place, so a
crash leaves either the old file or the new one, never half of one. Nothing here knows what the
files hold; the results layout is ``experiments.store``.

Writes go only where asked. A writer given an output directory ``root`` opens every directory
between ``root`` and the file without following symbolic links (a link there is refused, never
written through), and creates the missing ones the same way; ``root`` itself, named by the user,
may be a link. A target that exists and is not a regular file (a link, a FIFO, a device, a socket,
a directory) is refused, never replaced or opened. The lock and the write probe follow the same
rules.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import json
import os
import platform
import secrets
import stat
import subprocess
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np

from swarmwall import __version__
from swarmwall.errors import ExperimentError, UserError

MANIFEST = "manifest.json"
LOCK_NAME = ".lock"

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_DIRECTORY = getattr(os, "O_DIRECTORY", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISCHR, "a device"), (stat.S_ISBLK, "a device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def _check_target(name: str | Path, shown: Path, dir_fd: int | None = None) -> None:
    try:
        mode = os.stat(name, dir_fd=dir_fd, follow_symlinks=False).st_mode
    except FileNotFoundError:
        return
    if not stat.S_ISREG(mode):
        raise UserError(f"{shown} exists and is {_kind(mode)}, not a regular file; swarmwall never writes through "
                        "or over it (remove it, or choose another path)")


def check_target(path: Path) -> None:
    """Refuse (UserError) an existing ``path`` that is not a regular file: writing it would follow
    a link or replace a FIFO, a device or a directory."""
    _check_target(path, Path(path))


def open_append(path: Path) -> IO[str]:
    """``path`` opened to append text (a log), created if missing; never through a symbolic link, and
    never a FIFO, device or directory (UserError, as :func:`check_target`)."""
    check_target(path)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NONBLOCK | _NOFOLLOW | _CLOEXEC, 0o644)
    except OSError as err:  # a link or FIFO put there since the check
        raise UserError(f"cannot open {path} to append to it: {err.strerror or err}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        check_target(path)
    return os.fdopen(fd, "a")


@contextmanager
def _dir_fd(root: Path, parts: tuple[str, ...], create: bool, target: Path) -> Iterator[int]:
    """A descriptor of directory ``root/parts...``: every part is opened without following a
    link, and made when missing if ``create``; errors are named by ``target``."""
    try:
        fd = os.open(root, os.O_RDONLY | _DIRECTORY | _CLOEXEC)
    except OSError as err:  # named by the file asked for
        raise OSError(err.errno, err.strerror, str(target)) from None
    try:
        where = Path(root)
        for part in parts:
            where = where / part
            if create:
                with contextlib.suppress(FileExistsError):
                    os.mkdir(part, dir_fd=fd)
            try:
                sub = os.open(part, os.O_RDONLY | _DIRECTORY | _NOFOLLOW | _CLOEXEC, dir_fd=fd)
            except OSError as err:
                if err.errno in (errno.ELOOP, errno.ENOTDIR):
                    mode = os.stat(part, dir_fd=fd, follow_symlinks=False).st_mode
                    raise UserError(f"{where} is {_kind(mode)}, not a directory; swarmwall never writes through it "
                                    "(remove it, or choose another output directory)") from None
                raise OSError(err.errno, err.strerror, str(where)) from None
            os.close(fd)
            fd = sub
        yield fd
    finally:
        os.close(fd)


def _parts(path: Path, root: Path | None) -> tuple[Path, tuple[str, ...]]:
    root = path.parent if root is None else Path(root)
    return root, path.parent.relative_to(root).parts


def check_dirs(root: Path, rel: str | Path) -> None:
    """Refuse (UserError) a link or a non-directory on the way from ``root`` to ``root/rel``;
    a missing part is fine (a writer makes it)."""
    root = Path(root)
    with contextlib.suppress(FileNotFoundError), _dir_fd(root, Path(rel).parts, False, root / rel):
        pass


def atomic_write(path: Path, write: Callable[[IO[bytes]], None], root: Path | None = None) -> None:
    """Call ``write(f)`` on a temporary file beside ``path``, fsync it and rename it to ``path``.

    ``root``: the output directory ``path`` lies in (default its parent); the directories below
    it are made when missing and never followed if they are links. An existing ``path`` that is
    not a regular file is refused."""
    path = Path(path)
    root, parts = _parts(path, root)
    with _dir_fd(root, parts, True, path) as dfd:
        tmp = f".{path.name}.{secrets.token_hex(6)}.tmp"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC, 0o666, dir_fd=dfd)
        try:
            with os.fdopen(fd, "wb") as f:
                write(f)
                f.flush()
                os.fsync(f.fileno())
            _check_target(path.name, path, dfd)
            os.replace(tmp, path.name, src_dir_fd=dfd, dst_dir_fd=dfd)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp, dir_fd=dfd)
            raise


def atomic_write_bytes(path: Path, data: bytes, root: Path | None = None) -> None:
    atomic_write(path, lambda f: f.write(data), root)


def replace_file(tmp: Path, path: Path) -> None:
    """Rename the finished temporary ``tmp`` (made by ``tempfile.mkstemp`` beside ``path``) to
    ``path``, with ordinary permissions; an existing ``path`` that is not a regular file is refused."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files
    check_target(path)
    os.replace(tmp, path)


def remove_file(path: Path, root: Path | None = None) -> bool:
    """Remove ``path`` if it is a regular file (anything else is left alone); the directories
    between ``root`` and it are never followed. Whether a file was removed."""
    path = Path(path)
    root, parts = _parts(path, root)
    try:
        with _dir_fd(root, parts, False, path) as dfd:
            if not stat.S_ISREG(os.stat(path.name, dir_fd=dfd, follow_symlinks=False).st_mode):
                return False
            os.unlink(path.name, dir_fd=dfd)
            return True
    except FileNotFoundError:
        return False


def check_writable_dir(path: Path) -> None:
    """Make directory ``path`` if needed and check that a file can be made there (a fresh name,
    so no link or file already there is ever opened)."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    fd, probe = tempfile.mkstemp(dir=path, prefix=".write-test.")
    os.close(fd)
    os.unlink(probe)


@contextmanager
def dir_lock(path: Path, what: str) -> Iterator[None]:
    """Hold directory ``path``'s lock (its LOCK_NAME file) while the block runs: another process
    that asks for it gets a UserError at once, naming the holder's pid, instead of writing the same
    files. The lock is the kernel's (flock), so it dies with its holder however the holder dies;
    where flock is missing (Windows) nothing is locked. A lock file that is a link or anything
    but a regular file is refused, never opened."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    path = Path(path)
    lock = path / LOCK_NAME
    try:
        path.mkdir(parents=True, exist_ok=True)
        with _dir_fd(path, (), False, lock) as dfd:
            _check_target(LOCK_NAME, lock, dfd)
            fd = os.open(LOCK_NAME, os.O_RDWR | os.O_CREAT | _NOFOLLOW | os.O_NONBLOCK | _CLOEXEC, 0o666, dir_fd=dfd)
    except OSError as err:
        raise UserError(f"cannot write to {path}: {err.strerror or err}") from None
    with os.fdopen(fd, "r+") as f:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):  # swapped in since it was checked
            raise UserError(f"{lock} is {_kind(mode)}, not a regular file; remove it")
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


def write_text(path: Path, text: str, root: Path | None = None) -> None:
    atomic_write_bytes(path, text.encode(), root)


def write_json(path: Path, obj: Any, root: Path | None = None) -> None:
    """Indented, key-sorted JSON; NumPy scalars and arrays and paths are converted."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n", root)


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


def write_table(path: Path, table, root: Path | None = None) -> None:
    """A ``pyarrow.Table`` as zstd-compressed Parquet."""
    import pyarrow.parquet as pq

    atomic_write(path, lambda f: pq.write_table(table, f, compression="zstd"), root)


def write_npz(path: Path, root: Path | None = None, **arrays: np.ndarray) -> None:
    atomic_write(path, lambda f: np.savez_compressed(f, **arrays), root)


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
