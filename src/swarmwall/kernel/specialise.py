"""Kernels specialised for one controller (and, for RL, one in-kernel policy).

The step calls the controller's ``decide`` and the block loop its policy stage as globals named
``DECIDE`` and ``CHOOSE`` / ``POLICY_SCRATCH``, which this module binds: :func:`specialise` copies
each kernel on the path from the entry points to those calls with its globals rebound (the
controller's functions, and the copies of the kernels it calls), and jits the copies. numba
compiles a copy as it compiles any kernel, with the controller's functions inlined or called
directly, so a controller from another package runs as fast as a built-in one; each copy is cached
on disk under its own name, which carries a hash of the controller's source file. (Passing the
functions as arguments would specialise the same way, but numba cannot cache a kernel that takes a
function argument, so every process would compile it again.)
"""

from __future__ import annotations

import hashlib
import inspect
import types
from typing import Any

from numba import njit


def source_tag(*functions: Any) -> str:
    """A name-safe hash of the source files and names of the numba ``functions``."""
    h = hashlib.sha256()
    for f in functions:
        py = f.py_func
        h.update(f"{py.__module__}.{py.__qualname__}\0".encode())
        try:
            h.update(open(inspect.getsourcefile(py), "rb").read())
        except (OSError, TypeError):
            h.update(py.__code__.co_code)
    return h.hexdigest()[:12]


def specialise(templates: list[Any], binds: dict[str, Any], tag: str) -> dict[str, Any]:
    """Copies of the numba ``templates`` (name -> jitted copy) whose globals ``binds`` and the
    templates' own names resolve to the bound functions and to each other's copies; each copy is
    cached as ``<name>__<tag>``."""
    copies: dict[str, Any] = {}
    scopes = []
    for t in templates:
        py = t.py_func
        scope = dict(py.__globals__)
        fn = types.FunctionType(py.__code__, scope, py.__name__, py.__defaults__, py.__closure__)
        fn.__qualname__ = f"{py.__qualname__}__{tag}"
        fn.__doc__ = py.__doc__
        fn.__module__ = py.__module__
        options = {k: v for k, v in t.targetoptions.items() if k != "nopython"}
        copies[py.__name__] = njit(cache=True, **options)(fn)
        scopes.append(scope)
    for scope in scopes:
        scope.update(binds)
        scope.update(copies)
    return copies
