"""What every command shares: config options, one-line errors, atomic output."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from swarmwall.config import Config, load_config
from swarmwall.errors import SwarmwallError, UserError

EXIT_USAGE = 2

ConfigOpt = Annotated[Path | None, typer.Option("--config", "-c", help="TOML config file (default: the paper's)")]
SetOpt = Annotated[list[str] | None, typer.Option("--set", "-s", help="override, e.g. --set sensing.sigma_d=0.1")]
PolicyOpt = Annotated[str | None, typer.Option(
    help="RL policy: a shipped NAME (default: paper), a policy or checkpoint file, or a run dir")]
PrecisionOpt = Annotated[str | None, typer.Option(
    help="RL policy arithmetic: auto (default: fused kernels, bfloat16 Q/K on CPUs with AMX), fp32 (the exact "
         "fp32 torch network, for exact comparisons) or bf16")]


def fail(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(EXIT_USAGE)


def guarded(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Turn expected errors into one-line messages and exit code 2 (never a traceback)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except SwarmwallError as err:
            fail(str(err))
        except PermissionError as err:
            fail(f"permission denied: {err.filename or err}")
        except OSError as err:
            where = f": {err.filename}" if err.filename else ""
            fail(f"{err.strerror or err}{where}")
        except KeyboardInterrupt:
            typer.echo("interrupted; completed work is kept", err=True)
            sys.exit(130)

    return wrapper


def build_config(config: Path | None, overrides: list[str] | None, **fields: Any) -> Config:
    """Load ``config`` with ``--set`` overrides, then the command's own options
    (``section__key=value``; None means "not given")."""
    cfg = load_config(config, list(overrides or []))
    given = {k.replace("__", "."): v for k, v in fields.items() if v is not None}
    return cfg.replace(**given) if given else cfg


def option_list(text: str | None, cast, what: str) -> tuple | None:
    """The items of a comma-separated option ``--what`` cast by ``cast``; None when not given."""
    if text is None:
        return None
    try:
        items = tuple(cast(x.strip()) for x in text.split(",") if x.strip())
    except ValueError:
        raise UserError(f"--{what} expects a comma-separated list, got {text!r}") from None
    if not items:
        raise UserError(f"--{what} is empty")
    return items


def ensure_writable_dir(path: Path) -> Path:
    """Create ``path`` if needed and check that files can be written there."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise UserError(f"cannot write to output directory {path}: {err.strerror or err}") from None
    return path
