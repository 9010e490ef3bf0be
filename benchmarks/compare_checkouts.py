"""Throughput of this checkout against an older one, alternating runs in separate processes.

    git archive f781dad src | tar -x -C /tmp/old
    python benchmarks/compare_checkouts.py /tmp/old/src --threads 1 --pairs 3 --seconds 8
    python benchmarks/compare_checkouts.py /tmp/old/src --train 1000 --pairs 3

With ``--train STEPS``: RL training of the paper config instead (each checkout's own ``rl.train``,
evaluations and checkpoints off, one torch thread), steps/s over STEPS steps after learning_starts
+ 500, in wall time and in CPU time of the process.

SM (or ``--controller``), case 3, 100 replications x 60 robots, the paper's metrics, 100 steps per
timed run, median over ``--seconds`` of runs (``--plugin``: also the example plug-in controller in
this checkout; ``--plugin-metric``: also the SM with the example plug-in metric in this checkout);
each pair runs the old checkout then this one, so both see the same load. The
old checkout is stepped the way its own benchmark stepped it (``advance(sense(...))`` per step), this
one with ``Session.run``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import sys, time, numpy as np, numba
numba.set_num_threads(int(sys.argv[1]))
from swarmwall.config import load_config
name = sys.argv[3]
policy = None
if name == "rl":
    from swarmwall.rl.policy import load_policy
    policy = load_policy(None, precision="table")
elif name == "retreat":  # the example plug-in (examples/controller-plugin), registered as its entry point would
    sys.path.insert(0, sys.argv[4])
    import swarmwall_retreat
    from swarmwall.controllers import register
    register(swarmwall_retreat.SPEC)
sets = []
if name == "sm+radius_same":  # the example plug-in metric (examples/metric-layout-plugin) on the SM
    sys.path.insert(0, sys.argv[5])
    import swarmwall_radius_same
    from swarmwall.metrics import register as register_metric
    register_metric(swarmwall_radius_same.SPEC)
    name, sets = "sm", ['metrics.plugins=["radius_same"]']
cfg = load_config(None, [f'controller.name="{name}"', "run.case=3", *sets])
try:
    from swarmwall.simulation import Session
except ImportError:
    Session = None
if Session is None:
    from swarmwall.simulation import make_state
    from swarmwall.world.params import kernel_params
    from swarmwall.world.step import advance, sense
    p = kernel_params(cfg)
    st0 = make_state(cfg, 100, 3)
    def run():
        s = st0
        for _ in range(100):
            s, _ = advance(s, sense(s, p), p, 1, extra=False)
else:
    ses = Session(cfg, 100, policy, extra=False)
    st0 = ses.state
    def run():
        ses.reset(st0)
        ses.run(100)
run()
ts = []
end = time.time() + float(sys.argv[2])
while time.time() < end or len(ts) < 3:
    t0 = time.perf_counter()
    run()
    ts.append(time.perf_counter() - t0)
print(6000 * 100 / np.median(ts))
"""


TRAIN_CHILD = r"""
import sys, tempfile, time
from pathlib import Path
import swarmwall
from swarmwall.config import load_config
from swarmwall.rl.train import train
steps = int(sys.argv[1])
warm = load_config(None, []).rl.learning_starts + 500
cfg = load_config(None, [f"rl.total_steps={warm + steps}", "rl.eval_every=100000000", "rl.checkpoint_every=100000000"])
marks = {}
with tempfile.TemporaryDirectory() as d:
    train(cfg, Path(d), on_progress=lambda p: marks.__setitem__(p.step, (time.perf_counter(), time.process_time())),
          progress_every=100, final_eval=False)
(w0, c0), (w1, c1) = marks[warm], marks[warm + steps]
print(steps / (w1 - w0), steps / (c1 - c0))
"""


PLUGIN = str(Path(__file__).resolve().parents[1] / "examples" / "controller-plugin")
METRIC_PLUGIN = str(Path(__file__).resolve().parents[1] / "examples" / "metric-layout-plugin")


def measure(src: str, threads: int, seconds: float, controller: str = "sm") -> float:
    env = dict(os.environ, PYTHONPATH=src, OMP_WAIT_POLICY="PASSIVE")
    out = subprocess.run([sys.executable, "-c", CHILD, str(threads), str(seconds), controller, PLUGIN, METRIC_PLUGIN],
                         env=env, check=True, capture_output=True, text=True).stdout
    return float(out.strip().splitlines()[-1])


def measure_train(src: str, steps: int) -> tuple[float, float]:
    """(wall, CPU) training steps/s of the checkout ``src``."""
    env = dict(os.environ, PYTHONPATH=src, OMP_WAIT_POLICY="PASSIVE")
    out = subprocess.run([sys.executable, "-c", TRAIN_CHILD, str(steps)], env=env, check=True,
                         capture_output=True, text=True).stdout
    wall, cpu = out.strip().splitlines()[-1].split()
    return float(wall), float(cpu)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old_src", help="the src/ directory of the older checkout")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--train", type=int, default=0, help="compare RL training over this many steps instead")
    ap.add_argument("--controller", default="sm", help="sm, rl (the shipped policy, table precision), or any "
                    "controller of both checkouts")
    ap.add_argument("--plugin", action="store_true", help="also time the example plug-in controller (retreat) "
                    "in this checkout, after each pair")
    ap.add_argument("--plugin-metric", action="store_true", help="also time the SM with the example plug-in "
                    "metric (radius_same, all pairs) in this checkout, after each pair")
    args = ap.parse_args()
    here = str(Path(__file__).resolve().parents[1] / "src")
    for _ in range(args.pairs if args.train else 0):
        load = os.getloadavg()[0]
        old_w, old_c = measure_train(args.old_src, args.train)
        new_w, new_c = measure_train(here, args.train)
        print(f"training: old {old_w:.1f} wall / {old_c:.1f} CPU steps/s, this {new_w:.1f} / {new_c:.1f} "
              f"({new_w / old_w:.2f}x wall, {new_c / old_c:.2f}x CPU), load average {load:.1f} -> "
              f"{os.getloadavg()[0]:.1f}", flush=True)
    for _ in range(0 if args.train else args.pairs):
        old = measure(args.old_src, args.threads, args.seconds, args.controller)
        new = measure(here, args.threads, args.seconds, args.controller)
        line = (f"{args.controller}, threads {args.threads}: old {old / 1e6:.3f} M, this {new / 1e6:.3f} M "
                f"agent-steps/s ({new / old:.2f}x)")
        if args.plugin:
            plug = measure(here, args.threads, args.seconds, "retreat")
            line += f"; retreat plug-in {plug / 1e6:.3f} M ({plug / new:.2f}x this {args.controller})"
        if args.plugin_metric:
            plug = measure(here, args.threads, args.seconds, "sm+radius_same")
            line += f"; SM with the radius_same plug-in metric {plug / 1e6:.3f} M ({plug / new:.2f}x this)"
        print(f"{line}, load average {os.getloadavg()[0]:.1f}", flush=True)
