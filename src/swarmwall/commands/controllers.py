"""``swarmwall controllers``, ``swarmwall metrics`` and ``swarmwall layouts``: every installed
controller, metric and layout (the built-in ones, then those of other packages' entry points),
each with where it comes from."""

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


def describe_metrics() -> str:
    """One block of text per metric (built-in ones first, then plug-ins)."""
    from swarmwall.metrics import all_metrics

    blocks = []
    for spec in all_metrics().values():
        how = ("computed when metrics.plugins names it" if spec.measure is not None
               else f"built in ({spec.group}), always computed" + (" unless the extra metrics are off"
                                                                    if spec.group == "extra" else ""))
        lines = [f"{spec.name}: {spec.description}",
                 f"  column:  {how}",
                 f"  config:  {', '.join(spec.config_keys()) or 'none of its own'}",
                 f"  from:    {spec.source}"]
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def describe_layouts() -> str:
    """One block of text per layout (built-in ones first, then plug-ins)."""
    from swarmwall.world.layouts import all_layouts

    blocks = []
    for lay in all_layouts().values():
        how = f"{len(lay.regions())} region(s)" if lay.regions is not None else "its own generator"
        extras = [f"{len(lay.obstacles)} obstacle(s)"] if lay.obstacles else []
        extras += ["forage sites"] if lay.task_sites else []
        lines = [f"{lay.number} {lay.name}: {lay.description}",
                 f"  places:  {', '.join([how] + extras)}",
                 f"  from:    {lay.source}"]
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def controllers() -> None:
        """List every controller: the built-in ones and those installed by other packages
        (entry-point group swarmwall.controllers; docs/plugins.md)."""
        typer.echo(describe())

    @app.command()
    @guarded
    def metrics() -> None:
        """List every metric: the built-in ones and those installed by other packages (entry-point
        group swarmwall.metrics; computed when metrics.plugins names them; docs/plugins.md)."""
        typer.echo(describe_metrics())

    @app.command()
    @guarded
    def layouts() -> None:
        """List every layout (--case NUMBER or NAME): the built-in ones and those installed by other
        packages (entry-point group swarmwall.layouts; docs/plugins.md)."""
        typer.echo(describe_layouts())
