"""Baselines of standard MARL algorithms on the walling task (docs/marl-benchmark.md): BenchMARL's
MAPPO and IPPO on continuous control (turn rate, speed) and IQL, MAPPO and IPPO on the four modes,
cases 1 and 3, three seeds each, a fixed frame budget, every policy evaluated greedily on fixed
replications beside the SM, the CRW, the potential field and the shipped DQN, and aggregated across
seeds x cases (``experiments.aggregate``: IQM, stratified bootstrap 95% CIs, probability of
improvement over the SM).

    nohup nice -n 19 python benchmarks/marl_benchmark.py --out marl-bench --doc docs/marl-benchmark.md \\
        --results docs/results/marl-benchmark/results.json > marl-bench.log 2>&1 &
    python benchmarks/marl_benchmark.py --out /tmp/marl-smoke --smoke      # the same pipeline, tiny

Resumable: each training run (algorithm, case, seed) trains, is evaluated and writes
``runs/<name>/scores.json`` as its last act; a rerun of the same command skips the runs and
baselines already there (an interrupted run restarts from its beginning) and then rewrites the
report (after every run, so a report of the algorithms finished so far is always there). The
protocol is stored in ``protocol.json``; a rerun with another protocol in the same directory is
refused. One thread for torch and numba throughout (the machine is shared). An algorithm named
``<name>_continuous`` runs on ``action_type="continuous"``, the others on the four modes.
``--group-map swarm`` trains one policy per swarm (BenchMARL's groups "a" and "b"; a protocol of its
own, so its own ``--out``), scored on the same replications as the table's runs.
``--only baselines,mappo_continuous`` makes this process compute only those (the baselines, the
runs of those algorithms) and read the rest where it is stored: several such processes on
disjoint parts of one directory share the work.
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # run as a script; imported (by its tests), the importer's threads stay
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from benchmarl.experiment.callback import Callback  # noqa: E402

from swarmwall.config import load_config  # noqa: E402
from swarmwall.experiments.aggregate import summarize  # noqa: E402
from swarmwall.experiments.seed_eval import rollout_scores  # noqa: E402
from swarmwall.io import write_json, write_text  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_DQN = ROOT / "src" / "swarmwall" / "policies" / "policy.pt"
FULL = {
    # continuous control first: with the time left short, those are the runs not made before
    "algorithms": ["mappo_continuous", "ippo_continuous", "iql", "mappo", "ippo"], "cases": [1, 3], "seeds": [0, 1, 2],
    "frames": 3000,  # swarm steps per training run (x 60 robots = 180,000 robot transitions)
    "batch_frames": 600, "max_cycles": 200, "timer_s": 3.0, "overrides": [],
    # BenchMARL's defaults but for these, which make a run fit the budget: an MLP of 64-64 (tanh)
    # instead of 256-256, IQL's optimizer steps per batch 100 instead of 1000, lr 3e-4 instead of 5e-5
    "hidden": [64, 64], "iql_optimizer_steps": 100, "lr": 3e-4,
    # training worlds use world seeds 0-2 (the experiment seeds); evaluation another world seed
    "evaluation": {"world_seed": 100, "reps": 5, "steps": 1000},  # replications 0..reps-1
}
SMOKE = {**FULL, "seeds": [0], "frames": 60, "batch_frames": 30, "max_cycles": 30,
         "overrides": ["world.robots_a=3", "world.robots_b=3"],
         "evaluation": {"world_seed": 100, "reps": 2, "steps": 40}}
SCORES = {"coverage": True, "mixing": False, "mixing_early": False, "settling": False}  # higher is better?
BASELINES = ("sm", "crw", "potential", "dqn")
MARK_BEGIN, MARK_END = "<!-- marl-benchmark: begin -->", "<!-- marl-benchmark: end -->"


def eval_config(p: dict, case: int):
    e = p["evaluation"]
    return load_config(None, list(p["overrides"])).replace(**{
        "run.case": case, "run.seed": e["world_seed"], "run.steps": e["steps"], "controller.timer_s": p["timer_s"]})


def rep_ids(p: dict) -> np.ndarray:
    return np.arange(p["evaluation"]["reps"], dtype=np.int64)


class Curve(Callback):
    """The learning curve of a BenchMARL run: frames collected and mean reward per robot-step of each batch."""

    def __init__(self):
        super().__init__()
        self.points: list[dict] = []

    def on_batch_collected(self, batch):
        rewards = [batch["next", g, "reward"] for g in self.experiment.group_map]  # every group's robots
        mean = (float(rewards[0].mean()) if len(rewards) == 1
                else sum(float(r.sum()) for r in rewards) / sum(r.numel() for r in rewards))
        self.points.append({"frames": int(self.experiment.total_frames), "reward": mean})


class Recorded:
    """Metrics (B, T + 1) by name, read like a ``simulation.Rollout`` by ``rollout_scores``."""

    def __init__(self, rows: list[dict[str, np.ndarray]]):
        self._m = {name: np.stack([r[name] for r in rows], axis=1) for name in rows[0]}
        self.names = list(self._m)  # as a Rollout's: rollout_scores reads the n_<state> counts from them

    def metric(self, name: str) -> np.ndarray:
        return self._m[name]


def action_type(algorithm: str) -> str:
    return "continuous" if algorithm.endswith("_continuous") else "modes"


def label(algorithm: str) -> str:
    name = algorithm.split("_")[0].upper()
    return f"{name}, continuous" if action_type(algorithm) == "continuous" else f"{name}, modes"


def greedy_rollout(p: dict, case: int, act, actions: str = "modes") -> dict:
    """Scores of ``act`` (flat observations (E, N, K, 4) -> modes (E, N), or (E, N, 2) continuous
    actions with ``actions="continuous"``) on the evaluation replications of ``case``, every robot
    asked every step (committed robots ignore theirs)."""
    from swarmwall.env import make_vec

    cfg = eval_config(p, case)
    vec = make_vec(len(rep_ids(p)), cfg, max_steps=cfg.run.steps, autoreset=False, obs_format="flat",
                   action_type=actions)
    obs, info = vec.reset(seed=cfg.run.seed)  # replications 0..E-1, as rep_ids(p)
    rows = [info["metrics"]]
    for _ in range(cfg.run.steps):
        obs, _, _, _, info = vec.step(act(obs))
        rows.append(info["metrics"])
    return rollout_scores(vec.cfg, Recorded(rows))  # the config the env ran (its controller)


def baseline_scores(p: dict, name: str, case: int) -> dict:
    from swarmwall.simulation import Session

    cfg = eval_config(p, case)
    if name == "dqn":
        from swarmwall import runtime
        from swarmwall.rl.policy import load_network, make_policy

        net, _ = load_network(SHIPPED_DQN)
        c = cfg.replace(**{"controller.name": "rl"})
        with runtime.torch_threads(1):
            return rollout_scores(c, Session(c, rep_ids(p), make_policy(net, cfg.controller.precision),
                                             extra=False).run())
    c = cfg.replace(**{"controller.name": name})
    return rollout_scores(c, Session(c, rep_ids(p), extra=False).run())


def train_and_evaluate(p: dict, algorithm: str, case: int, seed: int, folder: Path) -> dict:
    """One BenchMARL run to ``p["frames"]`` frames, its learning curve, then its greedy policy's scores."""
    import torch
    from benchmarl.algorithms import IppoConfig, IqlConfig, MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from swarmwall.env.benchmarl import SwarmWallTask

    torch.set_num_threads(1)
    kind = action_type(algorithm)
    task = SwarmWallTask.WALLING.get_task({"case": case, "timer_s": p["timer_s"], "max_cycles": p["max_cycles"],
                                           "obs_format": "flat", "overrides": list(p["overrides"]),
                                           "action_type": kind, "group_map": p.get("group_map", "agents")})
    c = ExperimentConfig.get_from_yaml()
    c.sampling_device = c.train_device = c.buffer_device = "cpu"
    c.max_n_frames = p["frames"]
    c.on_policy_collected_frames_per_batch = c.off_policy_collected_frames_per_batch = p["batch_frames"]
    c.on_policy_n_envs_per_worker = c.off_policy_n_envs_per_worker = 1
    c.off_policy_n_optimizer_steps = p["iql_optimizer_steps"]
    c.lr = p["lr"]
    c.evaluation = c.render = c.create_json = c.checkpoint_at_end = False
    c.loggers = []
    c.save_folder = str(folder)
    algo = {"iql": IqlConfig, "mappo": MappoConfig, "ippo": IppoConfig}[algorithm.split("_")[0]].get_from_yaml()
    mlp = MlpConfig(num_cells=list(p["hidden"]), activation_class=torch.nn.Tanh, layer_class=torch.nn.Linear)
    curve = Curve()
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        exp = Experiment(task=task, algorithm_config=algo, model_config=mlp, critic_model_config=mlp, seed=seed,
                         config=c, callbacks=[curve])
        exp.run()
    took = time.perf_counter() - t0
    policy = exp.policy
    torch.save(policy.state_dict(), folder / "policy_state.pt")
    # each group's robots, by index: the agents are named <swarm letter>_<i> in robot order
    names = [a for agents in exp.group_map.values() for a in agents]
    order = {a: i for i, a in enumerate(sorted(names, key=lambda a: (a.split("_")[0], int(a.split("_")[1]))))}
    members = {g: np.array([order[a] for a in agents]) for g, agents in exp.group_map.items()}

    def act(obs: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(obs.reshape(*obs.shape[:2], -1))
        td = TensorDict({g: TensorDict({"observation": x[:, idx]}, batch_size=(x.shape[0], len(idx)))
                         for g, idx in members.items()}, batch_size=x.shape[:1])
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            out = policy(td)
        first = out[next(iter(members)), "action"].numpy()
        actions = np.zeros((x.shape[0], x.shape[1], *first.shape[2:]), first.dtype)
        for g, idx in members.items():
            actions[:, idx] = out[g, "action"].numpy()
        return actions

    t1 = time.perf_counter()
    scores = greedy_rollout(p, case, act, kind)
    return {"algorithm": algorithm, "case": case, "seed": seed, "frames": int(exp.total_frames),
            "train_s": took, "eval_s": time.perf_counter() - t1, "curve": curve.points, "scores": scores}


def aggregates(p: dict, runs: dict, base: dict) -> dict:
    """algorithm -> score -> ``summarize`` over seeds x cases, against the SM (the algorithms whose
    runs are all there)."""
    out = {}
    for algorithm in done(p, runs):
        out[algorithm] = {}
        for score, higher in SCORES.items():
            x = np.array([[runs[(algorithm, case, seed)]["scores"][score] for case in p["cases"]]
                          for seed in p["seeds"]])
            sm = np.array([[base[("sm", case)][score] for case in p["cases"]]])
            out[algorithm][score] = summarize(x, sm, higher_is_better=higher, seed=0)
    return out


def report(p: dict, runs: dict, base: dict, agg: dict) -> str:
    """The markdown of the results: the aggregate table, per-case means and the learning curves."""
    pct = {"coverage": 100, "mixing": 100, "mixing_early": 100, "settling": 1}
    head = "| controller | coverage (%) | mixing (%) | mixing, first 300 steps (%) | settling (steps) |"
    lines = [f"Budget: {p['frames']:,} frames (swarm steps) per run, batches of {p['batch_frames']}, episodes of "
             f"{p['max_cycles']} steps; evaluation: world seed {p['evaluation']['world_seed']}, replications "
             f"0..{p['evaluation']['reps'] - 1}, "
             f"{p['evaluation']['steps']} steps, timer {p['timer_s']} s, cases {', '.join(map(str, p['cases']))}; "
             f"seeds {', '.join(map(str, p['seeds']))}.", "",
             "IQM over seeds x cases [stratified bootstrap 95% CI]; P = probability of improving on the SM "
             "(0.5: no difference). The baselines are one run each: their mean over the cases. Settling: the "
             "first step from which both replication-mean coverage curves stay within MODEL.md's band "
             f"around their final level; {p['evaluation']['steps'] + 1} if one never does.", "",
             head, "|---|---|---|---|---|"]
    algorithms = done(p, runs)
    for algorithm in algorithms:
        cells = []
        for score in SCORES:
            s, k = agg[algorithm][score], pct[score]
            lo, hi = s["iqm_ci"]
            cells.append(f"{k * s['iqm']:.1f} [{k * lo:.1f}, {k * hi:.1f}], P {s['probability_of_improvement']:.2f}")
        lines.append(f"| {label(algorithm)} (BenchMARL, MLP) | " + " | ".join(cells) + " |")
    names = {"sm": "SM", "crw": "CRW (no walling)", "potential": "potential field",
             "dqn": "shipped DQN (`policies/policy.pt`)"}
    for b in BASELINES:
        cells = [f"{pct[s] * np.mean([base[(b, case)][s] for case in p['cases']]):.1f}" for s in SCORES]
        lines.append(f"| {names[b]} | " + " | ".join(cells) + " |")
    lines += ["", "Per case (mean over seeds; baselines: their one run):", "",
              "| controller | case | coverage (%) | mixing (%) | mixing, first 300 steps (%) | settling (steps) |",
              "|---|---|---|---|---|---|"]
    for case in p["cases"]:
        for algorithm in algorithms:
            vals = [np.mean([runs[(algorithm, case, s)]["scores"][k] for s in p["seeds"]]) for k in SCORES]
            lines.append(f"| {label(algorithm)} | {case} | " + " | ".join(
                f"{pct[k] * v:.1f}" for k, v in zip(SCORES, vals, strict=True)) + " |")
        for b in BASELINES:
            lines.append(f"| {names[b]} | {case} | " + " | ".join(
                f"{pct[k] * base[(b, case)][k]:.1f}" for k in SCORES) + " |")
    if algorithms:
        first = runs[(algorithms[0], p["cases"][0], p["seeds"][0])]["curve"]
        lines += ["", "Learning curves: mean reward per robot-step of each collected batch (mean over seeds), "
                  "by frames collected:", "", "| algorithm | case | " + " | ".join(str(pt["frames"]) for pt in first)
                  + " |", "|---|---|" + "---|" * len(first)]
    for algorithm in algorithms:
        for case in p["cases"]:
            curves = np.array([[pt["reward"] for pt in runs[(algorithm, case, s)]["curve"]] for s in p["seeds"]])
            lines.append(f"| {label(algorithm)} | {case} | " + " | ".join(f"{v:+.3f}" for v in curves.mean(0)) + " |")
    imported = sorted({(label(k[0]), r["imported_from"]) for k, r in runs.items() if "imported_from" in r})
    for name, where in imported:
        lines += ["", f"The {name} runs are an earlier run's of the same protocol, not retrained here: {where}."]
    missing = [a for a in p["algorithms"] if a not in algorithms]
    if missing:
        lines += ["", f"Not finished yet: {', '.join(label(a) for a in missing)}."]
    cost = sum(r["train_s"] + r["eval_s"] for r in runs.values())
    lines += ["", f"Wall time of the {len(runs)} runs (training and evaluation): {cost / 60:.0f} min."]
    return "\n".join(lines)


def done(p: dict, runs: dict) -> list[str]:
    """The algorithms of ``p`` whose runs (every case and seed) are all in ``runs``."""
    return [a for a in p["algorithms"] if all((a, c, s) in runs for c in p["cases"] for s in p["seeds"])]


def write_doc(doc: Path, text: str) -> None:
    """Replace what lies between the markers of ``doc`` with ``text``."""
    old = doc.read_text()
    a, b = old.index(MARK_BEGIN) + len(MARK_BEGIN), old.index(MARK_END)
    write_text(doc, old[:a] + "\n" + text + "\n" + old[b:])


def publish(out: Path, p: dict, runs: dict, base: dict, doc: Path | None, results: Path | None) -> str:
    """The report of what is stored: ``out/results.json``, ``out/report.md`` and, with ``doc`` or
    ``results``, the marked section of ``doc`` and a copy of the results file."""
    agg = aggregates(p, runs, base)
    data = {"protocol": p, "aggregates": agg, "runs": [runs[k] for k in sorted(runs)],
            "baselines": {f"{n}-case{c}": v for (n, c), v in base.items()}}
    write_json(out / "results.json", data)
    if results is not None:
        results.parent.mkdir(parents=True, exist_ok=True)
        write_json(results, data)
    text = report(p, runs, base, agg)
    write_text(out / "report.md", text + "\n")
    if doc is not None:
        write_doc(doc, text)
    return text


def run(out: Path, p: dict, doc: Path | None = None, results: Path | None = None,
        only: set[str] | None = None) -> str:
    """Everything of protocol ``p`` under ``out`` that is not there yet (with ``only``: of those
    parts, "baselines" and algorithm names), then the report (returned, written to ``out/report.md``
    and, with ``doc``, into its marked section; rewritten after every run, so that it always holds
    the algorithms finished so far; not before every baseline is there)."""
    out.mkdir(parents=True, exist_ok=True)
    stored = out / "protocol.json"
    if stored.exists() and json.loads(stored.read_text()) != p:
        raise SystemExit(f"error: {out} holds results of another protocol ({stored}); use another --out")
    write_json(stored, p)
    base = {}
    for name in BASELINES:
        for case in p["cases"]:
            f = out / "baselines" / f"{name}-case{case}.json"
            if not f.exists() and only is not None and "baselines" not in only:
                continue
            if not f.exists():
                f.parent.mkdir(exist_ok=True)
                write_json(f, baseline_scores(p, name, case))
                print(f"baseline {name}, case {case}: done", flush=True)
            base[(name, case)] = json.loads(f.read_text())
    keys = [(a, c, s) for a in p["algorithms"] for c in p["cases"] for s in p["seeds"]]
    folders = {k: out / "runs" / f"{k[0]}-case{k[1]}-seed{k[2]}" for k in keys}
    # every stored run first, so that a report written after a new run shows all the finished ones
    runs = {k: json.loads((f / "scores.json").read_text()) for k, f in folders.items() if (f / "scores.json").exists()}
    for algorithm, case, seed in keys:
        folder = folders[(algorithm, case, seed)]
        f = folder / "scores.json"
        if not f.exists() and only is not None and algorithm not in only:
            continue
        if not f.exists():
            folder.mkdir(parents=True, exist_ok=True)
            result = train_and_evaluate(p, algorithm, case, seed, folder)
            write_json(f, result)
            print(f"{algorithm}, case {case}, seed {seed}: trained in {result['train_s']:.0f} s, "
                  f"evaluated in {result['eval_s']:.0f} s, scores {result['scores']}", flush=True)
            runs[(algorithm, case, seed)] = json.loads(f.read_text())
            base = stored_baselines(out, p)  # another process may have computed them meanwhile
            if base is not None:
                publish(out, p, runs, base, doc, results)
    base = stored_baselines(out, p)
    if base is None:
        return "baselines missing: no report yet"
    return publish(out, p, runs, base, doc, results)


def stored_baselines(out: Path, p: dict) -> dict | None:
    """(name, case) -> stored scores of every baseline, or None while one is missing."""
    files = {(name, case): out / "baselines" / f"{name}-case{case}.json" for name in BASELINES for case in p["cases"]}
    if not all(f.exists() for f in files.values()):
        return None
    return {k: json.loads(f.read_text()) for k, f in files.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="results directory (resumed if it exists)")
    ap.add_argument("--smoke", action="store_true", help="the same pipeline on a tiny world, in minutes")
    ap.add_argument("--doc", type=Path, help="markdown file whose marked results section is rewritten")
    ap.add_argument("--results", type=Path, help="where a copy of results.json is written (the published data)")
    ap.add_argument("--only", help="comma-separated parts this process computes: baselines and algorithm names")
    ap.add_argument("--group-map", choices=["agents", "swarm"], default="agents",
                    help="BenchMARL groups: one of all robots (the published table) or one per swarm")
    args = ap.parse_args(argv)
    p = SMOKE if args.smoke else FULL
    if args.group_map != "agents":  # the published protocol has no such key: its directories stay valid
        p = {**p, "group_map": args.group_map}
    only = None if args.only is None else set(args.only.split(","))
    unknown = sorted((only or set()) - {"baselines", *p["algorithms"]})
    if unknown:
        raise SystemExit(f"error: --only: unknown part(s) {', '.join(unknown)} "
                         f"(known: baselines, {', '.join(p['algorithms'])})")
    print(run(args.out, p, args.doc, args.results, only))
    return 0


if __name__ == "__main__":
    sys.exit(main())
