"""``swarmwall bench``: simulator throughput (see benchmarks/ and docs/benchmarks.md)."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from swarmwall.commands.common import UserError, guarded


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def bench(
        json_out: Annotated[bool, typer.Option("--json", help="print one JSON object on the last line")] = False,
        repeats: Annotated[int, typer.Option(help="timed runs per figure (median)")] = 5,
        rl: Annotated[bool, typer.Option("--rl/--no-rl", help="also the RL policy, simulate --controller rl and "
                                         "training (needs torch)")] = True,
        train_steps: Annotated[int, typer.Option(help="RL training steps timed after the warm-up; 0 = skip")] = 1000,
        env: Annotated[bool, typer.Option("--env/--no-env", help="also the environment with random continuous "
                                          "actions")] = True,
    ) -> None:
        """Agent-steps per second of the SM controller (case 3, 100 x 60 robots) and per-step scaling;
        with --env (default) the continuous-control environment's robot-steps per second under
        ``env``; with --rl (default, when torch is installed) the RL rates under ``rl``."""
        from swarmwall.benchmark import run_benchmarks

        if not 1 <= repeats <= 1000:
            raise UserError("--repeats must be in 1..1000 (the median of that many timed runs)")
        if not 0 <= train_steps <= 1_000_000:
            raise UserError("--train-steps must be in 0..1000000")

        echo = None if json_out else typer.echo
        res = run_benchmarks(repeats=repeats, echo=echo)
        if env:
            res["env"] = env_against_sm(res, repeats, echo or (lambda _m: None))
        if rl:
            try:
                import torch  # noqa: F401
            except ImportError:
                (echo or (lambda _m: None))("RL skipped: torch is not installed")
            else:
                from swarmwall.rl.benchmark import rl_benchmarks

                res["rl"] = rl_benchmarks(train_steps=train_steps, echo=echo)
                res["rl"] |= rl_against_sm(res, repeats, echo or (lambda _m: None))
        if json_out:
            typer.echo(json.dumps(res))


def env_against_sm(res: dict, repeats: int, say, envs: int = 100, steps: int = 100) -> dict:
    """The vector env with ``action_type="continuous"`` (case 3, ``envs`` x 60 robots, every metric,
    dict observations and rewards each step) stepped ``steps`` times with uniform random actions
    drawn before the timing: robot-steps per second (median of ``repeats`` runs), and its share of
    the SM's agent-steps per second with every metric, stepped one step at a time as the env is
    (``agent_steps_per_s_all_metrics_step``) and in the multi-step kernel (``..._all_metrics``)."""
    import statistics
    import time

    import numpy as np

    from swarmwall.config import load_config
    from swarmwall.env import make_vec

    cfg = load_config(None, ["run.case=3"])
    vec = make_vec(envs, cfg, action_type="continuous", max_steps=steps + 2, autoreset=False, seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(vec.action_low, vec.action_high, (steps + 2, envs, vec.n_agents, 2))
    vec.reset(seed=0)
    vec.step(actions[0])  # compile / load the kernels
    times = []
    for _ in range(repeats):
        vec.reset(seed=0)
        t0 = time.perf_counter()
        for t in range(steps):
            vec.step(actions[t])
        times.append(time.perf_counter() - t0)
    rate = envs * vec.n_agents * steps / statistics.median(times)
    out = {"robot_steps_per_s_continuous": rate, "envs": envs, "robots": vec.n_agents, "steps": steps,
           "share_of_sm_agent_steps_step": rate / res["agent_steps_per_s_all_metrics_step"],
           "share_of_sm_agent_steps_all_metrics": rate / res["agent_steps_per_s_all_metrics"]}
    say(f"env, continuous control, random actions, case 3, {envs} x {vec.n_agents} robots: {rate / 1e3:.0f} k "
        f"robot-steps/s, {out['share_of_sm_agent_steps_step']:.1%} of the SM stepped one step at a time, "
        f"{out['share_of_sm_agent_steps_all_metrics']:.1%} of its multi-step kernel (every metric)")
    return out


def rl_against_sm(res: dict, repeats: int, say) -> dict:
    """The RL workload (case 3, 100 x 60, timer 0 s, the default policy) timed as ``run_benchmarks``
    timed the SM in ``res`` (median of ``repeats`` runs of 100 steps), with the paper's metrics and
    with every metric, and its share of the SM's rate for the same metrics on both sides (simulate
    computes every metric for either controller)."""
    from swarmwall.benchmark import time_steps
    from swarmwall.rl.benchmark import TIMER_SETS
    from swarmwall.rl.policy import load_policy

    policy = load_policy(None)
    out = {}
    for extra, key, sm_key in ((False, "paper_metrics", "agent_steps_per_s"),
                               (True, "all_metrics", "agent_steps_per_s_all_metrics")):
        rate = 100 * 60 / time_steps("rl", 3, 100, 30, 100, repeats, extra=extra, policy=policy, sets=TIMER_SETS)
        out[f"robot_steps_per_s_{key}"] = rate
        out["share_of_sm_agent_steps" + ("_all_metrics" if extra else "")] = rate / res[sm_key]
        say(f"  RL timed as the SM ({key.replace('_', ' ')}): {rate / 1e3:.0f} k robot-steps/s, "
            f"{rate / res[sm_key]:.1%} of the SM")
    return out
