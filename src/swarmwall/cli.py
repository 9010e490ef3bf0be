"""The ``swarmwall`` command line. Each command lives in ``swarmwall.commands.<name>``."""

from __future__ import annotations

import importlib

import typer

# Modules that add commands; an optional one whose extra is missing still registers, and its
# command explains what to install when run.
COMMAND_MODULES = [
    "swarmwall.commands.simulate",
    "swarmwall.commands.bench",
    "swarmwall.commands.view",
    "swarmwall.commands.render",
    "swarmwall.commands.reproduce",
    "swarmwall.commands.figures",
    "swarmwall.commands.train",
    "swarmwall.commands.evaluate",
    "swarmwall.commands.sweep",
    "swarmwall.commands.export",
    "swarmwall.commands.verify",
    "swarmwall.commands.controllers",
]


def build_app() -> typer.Typer:
    app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                      help="Ant-inspired walling between two robot swarms: simulate, train, reproduce.")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(app)
    return app


def main() -> None:
    # The thread policy (swarmwall.runtime) was applied when the package was imported.
    build_app()()


if __name__ == "__main__":
    main()
