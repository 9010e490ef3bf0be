"""What a trained policy does differently from the SM: the figure of docs/rl.md.

    python -m swarmwall.rl.analysis [--policy PATH] [--reps 8] [--steps 1000] --out docs/figures/rl_vs_sm.png

Three rows, one column per layout (cases 1 and 3 by default): (1) coverage of A and B and mixing
over steps, RL vs SM, replication means; (2) the share of robots in each mode (RL) and state (SM);
(3) the RL policy's choice among the four modes as a function of how many non-nestmates the robot
senses, over every decision taken in those rollouts.
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np

from swarmwall.config import Config, load_config
from swarmwall.controllers.rl import MODES
from swarmwall.io import atomic_write_bytes
from swarmwall.rl.policy import load_policy
from swarmwall.simulation import run


class Recorder:
    """Wraps a policy and counts its actions per number of sensed non-nestmates (0..K)."""

    def __init__(self, policy, k: int):
        self.policy = policy
        self.counts = np.zeros((k + 1, len(MODES)), np.int64)

    def __call__(self, tokens: np.ndarray, mask: np.ndarray) -> np.ndarray:
        act = np.asarray(self.policy(tokens, mask))
        others = (mask & (tokens[..., 2] == 0)).sum(axis=-1)
        np.add.at(self.counts, (others.reshape(-1), act.reshape(-1).astype(np.int64)), 1)
        return act


def rollouts(cfg: Config, policy, case: int, reps: int, steps: int) -> dict:
    out = {}
    for name in ("rl", "sm"):
        c = cfg.replace(**{"controller.name": name, "run.case": case, "run.reps": reps, "run.steps": steps})
        rec = Recorder(policy, cfg.sensing.k) if name == "rl" else None
        roll = run(c, policy=rec)
        out[name] = (roll, rec)
    return out


def behaviour_figure(cfg: Config, policy, path: Path, cases=(1, 3), reps: int = 8, steps: int = 1000) -> dict:
    """Draw the figure to ``path`` (PNG); returns the numbers plotted (for the docs)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, len(cases), figsize=(5.2 * len(cases), 10.5), squeeze=False)
    summary = {}
    n = cfg.n_robots
    for col, case in enumerate(cases):
        data = rollouts(cfg, policy, case, reps, steps)
        ax = axes[0, col]
        for name, ls in (("rl", "-"), ("sm", "--")):
            roll = data[name][0]
            mean = {m: roll.metric(m).mean(axis=0) * 100 for m in ("coverage_a", "coverage_b", "mixing")}
            for metric, colour in (("coverage_a", "tab:orange"), ("coverage_b", "k"), ("mixing", "tab:purple")):
                ax.plot(mean[metric], ls=ls, color=colour, lw=1.2, label=f"{name.upper()} {metric.replace('_', ' ')}")
            summary[f"case{case}_{name}"] = {m: float(v[-1]) for m, v in mean.items()}
        ax.set_title(f"case {case}: RL (solid) vs SM (dashed), {reps} reps")
        ax.set_xlabel("step")
        ax.set_ylabel("%")
        ax.grid(alpha=0.3)
        if col == 0:
            ax.legend(fontsize=7, ncol=2)
        ax = axes[1, col]
        for name, ls in (("rl", "-"), ("sm", "--")):
            roll = data[name][0]
            for j, metric in enumerate(m for m in roll.names if m.startswith("n_") and m[2:] in
                                        (MODES if name == "rl" else ("moving", "walling", "avoiding"))):
                share = roll.metric(metric).mean(axis=0) / n * 100
                ax.plot(share, ls=ls, color=f"C{j}", lw=1.1, label=f"{name.upper()} {metric[2:]}")
        ax.set_title("robots per mode (RL) / state (SM), %")
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, ncol=2)
        ax = axes[2, col]
        counts = data["rl"][1].counts
        frac = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1)
        bottom = np.zeros(len(frac))
        for j, mode in enumerate(MODES):
            ax.bar(np.arange(len(frac)), frac[:, j] * 100, bottom=bottom, color=f"C{j}", label=mode)
            bottom += frac[:, j] * 100
        for x, tot in enumerate(counts.sum(axis=1)):
            ax.text(x, 101, f"{tot / max(counts.sum(), 1) * 100:.0f}%", ha="center", fontsize=6)
        ax.set_ylim(0, 108)
        ax.set_title("RL decisions by non-nestmates sensed (share of decisions on top)", fontsize=9)
        ax.set_xlabel("non-nestmates sensed")
        ax.set_ylabel("% of decisions")
        ax.legend(fontsize=6)
        summary[f"case{case}_rl_actions_by_others"] = counts.tolist()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(Path(path), buf.getvalue())
    return summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default=None)
    ap.add_argument("--reps", type=int, default=8)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--timer", type=float, default=3.0)
    ap.add_argument("--out", type=Path, default=Path("docs/figures/rl_vs_sm.png"))
    a = ap.parse_args()
    cfg = load_config(None, [f"controller.timer_s={a.timer}"])
    import json

    print(json.dumps(behaviour_figure(cfg, load_policy(a.policy), a.out, reps=a.reps, steps=a.steps)))


if __name__ == "__main__":
    main()
