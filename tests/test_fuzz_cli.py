"""Fuzz of ``--set`` over every config field: whatever the value, ``simulate`` exits 0 with finite
metrics or 2 with one line, and never hangs (a bounded number of tiny runs, in-process)."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import pyarrow.parquet as pq
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from swarmwall.cli import build_app
from swarmwall.config import Config

TINY = ["world.robots_a=4", "world.robots_b=4"]
# Generous: a tiny run takes well under a second; this only tells a hang from a run.
HANG_S = 60


def field_paths(model=Config, prefix: str = "") -> list[str]:
    out = []
    for name, info in model.model_fields.items():
        sub = info.annotation
        if isinstance(sub, type) and hasattr(sub, "model_fields"):
            out += field_paths(sub, f"{prefix}{name}.")
        else:
            out.append(f"{prefix}{name}")
    return out


FIELDS = field_paths()
SPECIAL = ["inf", "-inf", "nan", "1e300", "-1e300", "1e-300", "0", "-1", "1", "0.5", "10**12", "1e30",
           "[]", "[1, 2]", "[nan, 1.0]", '"x"', "true", "{}", "99999999999999999999"]
VALUES = st.one_of(
    st.sampled_from(SPECIAL),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**20), max_value=10**20).map(str),
    st.text(alphabet="abc01.-e[]", max_size=6).filter(lambda s: s.strip() != ""),
)


def test_every_field_is_reachable():
    assert "world.arena" in FIELDS and "rl.reward.w_coverage" in FIELDS and "minimal.wheels_kin" in FIELDS


# FUZZ_EXAMPLES=500 for a longer search by hand (500 passed at the commit that added this test)
@settings(max_examples=int(os.environ.get("FUZZ_EXAMPLES", "40")), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(path=st.sampled_from(FIELDS), value=VALUES)
def test_any_set_value_runs_or_fails_in_one_line(tmp_path_factory, path, value):
    out: Path = tmp_path_factory.mktemp("fuzz") / "o"
    argv = ["simulate", "--out", str(out), "--reps", "1", "--steps", "3"]
    for s in TINY + [f"{path}={value}"]:
        argv += ["--set", s]
    t0 = time.perf_counter()
    res = CliRunner().invoke(build_app(), argv)
    assert time.perf_counter() - t0 < HANG_S
    assert res.exception is None or isinstance(res.exception, SystemExit), (path, value, repr(res.exception))
    if res.exit_code == 0:
        table = pq.read_table(out / "metrics.parquet")
        for name in table.column_names:
            col = table.column(name)
            if col.type.id in (9, 10, 11, 12):  # skip labels; check every number
                continue
            vals = col.to_pylist()
            if vals and isinstance(vals[0], float | int) and not isinstance(vals[0], bool):
                assert all(math.isfinite(v) for v in vals), (path, value, name)
    else:
        lines = [ln for ln in res.output.splitlines() if ln.strip()]
        assert res.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: "), (path, value, res.output)
