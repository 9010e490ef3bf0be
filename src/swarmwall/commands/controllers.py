"""``swarmwall controllers``: every installed controller, its states, config keys and origin."""

from __future__ import annotations

import typer

from swarmwall.commands.common import guarded
from swarmwall.controllers import all_controllers


def describe() -> str:
    """One block of text per controller (built-in ones first, then plug-ins)."""
    blocks = []
    for spec in all_controllers().values():
        keys = ", ".join(spec.config_keys()) or "none of its own"
        lines = [f"{spec.name}: {spec.description}",
                 f"  states:  {', '.join(spec.states)}",
                 f"  config:  {keys}",
                 f"  policy:  {'needs one (--policy)' if spec.needs_policy else 'none'}",
                 f"  from:    {spec.source}"]
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def controllers() -> None:
        """List every controller: the built-in ones and those installed by other packages
        (entry-point group swarmwall.controllers; docs/plugins.md)."""
        typer.echo(describe())
