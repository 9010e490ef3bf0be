"""Time per decision of the robot-side controller (``swarmwall.robot``), one robot at a time.

    python benchmarks/bench_robot.py [--steps 200] [--out results/bench_robot.json]

Readings are real: every robot's readings of a simulated case-3 replication (``--steps`` steps,
60 robots), fed to one controller per robot exactly as on the robots (a Python call per decision).
Reports the median and 99th percentile of the wall time of one ``step`` call for the SM controller
and the RL controller with the exported ONNX policy (one onnxruntime thread), and the RL time of
the onnxruntime call alone; with the load average, since the machine may be shared.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from swarmwall.config import load_config
from swarmwall.robot import OnnxPolicy, RLController, RobotParams, SMController
from swarmwall.simulation import Session


def recorded_readings(cfg, steps: int) -> tuple[list[list[list[tuple]]], list[np.ndarray]]:
    """readings[t][i] = robot i's (distance, aoa, same, moving) list at step t, and headings[t]."""
    s = Session(cfg, np.array([0]), extra=False)
    readings, headings = [], []
    for _ in range(steps):
        r = s.readings
        rows = []
        for i in range(cfg.n_robots):
            n = int(r.valid[0, i].sum())
            rows.append(list(zip(r.dist[0, i, :n].tolist(), r.aoa[0, i, :n].tolist(), r.same[0, i, :n].tolist(),
                                 r.moving[0, i, :n].tolist(), strict=True)))
        readings.append(rows)
        headings.append(s.state.heading[0].copy())
        s.step()
    return readings, headings


def time_decisions(controllers, readings, headings) -> np.ndarray:
    """Seconds of every ``step`` call, robot by robot, step by step."""
    out = []
    for rows, head in zip(readings, headings, strict=True):
        for ctrl, rd, h in zip(controllers, rows, head.tolist(), strict=True):
            t0 = time.perf_counter()
            ctrl.step(rd, h)
            out.append(time.perf_counter() - t0)
    return np.array(out)


def stats(seconds: np.ndarray) -> dict[str, float]:
    us = seconds * 1e6
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max()),
            "decisions": int(len(us))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    cfg = load_config(None, ["run.case=3", 'controller.name="sm"'])
    params = RobotParams.from_config(cfg)
    readings, headings = recorded_readings(cfg, args.steps)
    n = cfg.n_robots
    sm = time_decisions([SMController(params, robot=i) for i in range(n)], readings, headings)
    from swarmwall.rl.export import export

    with tempfile.TemporaryDirectory() as tmp:
        export(None, Path(tmp) / "policy.onnx")
        policy = OnnxPolicy(Path(tmp) / "policy.onnx")
        rl = time_decisions([RLController(params, policy, robot=i) for i in range(n)], readings, headings)
        tok, mask = RLController(params, policy).observation(readings[-1][0])
        calls = []
        for _ in range(2000):
            t0 = time.perf_counter()
            policy(tok, mask)
            calls.append(time.perf_counter() - t0)
    result = {"sm": stats(sm), "rl_onnx": stats(rl), "onnx_call": stats(np.array(calls)),
              "budget_us_at_10_hz": 1e5, "machine": platform.processor() or platform.machine(),
              "cpus": os.cpu_count(), "loadavg_1min": os.getloadavg()[0]}
    for name in ("sm", "rl_onnx", "onnx_call"):
        s = result[name]
        print(f"{name:10s} median {s['median_us']:8.1f} us   p99 {s['p99_us']:8.1f} us   max {s['max_us']:8.1f} us"
              f"   ({s['decisions']} calls)")
    print(f"load average (1 min) {result['loadavg_1min']:.2f} on {result['cpus']} CPUs; 10 Hz leaves 100,000 us")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
