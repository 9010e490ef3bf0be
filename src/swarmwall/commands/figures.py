"""``swarmwall figures DIR``: the paper's figures and the claims report from stored results."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from swarmwall.commands.common import UserError, guarded


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def figures(
        out: Annotated[Path, typer.Argument(help="a reproduce output directory")],
        band: Annotated[str, typer.Option(help="band over replications: minmax or p5-95")] = "minmax",
        formats: Annotated[str, typer.Option("--format", help="comma-separated: png,pdf")] = "png,pdf",
        report: Annotated[bool, typer.Option("--report/--no-report", help="also write report.md/.html")] = True,
    ) -> None:
        """Draw the figures (and write the report) of DIR from its Parquet files; never simulates."""
        from swarmwall.viz.figures import make_figures

        if not out.is_dir():
            raise UserError(f"no such directory: {out}")
        fmts = tuple(f.strip() for f in formats.split(",") if f.strip())
        paths = make_figures(out, band=band, formats=fmts)
        typer.echo(f"{len(paths)} figure files in {out / 'figures'}")
        if report:
            from swarmwall.experiments.report import write_report

            typer.echo(f"report: {write_report(out)}")
