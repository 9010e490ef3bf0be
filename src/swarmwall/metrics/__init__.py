"""Metrics of a walling run: convex-hull coverage and mixing ratio (``hull``), settling time and
bootstrap confidence intervals (``settling``), the extra metrics (``extra``), and the metric
registry: name -> :class:`~swarmwall.metrics.spec.MetricSpec`.

The built-in metrics are registered here with :func:`register`, the metrics of other packages
through the entry-point group ``swarmwall.metrics`` (an entry point names a module with a ``SPEC``,
or a ``MetricSpec``; docs/plugins.md), by the same function. A plug-in metric is computed when
``metrics.plugins`` names it: the step kernels call its numba ``measure`` for every row after every
step (``kernel.measure``), and its values are a named column of the rollout (``Rollout.metric``) and
of ``metrics.parquet``. The built-in metrics are computed by the kernels' own stages, which share
their neighbour searches (their ``measure`` is None).
"""

from __future__ import annotations

from typing import Any

from swarmwall.config import METRIC_GROUP, Config, validate_section
from swarmwall.errors import MetricError
from swarmwall.metrics.extra import EXTRA_METRICS
from swarmwall.metrics.spec import MetricSpec
from swarmwall.plugins import add, load_once

_DESCRIPTIONS = {
    "coverage_a": "area of swarm A's convex hull, fraction of the arena (the paper's; coverage_b, ... alike)",
    "coverage_b": "area of swarm B's convex hull, fraction of the arena",
    "mixing": "area of the hulls' intersection over that of their union (the paper's mixing ratio)",
    "hull_overlap": "area of the hulls' intersection, fraction of the arena (Santos et al.)",
    "n_clusters": "connected groups of nestmates closer than metrics.cluster_dist",
    "knn_same": "mean fraction of nestmates among each robot's metrics.knn nearest robots",
    "n_contacts": "cross-swarm pairs whose bodies touch (metrics.contact_tol)",
    "gap": "smallest distance between robots of different swarms, m",
    "n_stationary": "robots that moved at most metrics.stationary_frac of a full step",
}
_BUILT_IN = tuple(MetricSpec(name, _DESCRIPTIONS[name], group=group)
                  for group, names in (("paper", ("coverage_a", "coverage_b", "mixing")), ("extra", EXTRA_METRICS))
                  for name in names)

METRICS: dict[str, MetricSpec] = {}
_loaded_plugins = False


def register(spec: MetricSpec, source: str | None = None) -> MetricSpec:
    """Add a metric (``source``: where it comes from, for ``swarmwall metrics``); its config
    section, if any, becomes a top-level config section. A name already taken is refused."""
    if source is not None and spec.measure is None:
        raise MetricError(f"{source}: a plug-in metric needs a numba measure function")
    return add(METRICS, spec, source, "metric", MetricError)


for _spec in _BUILT_IN:
    register(_spec)


def all_metrics() -> dict[str, MetricSpec]:
    """Every metric: the built-in ones, then those of the entry-point group ``swarmwall.metrics``
    (loaded the first time)."""
    load_once(globals(), METRIC_GROUP, MetricSpec, "metric", register, MetricError)
    return METRICS


def get_metric(name: str) -> MetricSpec:
    if name not in METRICS:
        all_metrics()
    try:
        return METRICS[name]
    except KeyError:
        plugins = [m.name for m in METRICS.values() if m.measure is not None]
        raise MetricError(f"unknown metric {name!r} in metrics.plugins (plug-in metrics: "
                          f"{', '.join(plugins) or 'none installed'}; `swarmwall metrics` lists them)") from None


def plugin_metrics(cfg: Config) -> tuple[MetricSpec, ...]:
    """The plug-in metrics ``cfg.metrics.plugins`` names, in its order (MetricError for an unknown
    name, a built-in one, or a repeated one)."""
    names = list(cfg.metrics.plugins)
    if len(set(names)) != len(names):
        raise MetricError(f"metrics.plugins names a metric twice: {names}")
    specs = tuple(get_metric(n) for n in names)
    for s in specs:
        if s.measure is None:
            raise MetricError(f"metrics.plugins: {s.name!r} is a built-in metric, always computed; "
                              "name plug-in metrics only")
    return specs


def section_of(spec: MetricSpec, cfg: Config) -> Any:
    """The metric's validated config section (its defaults where the config has none), or None."""
    if spec.config is None:
        return None
    value = cfg.section(spec.section)
    return value if isinstance(value, spec.config) else validate_section(spec.config, spec.section, value)


def metric_params(spec: MetricSpec, cfg: Config) -> tuple:
    """The metric's own parameter record for its ``measure`` (``MetricSpec.params``)."""
    return spec.params(cfg, section_of(spec, cfg))


__all__ = ["METRICS", "MetricSpec", "all_metrics", "get_metric", "metric_params",
           "plugin_metrics", "register", "section_of"]
