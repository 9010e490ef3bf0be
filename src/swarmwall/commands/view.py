"""``swarmwall view``: the live pygame-ce viewer."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from swarmwall.commands.common import CaseOpt, ConfigOpt, PolicyOpt, SetOpt, UserError, build_config, guarded


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def view(
        controller: Annotated[str | None, typer.Option(help="sm, crw, rl, ...")] = None,
        case: CaseOpt = None,
        timer: Annotated[float | None, typer.Option(help="walling timer, seconds")] = None,
        seed: Annotated[int | None, typer.Option(help="master seed (replication 0 is shown)")] = None,
        policy: PolicyOpt = None,
        size: Annotated[int, typer.Option(help="arena size in pixels")] = 640,
        max_fps: Annotated[int, typer.Option(help="frame-rate cap; 0 = uncapped (benchmarking)")] = 60,
        frames: Annotated[int, typer.Option(help="quit after this many frames; 0 = run until closed")] = 0,
        script: Annotated[Path | None, typer.Option(help="scripted input: '<frame> <key> ...' lines")] = None,
        shots: Annotated[Path, typer.Option(help="directory for screenshots (key p)")] = Path("."),
        config: ConfigOpt = None,
        set_: SetOpt = None,
    ) -> None:
        """Watch one replication live. Keys: space pause, . or -> step, r reset, n new seed, +/- speed,
        1-5 case, c controller, h hulls, s sensing radius, p screenshot, q/Esc quit; click a robot."""
        cfg = build_config(config, set_, controller__name=controller, run__case=case,
                           controller__timer_s=timer, run__seed=seed, controller__policy=policy)
        from swarmwall.controllers import get_controller

        get_controller(cfg.controller.name)
        if size < 120:
            raise UserError("--size must be >= 120 pixels")
        if frames < 0:
            raise UserError("--frames must be >= 0")
        plan = None
        if script is not None:
            from swarmwall.viz.viewer import parse_script

            try:
                plan = parse_script(script.read_text())
            except FileNotFoundError:
                raise UserError(f"script not found: {script}") from None
            except ValueError as err:
                raise UserError(f"{script}: {err}") from None
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        try:
            import pygame  # noqa: F401
        except ImportError:
            raise UserError("the viewer needs pygame-ce: pip install 'swarmwall[viz]'") from None
        from swarmwall.viz.viewer import PolicyUnavailable, Viewer

        try:
            viewer = Viewer(cfg, size=size, panel=max(220, size * 2 // 5), max_fps=max_fps, shots_dir=shots)
        except PolicyUnavailable as err:
            raise UserError(str(err)) from None
        except Exception as err:
            if type(err).__name__ == "error":  # pygame.error: no display, bad video driver
                raise UserError(f"cannot open a window: {err} (headless? set SDL_VIDEODRIVER=dummy)") from None
            raise
        try:
            stats = viewer.run(frames=frames, script=plan)
        finally:
            viewer.close()
        typer.echo(f"{stats.frames} frames, {stats.steps} steps in {stats.seconds:.2f} s: {stats.fps:.1f} FPS"
                   + (f"; {len(stats.screenshots)} screenshot(s) in {shots}" if stats.screenshots else ""),
                   err=True)
