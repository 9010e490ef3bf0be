"""RL throughput: the policy alone, ``simulate --controller rl``, and training (``swarmwall bench``,
benchmarks/bench_rl.py, docs/benchmarks.md).

The inference workload is the issue's: 100 replications x 60 robots, case 3, timer 0 s, so every
robot decides every step.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from swarmwall.config import Config, load_config
from swarmwall.simulation import run

TIMER_SETS = ("controller.timer_s=0.0",)  # every robot decides every step
INFERENCE_SETS = ['controller.name="rl"', "run.case=3", *TIMER_SETS, "run.reps=100"]


class Recorder:
    """Wraps a policy: seconds spent in it, decisions answered, and (up to ``keep`` calls) copies
    of the observations it saw, tokens (n, K, 3) and mask (n, K)."""

    def __init__(self, policy: Callable, keep: int = 0):
        self.policy, self.keep = policy, keep
        self.seconds, self.decisions = 0.0, 0
        self.obs: list[tuple[np.ndarray, np.ndarray]] = []

    def __call__(self, tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        out = self.policy(tokens, mask)
        self.seconds += time.perf_counter() - t0
        self.decisions += int(np.prod(out.shape))
        if len(self.obs) < self.keep:
            k = mask.shape[-1]
            self.obs.append((tokens.reshape(-1, k, 3).copy(), mask.reshape(-1, k).copy()))
        return out

    def observations(self) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate([t for t, _ in self.obs]), np.concatenate([m for _, m in self.obs])


def inference_config(steps: int) -> Config:
    return load_config(None, INFERENCE_SETS + [f"run.steps={steps}"])


def simulate_rate(policy: Callable, steps: int, keep: int = 0) -> tuple[dict, Recorder]:
    """robot_steps_per_s of ``simulation.run`` on the inference workload with ``policy`` (after a
    2-step warm-up), the path ``simulate`` takes (one kernel call for a policy with ``run_block``);
    then, stepping with the policy wrapped in a Recorder (which has no ``run_block``), the policy's
    share of the time and that path's robot_steps_per_s; and the Recorder (``keep`` calls observed)."""
    cfg = inference_config(steps)
    rec = Recorder(policy, keep)
    run(inference_config(2), policy=policy)
    run(inference_config(2), policy=Recorder(policy))
    robot_steps = cfg.run.reps * cfg.n_robots * steps
    t0 = time.perf_counter()
    run(cfg, policy=policy)
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    run(cfg, policy=rec)
    stepping = time.perf_counter() - t0
    return {"robot_steps_per_s": robot_steps / wall, "robot_steps_per_s_stepping": robot_steps / stepping,
            "policy_share": rec.seconds / stepping}, rec


def decision_rate(policy: Callable, tokens: np.ndarray, mask: np.ndarray, repeats: int = 5) -> float:
    """Decisions per second of ``policy`` alone on one batch (tokens (n, K, 3)), best of ``repeats``."""
    policy(tokens, mask)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        policy(tokens, mask)
        best = min(best, time.perf_counter() - t0)
    return len(tokens) / best


def train_rate(steps: int, warmup: int | None = None, sets: list[str] | None = None) -> float:
    """Training steps per second of the paper config over ``steps`` steps after ``warmup``
    (default: learning_starts + 500, so JIT, replay and the gradient updates are all running),
    evaluations and checkpoints off."""
    from swarmwall.rl.train import train

    base = load_config(None, sets or [])
    warmup = base.rl.learning_starts + 500 if warmup is None else warmup
    cfg = load_config(None, (sets or []) + [f"rl.total_steps={warmup + steps}", "rl.eval_every=100000000",
                                            "rl.checkpoint_every=100000000"])
    marks: dict[int, float] = {}
    with tempfile.TemporaryDirectory() as d:
        train(cfg, Path(d), on_progress=lambda pr: marks.__setitem__(pr.step, time.perf_counter()),
              progress_every=100, final_eval=False)
    return steps / (marks[warmup + steps] - marks[warmup])


def train_breakdown(variants: dict[str, list[str]], steps: int = 200, blocks: int = 5,
                    warmup: int | None = None) -> dict:
    """Training steps/s of each variant (config overrides of the paper config) and where a step's
    time goes, side by side in this process: every variant's ``TrainState`` is warmed up
    (default learning_starts + 200 steps), then ``blocks`` blocks of ``steps`` steps run
    round-robin over the variants, so that all see the same machine load. Per variant: steps/s
    in wall and in CPU time (this process's, all threads) and each part's CPU ms per step
    (``train.training_step``'s marks); each variant with its ``rl.torch_threads`` torch threads,
    as ``train`` runs it."""
    from collections import defaultdict

    from swarmwall import runtime
    from swarmwall.rl.train import TrainState, training_step

    runs = {}
    for name, sets in variants.items():
        cfg = load_config(None, sets)
        with runtime.threads(torch=cfg.rl.torch_threads):
            ts = TrainState.fresh(cfg)
            for _ in range(cfg.rl.learning_starts + 200 if warmup is None else warmup):
                training_step(cfg, ts)
        runs[name] = (cfg, ts, defaultdict(float), [0.0, 0.0])
    for _ in range(blocks):
        for cfg, ts, parts, tot in runs.values():
            last = [time.process_time()]

            def mark(part: str, parts=parts, last=last) -> None:
                now = time.process_time()
                parts[part] += now - last[0]
                last[0] = now

            with runtime.threads(torch=cfg.rl.torch_threads):
                w0, c0 = time.perf_counter(), time.process_time()
                for _ in range(steps):
                    training_step(cfg, ts, mark)
                tot[0] += time.perf_counter() - w0
                tot[1] += time.process_time() - c0
    n = steps * blocks
    return {name: {"steps_per_s_wall": n / tot[0], "steps_per_s_cpu": n / tot[1],
                   "cpu_ms_per_step": {k: 1e3 * v / n for k, v in parts.items()}}
            for name, (_, _, parts, tot) in runs.items()}


def rl_benchmarks(sim_steps: int = 20, train_steps: int = 1000, echo: Callable[[str], None] | None = None) -> dict:
    """The ``rl`` entry of ``swarmwall bench --json``: the default policy (``load_policy()``).
    ``robot_steps_per_s`` is ``simulate``'s workload as that command runs it (every metric, one run
    of ``sim_steps`` steps from the initial layout); ``swarmwall bench`` adds the same workload
    timed as it times the SM."""
    from swarmwall.rl.policy import load_policy

    say = echo or (lambda _msg: None)
    pol = load_policy(None)
    sim, rec = simulate_rate(pol, sim_steps, keep=sim_steps)
    tok, mask = rec.observations()
    n = inference_config(1).run.reps * inference_config(1).n_robots
    res = {"policy_precision": pol.precision, "policy_backend": pol.backend,
           "robot_steps_per_s": sim["robot_steps_per_s"],
           "robot_steps_per_s_stepping": sim["robot_steps_per_s_stepping"],
           "policy_share_of_simulate_stepping": sim["policy_share"],
           "decisions_per_s": decision_rate(pol, tok[-n:], mask[-n:])}
    say(f"RL ({pol.backend}, {pol.precision}), case 3, timer 0 s, 100 reps x 60 robots: "
        f"{res['robot_steps_per_s'] / 1e3:.0f} k robot-steps/s; policy alone {res['decisions_per_s'] / 1e3:.0f} "
        "k decisions/s")
    if pol.precision != "table":  # the GEMM-free projection, side by side in the same run
        table = load_policy(None, "table")
        t_sim, _ = simulate_rate(table, sim_steps)
        res["table"] = {"robot_steps_per_s": t_sim["robot_steps_per_s"], "policy_share_of_simulate_stepping":
                        t_sim["policy_share"], "decisions_per_s": decision_rate(table, tok[-n:], mask[-n:])}
        say(f"  --precision table: {res['table']['robot_steps_per_s'] / 1e3:.0f} k robot-steps/s; policy alone "
            f"{res['table']['decisions_per_s'] / 1e3:.0f} k decisions/s")
    if train_steps > 0:
        res["train_steps_per_s"] = train_rate(train_steps)
        say(f"  training, paper config: {res['train_steps_per_s']:.0f} steps/s")
    return res
