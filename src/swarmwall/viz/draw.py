"""Matplotlib drawing of one world snapshot: robots coloured by swarm, with their convex hulls, and
the obstacles (grey polygons)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmwall.io import atomic_write
from swarmwall.metrics.hull import convex_hull

# swarm A orange, swarm B black (as in the paper); C blue and D green when there are more swarms
COLOURS = ("#f28e2b", "#222222", "#2f6db5", "#3a9e45")
SWARM_NAMES = ("A", "B", "C", "D")
OBSTACLE_COLOUR = "#a8a8a8"  # never a swarm colour


def hull_polygon(points: np.ndarray) -> np.ndarray:
    """Convex hull vertices (m, 2), counter-clockwise, of ``points`` (n, 2); empty if degenerate."""
    pts = np.array(points, dtype=np.float64, order="C")  # a copy: convex_hull sorts it in place
    n = len(pts)
    out = np.empty((n + 1, 2))
    m = convex_hull(pts, n, out) if n else 0
    return out[:m] if m >= 3 else np.empty((0, 2))


def draw_swarms(ax, pos: np.ndarray, swarm: np.ndarray, arena: float, radius: float = 0.1,
                hulls: bool = True, title: str | None = None, obstacles: list | None = None) -> None:
    """Draw robots ``pos`` (N, 2) with ``swarm`` (N,) ids on ``ax``; the arena is [0, arena]^2;
    ``obstacles`` polygons ([x, y] vertices, m) under them."""
    from matplotlib.patches import Polygon

    for poly in obstacles or []:
        ax.add_patch(Polygon(np.asarray(poly), closed=True, facecolor=OBSTACLE_COLOUR, edgecolor="none", zorder=1))
    size = max(4.0, (radius / arena * 300) ** 2)
    for s in range(int(swarm.max()) + 1 if len(swarm) else 0):
        pts = pos[swarm == s]
        if hulls and len(pts) >= 3:
            poly = hull_polygon(pts)
            if len(poly):
                ax.add_patch(Polygon(poly, closed=True, facecolor=COLOURS[s], alpha=0.12,
                                     edgecolor=COLOURS[s], lw=1.0))
        ax.scatter(pts[:, 0], pts[:, 1], s=size, c=COLOURS[s], label=f"swarm {SWARM_NAMES[s]}",
                   edgecolors="none", zorder=3)
    ax.set_xlim(0, arena)
    ax.set_ylim(0, arena)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)


def frames_figure(frames: list[tuple[str, np.ndarray]], swarm: np.ndarray, arena: float, radius: float,
                    path, obstacles: list | None = None) -> None:
    """One row of panels, one per (title, positions (N, 2)), saved to ``path``; ``obstacles`` as in
    :func:`draw_swarms`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(frames), figsize=(3.2 * len(frames), 3.4), squeeze=False)
    for ax, (title, pos) in zip(axes[0], frames, strict=True):
        draw_swarms(ax, pos, swarm, arena, radius, title=title, obstacles=obstacles)
    axes[0][0].legend(loc="upper center", fontsize=7, ncol=int(swarm.max()) + 1, frameon=False,
                      bbox_to_anchor=(0.5, -0.02))
    fig.tight_layout()
    fmt = Path(path).suffix[1:] or "png"
    atomic_write(Path(path), lambda f: fig.savefig(f, dpi=130, format=fmt))
    plt.close(fig)
