"""The paper's claims 1 and 2 read every way their words allow, from stored results
(docs/calibration-readings.md).

Claim 1, "the RL controller stabilizes in fewer than 250 steps, while the SM controller needs
400-500 steps to reach a comparable state" (case 1), leaves open *what* settles and *what* the
settled level is. Each reading is a settling step (``report.system_settling``: the latest settling
step of the replication-mean curves of a set of metrics, band +-``settle_tol`` around the mean of
the last ``settle_tail`` of the run, bootstrap CI over replications) of

- a set of metrics: the system (coverage A, coverage B and mixing: the report's reading), the
  coverage of both swarms (the RL study's), each of coverage A, coverage B, mixing alone, and the
  neighbour measure alone;
- a run length: the settled level is the mean of the last 10% of a 1,000-step run (steps
  901-1,000: the paper's figures stop at 1,000) or of a 5,000-step run (the report's). The first
  1,000 steps of a 5,000-step run *are* the 1,000-step run (a replication depends only on its seed
  and id), so both come from the same stored cells.

It holds when RL's CI lies below 250 and the SM's CI overlaps [400, 500] (the report's rule).

Claim 2, "within the first 300 steps, the RL controller's mixing ratio is 40-50% lower than the SM
controller's" (case 3), leaves open the statistic and the unit. Each reading is a paired bootstrap
CI over replications of

- the mixing's mean over steps 1-300 (the report's reading) or its value at step 300;
- a relative reduction, 1 - RL / SM (the report's), or a difference in percentage points, SM - RL;
- the paper's hull measure (``mixing``) or the neighbour measure: the cross-swarm share of each
  robot's 7 nearest, 1 - ``knn_same``, so a hull gain is not read as sorting.

It holds when the CI overlaps [40, 50] (% or points). Stored across-seed evaluations
(``swarmwall evaluate`` of a ``train --seeds`` directory, ``experiments.seed_eval``) add the
readings they hold (coverage settling of 1,000-step runs; the mean over steps 1-300, relative and
in points), as IQM over seeds with stratified bootstrap CIs (``experiments.aggregate``); the oracle
bound (``experiments.oracle``) is set beside claim 2.

``python -m swarmwall.experiments.readings --world NAME=DIR[,DIR] ... --out DIR`` writes
``readings.csv``, ``readings.json`` and ``readings.md``; with ``--summary``, the calibration summary
the claims report reads (``report.calibration_lines``). Nothing here simulates.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarmwall.errors import SwarmwallError
from swarmwall.experiments.aggregate import summarize
from swarmwall.experiments.analysis import complete_cells, find_cell, load_manifest
from swarmwall.experiments.plan import GRID, Cell
from swarmwall.experiments.report import ci_overlaps, paired_mean_ci, system_settling
from swarmwall.experiments.results import cell_array
from swarmwall.io import write_csv, write_json, write_text

MEASURES = ["coverage_a", "coverage_b", "mixing", "knn_same"]
# what settles: name -> (label, indices into MEASURES)
SETTLING_SETS: dict[str, tuple[str, tuple[int, ...]]] = {
    "system": ("the system (coverage A, B and mixing)", (0, 1, 2)),
    "coverage": ("coverage of both swarms", (0, 1)),
    "coverage_a": ("coverage A", (0,)),
    "coverage_b": ("coverage B", (1,)),
    "mixing": ("mixing (hull)", (2,)),
    "neighbour": ("same-swarm share of the 7 nearest", (3,)),
}
HORIZONS = (1000, 5000)
RL_BELOW = 250          # claim 1: RL stabilizes in fewer than 250 steps
SM_BAND = (400, 500)    # claim 1: the SM needs 400-500 steps
REDUCTION = (0.40, 0.50)  # claim 2: 40-50% lower
EARLY = 300             # claim 2: within the first 300 steps
CLAIM_IDS = ("settling", "case3_mixing", "small_swarm_spike", "timer_case2", "vs_no_walling")
BEGIN, END = "<!-- readings:begin -->", "<!-- readings:end -->"  # the tables
HOLD_BEGIN, HOLD_END = "<!-- readings:holding:begin -->", "<!-- readings:holding:end -->"  # which hold


class ReadingsError(SwarmwallError, ValueError):
    """Inputs the readings cannot use."""


@dataclass
class World:
    """The stored results of one world: reproduce directories (cells looked up in order)."""

    name: str
    dirs: list[Path]

    def __post_init__(self) -> None:
        self._manifests = {d: load_manifest(d) for d in self.dirs}  # verifies every stored file once

    def cell(self, controller: str, case: int, timer: float) -> tuple[Path, Cell] | None:
        for d, (manifest, cells) in self._manifests.items():
            c = find_cell(complete_cells(manifest, cells), GRID, controller, case, timer)
            if c is not None:
                return d, c
        return None

    def config(self, key: str) -> set[tuple]:
        return {tuple(sorted(m["config"][key].items())) for m, _ in self._manifests.values()}

    def metrics(self) -> tuple[float, float]:
        """(settle_tol, settle_tail) of the directories' config (all must agree)."""
        seen = {(float(m["config"]["metrics"]["settle_tol"]), float(m["config"]["metrics"]["settle_tail"]))
                for m, _ in self._manifests.values()}
        if len(seen) != 1:
            raise ReadingsError(f"world {self.name}: its directories use different settling bands {sorted(seen)}")
        return seen.pop()

    def speed(self) -> float:
        """The world's speed (m/s); its directories must agree on the world and the sensing."""
        if len(self.config("world")) != 1 or len(self.config("sensing")) != 1:
            raise ReadingsError(f"world {self.name}: its directories are of different worlds")
        return float(next(iter(self._manifests.values()))[0]["config"]["world"]["speed"])


def paired_values(world: World, controller_a: str, controller_b: str, case: int, timer: float
                  ) -> tuple[np.ndarray, np.ndarray] | None:
    """The two cells' (R, T + 1, 4) arrays of MEASURES on their common replications, or None."""
    got = [world.cell(c, case, timer) for c in (controller_a, controller_b)]
    if any(g is None for g in got):
        return None
    (da, ca), (db, cb) = got
    ra, va = cell_array(da, ca.id, MEASURES)
    rb, vb = cell_array(db, cb.id, MEASURES)
    common = np.intersect1d(ra, rb)
    t = min(va.shape[1], vb.shape[1])
    return va[np.searchsorted(ra, common), :t], vb[np.searchsorted(rb, common), :t]


def _ci(point: float, boots: np.ndarray) -> tuple[float, float, float]:
    lo, hi = np.quantile(boots, [0.025, 0.975])
    return float(point), float(lo), float(hi)


def settling_readings(sm: np.ndarray, rl: np.ndarray, tol: float, tail: float, n_boot: int = 1000,
                      seed: int = 0, horizons=HORIZONS) -> list[dict[str, Any]]:
    """Claim 1's readings of paired case-1 arrays ``sm``, ``rl`` (R, T + 1, 4 = MEASURES): one row per
    run length <= T and set of SETTLING_SETS, the SM's and RL's settling [CI] and whether it holds."""
    rows = []
    t_len = sm.shape[1] - 1
    for h in horizons:
        if h > t_len:
            continue
        for key, (label, idx) in SETTLING_SETS.items():
            row: dict[str, Any] = {"claim": 1, "reading": f"{key}@{h}", "what": label, "run_steps": h}
            for name, v in (("sm", sm), ("rl", rl)):
                point, boots = system_settling(v[:, :h + 1][:, :, list(idx)], tol, tail, n_boot, seed)
                row[name] = _ci(point, boots.astype(float))
            row["rl_holds"] = row["rl"][2] < RL_BELOW
            row["sm_holds"] = ci_overlaps(row["sm"][1], row["sm"][2], *SM_BAND)
            row["holds"] = bool(row["rl_holds"] and row["sm_holds"])
            rows.append(row)
    return rows


def _neighbour_mixing(v: np.ndarray) -> np.ndarray:
    """Cross-swarm share of the 7 nearest, (R, T + 1)."""
    return 1.0 - v[:, :, 3]


READINGS_2 = {  # name -> (label, relative?)
    "relative": ("relative reduction, 1 - RL / SM", True),
    "points": ("difference in points, SM - RL", False),
}


def reduction_readings(sm: np.ndarray, rl: np.ndarray, n_boot: int = 1000, seed: int = 0,
                       early: int = EARLY) -> list[dict[str, Any]]:
    """Claim 2's readings of paired case-3 arrays (R, T + 1, 4 = MEASURES), T >= ``early``: per
    measure (hull, neighbour), statistic (mean over 1..early, value at early) and form (relative,
    points), the SM's and RL's means, the reduction [paired bootstrap CI] and whether it holds."""
    if sm.shape[1] - 1 < early:
        raise ReadingsError(f"claim 2 needs runs of at least {early} steps, got {sm.shape[1] - 1}")
    rows = []
    for measure, series in (("hull", lambda v: v[:, :, 2]), ("neighbour", _neighbour_mixing)):
        a_all, b_all = series(sm), series(rl)
        for stat, pick in (("mean", lambda x: x[:, 1:early + 1].mean(axis=1)), ("at", lambda x: x[:, early])):
            a, b = pick(a_all), pick(b_all)
            for form, (label, relative) in READINGS_2.items():
                def fn(x, y, relative=relative):
                    return 1.0 - y / np.where(x > 0, x, np.nan) if relative else x - y
                red = paired_mean_ci(a, b, fn, n_boot, seed)
                rows.append({"claim": 2, "reading": f"{measure}:{stat}:{form}", "measure": measure,
                             "statistic": f"mean over steps 1-{early}" if stat == "mean" else f"at step {early}",
                             "what": label, "sm": float(a.mean()), "rl": float(b.mean()), "reduction": red,
                             "holds": ci_overlaps(red[1], red[2], *REDUCTION)})
    return rows


def world_readings(world: World, n_boot: int = 1000, seed: int = 0) -> dict[str, Any]:
    """Both claims' readings of one world, per walling timer found (0 s and 3 s)."""
    tol, tail = world.metrics()
    out: dict[str, Any] = {"world": world.name, "dirs": [str(d) for d in world.dirs], "settle_tol": tol,
                           "settle_tail": tail, "speed": world.speed(), "claim1": [], "claim2": []}
    for timer in (0.0, 3.0):
        c1 = paired_values(world, "sm", "rl", 1, timer)
        if c1 is not None:
            out["claim1"] += [{**r, "timer_s": timer, "reps": int(c1[0].shape[0])}
                              for r in settling_readings(*c1, tol, tail, n_boot, seed)]
        c3 = paired_values(world, "sm", "rl", 3, timer)
        if c3 is not None:
            out["claim2"] += [{**r, "timer_s": timer, "reps": int(c3[0].shape[0])}
                              for r in reduction_readings(*c3, n_boot, seed)]
    return out


def across_seeds(per_seed: list[dict[str, Any]], n_boot: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Every reading of ``world_readings`` of several worlds that differ only in the RL policy (one
    training seed each, the same replications): per reading and timer, RL's settling step or
    reduction as the IQM over seeds [stratified bootstrap 95% CI] (``aggregate.summarize``), the SM
    as in any one of them (the same cells). Holds by the same rules, on the IQM's CI."""
    if not per_seed:
        raise ReadingsError("no per-seed results to aggregate")
    out: dict[str, Any] = {"seeds": len(per_seed), "dirs": [d for w in per_seed for d in w["dirs"]],
                           "claim1": [], "claim2": []}
    for claim, key in (("claim1", "rl"), ("claim2", "reduction")):
        first = per_seed[0][claim]
        for i, row in enumerate(first):
            vals = []
            for w in per_seed:
                r = w[claim][i]
                if (r["reading"], r["timer_s"]) != (row["reading"], row["timer_s"]):
                    raise ReadingsError("the per-seed directories hold different cells")
                vals.append(r[key][0])
            summ = summarize(np.array(vals)[:, None], reps=n_boot, seed=seed)
            agg = {**row, key: (summ["iqm"], *summ["iqm_ci"]), "per_seed": vals}
            if claim == "claim1":
                agg["rl_holds"] = agg["rl"][2] < RL_BELOW
                agg["holds"] = bool(agg["rl_holds"] and row["sm_holds"])
            else:
                agg["rl"] = float(np.mean([w[claim][i]["rl"] for w in per_seed]))
                agg["holds"] = ci_overlaps(agg[key][1], agg[key][2], *REDUCTION)
            out[claim].append(agg)
    return out


def seed_readings(path: Path, n_boot: int = 2000) -> dict[str, Any]:
    """The readings an across-seed evaluation (``evaluate_seeds.json``) holds: claim 1 as the
    coverage settling of its runs, claim 2 as the mean over steps 1-300, relative and in points."""
    try:
        ev = json.loads(Path(path).read_text())
        pr, agg = ev["protocol"], ev["aggregates"]
        seeds = sorted(ev["seeds"], key=int)
        early = np.array([[ev["seeds"][s]["3"]["mixing_early"]] for s in seeds])
        sm_early = float(ev["sm"]["3"]["mixing_early"])
        settle = agg["settling_case1"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ReadingsError(f"{path} is not an across-seed evaluation ({err})") from None
    points = summarize(sm_early - early, reps=n_boot, seed=int(pr["world_seed"]))
    rel = agg["mixing_reduction_case3"]
    return {"source": str(path), "seeds": len(seeds), "protocol": pr, "claim1": {
        "reading": f"coverage@{pr['steps']}", "rl": [settle["iqm"], *settle["iqm_ci"]], "sm": settle["sm"],
        "rl_holds": bool(settle["iqm_ci"][1] < RL_BELOW), "sm_holds": bool(SM_BAND[0] <= settle["sm"] <= SM_BAND[1]),
        "holds": bool(settle["iqm_ci"][1] < RL_BELOW and SM_BAND[0] <= settle["sm"] <= SM_BAND[1])},
        "claim2": [
            {"reading": f"hull:mean:relative (steps 1-{pr['early_steps']})", "sm": sm_early,
             "rl": float(np.mean(early)), "reduction": [rel["iqm"], *rel["iqm_ci"]],
             "holds": ci_overlaps(*rel["iqm_ci"], *REDUCTION)},
            {"reading": f"hull:mean:points (steps 1-{pr['early_steps']})", "sm": sm_early,
             "rl": float(np.mean(early)), "reduction": [points["iqm"], *points["iqm_ci"]],
             "holds": ci_overlaps(*points["iqm_ci"], *REDUCTION)}]}


def oracle_rows(path: Path) -> list[dict[str, Any]]:
    """The oracle bound's rows (``oracle_bound.csv`` or ``.json`` of ``experiments.oracle``)."""
    path = Path(path)
    try:
        if path.suffix == ".json":
            rows = json.loads(path.read_text())["rows"]
        else:
            with path.open() as f:
                rows = [{k: (v if k == "who" else float(v)) for k, v in r.items() if v != ""}
                        for r in csv.DictReader(f)]
    except (OSError, ValueError, KeyError) as err:
        raise ReadingsError(f"cannot read the oracle bound {path} ({err})") from None
    return rows


# -- rendering -------------------------------------------------------------------------------------

def _pct(v: float) -> str:
    return f"{100 * v:.1f}"


def _ci_pct(v) -> str:
    return f"{100 * v[0]:.1f} [{100 * v[1]:.1f}, {100 * v[2]:.1f}]"


def _steps(v) -> str:
    return f"{v[0]:.0f} [{v[1]:.0f}, {v[2]:.0f}]"


def _yn(h) -> str:
    return "**yes**" if h else "no"


def _by_timer(rows: list[dict[str, Any]]) -> list[tuple[dict[str, Any] | None, dict[str, Any] | None]]:
    """(timer 0 s row, timer 3 s row) per reading, in the readings' order."""
    out = []
    for key in dict.fromkeys(r["reading"] for r in rows):
        rs = {r["timer_s"]: r for r in rows if r["reading"] == key}
        out.append((rs.get(0.0), rs.get(3.0)))
    return out


def _holds(r: dict[str, Any] | None, halves: bool) -> str:
    if r is None:
        return "-"
    if halves:
        return f"{_yn(r['holds'])} ({'yes' if r['rl_holds'] else 'no'}/{'yes' if r['sm_holds'] else 'no'})"
    return _yn(r["holds"])


def claim1_table(rows: list[dict[str, Any]], rl: str = "RL") -> list[str]:
    L = [f"| what settles | run | SM 0 s | {rl} 0 s | SM 3 s | {rl} 3 s | holds 0 s (RL/SM) | holds 3 s (RL/SM) |",
         "|---|---|---|---|---|---|---|---|"]
    for r0, r3 in _by_timer(rows):
        first = r0 or r3
        cells = []
        for r in (r0, r3):
            cells += [_steps(r["sm"]), _steps(r["rl"])] if r else ["-", "-"]
        L.append(f"| {first['what']} | {first['run_steps']:,} | " + " | ".join(cells)
                 + f" | {_holds(r0, True)} | {_holds(r3, True)} |")
    return L + [""]


def claim2_table(rows: list[dict[str, Any]], rl: str = "RL") -> list[str]:
    L = [f"| measure | statistic | reduction as | SM 0 s | {rl} 0 s | reduction 0 s | SM 3 s | {rl} 3 s | "
         "reduction 3 s | holds 0 s / 3 s |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r0, r3 in _by_timer(rows):
        first = r0 or r3
        cells = []
        for r in (r0, r3):
            cells += [_pct(r["sm"]), _pct(r["rl"]), _ci_pct(r["reduction"])] if r else ["-"] * 3
        L.append(f"| {first['measure']} | {first['statistic']} | {first['what']} | " + " | ".join(cells)
                 + f" | {_holds(r0, False)} / {_holds(r3, False)} |")
    return L + [""]


def markdown(res: dict[str, Any]) -> str:
    """The tables of every world (claim 1, claim 2, across seeds, the bound) and which readings hold."""
    L: list[str] = []
    for w in res["worlds"]:
        name = w["world"]
        L += [f"### {name} world", "", f"Settling band +-{100 * w['settle_tol']:g} points around the mean of the last "
              f"{w['settle_tail']:.0%} of the run; speed {w['speed']:g} m/s. Holds (claim 1) = RL's CI below "
              f"{RL_BELOW} and the SM's CI overlapping {SM_BAND[0]}-{SM_BAND[1]} (each half in brackets); holds "
              "(claim 2) = the reduction's CI overlapping 40-50 (% or points). Neighbour measure: the "
              "cross-swarm share of each robot's 7 nearest (1 - `knn_same`).", ""]
        if not w["dirs"]:
            L += ["**One policy**: this world's report cells are not part of these readings (not run when they "
                  "were computed); its RL readings are across training seeds only.", ""]
        if w["claim1"]:
            L += [f"**Claim 1, one policy** (the report's cells, {w['claim1'][0]['reps']} replications; "
                  f"{', '.join(f'`{d}`' for d in w['dirs'])}): settling step [95% CI].", ""]
            L += claim1_table(w["claim1"])
        if w["claim2"]:
            L += [f"**Claim 2, one policy** ({w['claim2'][0]['reps']} replications): mixing of the SM and RL (%), "
                  "RL's reduction [paired 95% CI].", ""]
            L += claim2_table(w["claim2"])
        for g in w.get("across", []):
            reps = (g["claim1"] or g["claim2"])[0]["reps"]
            L += [f"**Across {g['seeds']} training seeds: {g['label']}** ({reps} replications, one directory per "
                  f"seed: `{g['dirs'][0]}` ...). RL = IQM over seeds [stratified bootstrap 95% CI]; SM as in each "
                  "(the same cells).", ""]
            L += claim1_table(g["claim1"], "RL IQM") + claim2_table(g["claim2"], "RL mean")
        for s in w.get("seeds", []):
            pr = s["protocol"]
            L += [f"Stored across-seed evaluation `{s['source']}` ({s['seeds']} seed{'s' if s['seeds'] > 1 else ''}, "
                  f"replications {pr['rep_ids'][0]}-{pr['rep_ids'][-1]}, {pr['steps']:,} steps, timer "
                  f"{pr['timer_s']:g} s; IQM [stratified 95% CI]):", "",
                  f"- claim 1, coverage of both swarms settling in a {pr['steps']:,}-step run: RL "
                  f"{_steps(s['claim1']['rl'])}, SM {s['claim1']['sm']:.0f}; holds: "
                  f"{_holds(s['claim1'], True)}"]
            for r in s["claim2"]:
                L.append(f"- claim 2, {r['reading']}: SM {_pct(r['sm'])}%, RL {_pct(r['rl'])}% (mean over seeds), "
                         f"reduction {_ci_pct(r['reduction'])}; holds: {_yn(r['holds'])}")
            L.append("")
        if w.get("oracle"):
            L += ["The 300-step bound at this speed (case 3, `experiments.oracle`, replications 0-19): reduction "
                  "against the SM, hull measure; the same-swarm share of the 7 nearest at step 300.", "",
                  "| who | reduction at step 300 % | reduction of the mean over 1-300 % | "
                  "same-swarm share of 7 nearest at 300 % |", "|---|---|---|---|"]
            for r in w["oracle"]:
                L.append(f"| {r['who']} | {_pct(r['reduction_at_end'])} | {_pct(r['reduction_mean'])} | "
                         f"{_pct(r['knn_same_at_end'])} |")
            L.append("")
        held = w["holding"]
        L += [f"**Readings that hold in the {name} world:** claim 1: {held_text(held['claim1'])}; "
              f"claim 2: {held_text(held['claim2'])}.", ""]
    return "\n".join(L)


def holding(w: dict[str, Any]) -> dict[str, list[dict[str, Any]]]:
    """The readings of each claim that hold: {reading, source, timer_s} each."""
    out: dict[str, list[dict[str, Any]]] = {"claim1": [], "claim2": [], "claim1_sm": [], "claim1_rl": []}
    for half in ("sm", "rl"):  # claim 1's halves: where the SM's 400-500 and RL's < 250 hold on their own
        out[f"claim1_{half}"] += [{"reading": r["reading"], "source": "one policy", "timer_s": r["timer_s"]}
                                  for r in w["claim1"] if r[f"{half}_holds"]]
        for g in w.get("across", []):
            out[f"claim1_{half}"] += [{"reading": r["reading"], "source": f"{g['label']}, {g['seeds']} seeds",
                                       "timer_s": r["timer_s"]} for r in g["claim1"] if r[f"{half}_holds"]]
    for claim in ("claim1", "claim2"):
        out[claim] += [{"reading": r["reading"], "source": "one policy", "timer_s": r["timer_s"]}
                       for r in w[claim] if r["holds"]]
        for g in w.get("across", []):
            out[claim] += [{"reading": r["reading"], "source": f"{g['label']}, {g['seeds']} seeds",
                            "timer_s": r["timer_s"]} for r in g[claim] if r["holds"]]
        for s in w.get("seeds", []):
            rs = [s["claim1"]] if claim == "claim1" else s["claim2"]
            out[claim] += [{"reading": r["reading"], "source": s["source"], "timer_s": s["protocol"]["timer_s"]}
                           for r in rs if r["holds"]]
    return out


def held_text(held: list[dict[str, Any]]) -> str:
    """'none', or per source the readings that hold with their timers: 'one policy: mixing@1000 (0/3 s)'."""
    if not held:
        return "none"
    by: dict[str, dict[str, list[str]]] = {}
    for h in held:
        by.setdefault(h["source"], {}).setdefault(h["reading"], []).append(f"{h['timer_s']:g}")
    return "; ".join(f"{src}: " + ", ".join(f"{k} ({'/'.join(t)} s)" for k, t in v.items()) for src, v in by.items())


def holding_table(res: dict[str, Any]) -> str:
    """Which readings hold, per claim and world (the short form for docs/calibration.md)."""
    worlds = res["worlds"]
    L = ["| claim 1 or 2 holds under | " + " | ".join(f"{w['world']} world" for w in worlds) + " |",
         "|---|" + "---|" * len(worlds)]
    for claim, label in (("claim1", "claim 1 (settling)"), ("claim1_rl", "claim 1, RL's half alone (< 250 steps)"),
                         ("claim1_sm", "claim 1, the SM's half alone (400-500 steps)"),
                         ("claim2", "claim 2 (case-3 reduction)")):
        L.append(f"| {label} | " + " | ".join(held_text(w["holding"][claim]) for w in worlds) + " |")
    n1 = {w["world"]: len(w["claim1"]) + sum(len(g["claim1"]) for g in w.get("across", [])) for w in worlds}
    n2 = {w["world"]: len(w["claim2"]) + sum(len(g["claim2"]) for g in w.get("across", [])) for w in worlds}
    L.append("| readings computed (claim 1 / claim 2, every source and timer) | "
             + " | ".join(f"{n1[w['world']]} / {n2[w['world']]}" for w in worlds) + " |")
    return "\n".join(L) + "\n"


def _splice(text: str, begin: str, end: str, body: str) -> str:
    return text[:text.index(begin)] + f"{begin}\n{body}{end}" + text[text.index(end) + len(end):]


def _csv_row(world: str, claim: int, r: dict[str, Any], source: str, timer: float, reps: int) -> dict[str, Any]:
    def num(v, k):
        return "" if v is None or k >= len(v) else round(float(v[k]), 6)

    sm = r["sm"] if isinstance(r["sm"], (list, tuple)) else [r["sm"]]
    rl = r["rl"] if isinstance(r["rl"], (list, tuple)) else [r["rl"]]
    red = r.get("reduction")
    return {"world": world, "claim": claim, "reading": r["reading"], "timer_s": timer, "reps": reps,
            "source": source, "sm": num(sm, 0), "sm_lo": num(sm, 1), "sm_hi": num(sm, 2), "rl": num(rl, 0),
            "rl_lo": num(rl, 1), "rl_hi": num(rl, 2), "reduction": num(red, 0), "reduction_lo": num(red, 1),
            "reduction_hi": num(red, 2), "holds": int(r["holds"])}


def csv_rows(res: dict[str, Any]) -> list[dict[str, Any]]:
    """One long-format row per (world, source, reading, timer): fractions and steps as computed
    (RL across seeds: its IQM and CI)."""
    rows = []
    for w in res["worlds"]:
        name = w["world"]
        for claim in (1, 2):
            rows += [_csv_row(name, claim, r, "one policy", r["timer_s"], r["reps"]) for r in w[f"claim{claim}"]]
            for g in w.get("across", []):
                rows += [_csv_row(name, claim, r, f"{g['label']}, {g['seeds']} seeds", r["timer_s"], r["reps"])
                         for r in g[f"claim{claim}"]]
            for s in w.get("seeds", []):
                t, n = s["protocol"]["timer_s"], len(s["protocol"]["rep_ids"])
                rs = [s["claim1"]] if claim == 1 else s["claim2"]
                rows += [_csv_row(name, claim, r, s["source"], t, n) for r in rs]
    return rows


# -- the summary the claims report reads -------------------------------------------------------------

def _claim(report: dict[str, Any], cid: str) -> dict[str, Any] | None:
    return next((c for c in report.get("claims", []) if c.get("id") == cid), None)


def _verdict(report: dict[str, Any] | None, cid: str) -> str:
    c = _claim(report, cid) if report else None
    return c["verdict"] if c else "not measured"


def _failed(report: dict[str, Any] | None, cid: str) -> list[str]:
    c = _claim(report, cid) if report else None
    return [x["text"] for x in c["conditions"] if x["holds"] is False] if c else []


def _status(report: dict[str, Any] | None, cid: str) -> str:
    """'**verdict**' and, from the report's conditions, which fail and how many could not be measured."""
    c = _claim(report, cid) if report else None
    text = f"**{_verdict(report, cid)}**"
    failed = _failed(report, cid)
    unmeasured = [x["text"] for x in (c or {}).get("conditions", []) if x["holds"] is None]
    if failed:
        text += f" (not shown there: {'; '.join(failed)})"
    if unmeasured:
        text += f" ({len(unmeasured)} of its conditions not measured there, e.g. {unmeasured[0]})"
    return text


def _bound(rows: list[dict[str, Any]], speed: float) -> dict[str, dict[str, Any]]:
    return {r["who"]: r for r in rows if math.isclose(float(r["speed_m_s"]), speed)}


def _measure(report: dict[str, Any] | None, cid: str, label: str) -> str | None:
    c = _claim(report, cid) if report else None
    m = next((m for m in (c or {}).get("measured", []) if m.get("label") == label), None)
    if m is None:
        return None
    d = 0 if m["unit"] == "steps" else 1
    return f"{m['value']:.{d}f} [{m['lo']:.{d}f}, {m['hi']:.{d}f}]"


def _across(w: dict[str, Any], claim: str, reading: str, timer: float = 3.0) -> list[tuple[str, dict[str, Any]]]:
    return [(f"{g['label']}, {g['seeds']} seeds", r) for g in w.get("across", []) for r in g[claim]
            if r["reading"] == reading and r["timer_s"] == timer]


def summary(res: dict[str, Any], reports: dict[str, dict[str, Any]], default: str = "default",
            calibrated: str = "calibrated") -> dict[str, Any]:
    """The calibration summary for the claims report: per claim one line on what the calibrated world
    and the 300-step bound show, every number from ``res`` (the readings of both worlds, with their
    across-seed results and the bound) and the worlds' report.json ``reports``."""
    worlds = {w["world"]: w for w in res["worlds"]}
    if default not in worlds or calibrated not in worlds:
        raise ReadingsError(f"the summary needs the worlds {default!r} and {calibrated!r}")
    d, c = worlds[default], worlds[calibrated]
    rd, rc = reports.get(default), reports.get(calibrated)
    lines: dict[str, str] = {}
    every = "read every way its words allow (docs/calibration-readings.md)"

    parts = [f"{who} {v}" for who, v in (
        ("SM", " / ".join(x for x in (_measure(rc, "settling", f"SM settling, timer {t} s") for t in (0, 3)) if x)),
        ("RL", " / ".join(x for x in (_measure(rc, "settling", f"RL settling, timer {t} s") for t in (0, 3)) if x)))
             if v]
    seeds = [f"{src}: RL {_steps(r['rl'])} against the SM's {r['sm'][0]:.0f} (1,000-step runs, 3 s)"
             for src, r in _across(c, "claim1", "system@1000")]
    lines["settling"] = (
        f"Calibrated world (docs/results/paper-calibrated/report.md): {_status(rc, 'settling')}"
        + (f" (settling steps, timers 0 / 3 s: {'; '.join(parts)})" if parts else "")
        + (f"; across training seeds, {'; '.join(seeds)}" if seeds else "")
        + f". The claim, {every}, holds in the default world under: {held_text(d['holding']['claim1'])}; in the "
        f"calibrated world under: {held_text(c['holding']['claim1'])}.")
    bd = _bound(d.get("oracle", []), d["speed"])
    bc = _bound(c.get("oracle", []), c["speed"])
    red = [x for x in (_measure(rc, "case3_mixing", f"mixing reduction RL vs SM, steps 1-{EARLY}, timer {t} s")
                       for t in (0, 3)) if x]
    seeds = [f"{src}: {_ci_pct(r['reduction'])}%" for src, r in _across(c, "claim2", "hull:mean:relative")]
    b2 = ""
    if "oracle" in bd and "oracle" in bc:
        reach = min(bd["oracle"]["reduction_mean"], bc["oracle"]["reduction_mean"]) >= REDUCTION[0]
        b2 = (f" The 300-step bound (an oracle with global knowledge, `experiments.oracle`) removes "
              f"{_pct(bd['oracle']['reduction_mean'])}% of the SM's mean mixing over steps 1-{EARLY} in the default "
              f"world and {_pct(bc['oracle']['reduction_mean'])}% in the calibrated one "
              f"({_pct(bd['oracle']['reduction_at_end'])}% and {_pct(bc['oracle']['reduction_at_end'])}% at step "
              f"{EARLY})"
              + (f"; the differential-potential baseline {_pct(bd['potential']['reduction_mean'])}% and "
                 f"{_pct(bc['potential']['reduction_mean'])}%" if "potential" in bd and "potential" in bc else "")
              + ": 40-50% is physically "
              + ("reachable in both worlds." if reach else "out of reach in at least one world."))
    lines["case3_mixing"] = (
        f"Calibrated world (its report): {_status(rc, 'case3_mixing')}"
        + (f" (RL's reduction of the SM's mean mixing over steps 1-{EARLY}, timers 0 / 3 s: {' / '.join(red)}%)"
           if red else "")
        + (f"; across training seeds (3 s), {'; '.join(seeds)}" if seeds else "") + "." + b2
        + f" The claim, {every}, holds in the default world under: {held_text(d['holding']['claim2'])}; in the "
        f"calibrated world under: {held_text(c['holding']['claim2'])}.")
    for cid in CLAIM_IDS[2:]:
        lines[cid] = (f"Calibrated world (its report): {_status(rc, cid)}; default world: {_verdict(rd, cid)}. "
                      "The 300-step bound does not bear on this claim.")
    return {"document": "docs/calibration.md", "readings": "docs/calibration-readings.md",
            "command": res.get("command", ""),
            "worlds": {k: {"dirs": w["dirs"], "speed": w["speed"], "holding": w["holding"]} for k, w in worlds.items()},
            "verdicts": {k: {cid: _verdict(r, cid) for cid in CLAIM_IDS} for k, r in reports.items()},
            "lines": lines}


# -- command line ---------------------------------------------------------------------------------

def _pairs(items: list[str], what: str) -> dict[str, str]:
    out = {}
    for it in items:
        name, sep, value = it.partition("=")
        if not sep or not name or not value:
            raise ReadingsError(f"--{what} {it!r}: expected NAME=VALUE")
        out[name] = value
    return out


def run(args: argparse.Namespace) -> dict[str, Any]:
    worlds = _pairs(args.world, "world")
    if not worlds:
        raise ReadingsError("name at least one --world NAME=DIR[,DIR]")
    seeds, oracles = _pairs(args.seeds, "seeds"), _pairs(args.oracle, "oracle")
    across: dict[str, list[str]] = {}
    for it in args.across:
        name, _, value = it.partition("=")
        across.setdefault(name, []).append(value)
    reports = {}
    for name, p in _pairs(args.report, "report").items():
        try:
            reports[name] = json.loads(Path(p).read_text())
        except (OSError, ValueError) as err:
            raise ReadingsError(f"cannot read the report {p} ({err})") from None
    for extra in (seeds, oracles, reports, across):
        unknown = set(extra) - set(worlds)
        if unknown:
            raise ReadingsError(f"no --world named {sorted(unknown)[0]!r}")
    res: dict[str, Any] = {"command": "python -m swarmwall.experiments.readings " + " ".join(args.argv),
                           "worlds": []}
    for name, dirs in worlds.items():
        groups = []
        for item in across.get(name, []):
            label, sep, dirs_ = item.partition(":")
            if not sep or not dirs_:
                raise ReadingsError(f"--across {name}={item!r}: expected NAME=LABEL:DIR,DIR,...")
            per = [world_readings(World(f"{name}/{d}", [Path(d)]), args.n_boot) for d in dirs_.split(",")]
            groups.append((per[0], {"label": label, **across_seeds(per)}))
        if dirs == "-":  # no report cells of this world (yet): its setting from its across-seed directories
            if not groups:
                raise ReadingsError(f"--world {name}=-: a world without report cells needs an --across")
            first = groups[0][0]
            w = {"world": name, "dirs": [], "claim1": [], "claim2": [],
                 **{k: first[k] for k in ("settle_tol", "settle_tail", "speed")}}
        else:
            w = world_readings(World(name, [Path(d) for d in dirs.split(",")]), args.n_boot)
        if groups:
            w["across"] = [g for _, g in groups]
        if name in seeds:
            w["seeds"] = [seed_readings(Path(p)) for p in seeds[name].split(",")]
        if name in oracles:  # the rows at the world's own speed
            w["oracle"] = [r for r in oracle_rows(Path(oracles[name]))
                           if math.isclose(float(r["speed_m_s"]), w["speed"])]
        w["holding"] = holding(w)
        res["worlds"].append(w)
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "readings.json", res)
    write_csv(args.out / "readings.csv", csv_rows(res))
    md = markdown(res)
    write_text(args.out / "readings.md", md)
    for doc in args.doc:
        text = doc.read_text()
        pairs = [(b, e, body) for b, e, body in ((BEGIN, END, md), (HOLD_BEGIN, HOLD_END, holding_table(res)))
                 if b in text and e in text]
        if not pairs:
            raise ReadingsError(f"{doc} has neither {BEGIN} ... {END} nor {HOLD_BEGIN} ... {HOLD_END} markers")
        for b, e, body in pairs:
            text = _splice(text, b, e, body)
        write_text(doc, text)
    if args.summary is not None:
        write_json(args.summary, summary(res, reports))
    return res


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(prog="python -m swarmwall.experiments.readings",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--world", action="append", default=[],
                    help="NAME=DIR[,DIR]: reproduce directories of a world (its report's cells); NAME=- for none")
    ap.add_argument("--seeds", action="append", default=[],
                    help="NAME=FILE: an evaluate_seeds.json of that world (swarmwall evaluate of train --seeds)")
    ap.add_argument("--across", action="append", default=[],
                    help="NAME=LABEL:DIR,DIR,...: reproduce directories of one policy each (training seeds), "
                    "aggregated over seeds")
    ap.add_argument("--oracle", action="append", default=[], help="NAME=FILE: oracle_bound.csv/.json of that world")
    ap.add_argument("--report", action="append", default=[], help="NAME=FILE: the world's report.json (summary)")
    ap.add_argument("--out", type=Path, required=True, help="directory for readings.csv/.json/.md")
    ap.add_argument("--doc", type=Path, action="append", default=[],
                    help="Markdown page whose readings markers get the tables (readings:begin/end) or the short "
                    "table of what holds (readings:holding:begin/end); repeatable")
    ap.add_argument("--summary", type=Path, help="write the calibration summary the claims report reads here")
    ap.add_argument("--n-boot", type=int, default=1000, help="bootstrap resamples (default 1000, the report's)")
    args = ap.parse_args(argv)
    args.argv = argv
    try:
        if args.n_boot < 10:
            raise ReadingsError("--n-boot must be >= 10")
        run(args)
        return 0
    except SwarmwallError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
