"""Calibration of the numbers the paper leaves out against its SM and no-walling results
(docs/calibration.md: the protocol, fixed before any candidate was run).

Every candidate of the grid (speed x encounter radius x CRW noise, SafeDist tied to the encounter
radius) is the base config with those values set (``Config.replace``), simulated with the
project's own stepper on the calibration replications, and summarised into one JSON file per
candidate (written atomically, skipped when rerun): the case-1 SM settling steps of the target and
the levels the constraints read. :func:`score` turns a summary into the constraints and the loss,
and :func:`select` applies the selection rule; the table of every candidate, the chosen one and a
heat map are written from the stored summaries alone.

Run it as ``python -m swarmwall.experiments.calibration run --out DIR`` and
``... table --out DIR --publish DIR2`` (``--help`` for the options).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import re
import sys
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarmwall.config import Config, load_config, validate
from swarmwall.errors import SwarmwallError
from swarmwall.experiments.report import system_settling
from swarmwall.io import write_csv, write_json, write_text
from swarmwall.metrics.settling import settled_level
from swarmwall.simulation import Session

HULL = ["coverage_a", "coverage_b", "mixing"]
SPEED, R_ENC, SIGMA = "world.speed", "sensing.r_enc", "world.crw_sigma"
# the grid of docs/calibration.md; today's values (configs/paper.toml) are in it
GRID: dict[str, tuple[float, ...]] = {SPEED: (0.2, 0.35, 0.6, 1.0, 1.6), R_ENC: (0.5, 1.0, 1.5), SIGMA: (0.2, 0.4)}
# each stage's whole grid: each later one (docs/calibration-stages.md) adds one encounter radius
STAGES: dict[int, dict[str, tuple[float, ...]]] = {
    1: GRID, 2: {**GRID, R_ENC: (*GRID[R_ENC], 2.0)}, 3: {**GRID, R_ENC: (*GRID[R_ENC], 2.0, 2.5)}}
# where each stage's table goes in its page
MARKERS = {1: "calibration:results", 2: "calibration:stage2", 3: "calibration:stage3"}
SAFE_OVER_ENC = 1.5  # SafeDist = this x r_enc (MODEL.md's ratio)
RANGE_MARGIN = 0.75  # the UWB range is at least SafeDist + this (15 sigma_d): the SM decides as with any range
CONSTRAINTS = ("C1", "C2", "C3", "C4")
SMALL_SIZES = ((10, 30), (30, 10))
MID_SIZES = ((20, 30), (30, 20))


class CalibrationError(SwarmwallError, ValueError):
    """A calibration directory or option that cannot be used."""


@dataclass(frozen=True)
class Protocol:
    """The fixed numbers of the protocol (docs/calibration.md). Tests shrink steps and replications."""

    seed: int = 2                 # world seed of the calibration replications (evaluation: 0)
    steps: int = 5000             # steps of every run
    reps_target: int = 50         # replications of the two case-1 cells of the target
    reps_other: int = 20          # replications of every other cell
    band: tuple[int, int] = (400, 500)  # the paper's case-1 SM settling, steps
    separated: float = 0.10       # C1: settled mixing at most this
    struggles: float = 0.20       # C2: case-3 mixing over steps 901-1000 at least this
    struggle_window: tuple[int, int] = (901, 1000)
    early: int = 300              # C2: the early mixing is the mean over steps 1..early
    declines: float = 0.05        # C2: settled mixing at least this below the early mixing
    spike_floor: float = 0.02     # C4: m10 - m30 at least max(this, spike_rel x m30)
    spike_rel: float = 0.5
    tie: float = 0.05             # selection: losses within this of the smallest are tied
    n_boot: int = 200             # bootstrap resamples of the settling CI (reported, not in the loss)


@dataclass(frozen=True)
class Candidate:
    speed: float
    r_enc: float
    sigma: float

    @property
    def id(self) -> str:
        return f"v{self.speed:g}_renc{self.r_enc:g}_sigma{self.sigma:g}"

    @property
    def safe_dist(self) -> float:
        return round(SAFE_OVER_ENC * self.r_enc, 10)

    def changes(self, base: Config) -> dict[str, float]:
        """The config keys this candidate sets on ``base``: its three values, SafeDist, and the UWB
        range where ``base``'s is less than SafeDist + RANGE_MARGIN."""
        out = {SPEED: self.speed, R_ENC: self.r_enc, "sensing.safe_dist": self.safe_dist, SIGMA: self.sigma}
        if base.sensing.uwb_range < self.safe_dist + RANGE_MARGIN:
            out["sensing.uwb_range"] = round(self.safe_dist + RANGE_MARGIN, 10)
        return out

    def config(self, base: Config) -> Config:
        return base.replace(**self.changes(base))

    def budget(self, base: Config, steps: int = 300) -> float:
        """Arena widths a robot travels in ``steps`` steps at full speed."""
        return self.speed * base.world.dt * steps / base.world.arena


def grid(values: dict[str, Sequence[float]] = GRID) -> list[Candidate]:
    return [Candidate(v, r, s) for v, r, s in itertools.product(values[SPEED], values[R_ENC], values[SIGMA])]


def _hull(cfg: Config, controller: str, case: int, reps: int, steps: int, seed: int, timer: float = 3.0,
          sizes: tuple[int, int] = (30, 30)) -> np.ndarray:
    """(R, T + 1, 3) coverage A, coverage B, mixing of replications 0..reps-1 of one cell."""
    c = cfg.replace(**{"controller.name": controller, "run.case": case, "run.seed": seed, "run.steps": steps,
                       "controller.timer_s": timer, "world.robots_a": sizes[0], "world.robots_b": sizes[1]})
    roll = Session(c, np.arange(reps), extra=False).run(steps)
    return np.stack([roll.metric(n) for n in HULL], axis=-1)


def _settled_mixing(vals: np.ndarray, tail: float) -> float:
    return float(settled_level(vals[:, :, 2], tail).mean())


def crw_summary(cfg: Config, proto: Protocol) -> dict[str, float]:
    """Settled mixing of the no-walling CRW in cases 1 and 3 (depends on speed and sigma only)."""
    tail = cfg.metrics.settle_tail
    return {f"crw_case{case}_mixing": _settled_mixing(_hull(cfg, "crw", case, proto.reps_other, proto.steps,
                                                            proto.seed), tail) for case in (1, 3)}


def sm_summary(cfg: Config, proto: Protocol, log: Callable[[str], None] = lambda s: None) -> dict[str, Any]:
    """Everything the loss reads from the SM cells of one candidate config (fractions and steps)."""
    tol, tail = cfg.metrics.settle_tol, cfg.metrics.settle_tail
    out: dict[str, Any] = {}
    for timer in (0.0, 3.0):
        vals = _hull(cfg, "sm", 1, proto.reps_target, proto.steps, proto.seed, timer)
        point, boots = system_settling(vals, tol, tail, proto.n_boot, 0)
        t = f"t{timer:g}"
        out[f"settle_{t}"] = int(point)
        out[f"settle_{t}_ci"] = [float(q) for q in np.quantile(boots, [0.025, 0.975])]
        out[f"case1_{t}_mixing"] = _settled_mixing(vals, tail)
        out[f"case1_{t}_coverage"] = float(settled_level(vals[:, :, :2], tail).mean())
        log(f"case 1, timer {timer:g} s: settles at {point}")
    out["case2_t3_mixing"] = _settled_mixing(_hull(cfg, "sm", 2, proto.reps_other, proto.steps, proto.seed), tail)
    v3 = _hull(cfg, "sm", 3, proto.reps_other, proto.steps, proto.seed)
    lo, hi = proto.struggle_window
    out["case3_t3_mixing"] = _settled_mixing(v3, tail)
    out["case3_t3_mixing_window"] = float(v3[:, lo:hi + 1, 2].mean())
    out["case3_t3_mixing_early"] = float(v3[:, 1:proto.early + 1, 2].mean())
    for name, group in (("m10", SMALL_SIZES), ("m20", MID_SIZES)):
        out[name] = float(np.mean([_settled_mixing(_hull(cfg, "sm", 1, proto.reps_other, proto.steps, proto.seed,
                                                         sizes=s), tail) for s in group]))
    out["m30"] = out["case1_t3_mixing"]
    log("constraint cells done")
    return out


def score(s: dict[str, Any], proto: Protocol) -> dict[str, Any]:
    """The constraints C1..C4 (bool each), the settling distances and the loss of a summary ``s``
    (docs/calibration.md, "Loss")."""
    lo, hi = proto.band
    mid = (lo + hi) / 2

    def dist(steps: float) -> float:
        return max(0.0, lo - steps, steps - hi) / mid

    checks = {
        "C1": max(s["case1_t0_mixing"], s["case1_t3_mixing"], s["case2_t3_mixing"]) <= proto.separated,
        "C2": (s["case3_t3_mixing_window"] >= proto.struggles
               and s["case3_t3_mixing"] <= s["case3_t3_mixing_early"] - proto.declines),
        "C3": s["case1_t3_mixing"] < s["crw_case1_mixing"] and s["case3_t3_mixing"] < s["crw_case3_mixing"],
        "C4": (s["m10"] - s["m30"] >= max(proto.spike_floor, proto.spike_rel * s["m30"])
               and s["m20"] - s["m30"] < (s["m10"] - s["m30"]) / 2),
    }
    d = (dist(s["settle_t0"]) + dist(s["settle_t3"])) / 2
    return {**checks, "settle_dist": d, "failed": sum(not v for v in checks.values()),
            "loss": d + sum(not v for v in checks.values())}


def nearness(c: Candidate, default: Candidate) -> float:
    """Sum over the three parameters of |log(value / today's value)|."""
    return sum(abs(math.log(a / b)) for a, b in ((c.speed, default.speed), (c.r_enc, default.r_enc),
                                                 (c.sigma, default.sigma)))


def select(rows: list[dict[str, Any]], default: Candidate, tie: float) -> dict[str, Any]:
    """The selection rule: the tied set (loss within ``tie`` of the smallest), then the candidate
    nearest ``default``, then the lower speed, then the smaller r_enc."""
    if not rows:
        raise CalibrationError("no candidate results to select from")
    best = min(r["loss"] for r in rows)
    tied = [r for r in rows if r["loss"] <= best + tie]
    key = [(nearness(r["candidate"], default), r["candidate"].speed, r["candidate"].r_enc) for r in tied]
    return tied[min(range(len(tied)), key=key.__getitem__)]


@dataclass
class Calibration:
    """A calibration directory: ``DIR/candidates/<id>.json`` per candidate, ``DIR/crw/<key>.json`` per
    (speed, sigma) of the shared CRW cells, ``DIR/protocol.json``."""

    out: Path
    base: Config
    proto: Protocol = field(default_factory=Protocol)
    candidates: list[Candidate] = field(default_factory=grid)

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        self._head = {"protocol": asdict(self.proto), "base": self.base.to_dict()}

    def _check_dir(self, create: bool = True) -> None:
        """Refuse a directory of another protocol or base config; with ``create``, start one."""
        path = self.out / "protocol.json"
        if path.exists():
            try:
                old = json.loads(path.read_text())
            except (OSError, ValueError) as err:
                raise CalibrationError(f"{path} is unreadable ({err}); remove it to start afresh") from None
            if old != json.loads(json.dumps(self._head)):
                raise CalibrationError(f"{self.out} holds a calibration with another protocol or base config; "
                                       "use another --out")
        elif not create:
            return
        else:
            self.out.mkdir(parents=True, exist_ok=True)
            write_json(path, self._head)
        for sub in ("candidates", "crw"):
            (self.out / sub).mkdir(exist_ok=True)

    def run(self, log: Callable[[str], None] = print) -> None:
        """Simulate every candidate not yet stored (the CRW cells once per speed and sigma)."""
        self._check_dir()
        for n, c in enumerate(self.candidates, 1):
            if self.load(c) is not None:
                continue
            log(f"[{n}/{len(self.candidates)}] {c.id}")
            t0 = time.perf_counter()
            cfg = c.config(self.base)
            crw_path = self.out / "crw" / f"v{c.speed:g}_sigma{c.sigma:g}.json"
            crw_key = {"speed": c.speed, "sigma": c.sigma}
            crw = _read(crw_path, crw_key)
            if crw is None:
                crw = crw_summary(cfg, self.proto)
                write_json(crw_path, {"key": crw_key, "summary": crw})
            summary = {**sm_summary(cfg, self.proto, log), **crw}
            write_json(self.out / "candidates" / f"{c.id}.json",
                       {"key": {"candidate": asdict(c)}, "summary": summary,
                        "wall_s": round(time.perf_counter() - t0, 1)})

    def load(self, c: Candidate) -> dict[str, Any] | None:
        """The stored summary of ``c``; None if missing, damaged or another candidate's."""
        return _read(self.out / "candidates" / f"{c.id}.json", {"candidate": asdict(c)})

    def rows(self) -> list[dict[str, Any]]:
        """One row per stored candidate: its values, its summary and its score."""
        rows = []
        for c in self.candidates:
            s = self.load(c)
            if s is not None:
                rows.append({"candidate": c, **s, **score(s, self.proto)})
        return rows


def _read(path: Path, key: dict[str, Any]) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data.get("summary") if isinstance(data, dict) and data.get("key") == key else None


def _default(base: Config) -> Candidate:
    return Candidate(base.world.speed, base.sensing.r_enc, base.world.crw_sigma)


def table_rows(cal: Calibration) -> tuple[list[dict[str, Any]], dict[str, Any] | None]:
    """CSV rows of every stored candidate and the chosen row (None before all are stored)."""
    rows = cal.rows()
    chosen = select(rows, _default(cal.base), cal.proto.tie) if len(rows) == len(cal.candidates) else None
    out = []
    for r in rows:
        c = r["candidate"]
        out.append({
            "id": c.id, "speed_m_s": c.speed, "r_enc_m": c.r_enc, "safe_dist_m": c.safe_dist, "crw_sigma": c.sigma,
            "arena_widths_300": round(c.budget(cal.base), 3),
            "settle_t0": r["settle_t0"], "settle_t3": r["settle_t3"],
            "settle_t0_ci": "{:.0f}-{:.0f}".format(*r["settle_t0_ci"]),
            "settle_t3_ci": "{:.0f}-{:.0f}".format(*r["settle_t3_ci"]),
            **{k: round(100 * r[k], 2) for k in ("case1_t0_mixing", "case1_t3_mixing", "case2_t3_mixing",
                                                 "case3_t3_mixing_early", "case3_t3_mixing_window",
                                                 "case3_t3_mixing", "crw_case1_mixing", "crw_case3_mixing",
                                                 "m10", "m20", "m30", "case1_t3_coverage")},
            **{k: int(r[k]) for k in CONSTRAINTS},
            "loss": round(r["loss"], 4), "chosen": int(chosen is not None and c == chosen["candidate"]),
        })
    return out, chosen


def markdown(rows: list[dict[str, Any]]) -> str:
    """The table of every candidate (percent for mixing)."""
    head = ["speed m/s", "widths/300", "r_enc m", "sigma", "settle 0 s", "settle 3 s", "mix c1 0/3 s, c2 %",
            "c3 early/901-1000/settled %", "CRW c1/c3 %", "m10/m20/m30 %", "C1-C4", "loss"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        mark = "**" if r["chosen"] else ""
        lines.append("| " + " | ".join([
            f"{mark}{r['speed_m_s']:g}{mark}", f"{r['arena_widths_300']:g}", f"{r['r_enc_m']:g}", f"{r['crw_sigma']:g}",
            f"{r['settle_t0']} [{r['settle_t0_ci']}]", f"{r['settle_t3']} [{r['settle_t3_ci']}]",
            f"{r['case1_t0_mixing']:.1f} / {r['case1_t3_mixing']:.1f} / {r['case2_t3_mixing']:.1f}",
            f"{r['case3_t3_mixing_early']:.1f} / {r['case3_t3_mixing_window']:.1f} / {r['case3_t3_mixing']:.1f}",
            f"{r['crw_case1_mixing']:.1f} / {r['crw_case3_mixing']:.1f}",
            f"{r['m10']:.1f} / {r['m20']:.1f} / {r['m30']:.1f}",
            "".join("y" if r[k] else "n" for k in CONSTRAINTS), f"{mark}{r['loss']:.3f}{mark}",
        ]) + " |")
    return "\n".join(lines) + "\n"


def heatmap(rows: list[dict[str, Any]], path: Path) -> Path:
    """The loss over speed x r_enc, one panel per sigma; each cell shows its two settling steps and
    the constraints it fails; the chosen cell is framed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    speeds = sorted({r["speed_m_s"] for r in rows})
    encs = sorted({r["r_enc_m"] for r in rows})
    sigmas = sorted({r["crw_sigma"] for r in rows})
    fig, axes = plt.subplots(1, len(sigmas), figsize=(5.2 * len(sigmas), 3.6), squeeze=False)
    vmax = max(r["loss"] for r in rows)
    for ax, sigma in zip(axes[0], sigmas, strict=True):
        grid_ = np.full((len(encs), len(speeds)), np.nan)
        for r in rows:
            if r["crw_sigma"] != sigma:
                continue
            i, j = encs.index(r["r_enc_m"]), speeds.index(r["speed_m_s"])
            grid_[i, j] = r["loss"]
            failed = ",".join(k for k in CONSTRAINTS if not r[k]) or "all hold"
            ax.text(j, i, f"{r['settle_t0']}/{r['settle_t3']}\n{failed}\n{r['loss']:.2f}", ha="center",
                    va="center", fontsize=6.5)
            if r["chosen"]:
                ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, lw=2.5, ec="black"))
        im = ax.imshow(grid_, origin="lower", cmap="viridis_r", vmin=0, vmax=vmax, aspect="auto")
        ax.set_xticks(range(len(speeds)), [f"{v:g}" for v in speeds])
        ax.set_yticks(range(len(encs)), [f"{v:g}" for v in encs])
        ax.set_xlabel("speed (m/s; 10 m arena, dt 0.1 s)")
        ax.set_ylabel("encounter radius (m)")
        ax.set_title(f"CRW sigma {sigma:g} rad: loss (settling 0 s/3 s, failed)", fontsize=9)
    fig.colorbar(im, ax=list(axes[0]), shrink=0.8, label="loss")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path


def calibrated_toml(paper_toml: str, c: Candidate, base: Config) -> str:
    """``configs/paper.toml``'s text with the chosen candidate's values and a header saying so."""
    values = {key.rsplit(".", 1)[1]: v for key, v in c.changes(base).items()}
    text = paper_toml
    for key, v in values.items():
        text, n = re.subn(rf"^{key}\s*=\s*([0-9.eE+-]+).*$",
                          lambda m, key=key, v=v: f"{key} = {v:g}  # calibrated, docs/calibration.md (paper.toml: "
                          f"{m.group(1)})", text, count=1, flags=re.M)
        if n != 1:
            raise CalibrationError(f"the base config text has no line '{key} = ...' to set")
    head = ("# configs/paper.toml at the setting chosen by the calibration of docs/calibration.md\n"
            f"# (candidate {c.id}: {c.budget(base):g} arena widths in 300 steps); everything else unchanged.\n")
    return head + text


def publish(cal: Calibration, dest: Path, doc: Path | None, config_out: Path | None,
            paper_toml: Path | None, marker: str = MARKERS[1]) -> dict[str, Any] | None:
    """Write results.csv, selection.json and the heat map into ``dest``, the table into ``doc``
    (between its ``<!-- marker:begin -->`` and ``<!-- marker:end -->`` lines) and, once every
    candidate is stored, the chosen config."""
    cal._check_dir(create=False)
    rows, chosen = table_rows(cal)
    if not rows:
        raise CalibrationError(f"{cal.out} holds no candidate results yet")
    dest.mkdir(parents=True, exist_ok=True)
    write_csv(dest / "calibration.csv", rows)
    heatmap(rows, dest / "calibration_heatmap.png")
    sel = None
    if chosen is not None:
        c = chosen["candidate"]
        default = _default(cal.base)
        values = {key: sorted({getattr(x, attr) for x in cal.candidates})
                  for key, attr in ((SPEED, "speed"), (R_ENC, "r_enc"))}
        sel = {"chosen": c.id, "changes": c.changes(cal.base), "loss": chosen["loss"],
               "tied": [r["id"] for r in rows if r["loss"] <= min(x["loss"] for x in rows) + cal.proto.tie],
               "at_speed_edge": c.speed in (values[SPEED][0], values[SPEED][-1]),
               "at_r_enc_edge": c.r_enc in (values[R_ENC][0], values[R_ENC][-1]),
               "nearness_to_default": nearness(c, default), "protocol": asdict(cal.proto)}
        write_json(dest / "calibration_selection.json", sel)
        if config_out is not None and paper_toml is not None:
            text = calibrated_toml(paper_toml.read_text(), c, cal.base)
            cfg = validate(tomllib.loads(text))
            if cfg.to_dict() != c.config(cal.base).to_dict():
                raise CalibrationError("the written calibrated config differs from the chosen candidate's")
            write_text(config_out, text)
    if doc is not None:
        begin, end = f"<!-- {marker}:begin -->", f"<!-- {marker}:end -->"
        image = Path(os.path.relpath(dest / "calibration_heatmap.png", doc.parent)).as_posix()
        text = doc.read_text()
        if begin not in text or end not in text:
            raise CalibrationError(f"{doc} has no {begin} ... {end} markers")
        status = (f"Chosen by the rule: **{sel['chosen']}** (loss {sel['loss']:.3f}; tied: {', '.join(sel['tied'])})."
                  if sel else f"{len(rows)} of {len(cal.candidates)} candidates stored; no selection yet.")
        body = (f"{begin}\n{len(rows)} candidates, every one (bold: the chosen one). Settling in steps "
                "[95% bootstrap CI]; mixing in %; C1-C4: y = holds.\n\n" + markdown(rows) + f"\n{status}\n\n"
                f"![calibration heat map]({image})\n{end}")
        write_text(doc, text[:text.index(begin)] + body + text[text.index(end) + len(end):])
    return sel


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m swarmwall.experiments.calibration", description=__doc__.split("\n")[0])
    ap.add_argument("phase", choices=("run", "table"), help="run: simulate the missing candidates; table: "
                    "write the table, selection and heat map from the stored results")
    ap.add_argument("--out", type=Path, required=True, help="calibration directory")
    ap.add_argument("--stage", type=int, choices=sorted(STAGES), default=1, help="1: the grid of "
                    "docs/calibration.md; 2, 3: it and the larger encounter radii of docs/calibration-stages.md")
    ap.add_argument("--config", type=Path, default=Path("configs/paper.toml"), help="base config")
    ap.add_argument("--publish", type=Path, help="table: directory for calibration.csv, selection, heat map")
    ap.add_argument("--doc", type=Path, help="table: Markdown page whose calibration markers get the table")
    ap.add_argument("--config-out", type=Path, help="table: write the chosen config here (all candidates stored)")
    args = ap.parse_args(argv)
    try:
        cal = Calibration(args.out, load_config(args.config), candidates=grid(STAGES[args.stage]))
        if args.phase == "run":
            cal.run(lambda s: print(time.strftime("%H:%M:%S"), s, flush=True))
        else:
            sel = publish(cal, args.publish or args.out, args.doc, args.config_out, args.config, MARKERS[args.stage])
            print(json.dumps(sel, indent=2) if sel else "not every candidate is stored yet")
    except SwarmwallError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
