"""What any controller can reach in 300 steps: an oracle with global knowledge against the local
controllers, as a function of the travel budget (docs/calibration.md, "The bound in 300 steps").

The oracle knows every robot's true position and swarm. Each step, a robot of swarm A that is not
at least ``clear`` metres inside the left half (x <= arena / 2 - clear) moves straight left at full
speed, one of swarm B straight right into the right half; a robot already there stands still. The
world's own physics then applies unchanged: the unicycle move, the arena walls and the body-overlap
resolution (``world.physics``), so robots meeting head-on push past each other as they would under
any controller. Mixing and the neighbour measure come from the world's metrics
(``kernel.measure.state_metrics``) on the true positions.

It is a constructive reference, not a proof: no controller moves a robot faster than the speed, and
the hull mixing of two swarms is 0 only once a line separates them, which from a uniform start
takes some robot about half an arena width of travel (for a vertical line; more for any other), so
the oracle's straight retreat to the midline is close to the fastest way to zero mixing; a smarter
oracle could shave its jams and choose the line per layout.

``python -m swarmwall.experiments.oracle --out DIR`` writes the curve table and the figure.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from numba import njit

from swarmwall.config import Config, load_config
from swarmwall.errors import SwarmwallError
from swarmwall.io import write_csv, write_json
from swarmwall.kernel.columns import metric_columns
from swarmwall.kernel.measure import state_metrics
from swarmwall.simulation import Session, make_state
from swarmwall.world.params import kernel_params
from swarmwall.world.physics import move_row, resolve_overlaps, walls_row
from swarmwall.world.state import WorldState

SPEEDS = (0.1, 0.2, 0.35, 0.6, 1.0, 1.6)  # m/s at dt 0.1 s in the 10 m arena: 0.3-4.8 widths / 300 steps
CONTROLLERS = ("sm", "potential")
MEASURES = ("mixing", "knn_same")


class OracleError(SwarmwallError, ValueError):
    """An oracle run that cannot be done."""


@njit(cache=True)
def oracle_step(pos, heading, vel, swarm, p, clear):
    """One oracle step of every row of ``pos`` (B, N, 2), in place: velocities, then the world's move,
    walls and overlap resolution."""
    half = 0.5 * p.arena
    for b in range(pos.shape[0]):
        for i in range(pos.shape[1]):
            sign = -1.0 if swarm[i] == 0 else 1.0
            away = (pos[b, i, 0] - half) * sign  # > 0: inside its own half by that much
            heading[b, i] = np.pi if sign < 0.0 else 0.0
            vel[b, i, 0] = sign * p.speed if away < clear else 0.0
            vel[b, i, 1] = 0.0
        move_row(b, pos, vel, p.dt)
        walls_row(b, pos, heading, vel, p.radius, p.arena)
        resolve_overlaps(b, pos, p)


def _measure_cols(names: tuple[str, ...]) -> list[int]:
    cols = dict(metric_columns("crw", extra=True))
    return [cols[n] for n in names]


def oracle_curves(cfg: Config, reps: int, steps: int = 300, clear: float | None = None,
                  case: int = 3) -> dict[str, np.ndarray]:
    """Mixing and the same-swarm fraction of the ``metrics.knn`` nearest, (R, steps + 1) each, of
    the oracle from layout ``case`` (replications 0..reps-1 of ``cfg.run.seed``). ``clear``: how far
    inside its half a robot stops, default two body diameters."""
    if cfg.n_swarms != 2:
        raise OracleError("the oracle splits the arena in two halves: it needs exactly two swarms")
    p = kernel_params(cfg.replace(**{"run.case": case}))
    if p.obstacle_sides.shape[0]:
        raise OracleError("the oracle moves straight lines: it is defined without obstacles")
    clear = 4.0 * p.radius if clear is None else float(clear)
    state: WorldState = make_state(cfg, reps, case)
    pos, heading, vel = state.pos.copy(), state.heading.copy(), state.vel.copy()
    cols = _measure_cols(MEASURES)
    out = np.empty((len(MEASURES), state.batch, steps + 1))
    for t in range(steps + 1):
        if t:
            oracle_step(pos, heading, vel, state.swarm, p, clear)
        m = state_metrics(replace(state, pos=pos, step=t), p)
        out[:, :, t] = m[:, cols].T
    return dict(zip(MEASURES, out, strict=True))


def controller_curves(cfg: Config, controller: str, reps: int, steps: int = 300,
                      case: int = 3) -> dict[str, np.ndarray]:
    """The same two measures for a controller of the project, the same replications."""
    c = cfg.replace(**{"controller.name": controller, "run.case": case})
    roll = Session(c, reps).run(steps)
    return {m: roll.metric(m) for m in MEASURES}


def budget(cfg: Config, steps: int = 300) -> float:
    """Arena widths travelled in ``steps`` steps at full speed."""
    return cfg.world.speed * cfg.world.dt * steps / cfg.world.arena


def bound_table(base: Config, speeds=SPEEDS, reps: int = 20, steps: int = 300,
                controllers=CONTROLLERS, seed: int = 0) -> list[dict]:
    """One row per (speed, who): the case-3 mixing at ``steps`` and its mean over steps 1..steps,
    the neighbour measure at ``steps``, and the reductions against the SM at the same speed,
    ``1 - x / SM`` (mixing at the step and of the mean)."""
    rows = []
    for v in speeds:
        cfg = base.replace(**{"world.speed": v, "run.seed": seed})
        curves = {"oracle": oracle_curves(cfg, reps, steps)}
        for name in controllers:
            curves[name] = controller_curves(cfg, name, reps, steps)
        sm = curves.get("sm")
        for who, cur in curves.items():
            mix = cur["mixing"]
            row = {"speed_m_s": v, "arena_widths": round(budget(cfg, steps), 3), "who": who, "reps": reps,
                   "mixing_at_end": float(mix[:, steps].mean()), "mixing_mean": float(mix[:, 1:].mean()),
                   "knn_same_at_end": float(cur["knn_same"][:, steps].mean())}
            if sm is not None:
                row["reduction_at_end"] = 1.0 - row["mixing_at_end"] / float(sm["mixing"][:, steps].mean())
                row["reduction_mean"] = 1.0 - row["mixing_mean"] / float(sm["mixing"][:, 1:].mean())
            rows.append(row)
    return rows


def bound_figure(rows: list[dict], path: Path, marks: dict[str, float] | None = None,
                 points: list[tuple[str, str, float, float]] | None = None) -> Path:
    """Reduction against the SM (at step 300 and of the mean over 1-300) against the budget, a line
    per oracle and controller; the paper's 40-50% band shaded; ``marks``: label -> budget lines;
    ``points``: (label, "reduction_at_end" or "reduction_mean", budget, reduction) measured elsewhere."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for ax, key, title in ((axes[0], "reduction_at_end", "case 3: mixing reduction vs SM at step 300"),
                           (axes[1], "reduction_mean", "case 3: reduction of the mean over steps 1-300")):
        for who in dict.fromkeys(r["who"] for r in rows):
            if who == "sm":
                continue
            pts = sorted((r["arena_widths"], 100 * r[key]) for r in rows if r["who"] == who)
            ax.plot(*zip(*pts, strict=True), marker="o", label=who)
        for label, panel, x, y in points or []:
            if panel == key:
                ax.plot([x], [100 * y], marker="*", ms=10, ls="none", label=label)
        ax.axhspan(40, 50, color="tab:red", alpha=0.15, label="paper: RL 40-50%")
        for label, x in (marks or {}).items():
            ax.axvline(x, color="grey", ls=":", lw=1)
            ax.text(x, ax.get_ylim()[0], f" {label}", rotation=90, va="bottom", fontsize=7, color="grey")
        ax.set_xscale("log")
        ticks = sorted({r["arena_widths"] for r in rows})
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
        ax.minorticks_off()
        ax.set_xlabel("arena widths travelled in 300 steps at full speed")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("reduction against the SM (%)")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m swarmwall.experiments.oracle", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="directory for oracle_bound.csv/.json and the figure")
    ap.add_argument("--config", type=Path, default=Path("configs/paper.toml"), help="base config")
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--speeds", default=",".join(f"{v:g}" for v in SPEEDS), help="comma-separated, m/s")
    ap.add_argument("--mark", action="append", default=[], help="LABEL=SPEED: a vertical line at that budget")
    ap.add_argument("--point", action="append", default=[],
                    help="LABEL;at_end|mean;SPEED;REDUCTION: a reduction measured elsewhere (a fraction)")
    ap.add_argument("--redraw", action="store_true", help="only redraw the figure from --out's oracle_bound.json")
    args = ap.parse_args(argv)
    try:
        base = load_config(args.config)
        speeds = tuple(float(v) for v in args.speeds.split(","))
        if args.reps < 1 or not speeds or min(speeds) <= 0:
            raise OracleError("--reps must be >= 1 and every speed > 0")
        marks = {label: budget(base.replace(**{"world.speed": float(v)}))
                 for label, _, v in (m.partition("=") for m in args.mark)}
        points = []
        for text in args.point:
            label, reading, v, value = text.split(";")
            if reading not in ("at_end", "mean"):
                raise OracleError(f"--point {text!r}: the reading is at_end or mean")
            points.append((label, f"reduction_{reading}", budget(base.replace(**{"world.speed": float(v)})),
                           float(value)))
        if args.redraw:
            try:
                rows = json.loads((args.out / "oracle_bound.json").read_text())["rows"]
            except (OSError, ValueError, KeyError) as err:
                raise OracleError(f"cannot read {args.out / 'oracle_bound.json'}: {err}") from None
        else:
            rows = bound_table(base, speeds, args.reps)
            args.out.mkdir(parents=True, exist_ok=True)
            write_csv(args.out / "oracle_bound.csv", [{k: (round(v, 4) if isinstance(v, float) else v)
                                                       for k, v in r.items()} for r in rows])
            write_json(args.out / "oracle_bound.json", {"rows": rows, "case": 3, "steps": 300, "seed": 0})
        bound_figure(rows, args.out / "oracle_bound.png", marks, points)
    except (SwarmwallError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
