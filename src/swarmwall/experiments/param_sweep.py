"""Parameter sweeps: any config value against controllers and layouts, on the reproduce runner.

A sweep is a :class:`~swarmwall.experiments.plan.Plan` whose cells are :class:`ParamCell` s: one per
(controller, case, value), each the base config with ``param = value`` applied first and the
cell's own fields (controller, case, reps, steps, seed) after. So a sweep directory is written,
resumed and executed (local or Ray) exactly like a ``reproduce`` directory, by the same
:class:`~swarmwall.experiments.runner.Runner`; a rerun redoes only missing chunks, and a changed
sweep is refused unless ``--force``.

Every cell shares the master seed, so replication r starts from the same layout for every value
and controller of a case (paired comparisons).

Summary: per cell and metric, the mean over the last ``metrics.settle_tail`` of the run of every
replication; the table gives the mean and standard deviation of that over replications.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from swarmwall.config import Config, ConfigError
from swarmwall.experiments.plan import Cell, ExperimentError, Plan, check_budget
from swarmwall.experiments.results import cell_array
from swarmwall.io import atomic_write, write_table
from swarmwall.metrics.settling import settled_level

PARAM = "param"
# Plan axes of the sweep itself; sweeping them through --param would be ambiguous.
RESERVED = {"controller.name", "run.case", "run.reps", "run.steps", "run.seed"}
# Metrics every controller stores (per-state counts differ between controllers).
SUMMARY_METRICS = ("coverage_a", "coverage_b", "mixing", "hull_overlap", "n_clusters", "knn_same",
                   "n_contacts", "gap", "n_stationary")
PERCENT = {"coverage_a", "coverage_b", "mixing", "hull_overlap", "knn_same"}


def _value_text(value: Any) -> str:
    return json.dumps(value) if not isinstance(value, str) else value


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", text)


@dataclass(frozen=True)
class ParamCell(Cell):
    """A cell of a sweep: :class:`Cell` plus ``param = value`` (``value`` as JSON text, so the cell
    stays hashable and its digest stable)."""

    param: str = ""
    value_json: str = "null"

    @property
    def value(self) -> Any:
        return json.loads(self.value_json)

    @property
    def id(self) -> str:
        return f"{PARAM}-{self.controller}-case{self.case}-{_safe(self.param)}={_safe(_value_text(self.value))}"

    def config(self, base: Config) -> Config:
        return base.replace(**{self.param: self.value, "controller.name": self.controller, "run.case": self.case,
                               "run.reps": self.reps, "run.steps": self.steps, "run.seed": self.seed})

    def labels(self) -> dict[str, Any]:
        lab = super().labels()
        v = self.value
        lab.update(param=self.param, value=float(v) if _numeric(v) else _value_text(v))
        return lab


def _numeric(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def check_param(base: Config, path: str) -> None:
    """Raise ExperimentError unless ``path`` names a config value that may be swept."""
    if path in RESERVED:
        raise ExperimentError(f"--param {path} is an axis of the sweep itself; use --controllers / --cases / "
                              "--reps / --steps / --seed")
    from swarmwall.controllers import full_dump

    node: Any = full_dump(base)  # plug-in controllers' sections too
    keys = path.split(".")
    if len(keys) < 2 or not all(keys):
        raise ExperimentError(f"--param expects section.key (e.g. sensing.sigma_d), got {path!r}")
    for depth, k in enumerate(keys):
        if not isinstance(node, dict) or k not in node:
            where = ".".join(keys[:depth]) or "the config"
            known = ", ".join(sorted(node)) if isinstance(node, dict) else "none (not a section)"
            raise ExperimentError(f"--param {path}: {where} has no {k!r} (known: {known})")
        node = node[k]
    if isinstance(node, dict):
        raise ExperimentError(f"--param {path} is a section, not a value")


def parse_values(text: str) -> tuple[Any, ...]:
    """Values of ``--values``: comma-separated TOML values (``;``-separated when they contain commas,
    e.g. lists)."""
    from swarmwall.config import _parse_value

    sep = ";" if ";" in text else ","
    items = tuple(_parse_value(x.strip()) for x in text.split(sep) if x.strip())
    if not items:
        raise ExperimentError("--values is empty")
    if len({json.dumps(v) for v in items}) != len(items):
        raise ExperimentError("--values lists a value twice")
    return items


def build_param_sweep_plan(base: Config, param: str, values: tuple[Any, ...], *, controllers: tuple[str, ...],
                     cases: tuple[int, ...], n_reps: int, steps: int, chunk_reps: int = 25) -> Plan:
    """The plan of a sweep: controllers x cases x values, each ``n_reps`` replications of ``steps``."""
    from swarmwall.controllers import get_controller

    check_param(base, param)
    if not controllers:
        raise ExperimentError("no controllers selected")
    for name in controllers:
        get_controller(name)
    if n_reps < 1 or steps < 1:
        raise ExperimentError("--reps and --steps must be >= 1")
    cells = []
    for ctrl in controllers:
        for case in cases:
            for v in values:
                probe = ParamCell("param", ctrl, case, 0.0, 1, 1, n_reps, steps, base.run.seed, param, json.dumps(v))
                try:
                    cfg = probe.config(base)
                except ConfigError as err:
                    raise ExperimentError(f"{param} = {_value_text(v)}: {err}") from None
                # the label fields follow the swept config (timer or swarm sizes may be the param)
                n_a, n_b = cfg.swarm_sizes[:2]
                cells.append(ParamCell("param", ctrl, case, float(cfg.controller.timer_s), n_a, n_b, n_reps, steps,
                                       base.run.seed, param, json.dumps(v)))
    return check_budget(Plan(base, tuple(cells), chunk_reps, snapshot_steps=()))


def summarize(out: Path, plan: Plan) -> pa.Table:
    """One row per (cell, metric): controller, case, value, metric, mean and std over replications of
    each replication's mean over the last ``settle_tail`` of the run; also the final-step mean."""
    tail = plan.base.metrics.settle_tail
    rows: dict[str, list] = {k: [] for k in ("controller", "case", "param", "value", "metric", "mean", "std",
                                              "final_mean", "reps", "steps")}
    for cell in plan.cells:
        _, vals = cell_array(out, cell.id, list(SUMMARY_METRICS))
        t1 = vals.shape[1]
        per_rep = settled_level(vals, tail)
        for j, name in enumerate(SUMMARY_METRICS):
            col = per_rep[:, j]
            finite = col[np.isfinite(col)]
            rows["controller"].append(cell.controller)
            rows["case"].append(cell.case)
            rows["param"].append(cell.param)
            rows["value"].append(_value_text(cell.value))
            rows["metric"].append(name)
            rows["mean"].append(float(finite.mean()) if finite.size else float("nan"))
            rows["std"].append(float(finite.std(ddof=1)) if finite.size > 1 else 0.0)
            rows["final_mean"].append(float(np.nanmean(vals[:, -1, j])))
            rows["reps"].append(vals.shape[0])
            rows["steps"].append(t1 - 1)
    table = pa.table(rows)
    write_table(out / "summary.parquet", table)
    return table


def summary_markdown(table: pa.Table, metrics: tuple[str, ...] = ("mixing", "coverage_a", "coverage_b",
                                                                   "knn_same")) -> str:
    """A Markdown table: one row per (controller, case, value), mean +- std of ``metrics`` (percent
    for fractions)."""
    d = table.to_pydict()
    key_rows: dict[tuple, dict[str, str]] = {}
    for i in range(table.num_rows):
        if d["metric"][i] not in metrics:
            continue
        key = (d["controller"][i], d["case"][i], d["value"][i])
        scale = 100.0 if d["metric"][i] in PERCENT else 1.0
        key_rows.setdefault(key, {})[d["metric"][i]] = f"{d['mean'][i] * scale:.1f} ± {d['std'][i] * scale:.1f}"
    param = d["param"][0] if table.num_rows else "value"
    head = ["controller", "case", param] + [m + (" %" if m in PERCENT else "") for m in metrics]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (ctrl, case, value), cols in key_rows.items():
        lines.append("| " + " | ".join([ctrl, str(case), value] + [cols.get(m, "") for m in metrics]) + " |")
    return "\n".join(lines) + "\n"


def param_sweep_figure(table: pa.Table, path: Path, metrics: tuple[str, ...] = SUMMARY_METRICS) -> Path:
    """One panel per metric, the metric against the swept value, a line per controller and case
    (mean over replications, bars one standard deviation)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = table.to_pydict()
    param = d["param"][0]
    values = list(dict.fromkeys(d["value"]))
    numeric = all(_is_number(v) for v in values)
    xpos = {v: (float(v) if numeric else k) for k, v in enumerate(values)}
    series = list(dict.fromkeys(zip(d["controller"], d["case"], strict=True)))
    cols = min(3, len(metrics))
    rows = math.ceil(len(metrics) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    styles = ["-", "--", ":", "-."]
    cases = list(dict.fromkeys(d["case"]))
    ctrls = list(dict.fromkeys(d["controller"]))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, metric in zip(axes.flat, metrics, strict=False):
        scale = 100.0 if metric in PERCENT else 1.0
        for ctrl, case in series:
            idx = [i for i in range(table.num_rows)
                   if d["controller"][i] == ctrl and d["case"][i] == case and d["metric"][i] == metric]
            x = np.array([xpos[d["value"][i]] for i in idx])
            y = np.array([d["mean"][i] for i in idx]) * scale
            e = np.array([d["std"][i] for i in idx]) * scale
            order = np.argsort(x)
            label = f"{ctrl}, case {case}" if len(cases) > 1 else ctrl
            ax.errorbar(x[order], y[order], yerr=e[order], marker="o", ms=3, capsize=2,
                        color=colors[ctrls.index(ctrl) % len(colors)],
                        ls=styles[cases.index(case) % len(styles)], label=label)
        ax.set_title(metric + (" (%)" if metric in PERCENT else ""))
        ax.set_xlabel(param)
        if not numeric:
            ax.set_xticks(range(len(values)), values)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(metrics):]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 5), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.04 + 0.025 * math.ceil(len(labels) / 5), 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda f: fig.savefig(f, dpi=120, format=path.suffix[1:] or "png"))
    plt.close(fig)
    return path


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False
