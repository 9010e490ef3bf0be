"""The tabulated projection (rl/fused_table.py) equals the product it replaces, h @ w (the Q/K
projection and the folded value terms), on
the tokens where a table could go wrong: cell edges, the grid's border, units exactly at zero,
bits other than 0 and 1, non-finite inputs; and the cells' lists of crossing units are complete."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from swarmwall.rl import fused_table as ft  # noqa: E402
from swarmwall.rl.fused import _embed_present, fold_arrays  # noqa: E402
from swarmwall.rl.policy import load_network  # noqa: E402


@pytest.fixture(scope="module")
def folded():
    f = fold_arrays(load_network(None)[0])
    return f, ft.build_table(f)


def project(f, t, tok):
    """(table projection, float64 reference h @ w) of tokens (V, 3)."""
    tok = np.ascontiguousarray(tok, np.float32)
    x = tok[:, None, :]
    m = np.ones((len(tok), 1), bool)
    offsets = np.arange(len(tok) + 1, dtype=np.int64)
    h = np.empty((len(tok), f["w_e"].shape[1]), np.float32)
    _embed_present(x, m, offsets, f["w_e"], f["b_e"], h, h.view(np.uint32), np.empty((0, h.shape[1]), np.uint16))
    out = np.full((len(tok), t["w"].shape[1]), np.nan, np.float32)
    ft.project(tok, f["w_e"], f["b_e"], t["w"], t["table"], t["cross_ptr"], t["cross_idx"], t["grid"], out)
    with np.errstate(invalid="ignore"):  # the NaN and inf tokens
        return out, h.astype(np.float64) @ t["w"].astype(np.float64)


def assert_close(qk, ref):
    # fp32 sums of ~128 terms of size <= ~40: the GEMM itself is ~1e-5 off the float64 product
    np.testing.assert_allclose(qk, ref, rtol=0, atol=5e-5 * max(1.0, np.abs(ref).max()))


def test_random_tokens_on_and_off_the_grid(folded):
    f, t = folded
    rng = np.random.default_rng(0)
    tok = np.stack([rng.uniform(-0.2, 1.5, 20_000), rng.uniform(-1.0, 1.0, 20_000),
                    rng.integers(0, 2, 20_000)], axis=1)
    assert_close(*project(f, t, tok))


def test_cell_edges_grid_border_and_units_at_zero(folded):
    f, t = folded
    us = np.linspace(ft.U_LO, ft.U_HI, ft.CELLS_U + 1)  # every cell edge, both borders included
    vs = np.linspace(ft.V_LO, ft.V_HI, ft.CELLS_V + 1)
    uu, vv = np.meshgrid(us, vs, indexing="ij")
    edges = [np.stack([uu.ravel(), vv.ravel(), np.full(uu.size, s)], axis=1) for s in (0.0, 1.0)]
    # points on a unit's line z_m = 0 (where the unit switches on), with u in the grid
    w_e, b_e = f["w_e"].astype(np.float64), f["b_e"].astype(np.float64)
    rng = np.random.default_rng(1)
    on_lines = []
    for s in (0.0, 1.0):
        for m in range(w_e.shape[1]):
            if abs(w_e[1, m]) > 1e-6:
                u = rng.uniform(0.0, 1.0, 8)
                v = -(u * w_e[0, m] + s * w_e[2, m] + b_e[m]) / w_e[1, m]
                keep = np.abs(v) <= 1.0
                on_lines.append(np.stack([u[keep], v[keep], np.full(keep.sum(), s)], axis=1))
    tok = np.concatenate(edges + on_lines)
    assert len(tok) > 2 * len(us) * len(vs)
    assert_close(*project(f, t, tok))


def test_other_bits_and_non_finite_tokens_take_the_direct_sum(folded):
    f, t = folded
    tok = np.array([[0.5, 0.1, 0.5], [0.5, 0.1, 2.0], [0.3, -0.4, -1.0], [ft.U_HI, 0.0, 1.0], [-1e-7, 0.0, 0.0],
                    [0.2, 1.0 + 1e-6, 0.0], [40.0, -30.0, 1.0]])
    assert_close(*project(f, t, tok))
    bad = np.array([[np.nan, 0.0, 0.0], [0.2, np.inf, 1.0]])
    qk, ref = project(f, t, bad)
    np.testing.assert_array_equal(np.isnan(qk), np.isnan(ref))  # NaN in, NaN out: as the GEMM


def test_every_unit_that_changes_sign_in_a_cell_is_listed(folded):
    f, t = folded
    w_e, b_e = f["w_e"].astype(np.float64), f["b_e"].astype(np.float64)
    cu, cv = ft.CELLS_U, ft.CELLS_V
    du, dv = (ft.U_HI - ft.U_LO) / cu, (ft.V_HI - ft.V_LO) / cv
    rng = np.random.default_rng(2)
    for s in (0, 1):
        for _ in range(200):
            i, j = int(rng.integers(cu)), int(rng.integers(cv))
            pts = np.stack([ft.U_LO + (i + rng.random(64)) * du, ft.V_LO + (j + rng.random(64)) * dv], axis=1)
            z = pts[:, :1] * w_e[0] + pts[:, 1:] * w_e[1] + s * w_e[2] + b_e  # (64, H)
            changes = set(np.nonzero((z > 0).any(axis=0) & (z <= 0).any(axis=0))[0])
            c = (s * cu + i) * cv + j
            listed = set(t["cross_idx"][t["cross_ptr"][c]:t["cross_ptr"][c + 1]])
            assert changes <= listed
