"""How honest ``reproduce``'s ETA was on a finished run: ``python benchmarks/eta_replay.py DIR``.

Replays the chunk wall times stored in DIR's manifest in the order the local executor runs them
(cheap cells first) and prints, after every 10% of the chunks, the remaining time predicted by the
cost-weighted ETA (``experiments.cost``) and by the former equal-agent-step ETA (remaining
agent-steps at the average rate so far) against the time that actually remained.
Nothing is simulated or timed here.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from swarmwall.config import Config
from swarmwall.controllers import get_controller
from swarmwall.experiments import cost
from swarmwall.experiments.analysis import load_manifest
from swarmwall.experiments.plan import Chunk, Plan


def agent_steps(ch: Chunk) -> int:
    return (ch.stop - ch.start) * ch.cell.steps * (ch.cell.robots_a + ch.cell.robots_b)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path, help="a finished reproduce output directory")
    args = ap.parse_args()
    manifest, cells = load_manifest(args.dir)
    plan = Plan(Config.model_validate(manifest["config"]), tuple(cells), manifest["plan"]["chunk_reps"])
    chunks = sorted(plan.all_chunks(),
                    key=lambda ch: (get_controller(ch.cell.controller).needs_policy, ch.cell.kind != "grid"))
    walls = [manifest["cells"][ch.cell.id]["chunks"][ch.id] for ch in chunks]
    tracker = cost.RateTracker()
    left = cost.units_by_part(chunks)
    total_steps = sum(agent_steps(ch) for ch in chunks)
    done_s = done_steps = 0.0
    print(f"{'chunks done':>12} {'part':>9} {'actual left':>12} {'cost ETA':>9} {'equal ETA':>10}")
    marks = {round(len(chunks) * k / 10) for k in range(1, 10)}
    for i, (ch, wall) in enumerate(zip(chunks, walls, strict=True), 1):
        tracker.add(cost.part(ch), cost.units(ch), wall)
        left[cost.part(ch)] -= cost.units(ch)
        done_s += wall
        done_steps += agent_steps(ch)
        if i in marks:
            actual = sum(walls[i:])
            weighted = tracker.remaining_s(left)
            equal = (total_steps - done_steps) * done_s / done_steps
            print(f"{i:>5}/{len(chunks):<6} {cost.part(ch):>9} {actual:>10.0f} s {weighted:>7.0f} s {equal:>8.0f} s")


if __name__ == "__main__":
    main()
