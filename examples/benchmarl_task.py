"""BenchMARL on the swarmwall env: the package's walling task (``swarmwall.env.benchmarl``) trained
with any of BenchMARL's discrete-action algorithms (MAPPO by default, IQL, QMIX, VDN, IPPO).

    pip install -e '.[env,marl]' -c constraints.txt
    python examples/benchmarl_task.py --frames 6000 --algorithm mappo --group-map swarm

The task is ``SwarmWallTask.WALLING.get_task({...})`` with its parameters (``TaskConfig``): here
the flat (7, 4) observation by default (flattened to 28 features for BenchMARL's MLPs), all robots
in one group so that ``share_policy_params`` gives the paper's one shared network, or one group
per swarm with ``--group-map swarm``; ``--drive b`` lets the SM drive swarm B while swarm A learns
(``--driver crw`` or ``potential`` for another); ``--action-type continuous`` gives each robot a
(turn rate, speed) instead of the four modes (MAPPO and IPPO take either):

    python examples/benchmarl_task.py --action-type continuous --group-map swarm --drive b --driver potential
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from benchmarl.algorithms import IppoConfig, IqlConfig, MappoConfig, QmixConfig, VdnConfig
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig
from torch import nn

from swarmwall.env.benchmarl import SwarmWallTask

ALGORITHMS = {"mappo": MappoConfig, "ippo": IppoConfig, "iql": IqlConfig, "qmix": QmixConfig, "vdn": VdnConfig}


def experiment_config(args, folder: Path) -> ExperimentConfig:
    """BenchMARL's defaults, sized for a short CPU run and without loggers or videos."""
    c = ExperimentConfig.get_from_yaml()
    c.sampling_device = c.train_device = c.buffer_device = "cpu"
    c.max_n_frames = args.frames
    c.on_policy_collected_frames_per_batch = c.off_policy_collected_frames_per_batch = args.batch_frames
    c.on_policy_n_envs_per_worker = c.off_policy_n_envs_per_worker = 1
    c.on_policy_n_minibatch_iters = 2
    c.on_policy_minibatch_size = min(args.batch_frames, 64)
    c.off_policy_n_optimizer_steps = 4
    c.off_policy_train_batch_size = 32
    c.off_policy_memory_size = 10 * args.batch_frames
    c.lr = args.lr
    c.evaluation = False
    c.render = False
    c.loggers = []
    c.create_json = False
    c.checkpoint_at_end = False
    c.save_folder = str(folder)
    return c


def train(args) -> Experiment:
    config = {"case": args.case, "timer_s": args.timer, "max_cycles": args.max_cycles, "obs_format": args.obs_format,
              "group_map": args.group_map, "driven_swarm": args.drive, "driver": args.driver,
              "action_type": args.action_type, "overrides": list(args.set or [])}
    task = SwarmWallTask.WALLING.get_task(config=config)
    algorithm = ALGORITHMS[args.algorithm].get_from_yaml()
    model = MlpConfig(num_cells=[args.hidden, args.hidden], activation_class=nn.Tanh, layer_class=nn.Linear)
    folder = Path(args.out or tempfile.mkdtemp(prefix="benchmarl_swarmwall_"))
    folder.mkdir(parents=True, exist_ok=True)
    exp = Experiment(task=task, algorithm_config=algorithm, model_config=model, critic_model_config=model,
                     seed=args.seed, config=experiment_config(args, folder))
    t0 = time.perf_counter()
    exp.run()
    print(f"{args.algorithm}: {exp.total_frames} frames, {exp.n_iters_performed} iterations in "
          f"{time.perf_counter() - t0:.1f} s; results in {exp.folder_name}")
    return exp


def parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algorithm", choices=sorted(ALGORITHMS), default="mappo")
    ap.add_argument("--frames", type=int, default=6000, help="swarm steps collected in all")
    ap.add_argument("--batch-frames", type=int, default=600, help="swarm steps per iteration")
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--case", type=int, default=3)
    ap.add_argument("--timer", type=float, default=3.0)
    ap.add_argument("--max-cycles", type=int, default=200, help="episode length")
    ap.add_argument("--obs-format", choices=["flat", "dict"], default="flat")
    ap.add_argument("--group-map", choices=["agents", "swarm"], default="agents")
    ap.add_argument("--drive", choices=["a", "b"], help="a swarm the SM drives while the other learns")
    ap.add_argument("--driver", choices=["sm", "crw", "potential"], default="sm", help="what drives --drive")
    ap.add_argument("--action-type", choices=["modes", "continuous"], default="modes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="BenchMARL's output folder (default: a new temporary one)")
    ap.add_argument("--set", action="append", help="config override, e.g. --set world.robots_a=10")
    return ap.parse_args(argv)


if __name__ == "__main__":
    train(parse())
