"""Headless video of one replication (``swarmwall render``), drawn by the viewer's own scene code.

Frame count: a video of ``steps`` steps sampled every ``every`` steps has
``steps // every + 1`` frames, showing steps 0, every, 2 * every, ..., (steps // every) * every
(frame 0 is the initial layout). Steps after the last multiple of ``every`` would never be shown,
so they are not simulated.

MP4 goes through imageio-ffmpeg (H.264, yuv420p); GIF through Pillow (palette per frame, loops
forever; GIF stores frame delays in 1/100 s, so the effective rate is 100 / round(100 / fps)).
The file is written under a temporary name next to ``out`` and renamed when complete.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from swarmwall.config import MAX_STEPS, Config
from swarmwall.errors import VideoError

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # no banner on stdout

FORMATS = (".mp4", ".gif")
MAX_SIZE = 4096
"""Largest arena side in pixels: a 4K frame, still encodable by every H.264 level that ffmpeg picks."""


@dataclass
class RenderResult:
    path: Path
    frames: int
    steps: int  # steps simulated (the last frame's step)
    size: tuple[int, int]  # (width, height) pixels


def frame_count(steps: int, every: int) -> int:
    """Frames of a video of ``steps`` steps sampled every ``every`` steps, the initial one included."""
    return steps // every + 1


def check_request(out: Path, steps: int, every: int, fps: int, size: int) -> str:
    ext = Path(out).suffix.lower()
    if ext not in FORMATS:
        raise VideoError(f"--out must end in .mp4 or .gif, got {str(out)!r}")
    if not 0 <= steps <= MAX_STEPS:
        raise VideoError(f"--steps must be in 0..{MAX_STEPS}")
    if not 1 <= every <= MAX_STEPS:
        raise VideoError(f"--every must be in 1..{MAX_STEPS}")
    if not 1 <= fps <= 240:
        raise VideoError("--fps must be in 1..240")
    if size < 64 or size > MAX_SIZE or size % 16:
        # H.264 needs dimensions that are multiples of 16 (else imageio rescales); one rule for both
        raise VideoError(f"--size must be a multiple of 16 in 64..{MAX_SIZE}")
    return ext


def render(cfg: Config, out: Path | str, steps: int, every: int = 1, fps: int = 30, size: int = 480,
           progress: Callable[[int], None] | None = None, policy=None) -> RenderResult:
    """Simulate replication 0 of ``cfg`` and write its video to ``out`` (.mp4 or .gif).

    ``policy``: what the RL controller's free robots ask (needed for that controller only);
    ``progress(1)`` is called after each frame is written.
    """
    out = Path(out)
    ext = check_request(out, steps, every, fps, size)
    import imageio.v2 as imageio
    import pygame

    from swarmwall.viz.scene import DrawOptions, LiveWorld, Scene, surface_to_array

    pygame.font.init()
    world = LiveWorld(cfg, policy=policy)
    scene = Scene(cfg, size=size, panel=size // 2)
    surface = scene.new_surface()
    opts = DrawOptions(info=[("controller", cfg.controller.name), ("case", str(cfg.run.case)),
                             ("timer", f"{cfg.controller.timer_s:g} s"), ("seed", str(cfg.run.seed))])
    n_frames = frame_count(steps, every)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.stem}.", suffix=ext)
    os.close(fd)
    try:
        if ext == ".gif":
            writer = imageio.get_writer(tmp, format="GIF", mode="I", duration=1000.0 / fps, loop=0)
        else:
            writer = imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                        pixelformat="yuv420p", macro_block_size=16, quality=7)
        with writer:
            for f in range(n_frames):
                if f:
                    world.advance(every)
                scene.draw(surface, world.state, world.readings, world.metrics, opts, world.history)
                writer.append_data(surface_to_array(surface))
                if progress is not None:
                    progress(1)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files; a video is meant to be shared
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return RenderResult(out, n_frames, world.step_index, scene.size_px)
