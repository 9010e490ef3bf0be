"""swarmwall.io: atomic writers leave the old file or the new one, CSV and manifests."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from swarmwall import io
from swarmwall.errors import ExperimentError


def test_writers_leave_only_the_target(tmp_path):
    io.write_json(tmp_path / "a.json", {"x": np.int64(3), "y": np.float32(0.5), "z": np.arange(2)})
    io.write_npz(tmp_path / "b.npz", pos=np.ones((2, 2)))
    io.write_table(tmp_path / "c.parquet", pa.table({"v": [1.0, 2.0]}))
    io.write_text(tmp_path / "d.txt", "hello\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.npz", "c.parquet", "d.txt"]
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": 3, "y": 0.5, "z": [0, 1]}
    assert pq.read_table(tmp_path / "c.parquet").column("v").to_pylist() == [1.0, 2.0]
    with np.load(tmp_path / "b.npz") as z:
        assert z["pos"].shape == (2, 2)


def test_a_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "a.json"
    io.write_json(path, {"ok": 1})
    with pytest.raises(TypeError):
        io.write_json(path, {"bad": object()})
    assert json.loads(path.read_text()) == {"ok": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_a_write_into_a_missing_directory_names_the_file_asked_for(tmp_path):
    target = tmp_path / "missing" / "a.json"
    with pytest.raises(FileNotFoundError) as err:
        io.write_json(target, {"ok": 1})
    assert err.value.filename == str(target)


def test_csv_header_order_and_empty_fields(tmp_path):
    rows = [{"step": 0, "value": 0.25, "lo": None}, {"step": 10, "value": 1.5, "lo": 1.0}]
    io.write_csv(tmp_path / "t.csv", rows, ["step", "value", "lo"])
    assert (tmp_path / "t.csv").read_text() == "step,value,lo\n0,0.25,\n10,1.5,1.0\n"
    io.write_csv(tmp_path / "none.csv", [])
    assert not (tmp_path / "none.csv").exists()


def test_manifest_round_trip_and_errors(tmp_path):
    assert io.read_manifest(tmp_path) is None
    io.write_manifest(tmp_path, {"cells": {}})
    assert io.read_manifest(tmp_path) == {"cells": {}}
    (tmp_path / io.MANIFEST).write_text("{not json")
    with pytest.raises(ExperimentError, match="cannot read"):
        io.read_manifest(tmp_path)
