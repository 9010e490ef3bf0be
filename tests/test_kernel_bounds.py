"""Kernels stay bounded on any float: no endless angle wrapping, no out-of-range cell index or hull
write, whatever the coordinates (huge, infinite, nan). Bad configs are refused before they get here;
these guard the kernels themselves."""

import math

import numpy as np
import pytest

from swarmwall.metrics.hull import convex_hull
from swarmwall.spatial import cell_list as grid
from swarmwall.world.sensing import wrap_angle


@pytest.mark.parametrize("a", [0.0, 3.0, -3.0, 4 * math.pi + 0.5, -7 * math.pi, 1e6, -1e30, 1e308])
def test_wrap_angle_is_bounded_and_exact(a):
    w = wrap_angle(a)
    assert -math.pi <= w < math.pi
    assert math.isclose(math.cos(w), math.cos(math.fmod(a, 2 * math.pi)), abs_tol=1e-9)


@pytest.mark.parametrize("a", [math.inf, -math.inf, math.nan])
def test_wrap_angle_of_non_finite_is_nan(a):
    assert math.isnan(wrap_angle(a))


@pytest.mark.parametrize("x", [math.inf, -math.inf, math.nan, 1e300, -1e300, 5e18])
def test_cell_index_stays_in_the_grid(x):
    nc = grid.grid_size(10.0, 1.0)
    assert 0 <= grid.cell_coord(x, 1.0, nc) < nc
    assert 1 <= grid.grid_size(x, 1.0) <= grid.MAX_SIDE


def test_grid_of_absurd_positions_is_bounded():
    pos = np.array([[[math.inf, 1.0], [math.nan, 2.0], [1e300, 3.0], [0.5, 0.5]]])
    start, items, cellx, celly, px, py, cell, nc = grid.make(pos, 0, 1.0)
    assert nc <= grid.MAX_SIDE and start.shape == (nc * nc + 1,)
    assert sorted(items) == [0, 1, 2, 3]
    assert ((cellx >= 0) & (cellx < nc) & (celly >= 0) & (celly < nc)).all()


def test_hull_chain_never_writes_past_its_output():
    n = 12
    pts = np.full((n, 2), np.nan)  # every orientation test is false: nothing is ever popped
    big = np.zeros((3 * n, 2))
    out = big[: n + 1]
    convex_hull(pts, n, out)
    assert (big[n + 1:] == 0).all()


# Values the config refuses, fed to the step kernels directly: before the fixes these aborted,
# segfaulted or spun forever, so the run is contained in a subprocess with a timeout.
_RAW_KERNELS = """
import math, sys
import numpy as np
from swarmwall.config import load_config
from swarmwall.controllers import get_controller
from swarmwall.simulation import make_state
from swarmwall.world.params import kernel_params
from swarmwall.kernel.rollout import advance
from swarmwall.kernel.sense import sense
cfg = load_config(None, ["world.robots_a=70", "world.robots_b=70", "world.grid_min=1"])
p = kernel_params(cfg)._replace(**{sys.argv[1]: float(sys.argv[2])})
state = make_state(cfg, 2)
cid = "sm"
for _ in range(60):
    state, metrics = advance(state, sense(state, p), p, cid)
print("done")
"""


@pytest.mark.parametrize("field, value", [("arena", "inf"), ("arena", "1e300"), ("dt", "inf"),
                                          ("crw_sigma", "1e30"), ("sigma_aoa", "inf"), ("speed", "inf")])
def test_step_kernels_survive_values_the_config_refuses(field, value):
    import os
    import subprocess
    import sys

    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    res = subprocess.run([sys.executable, "-c", _RAW_KERNELS, field, value], capture_output=True, text=True,
                         timeout=300, env=env)
    assert res.returncode == 0 and "done" in res.stdout, (field, value, res.returncode, res.stderr[-500:])
