"""Two `reproduce` runs of the same plan, claim by claim: a paired comparison of, say, two policy
precisions (docs/benchmarks.md).

    python benchmarks/compare_reports.py RUN_A RUN_B

Reads each run's report.json. For every claim: whether each of its conditions has the same verdict
in both runs, and every measured value that differs, with whether each value lies inside the
other run's 95% CI. Exit status 1 if a verdict differs or a value lies outside the other's CI.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def compare(a: dict, b: dict) -> tuple[list[str], bool]:
    """Lines of the comparison of two report.json objects, and whether they agree within CIs."""
    lines, ok, n, same = [], True, 0, 0
    claims_b = {c["id"]: c for c in b["claims"]}
    for ca in a["claims"]:
        cb = claims_b.get(ca["id"])
        if cb is None:
            lines.append(f"{ca['id']}: only in the first run")
            ok = False
            continue
        verdicts = [c["holds"] for c in ca["conditions"]] == [c["holds"] for c in cb["conditions"]]
        ok &= verdicts
        lines.append(f"{ca['id']}: verdicts {'the same' if verdicts else 'DIFFER'} ({ca['verdict']} / {cb['verdict']})")
        measured_b = {m["label"]: m for m in cb["measured"]}
        for ma in ca["measured"]:
            mb = measured_b.get(ma["label"])
            if mb is None:
                continue
            n += 1
            if ma["value"] == mb["value"]:
                same += 1
                continue
            inside = mb["lo"] <= ma["value"] <= mb["hi"] and ma["lo"] <= mb["value"] <= ma["hi"]
            ok &= inside
            lines.append(f"  {ma['label']}: {ma['value']:.4g} vs {mb['value']:.4g} "
                         f"({'each inside the other CI' if inside else 'OUTSIDE the other CI'})")
    lines.append(f"{n} measured values in both, {same} identical")
    return lines, ok


def main() -> None:
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    reports = [json.loads((Path(d) / "report.json").read_text()) for d in sys.argv[1:]]
    lines, ok = compare(*reports)
    print("\n".join(lines))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
