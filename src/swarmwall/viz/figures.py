"""The paper's figures from a ``reproduce`` output directory (stored results only; never simulates).

Every figure is saved as PNG (200 dpi) and PDF, sized for a 3.5 in journal column unless noted:

- ``panels_case<k>``: rows SM / RL, columns timer 0 / 3 s; coverage A, coverage B and mixing (%)
  over steps, mean line and a band over replications (min-max, or 5-95 percentiles).
- ``snapshots``: rows initial / SM at step 1000 / RL at step 1000, columns cases 1-5 (replication 0).
- ``sweep_heatmaps``: the swarm-size sweep, coverage A, coverage B and mixing over (robots A, robots
  B), settled level (``metrics.settling.settled_level``), averaged over the sweep's runs.
- ``baseline_mixing``: mixing over steps per case, every controller and the non-walling ``crw``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from swarmwall.errors import ExperimentError
from swarmwall.experiments.analysis import HULL, LABELS, complete_cells, find_cell, load_manifest, sweep_levels
from swarmwall.experiments.plan import GRID, SWEEP, Cell
from swarmwall.experiments.results import cell_array, read_snapshot
from swarmwall.io import atomic_write
from swarmwall.viz.draw import COLOURS, draw_swarms
from swarmwall.world.layouts import obstacle_polygons

METRIC_COLOURS = {"coverage_a": COLOURS[0], "coverage_b": COLOURS[1], "mixing": "#4e79a7"}
CTRL_STYLE = {("sm", 0.0): ("#e15759", "-"), ("sm", 3.0): ("#e15759", "--"), ("rl", 0.0): ("#4e79a7", "-"),
              ("rl", 3.0): ("#4e79a7", "--"), ("crw", None): ("#7f7f7f", ":")}
BANDS = ("minmax", "p5-95")
COLUMN_IN = 3.5
FORMATS = ("png", "pdf")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 7, "axes.titlesize": 7, "axes.labelsize": 7, "xtick.labelsize": 6,
                         "ytick.labelsize": 6, "legend.fontsize": 6, "axes.linewidth": 0.6,
                         "pdf.fonttype": 42, "ps.fonttype": 42})
    return plt


def band_of(values: np.ndarray, band: str) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper band over replications (axis 0) of ``values`` (R, T)."""
    if band == "minmax":
        return values.min(axis=0), values.max(axis=0)
    if band == "p5-95":
        lo, hi = np.percentile(values, [5, 95], axis=0)
        return lo, hi
    raise ExperimentError(f"unknown band {band!r} (known: {', '.join(BANDS)})")


def _save(fig, path_stem: Path, formats: tuple[str, ...]) -> list[Path]:
    paths = []
    for fmt in formats:
        p = path_stem.with_suffix(f".{fmt}")
        # like every other output: never half a figure, never through a link (root: the results directory)
        atomic_write(p, lambda f, fmt=fmt: fig.savefig(f, dpi=200, bbox_inches="tight", format=fmt),
                     root=path_stem.parent.parent)
        paths.append(p)
    return paths


def panel_figure(out: Path, cells: list[Cell], case: int, band: str, formats: tuple[str, ...],
                 timers: tuple[float, ...] = (0.0, 3.0)) -> list[Path]:
    plt = _plt()
    ctrls = ("sm", "rl")
    fig, axes = plt.subplots(2, len(timers), figsize=(COLUMN_IN, 2.9), sharex=True, sharey=True, squeeze=False)
    for i, ctrl in enumerate(ctrls):
        for j, timer in enumerate(timers):
            ax = axes[i][j]
            cell = find_cell(cells, GRID, ctrl, case, timer)
            if cell is None:
                ax.text(0.5, 0.5, "not run", ha="center", va="center", transform=ax.transAxes, color="0.4")
            else:
                _, vals = cell_array(out, cell.id, HULL)
                steps = np.arange(vals.shape[1])
                for k, name in enumerate(HULL):
                    v = vals[:, :, k] * 100
                    lo, hi = band_of(v, band)
                    col = METRIC_COLOURS[name]
                    ax.fill_between(steps, lo, hi, color=col, alpha=0.18, lw=0)
                    ax.plot(steps, v.mean(axis=0), color=col, lw=0.9, label=LABELS[name])
            ax.set_title(f"{ctrl.upper()}, timer {timer:g} s", pad=2)
            ax.grid(alpha=0.25, lw=0.4)
            if j == 0:
                ax.set_ylabel("%")
            if i == len(ctrls) - 1:
                ax.set_xlabel("step")
    axes[0][0].set_ylim(bottom=0)
    handles, labels = [], []
    for ax in axes.flat:
        h, lab = ax.get_legend_handles_labels()
        if h:
            handles, labels = h, lab
            break
    band_txt = "min-max" if band == "minmax" else "5-95 %"
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False, bbox_to_anchor=(0.5, -0.04),
                   title=f"case {case}: mean over replications, band {band_txt}", title_fontsize=6)
    fig.tight_layout(rect=(0, 0.06, 1, 1), h_pad=0.6, w_pad=0.4)
    paths = _save(fig, out / "figures" / f"panels_case{case}", formats)
    plt.close(fig)
    return paths


def paper_snapshots_figure(out: Path, cells: list[Cell], cases: list[int], timer: float, arena: float, radius: float,
                    formats: tuple[str, ...], obstacles: list | None = None) -> list[Path]:
    """Snapshots of replication 0 per case; each case's own obstacles and ``obstacles`` (the config's) drawn."""
    plt = _plt()
    rows = [("initial", None), ("SM", "sm"), ("RL", "rl")]
    fig, axes = plt.subplots(len(rows), len(cases), figsize=(COLUMN_IN, 0.78 * len(rows) + 0.35),
                             squeeze=False)
    for j, case in enumerate(cases):
        # The initial layout of replication 0 is the same in every cell of a case (shared seed).
        first = next((c for c in (find_cell(cells, GRID, n, case, timer) for n in ("sm", "rl", "crw")) if c), None)
        for i, (label, ctrl) in enumerate(rows):
            ax = axes[i][j]
            cell = first if ctrl is None else find_cell(cells, GRID, ctrl, case, timer)
            snap = read_snapshot(out, cell.id) if cell is not None else None
            if snap is None:
                ax.set_xticks([])
                ax.set_yticks([])
                ax.text(0.5, 0.5, "not run", ha="center", va="center", transform=ax.transAxes, fontsize=6,
                        color="0.4")
                step = None
            else:
                steps = list(snap["steps"])
                step = 0 if ctrl is None else max(steps)
                draw_swarms(ax, snap["positions"][steps.index(step)], snap["swarm"], arena, radius,
                            obstacles=obstacle_polygons(case, arena, obstacles))
                for c in ax.collections:
                    c.set_sizes([1.2])
            if i == 0:
                ax.set_title(f"case {case}", pad=2)
            if j == 0:
                ax.set_ylabel(label if ctrl is None else f"{label}, step {step}" if step is not None else label,
                              fontsize=6)
            for s in ax.spines.values():
                s.set_linewidth(0.4)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], marker="o", ls="", color=COLOURS[k], markersize=3, label=f"swarm {n}")
               for k, n in enumerate("AB")]
    fig.legend(handles=handles, loc="lower center", ncol=2, frameon=False, bbox_to_anchor=(0.5, -0.02),
               title=f"replication 0, timer {timer:g} s", title_fontsize=6)
    fig.tight_layout(rect=(0, 0.07, 1, 1), h_pad=0.2, w_pad=0.2)
    paths = _save(fig, out / "figures" / "snapshots", formats)
    plt.close(fig)
    return paths


def size_sweep_figure(out: Path, cells: list[Cell], tail: float, formats: tuple[str, ...]) -> list[Path]:
    plt = _plt()
    ctrls = [c for c in ("sm", "rl") if any(x.kind == SWEEP and x.controller == c for x in cells)]
    if not ctrls:
        return []
    data = {c: sweep_levels(out, cells, c, tail) for c in ctrls}
    fig, axes = plt.subplots(len(ctrls), 3, figsize=(COLUMN_IN, 1.25 * len(ctrls) + 0.45), squeeze=False)
    for k, name in enumerate(HULL):
        vmax = max(float(np.nanmax(data[c][2][:, :, k])) for c in ctrls) * 100
        vmin = min(float(np.nanmin(data[c][2][:, :, k])) for c in ctrls) * 100
        for i, c in enumerate(ctrls):
            sa, sb, grid = data[c]
            ax = axes[i][k]
            im = ax.imshow(grid[:, :, k] * 100, origin="lower", cmap="viridis", vmin=vmin, vmax=vmax,
                           aspect="auto")
            ticks = [t for t in range(len(sb)) if len(sb) <= 5 or t % 3 == 0]
            ax.set_xticks(ticks, [str(sb[t]) for t in ticks])
            ticks = [t for t in range(len(sa)) if len(sa) <= 5 or t % 3 == 0]
            ax.set_yticks(ticks, [str(sa[t]) for t in ticks] if k == 0 else [])
            if len(sa) <= 5 and len(sb) <= 5:
                for a in range(len(sa)):
                    for b in range(len(sb)):
                        v = grid[a, b, k] * 100
                        ax.text(b, a, f"{v:.0f}", ha="center", va="center", fontsize=5,
                                color="white" if v < (vmin + vmax) / 2 else "black")
            if i == 0:
                ax.set_title(f"{LABELS[name]} (%)", pad=2)
            if i == len(ctrls) - 1:
                ax.set_xlabel("robots in B")
            if k == 0:
                ax.set_ylabel(f"{c.upper()}\nrobots in A")
            if i == len(ctrls) - 1:
                cb = fig.colorbar(im, ax=axes[:, k].tolist(), orientation="horizontal", fraction=0.06, pad=0.32,
                                  aspect=18)
                cb.ax.tick_params(labelsize=5, length=2)
    fig.suptitle(f"case 1 sweep: settled level (last {tail:.0%} of the run), mean over runs", fontsize=6,
                 y=1.0)
    paths = _save(fig, out / "figures" / "sweep_heatmaps", formats)
    plt.close(fig)
    return paths


def baseline_figure(out: Path, cells: list[Cell], cases: list[int], formats: tuple[str, ...]) -> list[Path]:
    """Mixing over steps (replication mean) per case: every walling controller and timer vs crw."""
    plt = _plt()
    ncol = 3
    nrow = math.ceil((len(cases) + 1) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(COLUMN_IN, 1.15 * nrow + 0.2), sharex=True, sharey=True,
                             squeeze=False)
    flat = axes.flat
    handles: dict[str, object] = {}
    for case in cases:
        ax = next(flat)
        for c in cells:
            if c.kind != GRID or c.case != case:
                continue
            key = (c.controller, None if c.controller == "crw" else float(c.timer_s))
            colour, ls = CTRL_STYLE.get(key, ("k", "-"))
            _, vals = cell_array(out, c.id, ["mixing"])
            label = "CRW (no walling)" if c.controller == "crw" else f"{c.controller.upper()}, {c.timer_s:g} s"
            (line,) = ax.plot(vals[:, :, 0].mean(axis=0) * 100, color=colour, ls=ls, lw=0.9, label=label)
            handles.setdefault(label, line)
        ax.set_title(f"case {case}", pad=2)
        ax.grid(alpha=0.25, lw=0.4)
    for ax in axes[:, 0]:
        ax.set_ylabel("mixing (%)")
    rest = list(flat)
    for j in range(ncol):
        # The lowest drawn axes of each column carries the step labels (the legend slot has none).
        col = [axes[i][j] for i in range(nrow) if axes[i][j] not in rest]
        if col:
            col[-1].set_xlabel("step")
            col[-1].tick_params(labelbottom=True)
    if rest:
        leg_ax = rest[0]
        leg_ax.axis("off")
        order = sorted(handles, key=lambda s: (s.startswith("CRW"), s))
        leg_ax.legend([handles[k] for k in order], order, loc="center", frameon=False)
        for ax in rest[1:]:
            ax.axis("off")
    axes[0][0].set_ylim(bottom=0)
    fig.tight_layout(h_pad=0.4, w_pad=0.3)
    paths = _save(fig, out / "figures" / "baseline_mixing", formats)
    plt.close(fig)
    return paths


def make_figures(out: Path, band: str = "minmax", formats: tuple[str, ...] = FORMATS) -> list[Path]:
    """Draw every figure the stored results of ``out`` allow; returns the files written."""
    out = Path(out)
    if band not in BANDS:
        raise ExperimentError(f"unknown band {band!r} (known: {', '.join(BANDS)})")
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise ExperimentError(f"unknown figure format {bad[0]!r} (known: {', '.join(FORMATS)})")
    manifest, cells = load_manifest(out)
    done = complete_cells(manifest, cells)
    if not done:
        raise ExperimentError(f"{out} holds no completed cell yet")
    cfg = manifest["config"]
    grid = [c for c in done if c.kind == GRID]
    cases = sorted({c.case for c in grid})
    timers = tuple(sorted({float(c.timer_s) for c in grid if c.controller != "crw"})) or (0.0, 3.0)
    paths: list[Path] = []
    for case in cases:
        if any(c.case == case and c.controller != "crw" for c in grid):
            paths += panel_figure(out, grid, case, band, formats, timers)
    if grid:
        snap_timer = float(cfg["controller"]["timer_s"])
        if not any(math.isclose(c.timer_s, snap_timer) for c in grid if c.controller != "crw"):
            snap_timer = timers[-1]
        paths += paper_snapshots_figure(out, grid, cases, snap_timer, cfg["world"]["arena"], cfg["world"]["radius"],
                                 formats, cfg["world"].get("obstacles"))
        paths += baseline_figure(out, grid, cases, formats)
    paths += size_sweep_figure(out, done, float(cfg["metrics"]["settle_tail"]), formats)
    return paths
