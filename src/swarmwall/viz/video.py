"""Headless video of one replication (``swarmwall render``), drawn by the viewer's own scene code.

Frame count: a video of ``steps`` steps sampled every ``every`` steps has
``steps // every + 1`` frames, showing steps 0, every, 2 * every, ..., (steps // every) * every
(frame 0 is the initial layout). Steps after the last multiple of ``every`` would never be shown,
so they are not simulated.

MP4 goes through imageio-ffmpeg (H.264, yuv420p); GIF through Pillow (palette per frame, loops
forever; GIF stores frame delays in 1/100 s, so the effective rate is 100 / round(100 / fps)).
The file is written under a temporary name next to ``out`` and renamed when complete; an ``out``
that exists and is not a regular file (a link, a FIFO, a device) is refused, never replaced.

Frames x size is bounded before anything is drawn: the file's estimated size must fit the free
space where it is written, and a GIF, whose frames Pillow holds until the end, must fit the memory
limit of :mod:`swarmwall.budget`. The estimates are generous bounds of measured sizes (an MP4 of
the paper's scenes takes about 0.004-0.009 bytes per pixel per frame, a GIF 0.014-0.023 and about
5 bytes per pixel of memory), not measurements of the request.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from swarmwall import budget
from swarmwall.config import MAX_STEPS, Config
from swarmwall.errors import VideoError
from swarmwall.io import check_target, replace_file

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # no banner on stdout

FORMATS = (".mp4", ".gif")
MAX_SIZE = 4096
"""Largest arena side in pixels: a 4K frame, still encodable by every H.264 level that ffmpeg picks."""
FILE_BYTES_PER_PIXEL = {".mp4": 0.02, ".gif": 0.05}  # per frame, upper estimates
GIF_MEMORY_PER_PIXEL = 6.0  # bytes of each frame Pillow holds until the GIF is written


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
    check_target(out)
    check_budget(out, ext, frame_count(steps, every), size)
    return ext


def check_budget(out: Path, ext: str, frames: int, size: int) -> None:
    """Refuse a video whose estimated file does not fit the free disk space at ``out``, or (GIF)
    whose held frames do not fit the memory limit; the estimate is in the message."""
    width, height = size + size // 2, size  # the arena and the panel of half its width
    what = f"a video of {frames:,} frames of {width}x{height}"
    if ext == ".gif":
        budget.check(f"{what} (GIF)", memory=frames * width * height * GIF_MEMORY_PER_PIXEL)
    estimate = frames * width * height * FILE_BYTES_PER_PIXEL[ext]
    where = Path(out).absolute().parent
    while not where.exists() and where != where.parent:
        where = where.parent
    free = shutil.disk_usage(where).free
    if estimate > free:
        raise VideoError(f"{what} would take about {estimate / 1e9:.3g} GB (estimate), more than the "
                         f"{free / 1e9:.3g} GB free in {where} (fewer --steps, a larger --every or a smaller --size)")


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
        replace_file(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return RenderResult(out, n_frames, world.step_index, scene.size_px)
