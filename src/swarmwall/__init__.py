"""swarmwall: ant-inspired walling between two robot swarms.

The core (simulator, controllers, metrics) needs only NumPy and numba; torch, ray, pygame-ce and
pettingzoo are optional extras imported where they are used. Importing the package applies the
thread policy of :mod:`swarmwall.runtime` (passive OpenMP waiting).
"""

__version__ = "0.1.0"

from swarmwall import runtime as _runtime  # noqa: E402

_runtime.configure()
