"""benchmarks/compare_reports.py: a paired comparison of two report.json files agrees only when every
verdict is the same and every differing value lies inside the other run's CI."""

from __future__ import annotations

import copy
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from compare_reports import compare  # noqa: E402

REPORT = {"claims": [{"id": "case3_mixing", "verdict": "not reproduced",
                      "conditions": [{"holds": False, "text": "RL lower"}, {"holds": False, "text": "40-50%"}],
                      "measured": [{"label": "reduction", "value": 1.0, "lo": -2.0, "hi": 4.0, "unit": "%"},
                                   {"label": "SM mixing", "value": 75.0, "lo": 73.0, "hi": 77.0, "unit": "%"}]}]}


def test_identical_reports_agree():
    lines, ok = compare(REPORT, copy.deepcopy(REPORT))
    assert ok and lines[-1] == "2 measured values in both, 2 identical"


def test_a_value_inside_both_cis_agrees_one_outside_does_not():
    near = copy.deepcopy(REPORT)
    near["claims"][0]["measured"][0].update(value=1.5, lo=-1.5, hi=4.5)
    assert compare(REPORT, near)[1]
    far = copy.deepcopy(REPORT)
    far["claims"][0]["measured"][0].update(value=5.0, lo=3.0, hi=7.0)
    lines, ok = compare(REPORT, far)
    assert not ok and any("OUTSIDE" in line for line in lines)


def test_a_different_verdict_or_a_missing_claim_does_not_agree():
    flipped = copy.deepcopy(REPORT)
    flipped["claims"][0]["conditions"][0]["holds"] = True
    assert not compare(REPORT, flipped)[1]
    assert not compare(REPORT, {"claims": []})[1]
