"""``swarmwall export``: a trained policy as an ONNX model, checked against torch."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from swarmwall.commands.common import UserError, guarded
from swarmwall.io import check_target

MAX_CHECK_STEPS = 5000  # the check rollouts' length; more adds nothing but minutes


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def export(
        out: Annotated[Path, typer.Option("--out", "-o", help="the ONNX file to write")],
        policy: Annotated[str | None, typer.Option(help="policy file, checkpoint or run dir (default shipped)")] = None,
        check_steps: Annotated[int, typer.Option(help="steps of the check rollouts (cases 1, 3, 5; 2 reps)")] = 100,
        check_obs: Annotated[Path | None, typer.Option(help="check on these observations (.npz with tokens, "
                                                             "mask) instead of fresh rollouts")] = None,
    ) -> None:
        """Write the folded greedy Q-network as ONNX and check that onnxruntime's Q-values and
        greedy actions equal torch's on recorded rollout observations (exit 1 if not)."""
        from swarmwall.rl import export as ex

        if not 1 <= check_steps <= MAX_CHECK_STEPS:
            raise UserError(f"--check-steps must be in 1..{MAX_CHECK_STEPS}, got {check_steps}")
        if out.is_dir():
            raise UserError(f"--out {out} is a directory; give the .onnx file to write")
        check_target(out)  # a link, FIFO or device is never replaced
        ex.require_onnx()
        ex.require_onnxruntime()
        recorded = _load_observations(check_obs) if check_obs is not None else None
        if recorded is not None:
            ex.check_observations(*recorded)  # refused before anything is written
        meta = ex.export(policy, out)
        typer.echo(f"wrote {out} ({out.stat().st_size / 1e3:.0f} kB): ONNX opset {meta['opset']}, "
                   f"policy {meta['source']} (sha256 {meta['source_sha256'][:12]}), k = {meta['k']}, "
                   f"tokens normalised by UWB range {meta['uwb_range']} m")
        if recorded is not None:
            tokens, mask = recorded
            where = str(check_obs)
        else:
            tokens, mask = ex.record_observations(policy, steps=check_steps)
            where = f"rollouts of cases 1, 3, 5 ({check_steps} steps)"
        result = ex.check(out, policy, tokens, mask)
        typer.echo(f"check on {where}: {result.summary()}")
        if not result.ok:
            typer.echo("error: the ONNX model does not reproduce the torch policy", err=True)
            raise typer.Exit(1)


def _load_observations(path: Path):
    """tokens (M, K, 3) float32 and mask (M, K) bool from an .npz (no pickled objects)."""
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as data:
            tokens, mask = np.asarray(data["tokens"], np.float32), np.asarray(data["mask"], bool)
    except (OSError, KeyError, ValueError) as err:
        why = str(err).splitlines()[0][:80]
        raise UserError(f"--check-obs {path}: not an .npz of tokens and mask ({why})") from None
    if tokens.ndim != 3 or tokens.shape[2] != 3 or mask.shape != tokens.shape[:2] or len(tokens) == 0:
        raise UserError(f"--check-obs {path}: tokens (M, K, 3) and mask (M, K) expected, got {tokens.shape} "
                        f"and {mask.shape}")
    return tokens, mask
