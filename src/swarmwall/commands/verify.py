"""``swarmwall verify DIR``: check every stored result of a results directory against its
checksums and plan; exit 1 when something is damaged."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from swarmwall.commands.common import UserError, guarded

EXIT_DAMAGED = 1


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def verify(
        out: Annotated[Path, typer.Argument(help="a reproduce or sweep output directory")],
    ) -> None:
        """Verify DIR: each stored chunk's size and SHA-256 (or, for directories written before
        checksums, its rows) and that it belongs to the plan in manifest.json. Lists the damaged
        files and exits 1 if there are any; rerunning the command that wrote DIR repairs them."""
        from swarmwall.experiments.integrity import damaged_files, repair_hint

        if not out.is_dir():
            raise UserError(f"no such directory: {out}")
        bad = damaged_files(out)
        if bad:
            for item in bad:
                typer.echo(f"damaged: {item}")
            typer.echo(f"{len(bad)} damaged file{'s' if len(bad) > 1 else ''} in {out}; {repair_hint(out)}",
                       err=True)
            raise typer.Exit(EXIT_DAMAGED)
        typer.echo(f"{out}: every stored chunk verifies")
