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
    ) -> None:
        """Agent-steps per second of the SM controller (case 3, 100 x 60 robots) and per-step scaling."""
        from swarmwall.benchmark import run_benchmarks

        if not 1 <= repeats <= 1000:
            raise UserError("--repeats must be in 1..1000 (the median of that many timed runs)")

        res = run_benchmarks(repeats=repeats, echo=(None if json_out else typer.echo))
        if json_out:
            typer.echo(json.dumps(res))
