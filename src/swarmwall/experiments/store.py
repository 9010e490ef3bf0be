"""The results table: one tidy Parquet row per (replication, step), labels first, metrics by name.

Writing it atomically is :func:`swarmwall.io.write_table`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa


def metrics_table(metrics: np.ndarray, names: list[str], rep_ids: np.ndarray,
                  labels: dict[str, Any]) -> pa.Table:
    """Tidy rows, one per (replication, step): label columns, rep, step, then the metrics.

    ``metrics`` is (B, T + 1, M) with columns ``names``; ``rep_ids`` (B,) the replication ids of the
    rows; counts (``n_*``) are stored as int32, fractions as float64.
    """
    b, t1, _ = metrics.shape
    cols: dict[str, Any] = {}
    for key, value in labels.items():
        cols[key] = pa.array(np.full(b * t1, value)) if not isinstance(value, str) else pa.array([value] * (b * t1))
    cols["rep"] = pa.array(np.repeat(rep_ids.astype(np.int32), t1))
    cols["step"] = pa.array(np.tile(np.arange(t1, dtype=np.int32), b))
    for j, name in enumerate(names):
        col = metrics[:, :, j].reshape(-1)
        cols[name] = pa.array(col.astype(np.int32) if name.startswith("n_") else col)
    return pa.table(cols)
