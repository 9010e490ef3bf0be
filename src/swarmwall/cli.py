"""The ``swarmwall`` command line. Each command lives in ``swarmwall.commands.<name>``."""

from __future__ import annotations

import importlib
import re
import sys
from typing import Annotated, Any

import typer
from typer.core import TyperGroup

try:  # typer vendors click (0.20 and later); its exceptions are those its parser raises
    from typer._click import exceptions as click_errors
except ImportError:  # pragma: no cover - an older typer on the real click
    from click import exceptions as click_errors

from swarmwall import __version__
from swarmwall.commands.common import EXIT_USAGE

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

APP_HELP = "Ant-inspired walling between two robot swarms: simulate, train, reproduce."


class OneLineErrors(TyperGroup):
    """The group of commands, whose parse errors (a bad value, an unknown option) are one line
    ``error: ...`` and exit code 2, like every other bad input."""

    def main(self, args: Any = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click_errors.NoArgsIsHelpError as err:
            err.show()
            sys.exit(err.exit_code)
        except click_errors.ClickException as err:
            typer.echo(f"error: {usage_error_line(err)}", err=True)
            sys.exit(EXIT_USAGE if isinstance(err, click_errors.UsageError) else err.exit_code)
        except typer.Abort:
            typer.echo("aborted", err=True)
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)

    # A flag takes no value: its help row shows no type (typer would show ``<bool>``).
    def get_params(self, ctx: Any) -> list:
        return _untyped_flags(super().get_params(ctx))

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        cmd = super().get_command(ctx, cmd_name)
        if cmd is not None:
            _untyped_flags(cmd.get_params(ctx))
        return cmd


def _untyped_flags(params: list) -> list:
    for p in params:
        if getattr(p, "is_flag", False) and p.metavar is None:
            p.metavar = ""
    return params


def usage_error_line(err: click_errors.ClickException) -> str:
    """A click error as one line, naming the command whose ``--help`` explains the options."""
    message = " ".join(err.format_message().split())
    ctx = getattr(err, "ctx", None)
    if ctx is not None and isinstance(err, click_errors.UsageError):
        message += f" (see {ctx.command_path} --help)"
    return message


def plain_help(text: str | None) -> str | None:
    """A docstring as help text: reST literals (````x````) as plain ``x``, each paragraph on one line
    (the terminal wraps it), paragraphs separated by a blank line."""
    if not text:
        return text
    text = re.sub(r"``([^`]+)``", r"\1", text)
    paragraphs = re.split(r"\n\s*\n", text.strip())
    return "\n\n".join(" ".join(p.split()) for p in paragraphs)


def short_help(text: str | None) -> str | None:
    """The first sentence of a help text (the command list shows it)."""
    if not text:
        return text
    first = plain_help(text).split("\n\n")[0]
    match = re.search(r"(?<=[.;:])\s", first)
    return (first[:match.start()] if match else first).rstrip(".;:") + "."


def _version(value: bool) -> None:
    if value:
        typer.echo(f"swarmwall {__version__}")
        raise typer.Exit(0)


def build_app() -> typer.Typer:
    app = typer.Typer(cls=OneLineErrors, add_completion=False, no_args_is_help=True,
                      pretty_exceptions_enable=False, help=APP_HELP)

    @app.callback()
    def _root(version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                                    help="print the version and exit")] = False) -> None:
        pass

    for name in COMMAND_MODULES:
        importlib.import_module(name).register(app)
    for info in app.registered_commands:
        doc = info.help or (info.callback.__doc__ if info.callback else None)
        info.help = plain_help(doc)
        info.short_help = info.short_help or short_help(doc)
    return app


def main() -> None:
    # The thread policy (swarmwall.runtime) was applied when the package was imported.
    build_app()()


if __name__ == "__main__":
    main()
