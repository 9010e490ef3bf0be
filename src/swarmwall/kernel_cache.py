"""Where numba caches the compiled kernels: a directory named for the package's sources.

numba keys a cached kernel by the timestamp and size of the file that defines it, and nothing else.
Most kernels here inline functions from other modules (the multi-step rollouts inline sensing, the
step, the controllers and the RL policy), so after an update that changes only an inlined module a
cache in ``__pycache__`` would go on running the old arithmetic: a trajectory would depend on the
history of the checkout, not on (seed, replication). :func:`configure` (run on ``import
swarmwall``) points numba's cache at ``<cache home>/swarmwall/numba-<hash of every source file of
the package>``, so any change to the sources starts a fresh cache (the first run after it compiles
every kernel again, as a fresh clone does). Each use marks the directory (its modification time),
and directories of other sources not used for ``KEEP_DAYS`` days are deleted; deleting any of them
by hand is safe too. A ``NUMBA_CACHE_DIR`` set by the user is kept as it is.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import time
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
KEEP_DAYS = 30


def source_fingerprint(root: Path = _PACKAGE) -> str:
    """A hash of the relative path and bytes of every ``.py`` file under ``root``."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path | None:
    """``$XDG_CACHE_HOME/swarmwall/numba-<fingerprint>``, or under ``~/.cache`` where that variable
    is unset or relative (which the XDG specification says to ignore); None without an absolute
    home directory."""
    base = os.environ.get("XDG_CACHE_HOME", "")
    if not os.path.isabs(base):
        base = os.path.join(os.path.expanduser("~"), ".cache")
    if not os.path.isabs(base):
        return None
    return Path(base) / "swarmwall" / f"numba-{source_fingerprint()}"


def configure() -> None:
    """Set numba's cache directory to :func:`cache_dir` unless ``NUMBA_CACHE_DIR`` is set; where
    that directory cannot be written, leave numba's default (its cache next to the sources)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    path = cache_dir()
    if path is None:
        return
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    if not os.access(path, os.W_OK):
        return
    _mark_and_prune(path)
    os.environ["NUMBA_CACHE_DIR"] = str(path)
    if "numba" in sys.modules:  # imported before swarmwall: numba read its configuration already
        from numba.core import config

        config.CACHE_DIR = str(path)


def _mark_and_prune(path: Path) -> None:
    """Mark ``path`` as used now; delete its siblings ``numba-*`` unused for KEEP_DAYS days."""
    now = time.time()
    try:
        os.utime(path, (now, now))
        siblings = list(path.parent.glob("numba-*"))
    except OSError:
        return
    for other in siblings:
        try:
            if other != path and other.is_dir() and now - other.stat().st_mtime > KEEP_DAYS * 86400:
                shutil.rmtree(other, ignore_errors=True)
        except OSError:
            continue
