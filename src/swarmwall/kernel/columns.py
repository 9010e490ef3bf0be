"""The metric columns of the kernels' flat metrics array and their names.

Columns (fractions, not percent): the hull metrics, then ``MAX_STATES`` columns counting the robots
in each controller state code (named per controller by :func:`metric_columns`), then from
``SWARM_COL`` the hull metrics of worlds of more than two swarms (coverage_c, coverage_d,
mixing_max; reported only there, so two-swarm runs keep exactly their columns), then the task
metrics from ``TASK_COL``, then the extra metrics of ``metrics.extra`` from ``EXTRA_COL`` to
``N_METRICS``; a run's plug-in metrics (``metrics.plugins``) follow from ``PLUGIN_COL`` =
``N_METRICS``, in the order the config names them. With more than two swarms ``mixing`` is the
mean, and ``mixing_max`` the maximum, of the mixing ratio over the pairs of present swarms
(docs/model.md). Everything above the kernels reads metrics by name (:func:`metric_columns`),
never by column.
"""

from __future__ import annotations

from collections.abc import Sequence

from swarmwall.controllers import MAX_STATES, get_controller
from swarmwall.metrics.extra import EXTRA_METRICS
from swarmwall.world.state import MAX_SWARMS, SWARM_LETTERS
from swarmwall.world.task import N_TASK, TASK_METRICS

HULL_METRICS = ("coverage_a", "coverage_b", "mixing")
STATE_COL = len(HULL_METRICS)  # the per-state robot counts follow the hull metrics
SWARM_COL = STATE_COL + MAX_STATES  # the hull metrics of swarms C, D and mixing_max follow the state counts
SWARM_METRICS = tuple(f"coverage_{c}" for c in SWARM_LETTERS[2:MAX_SWARMS]) + ("mixing_max",)
MIXING_MAX_COL = SWARM_COL + MAX_SWARMS - 2
TASK_COL = SWARM_COL + len(SWARM_METRICS)  # then the task metrics (world.task)
EXTRA_COL = TASK_COL + N_TASK  # then the extra metrics, to the end
N_METRICS = EXTRA_COL + len(EXTRA_METRICS)
PLUGIN_COL = N_METRICS  # then the plug-in metrics of the run (metrics.plugins), in its order


def metric_columns(controller: str, extra: bool = True, n_swarms: int = 2,
                   task: bool = False, plugins: Sequence[str] = ()) -> list[tuple[str, int]]:
    """(name, column of the kernel's metrics array) of every metric reported for ``controller`` in
    a world of ``n_swarms`` swarms: the hull metrics, ``n_<state>`` for each of its states, then
    (with ``extra``) the extra metrics (``metrics.extra``), then (more than two swarms only)
    coverage_c, coverage_d of the swarms there are and mixing_max, then (with ``task``) the task
    metrics of ``world.task`` (trips of the swarms there are), then the plug-in metrics
    ``plugins`` (their names, as ``metrics.plugins`` gives them). The one map from names to the
    kernel's columns."""
    states = get_controller(controller).states
    cols = [(name, j) for j, name in enumerate(HULL_METRICS)]
    cols += [(f"n_{s}", STATE_COL + c) for c, s in enumerate(states)]
    if extra:
        cols += [(name, EXTRA_COL + j) for j, name in enumerate(EXTRA_METRICS)]
    if n_swarms > 2:
        cols += [(SWARM_METRICS[j], SWARM_COL + j) for j in range(n_swarms - 2)]
        cols += [("mixing_max", MIXING_MAX_COL)]
    if task:
        cols += [(name, TASK_COL + j) for j, name in enumerate(TASK_METRICS)
                 if not name.startswith("trips_") or j < n_swarms]
    cols += [(name, PLUGIN_COL + j) for j, name in enumerate(plugins)]
    return cols


def hull_metric_names(n_swarms: int = 2) -> list[str]:
    """The hull metrics of a world of ``n_swarms`` swarms, in table order: coverage_a, coverage_b,
    (coverage_c, coverage_d,) mixing (, mixing_max)."""
    names = [f"coverage_{c}" for c in SWARM_LETTERS[:n_swarms]] + ["mixing"]
    return names + ["mixing_max"] if n_swarms > 2 else names


def metric_label(name: str) -> str:
    """A metric's name for tables: "coverage_a" -> "coverage A", "mixing_max" -> "mixing max"."""
    head, _, tail = name.partition("_")
    return f"{head} {tail.upper() if len(tail) == 1 else tail}" if tail else head


def metric_names(controller: str) -> list[str]:
    return [name for name, _ in metric_columns(controller)]
