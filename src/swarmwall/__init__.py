"""swarmwall: ant-inspired walling between two robot swarms.

The core (simulator, controllers, metrics) needs only NumPy and numba; torch, ray, pygame-ce and
pettingzoo are optional extras imported where they are used. Importing the package applies the
thread policy of :mod:`swarmwall.runtime` (passive OpenMP waiting) and points numba's cache at a
directory named for the sources (:mod:`swarmwall.kernel_cache`).
"""

from importlib import metadata as _metadata

try:  # the version is set in one place, pyproject.toml, and read from the installed package
    __version__ = _metadata.version("swarmwall")
except _metadata.PackageNotFoundError:  # the sources on sys.path without an install
    __version__ = "0+unknown"

from swarmwall import kernel_cache as _kernel_cache  # noqa: E402
from swarmwall import runtime as _runtime  # noqa: E402

_runtime.configure()
_kernel_cache.configure()
