"""``swarmwall controllers``, ``swarmwall metrics`` and ``swarmwall layouts``: every installed
controller, metric and layout (the built-in ones, then those of other packages' entry points),
each with where it comes from."""

from __future__ import annotations

import typer

from swarmwall.commands.common import guarded
from swarmwall.controllers import all_controllers


def _block(head: str, **rows: str) -> str:
    """``head``, then one indented ``key: value`` line per row, values aligned."""
    return "\n".join([head] + [f"  {k + ':':<8} {v}" for k, v in rows.items()])


def describe() -> str:
    """One block of text per controller (built-in ones first, then plug-ins)."""
    return "\n\n".join(
        _block(f"{spec.name}: {spec.description}", states=", ".join(spec.states),
               config=", ".join(spec.config_keys()) or "none of its own",
               policy="needs one (--policy)" if spec.needs_policy else "none", **{"from": spec.source})
        for spec in all_controllers().values())


def describe_metrics() -> str:
    """One block of text per metric (built-in ones first, then plug-ins)."""
    from swarmwall.metrics import all_metrics

    blocks = []
    for spec in all_metrics().values():
        how = ("computed when metrics.plugins names it" if spec.measure is not None
               else f"built in ({spec.group}), always computed" + (" unless the extra metrics are off"
                                                                    if spec.group == "extra" else ""))
        blocks.append(_block(f"{spec.name}: {spec.description}", column=how,
                             config=", ".join(spec.config_keys()) or "none of its own", **{"from": spec.source}))
    return "\n\n".join(blocks)


def describe_layouts() -> str:
    """One block of text per layout (built-in ones first, then plug-ins)."""
    from swarmwall.world.layouts import all_layouts

    blocks = []
    for lay in all_layouts().values():
        how = f"{len(lay.regions())} region(s)" if lay.regions is not None else "its own generator"
        extras = [f"{len(lay.obstacles)} obstacle(s)"] if lay.obstacles else []
        extras += ["forage sites"] if lay.task_sites else []
        blocks.append(_block(f"{lay.number} {lay.name}: {lay.description}", places=", ".join([how] + extras),
                             **{"from": lay.source}))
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
