"""``swarmwall render``: a headless MP4 or GIF of one replication, drawn like the viewer."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, TextColumn, TimeRemainingColumn

from swarmwall.commands.common import CaseOpt, ConfigOpt, PolicyOpt, SetOpt, UserError, build_config, guarded
from swarmwall.commands.progress import progress_bar, status_console


def register(app: typer.Typer) -> None:
    @app.command()
    @guarded
    def render(
        out: Annotated[Path, typer.Option("--out", "-o", help="output video, .mp4 or .gif")],
        controller: Annotated[str | None, typer.Option(help="sm, crw, rl, ...")] = None,
        case: CaseOpt = None,
        timer: Annotated[float | None, typer.Option(help="walling timer, seconds")] = None,
        steps: Annotated[int, typer.Option(help="steps to simulate")] = 1000,
        every: Annotated[int, typer.Option(help="one frame every K steps")] = 5,
        seed: Annotated[int | None, typer.Option(help="master seed (replication 0 is shown)")] = None,
        fps: Annotated[int, typer.Option(help="frames per second of the video")] = 30,
        size: Annotated[int, typer.Option(help="arena size in pixels (multiple of 16)")] = 480,
        policy: PolicyOpt = None,
        config: ConfigOpt = None,
        set_: SetOpt = None,
    ) -> None:
        """Render a video: frames = steps // every + 1 (steps 0, K, 2K, ...), the panel as in the viewer."""
        from swarmwall.viz.video import check_request, frame_count

        check_request(out, steps, every, fps, size)
        cfg = build_config(config, set_, controller__name=controller, run__case=case,
                           controller__timer_s=timer, run__seed=seed, controller__policy=policy)
        from swarmwall.controllers import get_controller

        get_controller(cfg.controller.name)
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        try:
            import imageio  # noqa: F401
            import pygame  # noqa: F401
        except ImportError:
            raise UserError("render needs pygame-ce and imageio: pip install 'swarmwall[viz]'") from None
        from swarmwall.viz.video import render as render_video
        from swarmwall.viz.viewer import PolicyUnavailable, load_world

        policy = None
        if get_controller(cfg.controller.name).needs_policy:
            try:
                policy = load_world(cfg).policy  # fail before the progress bar, with a one-line message
            except PolicyUnavailable as err:
                raise UserError(str(err)) from None
        console = status_console()
        n = frame_count(steps, every)
        columns = (TextColumn("[bold]{task.description}"), BarColumn(),
                   TextColumn("{task.completed}/{task.total} frames"), TimeRemainingColumn())
        with progress_bar(*columns, console=console, transient=True) as bar:
            task = bar.add_task(f"render {out.name}", total=n)
            res = render_video(cfg, out, steps, every, fps, size, progress=lambda k: bar.advance(task, k),
                               policy=policy)
        kb = res.path.stat().st_size / 1024
        console.print(f"wrote {res.path}: {res.frames} frames (steps 0..{res.steps} every {every}), "
                      f"{res.size[0]}x{res.size[1]}, {kb:.0f} KiB")
