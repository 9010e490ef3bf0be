"""RL costs on this machine, every inference backend side by side in one run, and training.

    python benchmarks/bench_rl.py [--policy PATH] [--sim-steps 20] [--train-steps 1000] [--json]
                                  [--skip-train] [--skip-onnx]

Inference (the issue's workload: ``simulation.run`` of 100 replications x 60 robots, case 3,
timer 0 s, so every robot decides every step), for each backend: robot-steps/s of the whole
simulation, the policy's share of it, and decisions/s of the policy alone on one step's 6,000
observations. Backends: ``torch_fp32`` (the folded torch network, ``precision="fp32"``, the exact
path), ``torch_bf16`` (same, bfloat16 Q/K), ``fused_fp32`` and ``fused_bf16`` (rl/fused.py), and
``onnxruntime_fp32`` (the folded network exported to ONNX, CPU execution provider, one intra-op
thread, spinning off) when onnxruntime is installed. The SM's agent-steps/s is measured in the same
run (``swarmwall.benchmark.time_steps``). Agreement: the greedy actions of every backend against
the fp32 torch network's own forward on the observations of the torch_fp32 rollouts, with the
fp32 Q-gap (best minus second best) of the disagreements and its quantiles over all observations.

Training: ``rl.benchmark.train_rate``, steps/s of the paper config after the warm-up, for the
default ``rl.update = "fused"`` and for ``"autograd"``; ``rl.benchmark.train_breakdown`` (both
updates side by side in one process, interleaved blocks: wall and CPU steps/s, CPU ms per part of
a step); and ``update_variants``: the gradient update alone, timed side by side on a replay buffer
of recorded rollout observations (batch 64 x 7 tokens, one torch thread): torch autograd with the
target network's own forward, with the target folded (``policy._fold``), with the forwards under
bfloat16 autocast, under ``torch.compile``, and the fused update (``rl.fused_update``); and the
acting forward of 60 robots (the network's own eval forward vs. refolding + the fused path).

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


class _FoldedDense(torch.nn.Module):
    """The folded eval-mode network on padded (M, K, 3) tokens with dense, exportable ops."""

    def __init__(self, net):
        super().__init__()
        from swarmwall.rl.fused import fold_arrays

        f = {k: torch.from_numpy(v) for k, v in fold_arrays(net).items()}
        self.heads, self.hid = net.heads, net.hidden
        for k, v in f.items():
            self.register_buffer(k, v)

    def forward(self, x, m):
        mm, k, _ = x.shape
        nh, d = self.heads, self.hid // self.heads
        mf = m.to(x.dtype)
        h = torch.relu(x @ self.w_e + self.b_e) * mf[..., None]  # (M, K, H)
        qk = h @ self.w_qk  # (M, K, 2H)
        q = (qk[..., :self.hid] + self.b_q).reshape(mm, k, nh, d).transpose(1, 2)
        kk = qk[..., self.hid:].reshape(mm, k, nh, d).transpose(1, 2)
        s = q @ kk.transpose(-1, -2) + (mf[:, None, None, :] - 1.0) * 1e9  # (M, nh, K, K)
        att = torch.softmax(s, dim=-1)
        count = mf.sum(dim=1, keepdim=True)
        qw = mf / count.clamp(min=1.0)
        beta = (att * qw[:, None, :, None]).sum(dim=2)  # (M, nh, K)
        g = beta @ h  # (M, nh, H)
        out = torch.einsum("mnh,nha->ma", g, self.a)
        return out + (count > 0).to(x.dtype) * self.c + self.b_head


class OnnxPolicy:
    precision, backend = "fp32", "onnxruntime"

    def __init__(self, net, path: Path):
        import onnxruntime as ort

        model = _FoldedDense(net.eval())
        x, m = torch.zeros(4, 7, 3), torch.ones(4, 7, dtype=torch.bool)
        torch.onnx.export(model, (x, m), str(path), input_names=["x", "m"], output_names=["q"],
                          dynamic_axes={"x": {0: "n"}, "m": {0: "n"}, "q": {0: "n"}}, dynamo=False)
        opt = ort.SessionOptions()
        opt.intra_op_num_threads = 1
        opt.inter_op_num_threads = 1
        opt.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self.session = ort.InferenceSession(str(path), opt, providers=["CPUExecutionProvider"])

    def q_values(self, tokens, mask):
        k = mask.shape[-1]
        q = self.session.run(None, {"x": np.ascontiguousarray(tokens, np.float32).reshape(-1, k, 3),
                                    "m": np.ascontiguousarray(mask, bool).reshape(-1, k)})[0]
        return q.reshape(*mask.shape[:-1], -1)

    def __call__(self, tokens, mask):
        return self.q_values(tokens, mask).argmax(axis=-1).astype(np.int8)


def backends(net, tmp: Path, onnx: bool) -> dict:
    out = {"torch_fp32": GreedyPolicy(net), "torch_bf16": GreedyPolicy(net, "bf16"),
           "fused_fp32": FusedPolicy(net, "fp32"), "fused_bf16": FusedPolicy(net, "bf16")}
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


def update_variants(repeats: int = 300, compile_: bool = True) -> dict:
    """Milliseconds per gradient update (median of ``repeats``) of each variant, and per acting
    forward of 60 robots; see the module docstring."""
    import statistics
    import time

    from swarmwall.config import load_config
    from swarmwall.rl import train as T
    from swarmwall.rl.greedy import _fold, _folded_q

    cfg = load_config(None, [])
    ts = T.TrainState.fresh(cfg)
    obs = np.load(Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "rl_observations.npz")
    tok, mask = obs["tokens"], obs["mask"]
    n = len(tok) - 1
    rng = np.random.default_rng(0)
    ts.replay.add(tok[:n], mask[:n], rng.integers(0, 4, n), rng.normal(0, 1, n).astype(np.float32),
                  tok[1:], mask[1:], np.full(n, 0.99, np.float32))
    rl = cfg.rl

    def folded_target_loss(net, target, batch, folded):
        with torch.no_grad():
            next_q = _folded_q(folded, batch["next_obs"], batch["next_mask"]).max(dim=1).values
            td_target = batch["reward"] + batch["discount"] * next_q
        q = net(batch["obs"], batch["mask"]).gather(1, batch["action"][:, None]).squeeze(1)
        return torch.nn.functional.smooth_l1_loss(q, td_target)

    def update(loss_fn):
        batch = ts.replay.sample(rl.batch_size, ts.gen_sample)
        ts.net.train()
        loss = loss_fn(batch)
        ts.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(ts.net.parameters(), rl.grad_clip)
        ts.opt.step()

    folded = _fold(ts.target.eval(), torch.float32)
    variants = {
        "baseline": lambda b: T.td_loss(ts.net, ts.target, b),
        "target_folded": lambda b: folded_target_loss(ts.net, ts.target, b, folded),
    }

    def autocast_loss(b):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return T.td_loss(ts.net, ts.target, b).float()

    variants["autocast_bf16"] = autocast_loss
    if compile_:
        try:
            compiled = torch.compile(T.td_loss, dynamic=True)
            variants["torch_compile"] = lambda b: compiled(ts.net, ts.target, b)
        except Exception as err:
            print(f"torch.compile skipped: {err}")
    fused_ts = T.TrainState.fresh(cfg)
    fused_ts.replay = ts.replay
    res = {}
    with torch.inference_mode(False), torch.enable_grad():
        torch.set_num_threads(1)
        runs = {name: (lambda fn=fn: update(fn)) for name, fn in variants.items()}
        runs["fused_update"] = lambda: T.gradient_update(fused_ts, rl)
        for name, run_once in runs.items():
            try:
                t_first = time.perf_counter()
                run_once()
                first = time.perf_counter() - t_first
                for _ in range(20):
                    run_once()
                times = []
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    run_once()
                    times.append(time.perf_counter() - t0)
                res[name] = {"ms_per_update": 1e3 * statistics.median(times), "first_call_s": first}
            except Exception as err:  # a variant that does not run here is reported, not fatal
                res[name] = {"error": f"{type(err).__name__}: {str(err).splitlines()[0][:200]}"}
            print("update", name, res[name], flush=True)
        act_tok, act_mask = tok[:60][None], mask[:60][None]
        acting = {"network_forward": lambda: GreedyPolicy(ts.net, fold=False)(act_tok, act_mask),
                  "refold_fused_fp32": lambda: FusedPolicy(ts.net, "fp32")(act_tok, act_mask)}
        for name, fn in acting.items():
            fn()
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                fn()
                times.append(time.perf_counter() - t0)
            res[f"acting_{name}"] = {"ms_per_call": 1e3 * statistics.median(times)}
            print("acting", name, res[f"acting_{name}"], flush=True)
    return res


def train_comparison(steps: int) -> dict:
    """Training steps/s of the paper config with the default fused update and with torch autograd
    (``rl.update``), one after the other, then both side by side in interleaved blocks
    (``train_breakdown``, which also says where a step's time goes)."""
    from swarmwall.rl.benchmark import train_breakdown

    res = {"train_steps_per_s": train_rate(steps),
           "train_steps_per_s_autograd": train_rate(steps, sets=['rl.update="autograd"'])}
    res["breakdown"] = train_breakdown({"fused": [], "autograd": ['rl.update="autograd"']},
                                       steps=max(1, steps // 5), blocks=5)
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
    ap.add_argument("--skip-compile", action="store_true")
    a = ap.parse_args()
    res = {} if a.skip_inference else {"inference": inference(a.policy, a.sim_steps, not a.skip_onnx)}
    if not a.skip_train:
        res["update_variants"] = update_variants(compile_=not a.skip_compile)
        res["training"] = {**train_comparison(a.train_steps), "measured_steps": a.train_steps}
    print(json.dumps(res, indent=None if a.json else 2))


if __name__ == "__main__":
    main()
