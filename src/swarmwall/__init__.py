"""swarmwall: ant-inspired walling between two robot swarms.

The core (simulator, controllers, metrics) needs only NumPy and numba; torch, ray, pygame-ce and
pettingzoo are optional extras imported where they are used. Importing the package applies the
thread policy of :mod:`swarmwall.runtime` (passive OpenMP waiting) and points numba's cache at a
directory named for the sources (:mod:`swarmwall.kernel_cache`).
"""

__version__ = "0.1.0"

from swarmwall import kernel_cache as _kernel_cache  # noqa: E402
from swarmwall import runtime as _runtime  # noqa: E402

_runtime.configure()
_kernel_cache.configure()
