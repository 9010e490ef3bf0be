"""benchmarks/compile_profile.py: its summary of recorded compiles (kernels, tests, repeats)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "compile_profile.py"


def test_summary_sums_kernels_and_tests_and_names_repeats(tmp_path):
    spec = importlib.util.spec_from_file_location("compile_profile", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    (tmp_path / "compiles-11.json").write_text(json.dumps([["t.py::a", "m.rollout_kernel__sm", 30.0],
                                                           ["t.py::b", "m.advance_kernel__sm", 10.0]]))
    (tmp_path / "compiles-12.json").write_text(json.dumps([["u.py::c", "m.rollout_kernel__sm", 20.0]]))
    text = mod.summary(str(tmp_path))
    assert text.startswith("60 s of compiling in 3 compiles, workers 11: 40 s, 12: 20 s")
    kernels = text.split("kernels by compile time")[1].split("tests by")[0]
    assert kernels.index("50.0  rollout_kernel__sm  (t.py::a)") < kernels.index("10.0  advance_kernel__sm")
    assert "compiled in more than one worker:\n     50.0  rollout_kernel__sm" in text
    assert mod.summary(str(tmp_path / "none")).startswith("no compiles-*.json")
