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
    ) -> None:
        """Agent-steps per second of the SM controller (case 3, 100 x 60 robots) and per-step scaling;
        with --rl (default, when torch is installed) the RL rates under ``rl``."""
        from swarmwall.benchmark import run_benchmarks

        if not 1 <= repeats <= 1000:
            raise UserError("--repeats must be in 1..1000 (the median of that many timed runs)")
        if not 0 <= train_steps <= 1_000_000:
            raise UserError("--train-steps must be in 0..1000000")

        echo = None if json_out else typer.echo
        res = run_benchmarks(repeats=repeats, echo=echo)
        if rl:
            try:
                import torch  # noqa: F401
            except ImportError:
                (echo or (lambda _m: None))("RL skipped: torch is not installed")
            else:
                from swarmwall.rl.benchmark import rl_benchmarks

                res["rl"] = rl_benchmarks(train_steps=train_steps, echo=echo)
                # the same metrics on both sides: simulate computes every metric for either controller
                rl_res = res["rl"]
                rl_res["share_of_sm_agent_steps"] = rl_res["robot_steps_per_s_paper_metrics"] / res["agent_steps_per_s"]
                rl_res["share_of_sm_agent_steps_all_metrics"] = (rl_res["robot_steps_per_s_all_metrics"]
                                                                 / res["agent_steps_per_s_all_metrics"])
        if json_out:
            typer.echo(json.dumps(res))
