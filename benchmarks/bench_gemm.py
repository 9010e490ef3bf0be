"""Training's three fp32 products through torch (one thread) and through rl.gemm, side by side in
one process, alternating (docs/benchmarks.md, "Training at 300+ steps/s").

    python benchmarks/bench_gemm.py [--rows 448] [--repeats 5]

The shapes are the DQN update's: V present tokens (about 64 robots x 7) x 128 features, Q/K
projection to 256 columns, and its two backward products.
"""

from __future__ import annotations

import argparse
import json
import time

import swarmwall  # noqa: F401  (threading set-up before torch is imported)
from swarmwall.rl.gemm import BLOCKING, gemm


def _ms(f, n: int) -> float:
    f()
    t0 = time.perf_counter()
    for _ in range(n):
        f()
    return (time.perf_counter() - t0) / n * 1e3


def main() -> None:
    import numpy as np
    import torch

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=448)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--calls", type=int, default=2000)
    args = ap.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    v, hid = args.rows, 128
    h = rng.standard_normal((v, hid)).astype(np.float32)
    w = rng.standard_normal((hid, 2 * hid)).astype(np.float32)  # (H, 2H): forward's right factor
    wt = np.ascontiguousarray(w.T)
    g = rng.standard_normal((v, 2 * hid)).astype(np.float32)
    qk, dw, dh = (np.empty((v, 2 * hid), np.float32), np.empty((2 * hid, hid), np.float32),
                  np.empty((v, hid), np.float32))
    th, tw, twt, tg = (torch.from_numpy(x) for x in (h, w, wt, g))
    cases = {
        "forward h @ w": (lambda: th @ tw, lambda: gemm(h, w, qk)),
        "weight gradient g.T @ h": (lambda: tg.T @ th, lambda: gemm(g, h, dw, trans_a=True)),
        "input gradient g @ w.T": (lambda: tg @ twt, lambda: gemm(g, wt, dh)),
    }
    flop = 2 * v * hid * 2 * hid
    out = {"rows": v, "blocking": list(BLOCKING), "repeats": args.repeats, "cases": {}}
    for name, (tf, of) in cases.items():
        t_ms, o_ms = [], []
        for _ in range(args.repeats):
            t_ms.append(_ms(tf, args.calls))
            o_ms.append(_ms(of, args.calls))
        t, o = float(np.median(t_ms)), float(np.median(o_ms))
        out["cases"][name] = {"torch_ms": t, "own_ms": o, "torch_gflops": flop / t / 1e6, "own_gflops": flop / o / 1e6,
                              "speedup": t / o}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
