"""Compare the report of the tiny reproduce (record.REPRODUCE_ARGS) with tests/golden/report.json.

    .venv/bin/python tests/golden/diff_report.py [--write]

Prints every JSON path whose value differs. ``--write`` then replaces report.json (only that file:
the stored trajectories and Parquet columns are never re-recorded by this script). Use it only for a
change that is meant to alter report numbers, and list the changed paths in the commit message.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import record  # noqa: E402


def diff(old, new, path=""):
    if isinstance(old, dict) and isinstance(new, dict):
        for k in sorted(set(old) | set(new)):
            yield from diff(old.get(k), new.get(k), f"{path}.{k}" if path else k)
    elif isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        for i, (a, b) in enumerate(zip(old, new, strict=True)):
            label = a.get("label") or a.get("id") or a.get("text") if isinstance(a, dict) else None
            yield from diff(a, b, f"{path}[{i}{'=' + label if label else ''}]")
    elif old != new:
        yield f"{path}: {old!r} -> {new!r}"


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "repro"
        subprocess.run([sys.executable, "-m", "swarmwall.cli", "reproduce", "--out", str(out),
                        *record.REPRODUCE_ARGS], check=True, capture_output=True)
        new = record.stable_report(out / "report.json")
    old = json.loads(record.REPORT_OUT.read_text())
    changes = list(diff(old, new))
    print("\n".join(changes) or "no difference")
    if "--write" in sys.argv[1:] and changes:
        record.REPORT_OUT.write_text(json.dumps(new, indent=1, sort_keys=True) + "\n")
        print(f"wrote {record.REPORT_OUT}")


if __name__ == "__main__":
    main()
