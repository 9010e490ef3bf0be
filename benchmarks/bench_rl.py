"""RL costs on this machine, every inference backend side by side in one run, and training.

    python benchmarks/bench_rl.py [--policy PATH] [--sim-steps 20] [--train-steps 1000] [--json]
                                  [--skip-train] [--skip-onnx]

Inference (the issue's workload: ``simulation.run`` of 100 replications x 60 robots, case 3,
timer 0 s, so every robot decides every step), for each backend: robot-steps/s of the whole
simulation, the policy's share of it, and decisions/s of the policy alone on one step's 6,000
observations. Backends: ``torch_fp32`` (the folded torch network, ``precision="fp32"``, the exact
path), ``torch_bf16`` (same, bfloat16 Q/K), ``fused_fp32``, ``fused_bf16`` and ``fused_table``
(rl/fused.py, rl/fused_table.py), and ``onnxruntime_fp32`` (the model ``swarmwall export`` writes,
CPU execution provider, one intra-op thread, spinning off) when onnxruntime is installed: every
inference form of docs/rl.md's table. The SM's agent-steps/s is measured in the same
run (``swarmwall.benchmark.time_steps``). Agreement: the greedy actions of every backend against
the fp32 torch network's own forward on the observations of the torch_fp32 rollouts, with the
fp32 Q-gap (best minus second best) of the disagreements and its quantiles over all observations.

Training: ``rl.benchmark.train_rate``, steps/s of the paper config after the warm-up, for each
``rl.update`` ("simd", the default, "fused", "autograd"); ``rl.benchmark.train_breakdown`` (the
three side by side in one process, interleaved blocks: wall and CPU steps/s, CPU ms per part of a
step); and ``update_variants``: the gradient update alone under each ``rl.update``, on a replay
buffer of recorded rollout observations (batch 64 x 7 tokens, one torch thread), and the acting
call of 60 robots (the network's own eval forward vs. refolding + the fused fp32 path, with torch's
GEMM and with ``rl.gemm``).

Import order matters for every timing here: swarmwall is imported before torch, so that OpenMP
waits passively (``swarmwall.runtime``); with torch first, numba's and torch's pools spin against
each other and the acting step alone costs ~10x more (measured: 13 ms instead of 1.2 ms).
"""

from __future__ import annotations  # noqa: I001  (swarmwall before torch, below)

import argparse
import json
import tempfile
from pathlib import Path

import swarmwall  # noqa: F401  (first: OMP_WAIT_POLICY=PASSIVE before torch starts OpenMP, see runtime)
import numpy as np
import torch

from swarmwall.benchmark import time_steps
from swarmwall.rl.benchmark import decision_rate, inference_config, simulate_rate, train_rate
from swarmwall.rl.fused import FusedPolicy, has_amx
from swarmwall.rl.policy import GreedyPolicy, load_network


class OnnxPolicy:
    """The folded network as ``swarmwall export`` writes it (``rl.export.build_model``), run by
    onnxruntime with one intra-op thread, spinning off."""

    precision, backend = "fp32", "onnxruntime"

    def __init__(self, net, path: Path):
        import onnxruntime as ort

        from swarmwall.rl.export import build_model
        from swarmwall.rl.greedy import _fold

        path.write_bytes(build_model(_fold(net.eval(), torch.float32), {}).SerializeToString())
        opt = ort.SessionOptions()
        opt.intra_op_num_threads = 1
        opt.inter_op_num_threads = 1
        opt.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self.session = ort.InferenceSession(str(path), opt, providers=["CPUExecutionProvider"])

    def q_values(self, tokens, mask):
        k = mask.shape[-1]
        q = self.session.run(["q_values"], {"tokens": np.ascontiguousarray(tokens, np.float32).reshape(-1, k, 3),
                                            "mask": np.ascontiguousarray(mask, bool).reshape(-1, k)})[0]
        return q.reshape(*mask.shape[:-1], -1)

    def __call__(self, tokens, mask):
        return self.q_values(tokens, mask).argmax(axis=-1).astype(np.int8)


def backends(net, tmp: Path, onnx: bool) -> dict:
    out = {"torch_fp32": GreedyPolicy(net), "torch_bf16": GreedyPolicy(net, "bf16"),
           "fused_fp32": FusedPolicy(net, "fp32"), "fused_bf16": FusedPolicy(net, "bf16"),
           "fused_table": FusedPolicy(net, "table")}
    if onnx:
        try:
            out["onnxruntime_fp32"] = OnnxPolicy(net, tmp / "folded.onnx")
        except Exception as err:  # a missing extra or a failed export: reported, not fatal
            print(f"onnxruntime skipped: {type(err).__name__}: {str(err).splitlines()[0][:200]}")
    return out


def agreement(net, pols: dict, tok: np.ndarray, mask: np.ndarray) -> dict:
    with torch.inference_mode():
        ref = net.eval()(torch.from_numpy(tok), torch.from_numpy(mask)).numpy()
    best = ref.argmax(axis=1)
    top2 = np.sort(ref, axis=1)[:, -2:]
    gap = top2[:, 1] - top2[:, 0]
    res = {"observations": int(len(tok)),
           "fp32_q_gap_quantiles": {str(q): float(np.quantile(gap, q)) for q in (0.001, 0.01, 0.05, 0.5)}}
    for name, pol in pols.items():
        q = pol.q_values(tok, mask)
        differ = q.argmax(axis=1) != best
        res[name] = {"agreement": float(1.0 - differ.mean()), "disagreements": int(differ.sum()),
                     "max_abs_q_error": float(np.abs(q - ref).max()),
                     "q_gap_of_disagreements": sorted(float(g) for g in gap[differ])[:50],
                     "gap_rank_of_worst_disagreement": float((gap < gap[differ].max()).mean()) if differ.any()
                     else None}
    return res


def inference(policy_path, sim_steps: int, onnx: bool) -> dict:
    net, _ = load_network(policy_path)
    sm = 100 * 60 / time_steps("sm", 3, 100, 30, 50, 3, extra=True)  # every metric, as simulate_rate's runs
    res: dict = {"sm_agent_steps_per_s_all_metrics": sm, "amx": has_amx()}
    n = inference_config(1).run.reps * inference_config(1).n_robots
    with tempfile.TemporaryDirectory() as d:
        pols = backends(net, Path(d), onnx)
        obs = None
        for name, pol in pols.items():
            sim, rec = simulate_rate(pol, sim_steps, keep=sim_steps if obs is None else 0)
            if obs is None:
                obs = rec.observations()
            sim["share_of_sm"] = sim["robot_steps_per_s"] / sm
            sim["decisions_per_s"] = decision_rate(pol, obs[0][-n:], obs[1][-n:])
            res[name] = sim
            print(name, json.dumps(sim), flush=True)
        res["agreement"] = agreement(net, pols, *obs)
    return res


def update_variants(repeats: int = 300) -> dict:
    """Milliseconds per gradient update (median of ``repeats``) under each ``rl.update``, and per
    acting call of 60 robots (the network's own eval forward, and the refold + fused fp32 call that
    training acts with, through torch's GEMM and through ``rl.gemm``); see the module docstring."""
    import statistics
    import time

    from swarmwall.config import load_config
    from swarmwall.rl import train as T

    obs = np.load(Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "rl_observations.npz")
    tok, mask = obs["tokens"], obs["mask"]
    n = len(tok) - 1
    rng = np.random.default_rng(0)
    actions, rewards = rng.integers(0, 4, n), rng.normal(0, 1, n).astype(np.float32)

    def timed(fn) -> dict:
        t_first = time.perf_counter()
        fn()
        first = time.perf_counter() - t_first
        for _ in range(20):
            fn()
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return {"ms": 1e3 * statistics.median(times), "first_call_s": first}

    res = {}
    with torch.inference_mode(False), torch.enable_grad():
        torch.set_num_threads(1)
        for update in ("simd", "fused", "autograd"):
            cfg = load_config(None, [f'rl.update="{update}"'])
            ts = T.TrainState.fresh(cfg)
            ts.replay.add(tok[:n], mask[:n], actions, rewards, tok[1:], mask[1:], np.full(n, 0.99, np.float32))
            res[f"update_{update}"] = timed(lambda ts=ts, rl=cfg.rl: T.gradient_update(ts, rl))
            print("update", update, res[f"update_{update}"], flush=True)
        net = T.TrainState.fresh(load_config(None, [])).net.eval()
        act_tok, act_mask = tok[:60][None], mask[:60][None]

        def forward():
            with torch.inference_mode():
                return net(torch.from_numpy(act_tok), torch.from_numpy(act_mask)).argmax(-1)

        acting = {"network_forward": forward,
                  "refold_fused_fp32": lambda: FusedPolicy(net, "fp32")(act_tok, act_mask),
                  "refold_fused_fp32_own_gemm": lambda: FusedPolicy(net, "fp32", own_gemm=True)(act_tok, act_mask)}
        for name, fn in acting.items():
            res[f"acting_{name}"] = timed(fn)
            print("acting", name, res[f"acting_{name}"], flush=True)
    return res


def train_comparison(steps: int) -> dict:
    """Training steps/s of the paper config under each ``rl.update``, one after the other, then
    side by side in interleaved blocks (``train_breakdown``, which also says where a step's time
    goes)."""
    from swarmwall.rl.benchmark import train_breakdown

    sets = {u: [f'rl.update="{u}"'] for u in ("simd", "fused", "autograd")}
    res = {f"train_steps_per_s_{u}": train_rate(steps, sets=s) for u, s in sets.items()}
    res["breakdown"] = train_breakdown(sets, steps=max(1, steps // 5), blocks=5)
    return res


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--policy", default=None)
    ap.add_argument("--sim-steps", type=int, default=20)
    ap.add_argument("--train-steps", type=int, default=1000)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--skip-train", action="store_true")
    ap.add_argument("--skip-onnx", action="store_true")
    ap.add_argument("--skip-inference", action="store_true")
    a = ap.parse_args()
    res = {} if a.skip_inference else {"inference": inference(a.policy, a.sim_steps, not a.skip_onnx)}
    if not a.skip_train:
        res["update_variants"] = update_variants()
        res["training"] = {**train_comparison(a.train_steps), "measured_steps": a.train_steps}
    print(json.dumps(res, indent=None if a.json else 2))


if __name__ == "__main__":
    main()
