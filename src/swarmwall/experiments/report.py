"""The claims report of a ``reproduce`` directory: ``report.json``, ``report.md``, ``report.html``.

Every number is computed here from the stored Parquet files (never from a simulation), with 95%
bootstrap intervals over replications (``n_boot`` resamples, numpy ``PCG64(seed)``). Cells of the
same case share the master seed, so replication r starts from the same layout in every cell: the
comparisons between controllers and timers resample replications *paired* (one set of indices for
both sides).

Verdicts (documented in docs/reproduction.md): each claim is split into explicit conditions, each
of which holds or not on the data (or cannot be measured because a needed cell was not run):
``reproduced`` = every condition holds; ``partly`` = some hold; ``not reproduced`` = none holds;
``not measured`` = none could be evaluated. Conditions that could not be evaluated make an
otherwise full success ``partly``.
"""

from __future__ import annotations

import base64
import datetime as _dt
import json
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from swarmwall.errors import ExperimentError
from swarmwall.experiments.analysis import HULL, LABELS, complete_cells, find_cell, load_manifest
from swarmwall.experiments.plan import GRID, SWEEP, Cell
from swarmwall.experiments.results import cell_array
from swarmwall.io import atomic_write_bytes, read_manifest, write_json
from swarmwall.metrics.settling import bootstrap_mean_ci, settled_level, settling_rows

SUMMARY_STEPS = (300, 1000, 5000)
LEVEL = 0.95
SMALL_SWARM = 15  # the paper's threshold: "fewer than 15 robots per swarm"
SPIKE_RATIO = 1.5  # "a significant spike": at least 1.5 times the mixing of the other cells
EARLY_STEPS = 300  # "within the first 300 steps"

REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_MEASURED = "reproduced", "partly", "not reproduced", "not measured"


@dataclass
class Condition:
    text: str
    holds: bool | None  # None: could not be measured (a needed cell was not run)


@dataclass
class Claim:
    id: str
    statement: str
    measured: list[dict[str, Any]] = field(default_factory=list)  # label, value, lo, hi, unit
    conditions: list[Condition] = field(default_factory=list)
    criteria: str = ""

    @property
    def verdict(self) -> str:
        return verdict([c.holds for c in self.conditions])

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "statement": self.statement, "measured": self.measured,
                "conditions": [{"text": c.text, "holds": c.holds} for c in self.conditions],
                "criteria": self.criteria, "verdict": self.verdict}


def verdict(holds: list[bool | None]) -> str:
    measured = [h for h in holds if h is not None]
    if not measured:
        return NOT_MEASURED
    if all(measured) and len(measured) == len(holds):
        return REPRODUCED
    if any(measured):
        return PARTLY
    return NOT_REPRODUCED


def ci_overlaps(lo: float, hi: float, a: float, b: float) -> bool:
    return hi >= a and lo <= b


class Data:
    """Cached access to the stored cells of one output directory."""

    def __init__(self, out: Path, manifest: dict[str, Any], cells: list[Cell]):
        self.out = out
        self.manifest = manifest
        self.cells = complete_cells(manifest, cells)
        self._cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def find(self, kind: str, controller: str, case: int, timer: float | None = None) -> Cell | None:
        return find_cell(self.cells, kind, controller, case, timer)

    def values(self, cell: Cell) -> tuple[np.ndarray, np.ndarray]:
        """(reps (R,), hull metrics (R, T + 1, 3) as fractions)."""
        if cell.id not in self._cache:
            self._cache[cell.id] = cell_array(self.out, cell.id, HULL)
        return self._cache[cell.id]

    def drop(self, cell: Cell) -> None:
        self._cache.pop(cell.id, None)


def _draws(n: int, n_boot: int, seed: int) -> np.ndarray:
    """(n_boot, n) bootstrap indices; the same for every statistic of one seed, so paired."""
    return np.random.Generator(np.random.PCG64(seed)).integers(0, n, size=(n_boot, n))


def _quantiles(boots: np.ndarray, level: float = LEVEL) -> tuple[float, float]:
    a = (1 - level) / 2
    lo, hi = np.quantile(boots, [a, 1 - a])
    return float(lo), float(hi)


def paired_mean_ci(a: np.ndarray, b: np.ndarray, fn, n_boot: int, seed: int) -> tuple[float, float, float]:
    """``fn(mean(a), mean(b))`` and its bootstrap interval, resampling the paired rows of ``a``, ``b`` (R,)."""
    idx = _draws(len(a), n_boot, seed)
    boots = fn(a[idx].mean(axis=1), b[idx].mean(axis=1))
    lo, hi = _quantiles(boots)
    return float(fn(a.mean(), b.mean())), lo, hi


def _paired(data: Data, c1: Cell, c2: Cell) -> tuple[np.ndarray, np.ndarray]:
    """The two cells' metric arrays restricted to their common replications, in the same order."""
    r1, v1 = data.values(c1)
    r2, v2 = data.values(c2)
    common = np.intersect1d(r1, r2)
    return v1[np.searchsorted(r1, common)], v2[np.searchsorted(r2, common)]


def system_settling(vals: np.ndarray, tol: float, tail: float, n_boot: int, seed: int,
                    idx: np.ndarray | None = None) -> tuple[int, np.ndarray]:
    """Settling step of the whole system -- the latest of the settling steps of the replication-mean
    curves of coverage A, coverage B and mixing -- and its bootstrap distribution (n_boot,).

    ``vals`` is (R, T + 1, M), the report's M = 3 metrics (any other set of metrics gives the latest
    settling step of those); the curve index is the step. The metrics share each resample.
    """
    r = vals.shape[0]
    idx = _draws(r, n_boot, seed) if idx is None else idx
    point = max(per_metric_settling(vals, tol, tail))
    counts = np.zeros((len(idx), r))
    np.add.at(counts, (np.arange(len(idx))[:, None], idx), 1.0)
    boots = np.zeros(len(idx), np.int64)
    for k in range(vals.shape[2]):
        means = counts @ vals[:, :, k] / r
        boots = np.maximum(boots, settling_rows(means, tol, tail))
    return point, boots


def per_metric_settling(vals: np.ndarray, tol: float, tail: float) -> list[int]:
    """Settling step of the replication-mean curve of each metric of ``vals`` (R, T + 1, M): coverage A,
    coverage B, mixing in the report."""
    return [int(settling_rows(vals[:, :, k].mean(axis=0)[None], tol, tail)[0]) for k in range(vals.shape[2])]


def _m(label: str, value: float, lo: float, hi: float, unit: str) -> dict[str, Any]:
    return {"label": label, "value": float(value), "lo": float(lo), "hi": float(hi), "unit": unit}


def claim_settling(data: Data, timers: list[float], tol: float, tail: float, n_boot: int, seed: int) -> Claim:
    cl = Claim("settling", "Case 1: the RL controller stabilizes in fewer than 250 steps, while the SM "
               "controller needs 400-500 steps to reach a comparable state.")
    cl.criteria = (f"Settling step of the system = the latest settling step of the replication-mean curves of "
                   f"coverage A, coverage B and mixing (band +-{tol * 100:g} points around the mean of the "
                   f"last {tail:.0%} of the run), 95% bootstrap CI over replications. Per timer: RL holds if "
                   "the CI's upper end is < 250; SM holds if its CI overlaps [400, 500]; RL faster holds if "
                   "the paired bootstrap CI of SM - RL is above 0.")
    for timer in timers:
        sm, rl = data.find(GRID, "sm", 1, timer), data.find(GRID, "rl", 1, timer)
        res = {}
        for name, cell in (("SM", sm), ("RL", rl)):
            if cell is None:
                continue
            _, vals = data.values(cell)
            point, boots = system_settling(vals, tol, tail, n_boot, seed)
            lo, hi = _quantiles(boots)
            res[name] = (point, lo, hi)
            each = per_metric_settling(vals, tol, tail)
            m = _m(f"{name} settling, timer {timer:g} s", point, lo, hi, "steps")
            m["per_metric"] = dict(zip(HULL, each, strict=True))
            m["note"] = "per metric: " + ", ".join(f"{LABELS[h]} {v}" for h, v in zip(HULL, each, strict=True))
            cl.measured.append(m)
        cl.conditions.append(Condition(f"RL settles in < 250 steps (timer {timer:g} s)",
                                       None if "RL" not in res else res["RL"][2] < 250))
        cl.conditions.append(Condition(f"SM needs 400-500 steps (timer {timer:g} s)",
                                       None if "SM" not in res else ci_overlaps(res["SM"][1], res["SM"][2], 400, 500)))
        faster = None
        if sm is not None and rl is not None:
            a, b = _paired(data, sm, rl)
            idx = _draws(a.shape[0], n_boot, seed)
            pa_, ba = system_settling(a, tol, tail, n_boot, seed, idx)
            pb_, bb = system_settling(b, tol, tail, n_boot, seed, idx)
            lo, hi = _quantiles((ba - bb).astype(float))
            cl.measured.append(_m(f"SM - RL settling, timer {timer:g} s", pa_ - pb_, lo, hi, "steps"))
            faster = lo > 0
        cl.conditions.append(Condition(f"RL settles faster than SM (timer {timer:g} s)", faster))
    return cl


def claim_case3(data: Data, timers: list[float], n_boot: int, seed: int) -> Claim:
    cl = Claim("case3_mixing", "Case 3: within the first 300 steps, the RL controller's mixing ratio is "
               "40-50% lower than the SM controller's.")
    cl.criteria = (f"Relative reduction = 1 - mean RL mixing / mean SM mixing, mixing averaged over steps "
                   f"1-{EARLY_STEPS} per replication, paired bootstrap 95% CI. Per timer: RL lower holds if "
                   "the CI is above 0; magnitude holds if the CI overlaps [40%, 50%].")
    for timer in timers:
        sm, rl = data.find(GRID, "sm", 3, timer), data.find(GRID, "rl", 3, timer)
        lower = mag = None
        if sm is not None and rl is not None:
            a, b = _paired(data, sm, rl)
            t = min(EARLY_STEPS, a.shape[1] - 1)
            ea, eb = a[:, 1:t + 1, 2].mean(axis=1), b[:, 1:t + 1, 2].mean(axis=1)
            red, lo, hi = paired_mean_ci(ea, eb, lambda x, y: 1.0 - y / np.where(x > 0, x, np.nan), n_boot, seed)
            cl.measured.append(_m(f"mixing reduction RL vs SM, steps 1-{t}, timer {timer:g} s",
                                  100 * red, 100 * lo, 100 * hi, "%"))
            for name, e in (("SM", ea), ("RL", eb)):
                m, mlo, mhi = bootstrap_mean_ci(e, n_boot, seed, LEVEL)
                cl.measured.append(_m(f"{name} mixing, mean of steps 1-{t}, timer {timer:g} s",
                                      100 * m, 100 * mlo, 100 * mhi, "%"))
            lower = bool(lo > 0)
            mag = ci_overlaps(lo, hi, 0.40, 0.50)
        cl.conditions.append(Condition(f"RL mixes less than SM early on (timer {timer:g} s)", lower))
        cl.conditions.append(Condition(f"reduction is 40-50% (timer {timer:g} s)", mag))
    return cl


def claim_small_swarms(data: Data, tail: float, n_boot: int, seed: int) -> Claim:
    cl = Claim("small_swarm_spike", "Sweep (case 1): the mixing ratio spikes when a swarm has fewer than 15 "
               "robots, whatever the size of the other swarm.")
    cl.criteria = (f"Settled mixing per run = mean over the last {tail:.0%} of the run. Small = a swarm with "
                   f"< {SMALL_SWARM} robots. Per controller: higher holds if the bootstrap CI (runs resampled "
                   f"within each group) of mean(small) - mean(other) is above 0; spike holds if mean(small) "
                   f">= {SPIKE_RATIO:g} x mean(other); 'whatever the other size' holds if every small-swarm "
                   "cell's mean exceeds the median over the other cells.")
    ctrls = sorted({c.controller for c in data.cells if c.kind == SWEEP})
    if "rl" not in ctrls:  # the paper's sweep figure is of the RL controller
        cl.conditions.append(Condition("RL: sweep was run (the paper's figure shows RL)", None))
    for ctrl in ctrls:
        small, other, small_cells, other_cells = [], [], [], []
        for c in data.cells:
            if c.kind != SWEEP or c.controller != ctrl:
                continue
            _, vals = data.values(c)
            level = settled_level(vals[:, :, 2], tail)
            data.drop(c)
            if min(c.robots_a, c.robots_b) < SMALL_SWARM:
                small.append(level)
                small_cells.append(level.mean())
            else:
                other.append(level)
                other_cells.append(level.mean())
        name = ctrl.upper()
        if not small or not other:
            cl.conditions.append(Condition(f"{name}: sweep has both small and larger swarms", None))
            continue
        s, o = np.concatenate(small), np.concatenate(other)
        rng = np.random.Generator(np.random.PCG64(seed))
        boots = (s[rng.integers(0, len(s), (n_boot, len(s)))].mean(axis=1)
                 - o[rng.integers(0, len(o), (n_boot, len(o)))].mean(axis=1))
        lo, hi = _quantiles(boots)
        ms, slo, shi = bootstrap_mean_ci(s, n_boot, seed, LEVEL)
        mo, olo, ohi = bootstrap_mean_ci(o, n_boot, seed, LEVEL)
        cl.measured.append(_m(f"{name} settled mixing, a swarm < {SMALL_SWARM}", 100 * ms, 100 * slo, 100 * shi, "%"))
        cl.measured.append(_m(f"{name} settled mixing, both >= {SMALL_SWARM}", 100 * mo, 100 * olo, 100 * ohi, "%"))
        cl.measured.append(_m(f"{name} difference small - other", 100 * (ms - mo), 100 * lo, 100 * hi, "points"))
        cl.conditions.append(Condition(f"{name}: mixing higher with a small swarm", bool(lo > 0)))
        cl.conditions.append(Condition(f"{name}: at least {SPIKE_RATIO:g}x higher (a spike)",
                                       bool(ms >= SPIKE_RATIO * mo)))
        cl.conditions.append(Condition(f"{name}: every small-swarm cell above the median other cell",
                                       bool(min(small_cells) > float(np.median(other_cells)))))
    return cl


def claim_timer_case2(data: Data, n_boot: int, seed: int) -> Claim:
    cl = Claim("timer_case2", "Case 2: swarm A (orange, nearer the centre) covers more than swarm B; the 3 s "
               "walling timer mitigates this coverage imbalance.")
    cl.criteria = ("Imbalance per replication = mean over steps 1-T of coverage A - coverage B. Per "
                   "controller: imbalance holds if its bootstrap CI at timer 0 s is above 0; mitigation holds "
                   "if the paired bootstrap CI of imbalance(0 s) - imbalance(3 s) is above 0.")
    for ctrl in ("sm", "rl"):
        c0, c3 = data.find(GRID, ctrl, 2, 0.0), data.find(GRID, ctrl, 2, 3.0)
        name = ctrl.upper()
        imb = mit = None
        if c0 is not None and c3 is not None:
            a, b = _paired(data, c0, c3)
            ia = (a[:, 1:, 0] - a[:, 1:, 1]).mean(axis=1)
            ib = (b[:, 1:, 0] - b[:, 1:, 1]).mean(axis=1)
            for t, v in ((0, ia), (3, ib)):
                m, lo, hi = bootstrap_mean_ci(v, n_boot, seed, LEVEL)
                cl.measured.append(_m(f"{name} imbalance A - B, timer {t} s", 100 * m, 100 * lo, 100 * hi, "points"))
                if t == 0:
                    imb = bool(lo > 0)
            d, lo, hi = paired_mean_ci(ia, ib, lambda x, y: x - y, n_boot, seed)
            cl.measured.append(_m(f"{name} reduction by the timer", 100 * d, 100 * lo, 100 * hi, "points"))
            mit = bool(lo > 0)
        cl.conditions.append(Condition(f"{name}: A covers more than B at timer 0 s", imb))
        cl.conditions.append(Condition(f"{name}: the 3 s timer reduces the imbalance", mit))
    return cl


def claim_vs_crw(data: Data, cases: list[int], timers: list[float], n_boot: int, seed: int) -> tuple[Claim, list]:
    cl = Claim("vs_no_walling", "Both controllers mix less than robots that do not wall at all (CRW).")
    cl.criteria = ("Mixing per replication = mean over steps 1-T. For every case, controller and timer: holds if "
                   "the paired bootstrap CI of mixing(CRW) - mixing(controller) is above 0. One condition per "
                   "controller: it holds in every case and timer.")
    rows = []
    for ctrl in ("sm", "rl"):
        results = []
        for case in cases:
            crw = data.find(GRID, "crw", case)
            for timer in timers:
                c = data.find(GRID, ctrl, case, timer)
                if crw is None or c is None:
                    results.append(None)
                    continue
                a, b = _paired(data, crw, c)
                ma, mb = a[:, 1:, 2].mean(axis=1), b[:, 1:, 2].mean(axis=1)
                d, lo, hi = paired_mean_ci(ma, mb, lambda x, y: x - y, n_boot, seed)
                rows.append({"controller": ctrl, "case": case, "timer_s": timer, "crw": 100 * ma.mean(),
                             "controller_mixing": 100 * mb.mean(), "diff": 100 * d, "lo": 100 * lo, "hi": 100 * hi,
                             "holds": bool(lo > 0)})
                results.append(bool(lo > 0))
        name = ctrl.upper()
        measured = [r for r in results if r is not None]
        if measured:
            cl.measured.append({"label": f"{name}: cases x timers with less mixing than CRW",
                                "value": float(sum(measured)), "lo": None, "hi": None,
                                "unit": f"of {len(measured)}"})
        if not measured:
            holds = None
        elif not all(measured):
            holds = False
        else:  # every measured comparison holds; unknown if some could not be measured
            holds = True if len(measured) == len(results) else None
        cl.conditions.append(Condition(f"{name} mixes less than CRW in every case and timer", holds))
    return cl, rows


def case_summary(data: Data, cases: list[int], n_boot: int, seed: int) -> list[dict[str, Any]]:
    """Per case, cell and summary step: mean and bootstrap CI (%) of coverage A, coverage B, mixing."""
    rows = []
    for case in cases:
        for c in sorted((c for c in data.cells if c.kind == GRID and c.case == case),
                        key=lambda c: (c.controller == "crw", c.controller, c.timer_s)):
            _, vals = data.values(c)
            t_last = vals.shape[1] - 1
            for t in sorted({s for s in SUMMARY_STEPS if s <= t_last} | ({t_last} if t_last < max(SUMMARY_STEPS)
                                                                          else set())):
                row: dict[str, Any] = {"case": case, "cell": c.id, "controller": c.controller,
                                       "timer_s": None if c.controller == "crw" else c.timer_s, "step": t}
                for k, name in enumerate(HULL):
                    m, lo, hi = bootstrap_mean_ci(vals[:, t, k], n_boot, seed, LEVEL)
                    row[name] = [100 * m, 100 * lo, 100 * hi]
                rows.append(row)
    return rows


def compute(out: Path, n_boot: int = 1000, seed: int = 0) -> dict[str, Any]:
    """Every number of the report, as a JSON-able dict."""
    out = Path(out)
    manifest, cells = load_manifest(out)
    data = Data(out, manifest, cells)
    if not data.cells:
        raise ExperimentError(f"{out} holds no completed cell yet")
    cfg = manifest["config"]
    tol, tail = float(cfg["metrics"]["settle_tol"]), float(cfg["metrics"]["settle_tail"])
    grid = [c for c in data.cells if c.kind == GRID]
    cases = sorted({c.case for c in grid})
    timers = sorted({float(c.timer_s) for c in grid if c.controller != "crw"})
    claims = [claim_settling(data, timers, tol, tail, n_boot, seed), claim_case3(data, timers, n_boot, seed)]
    summary = case_summary(data, cases, n_boot, seed)
    claims.append(claim_timer_case2(data, n_boot, seed))
    vs, vs_rows = claim_vs_crw(data, cases, timers, n_boot, seed)
    claims.append(vs)
    claims.append(claim_small_swarms(data, tail, n_boot, seed))
    # the paper's order of claims (MODEL.md)
    order = ["settling", "case3_mixing", "small_swarm_spike", "timer_case2", "vs_no_walling"]
    claims.sort(key=lambda c: order.index(c.id))
    plan_cells = [Cell(**c) for c in manifest["plan"]["cells"]]
    return {
        "generated": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "directory": str(out), "n_boot": n_boot, "boot_seed": seed, "level": LEVEL,
        "complete": bool(manifest.get("complete")),
        "cells_done": len(data.cells), "cells_planned": len(plan_cells),
        "claims": [c.to_dict() for c in claims], "summary": summary, "vs_crw": vs_rows,
        "timing": manifest.get("wall_time_by_kind_controller_s", {}),
        "parts": manifest.get("parts", {}),
        "runs": [{k: r.get(k) for k in ("started", "git_commit", "executor", "cpus", "load_avg_at_start",
                                        "wall_time_s", "cpu_time_s", "cpu_utilisation")}
                 for r in manifest.get("runs", [])],
        "missing": [c.id for c in plan_cells if c.id not in {x.id for x in data.cells}],
    }


# -- rendering -------------------------------------------------------------------------------------

def fmt_ci(v: list[float] | tuple[float, float, float], digits: int = 1) -> str:
    m, lo, hi = v
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def fmt_measure(m: dict[str, Any]) -> str:
    if m["lo"] is None:
        return f"{m['value']:g} {m['unit']}"
    d = 0 if m["unit"] == "steps" else 1
    note = f" ({m['note']})" if m.get("note") else ""
    return f"{m['value']:.{d}f} [{m['lo']:.{d}f}, {m['hi']:.{d}f}] {m['unit']}{note}"


def _mark(h: bool | None) -> str:
    return "yes" if h is True else "no" if h is False else "n/a"


def render_markdown(rep: dict[str, Any], manifest: dict[str, Any], figures: list[str]) -> str:
    cfg = manifest["config"]
    w, s = cfg["world"], cfg["sensing"]
    plan = [Cell(**c) for c in manifest["plan"]["cells"]]
    grid = [c for c in plan if c.kind == GRID]
    sweep = [c for c in plan if c.kind == SWEEP]
    run = manifest["runs"][-1] if manifest.get("runs") else {}
    L: list[str] = ["# Reproduction of Kannapiran et al., \"Ant-inspired Walling Strategies for Scalable Swarm "
                    "Separation\" (SWARM 2025)", ""]
    status = "complete" if rep["complete"] else (f"INCOMPLETE: {rep['cells_done']} of {rep['cells_planned']} "
                                                 "cells done")
    commits = sorted({str(r.get("git_commit")) for r in manifest.get("runs", [])})
    L += [f"Generated {rep['generated']} from `{rep['directory']}` ({status}); last run at commit "
          f"`{run.get('git_commit')}`, swarmwall {run.get('versions', {}).get('swarmwall')}"
          + (f"; the results were written by {len(manifest['runs'])} runs at {len(commits)} commits "
             f"({', '.join(c[:12] for c in commits)})" if len(commits) > 1 else "") + ".", ""]
    counts = {v: sum(1 for c in rep["claims"] if c["verdict"] == v)
              for v in (REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_MEASURED)}
    L += [f"**Summary.** Of the paper's {len(rep['claims'])} quantitative claims, {counts[REPRODUCED]} reproduced, "
          f"{counts[PARTLY]} partly, {counts[NOT_REPRODUCED]} not reproduced and {counts[NOT_MEASURED]} not "
          "measured on this run (verdicts computed from the data by the rules below).", ""]
    for c in rep["claims"]:
        if c["verdict"] in (PARTLY, NOT_REPRODUCED):
            failed = [x["text"] for x in c["conditions"] if x["holds"] is False]
            if failed:
                L.append(f"- Where we disagree with the paper (\"{c['statement']}\"), the data do not show: "
                         + "; ".join(failed) + ".")
    L += ["", "## Setup", ""]
    reps = sorted({c.reps for c in grid})
    steps = sorted({c.steps for c in plan})
    L += [f"- Grid: cases {', '.join(str(c) for c in sorted({c.case for c in grid}))} x controllers "
          f"{', '.join(sorted({c.controller for c in grid}))} x timers "
          f"{', '.join(f'{t:g} s' for t in sorted({c.timer_s for c in grid if c.controller != 'crw'}))} "
          f"({len(grid)} cells), {'/'.join(map(str, reps))} replications of {'/'.join(map(str, steps))} steps, "
          f"{w['robots_a']} + {w['robots_b']} robots; `crw` is the no-walling baseline.",
          (f"- Sweep (case 1): robots per swarm {', '.join(map(str, sorted({c.robots_a for c in sweep})))} "
           f"for A and B, {sweep[0].reps} runs each, controllers "
           f"{', '.join(sorted({c.controller for c in sweep}))}, timer {sweep[0].timer_s:g} s ({len(sweep)} cells)."
           if sweep else "- Sweep: not run."),
          f"- Master seed {manifest['seed']}; replication r has the same initial layout in every cell of a case "
          "(paired comparisons).",
          f"- World: {w['arena']:g} m square arena, dt {w['dt']:g} s, speed {w['speed']:g} m/s, body radius "
          f"{w['radius']:g} m, CRW sigma {w['crw_sigma']:g} rad/step.",
          f"- Sensing: K = {s['k']} nearest within {s['uwb_range']:g} m, sigma_d {s['sigma_d']:g} m, sigma_AoA "
          f"{s['sigma_aoa_deg']:g} deg, packet loss {s['p_loss']:g}, encounter {s['r_enc']:g} m, SafeDist "
          f"{s['safe_dist']:g} m (MODEL.md; the values the paper does not give are ours).",
          f"- Statistics: 95% percentile bootstrap over replications ({rep['n_boot']} resamples, seed "
          f"{rep['boot_seed']}); values in % unless noted."]
    pol = manifest.get("policy")
    if pol:
        info = pol.get("info") or {}
        L.append(f"- RL policy: {pol['source']} (behavioural fingerprint `{pol['fingerprint']}`"
                 + (f", file sha256 `{info['sha256'][:16]}`" if info.get("sha256") else "") + ").")
    if rep["missing"]:
        L.append(f"- Not (yet) simulated: {len(rep['missing'])} cells, e.g. {', '.join(rep['missing'][:3])}.")
    L += ["", "## Claims", "", "| # | the paper says | we measure (95% CI) | verdict |", "|---|---|---|---|"]
    for i, c in enumerate(rep["claims"], 1):
        meas = "<br>".join(f"{m['label']}: {fmt_measure(m)}" for m in c["measured"]) or "not measured"
        L.append(f"| {i} | {c['statement']} | {meas} | **{c['verdict']}** |")
    L += ["", "### How each verdict is decided", ""]
    for i, c in enumerate(rep["claims"], 1):
        conds = "; ".join(f"{x['text']}: {_mark(x['holds'])}" for x in c["conditions"])
        L.append(f"{i}. {c['criteria']} Conditions: {conds}.")
    L += ["", "Verdict rule: *reproduced* = every condition holds; *partly* = some hold (or all measured ones "
          "hold but some could not be measured); *not reproduced* = none holds; *not measured* = no "
          "condition could be evaluated.", ""]
    L += calibration_lines([c["id"] for c in rep["claims"]])
    if rep["vs_crw"]:
        L += ["### Mixing against the no-walling baseline (mean over the run, %)", "",
              "| controller | case | timer | CRW | controller | CRW - controller [95% CI] | holds |",
              "|---|---|---|---|---|---|---|"]
        for r in rep["vs_crw"]:
            L.append(f"| {r['controller'].upper()} | {r['case']} | {r['timer_s']:g} s | {r['crw']:.1f} | "
                     f"{r['controller_mixing']:.1f} | {r['diff']:.1f} [{r['lo']:.1f}, {r['hi']:.1f}] | "
                     f"{_mark(r['holds'])} |")
        L.append("")
    L += ["## Per-case summary", "", "Mean over replications [95% bootstrap CI], in %.", ""]
    for case in sorted({r["case"] for r in rep["summary"]}):
        L += [f"### Case {case}", "", "| controller | timer | step | coverage A | coverage B | mixing |",
              "|---|---|---|---|---|---|"]
        for r in (r for r in rep["summary"] if r["case"] == case):
            timer = "-" if r["timer_s"] is None else f"{r['timer_s']:g} s"
            L.append(f"| {r['controller'].upper()} | {timer} | {r['step']} | {fmt_ci(r['coverage_a'])} | "
                     f"{fmt_ci(r['coverage_b'])} | {fmt_ci(r['mixing'])} |")
        L.append("")
    L += seed_study_lines()
    if rep["timing"]:
        L += _timing_lines(rep)
    if figures:
        L += ["## Figures", ""]
        for f in figures:
            L += [f"![{Path(f).stem}]({f})", ""]
    return "\n".join(L) + "\n"


def _study(key: str, v: float) -> str:
    """A study number as its table shows it: settling times in steps, the rest in %."""
    return f"{v:.0f}" if key.startswith("settling") else f"{100.0 * v:.1f}"


def seed_study_lines(path: Path | None = None) -> list[str]:
    """The section "RL across training seeds": the seed and reward study's evaluation table
    (docs/rl-study.md), from the summary its driver ships in swarmwall/policies/seed_study.json
    (``path`` overrides it); nothing when there is none. The report's own RL cells are one policy;
    this says how far one policy speaks for its training config."""
    if path is None:
        path = Path(str(resources.files("swarmwall") / "policies" / "seed_study.json"))
    if not path.is_file():
        return []
    st = json.loads(path.read_text())
    cols = dict(st["columns"])  # key -> label, in the study's column order
    pr = st["protocol"]
    L = ["## RL across training seeds", "",
         f"From the seed and reward study ({st['document']}; `{st['command']}`), not from this run: every "
         f"variant's seeds on replications {pr['rep_ids'][0]}-{pr['rep_ids'][-1]} of world seed {pr['world_seed']}, "
         f"cases {', '.join(map(str, pr['cases']))}, {pr['steps']} steps, timer {pr['timer_s']:g} s, precision "
         f"{pr['precision']}. Interquartile mean over seeds x cases [stratified bootstrap 95% CI]; P = the "
         f"probability that RL improves on the SM. Selected by the study's validation rule: "
         f"`{st['selected']}`.", "",
         "| variant | seeds | steps | " + " | ".join(cols.values()) + " |",
         "|" + "---|" * (3 + len(cols))]
    for name, row in st["variants"].items():
        cells = []
        for key in cols:
            a = row["aggregates"][key]
            lo, hi = a["iqm_ci"]
            cells.append(f"{_study(key, a['iqm'])} [{_study(key, lo)}, {_study(key, hi)}], "
                         f"P {a['probability_of_improvement']:.2f}")
        L.append(f"| {name} | {len(row['seeds'])} | {row['steps']:,} | " + " | ".join(cells) + " |")
    sm = next(iter(st["variants"].values()))["aggregates"]
    L += ["", "SM on the same replications: " + ", ".join(
        f"{label} {_study(key, sm[key]['sm'])}" for key, label in cols.items() if sm[key].get("sm") is not None)
        + ".", ""]
    return L


# The calibration summary (docs/calibration.md) the report reads when the repository has one.
CALIBRATION_SUMMARY = Path("docs") / "results" / "paper-calibrated" / "summary.json"


def _repo_root() -> Path:
    """The checkout this package runs from (src/swarmwall/experiments/report.py -> the repository)."""
    return Path(__file__).resolve().parents[3]


def calibration_lines(claim_ids: list[str], path: Path | None = None) -> list[str]:
    """The section "Beyond this world": per claim, in the report's order, one line on what the
    calibrated world and the 300-step bound show, from the summary written by
    ``python -m swarmwall.experiments.readings --summary`` (``path`` overrides the repository's
    CALIBRATION_SUMMARY); nothing when there is none (an installed package, a checkout without it)."""
    path = _repo_root() / CALIBRATION_SUMMARY if path is None else Path(path)
    try:
        st = json.loads(path.read_text())
        lines = st["lines"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    if not isinstance(lines, dict):
        return []
    L = ["### Beyond this world: the calibrated world and the 300-step bound", "",
         f"From {st.get('document', 'docs/calibration.md')} and {st.get('readings', 'docs/calibration-readings.md')} "
         "(`python -m swarmwall.experiments.readings ... --summary`), not from this run; numbered as the claims "
         "above.", ""]
    for i, cid in enumerate(claim_ids, 1):
        if isinstance(lines.get(cid), str):
            L.append(f"{i}. {lines[cid]}")
    return L + [""]


def rerender(dest: Path) -> Path:
    """Render ``report.md`` and ``report.html`` of a publication (or a run directory) again from its
    own ``report.json`` and ``manifest.json``: every number as computed when the report was written,
    the sections that read shipped summaries (the seed study, the calibration) as they are now.
    Needs no Parquet file; ``report.json`` is not touched."""
    dest = Path(dest)
    try:
        rep = json.loads((dest / "report.json").read_text())
    except (OSError, ValueError) as err:
        raise ExperimentError(f"cannot read {dest / 'report.json'} ({err})") from None
    manifest = read_manifest(dest)
    if manifest is None:
        raise ExperimentError(f"{dest} holds no manifest.json (not a report directory)")
    md = render_markdown(rep, manifest, _figures(dest))
    atomic_write_bytes(dest / "report.md", md.encode())
    atomic_write_bytes(dest / "report.html", render_html(md, dest).encode())
    return dest / "report.md"


def _timing_lines(rep: dict[str, Any]) -> list[str]:
    """Wall time, CPU time and CPU utilisation (CPU time / wall time) per part and per run."""
    parts = rep.get("parts") or {}

    def num(v: float | None, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    L = ["## Where the time went", "", "Sums over each part's chunks; CPU utilisation = CPU time / wall time of "
         "the simulating process (all threads), so its ceiling is the number of cores.", "",
         "| part | cells | wall time (s) | CPU time (s) | CPU utilisation |", "|---|---|---|---|---|"]
    for k, wall in sorted(rep["timing"].items()):
        p = parts.get(k, {})
        L.append(f"| {k} | {p.get('cells', '-')} | {wall:.1f} | {num(p.get('cpu_time_s'), '.1f')} | "
                 f"{num(p.get('cpu_utilisation'), '.2f')} |")
    runs = [r for r in rep.get("runs", []) if r.get("wall_time_s") is not None]
    if runs:
        L += ["", "| run started | commit | cores | load at start | wall time (s) | CPU time (s) | CPU utilisation |",
              "|---|---|---|---|---|---|---|"]
        for r in runs:
            load = "-" if not r.get("load_avg_at_start") else "/".join(f"{x:g}" for x in r["load_avg_at_start"])
            L.append(f"| {r['started']} | `{str(r.get('git_commit'))[:12]}` | {r.get('cpus')} | {load} | "
                     f"{r['wall_time_s']:.1f} | {num(r.get('cpu_time_s'), '.1f')} | "
                     f"{num(r.get('cpu_utilisation'), '.2f')} |")
        L.append("")
        L.append("A run's times cover its whole simulation phase, kernel compilation included; figures and the "
                 "report are not in them.")
    L.append("")
    return L


def render_html(markdown: str, out: Path) -> str:
    """A self-contained page: the markdown rendered, every figure embedded as base64 PNG."""
    from markdown_it import MarkdownIt

    body = MarkdownIt("commonmark", {"html": False}).enable("table").render(markdown)

    def embed(m: re.Match) -> str:
        p = out / m.group(1)
        try:
            data = base64.b64encode(p.read_bytes()).decode()
        except OSError:
            return m.group(0)
        return f'src="data:image/png;base64,{data}"'

    body = re.sub(r'src="(figures/[^"]+\.png)"', embed, body)
    style = ("body{font-family:system-ui,sans-serif;max-width:64em;margin:2em auto;padding:0 1em;line-height:1.45}"
             "table{border-collapse:collapse;margin:1em 0;font-size:0.9em}"
             "td,th{border:1px solid #ccc;padding:0.25em 0.6em;vertical-align:top}"
             "th{background:#f3f3f3}img{max-width:100%;height:auto}code{background:#f3f3f3}")
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>swarmwall reproduction "
            f"report</title><style>{style}</style></head><body>\n{body}</body></html>\n")


def _figures(out: Path) -> list[str]:
    """The report's figures (relative paths), in the report's order."""
    order = ["panels_case", "snapshots", "baseline_mixing", "sweep_heatmaps"]
    return sorted((f"figures/{p.name}" for p in (out / "figures").glob("*.png")),
                  key=lambda f: ([i for i, o in enumerate(order) if Path(f).name.startswith(o)] or [9], f))


def write_report(out: Path, n_boot: int = 1000, seed: int = 0) -> Path:
    """Write ``report.json``, ``report.md`` and ``report.html`` into ``out``; return the .md path."""
    out = Path(out)
    rep = compute(out, n_boot, seed)
    manifest, _ = load_manifest(out)
    md = render_markdown(rep, manifest, _figures(out))
    write_json(out / "report.json", rep)
    atomic_write_bytes(out / "report.md", md.encode())
    atomic_write_bytes(out / "report.html", render_html(md, out).encode())
    return out / "report.md"


def main(argv: list[str] | None = None) -> int:
    """``python -m swarmwall.experiments.report rerender DIR``: :func:`rerender`."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m swarmwall.experiments.report",
                                 description="render report.md/.html of DIR again from its report.json and manifest")
    ap.add_argument("action", choices=("rerender",))
    ap.add_argument("dir", type=Path, help="a publication (docs/results/paper) or a reproduce directory")
    args = ap.parse_args(argv)
    try:
        print(rerender(args.dir))
    except ExperimentError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
