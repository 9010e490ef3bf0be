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
from swarmwall.io import LOCK_NAME, check_writable_dir

EXIT_USAGE = 2

ConfigOpt = Annotated[Path | None, typer.Option("--config", "-c", help="TOML config file (default: the paper's)")]
SetOpt = Annotated[list[str] | None, typer.Option("--set", "-s", help="override, e.g. --set sensing.sigma_d=0.1")]


def case_number(text: str | int) -> int:
    """The number of the layout named or numbered ``text`` (``3``, ``uniform``, ``crossing-trails``)."""
    from swarmwall.world.layouts import get_layout

    text = str(text).strip()
    return get_layout(int(text) if text.isdigit() else text).number


# A layout option; build_config turns the name or number into the layout's number (run.case).
CaseOpt = Annotated[str | None, typer.Option(
    "--case", metavar="CASE", help="initial layout by number or name, e.g. 3 or crossing-trails "
    "(all: docs/reference/layouts.md)")]
PolicyOpt = Annotated[str | None, typer.Option(
    help="RL policy: a shipped NAME (default: paper), a policy or checkpoint file, or a run dir")]
PrecisionOpt = Annotated[str | None, typer.Option(
    help="RL policy arithmetic: auto (default: fused kernels, bfloat16 Q/K on CPUs with AMX, the table "
         "elsewhere), fp32 (the exact fp32 torch network, for exact comparisons), bf16, or table (fused fp32 "
         "with each token's query, key and value terms read from a piecewise-affine table instead of a GEMM)")]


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
    (``section__key=value``; None means "not given"); a layout (``run__case``, and ``run.case`` /
    ``rl.cases`` in the file or an override) is a number or a name; its layouts must exist."""
    from swarmwall.world.layouts import get_layout

    cfg = load_config(config, list(overrides or []), layout_number=case_number)
    if fields.get("run__case") is not None:
        fields["run__case"] = case_number(fields["run__case"])
    given = {k.replace("__", "."): v for k, v in fields.items() if v is not None}
    cfg = cfg.replace(**given) if given else cfg
    for case in {cfg.run.case, *cfg.rl.cases}:  # an unknown layout fails before anything is written
        get_layout(case)
    return cfg


def option_list(text: str | None, cast, what: str) -> tuple | None:
    """The items of a comma-separated option ``--what`` cast by ``cast``; None when not given."""
    if text is None:
        return None
    try:
        items = tuple(cast(x.strip()) for x in text.split(",") if x.strip())
    except SwarmwallError as err:  # an item the cast names, e.g. an unknown layout
        raise UserError(f"{err}; --{what} expects a comma-separated list of them") from None
    except ValueError:
        raise UserError(f"--{what} expects a comma-separated list, got {text!r}") from None
    if not items:
        raise UserError(f"--{what} is empty")
    return items


def ensure_writable_dir(path: Path) -> Path:
    """Create ``path`` if needed and check that files can be written there."""
    try:
        check_writable_dir(path)
    except OSError as err:
        raise UserError(f"cannot write to output directory {path}: {err.strerror or err}") from None
    return path


# The file in which each command records that it wrote a directory ("command" key).
OWNER_FILES = ("manifest.json", "evaluate.json", "evaluate_seeds.json")
# Directories of these commands hold results that only the same command may change.
PROTECTED = ("reproduce", "sweep")


def output_owner(path: Path) -> str | None:
    """The command that wrote directory ``path`` (the ``command`` of its manifest.json or
    evaluate.json); ``"damaged"`` for a results directory whose manifest is missing or cannot be
    read (its cells are still there); None when nothing says."""
    import json

    for name in OWNER_FILES:
        f = path / name
        if not f.is_file():
            continue
        try:
            data = json.loads(f.read_text())
        except (OSError, ValueError):
            data = None
        if isinstance(data, dict) and isinstance(data.get("command"), str):
            return data["command"]
    return "damaged" if (path / "cells").is_dir() else None


def claim_output_dir(path: Path, command: str, force: bool) -> Path:
    """``ensure_writable_dir`` for an output of ``command``: a directory that is missing, empty,
    or written by the same command is used; one written by another command, or holding anything
    else, is refused unless ``force``; a ``reproduce`` or ``sweep`` directory is never written by
    another command, even with ``force``."""
    if path.is_dir() and any(p.name != LOCK_NAME for p in path.iterdir()):
        owner = output_owner(path)
        if owner == "damaged" and command in PROTECTED:
            owner = command  # its own runner verifies and repairs it
        if owner != command:
            if owner in PROTECTED or owner == "damaged":
                writer = "reproduce" if owner == "damaged" else owner
                raise UserError(f"{path} holds the results of `swarmwall {writer}`; `swarmwall {command}` never "
                                "writes there (choose another --out)")
            if not force:
                what = f"the output of `swarmwall {owner}`" if owner else "files that are not its output"
                raise UserError(f"{path} is not empty and holds {what}; use --force to write into it anyway, "
                                "or choose another --out")
    elif path.exists() and not path.is_dir():
        raise UserError(f"{path} exists and is not a directory")
    return ensure_writable_dir(path)
