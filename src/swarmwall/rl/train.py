"""CTDE DQN for the RL-FSM hybrid: one Q-network shared by every robot, one replay buffer.

Read top to bottom, :func:`training_step` and :func:`train` are the whole algorithm (CleanRL
style); the helpers above them are small. One training step = one step of the ``num_envs``
training worlds (a ``simulation.Session``; every free robot decides, epsilon-greedy) + one
gradient update (:func:`gradient_update`) on a batch from the replay buffer. What carries from
step to step is a :class:`TrainState` (networks, optimizer, replay, generators, counters,
curves, the worlds) holding the :class:`OpenTransitions`;
both pack and unpack themselves, and that is the checkpoint.

Transitions are semi-Markov. A robot only decides when it is free (``timer == 0``); a STANDSTILL
commits it for the walling timer (longer if moving nestmates keep resetting it), during which it
ignores actions. So a transition starts at a decision and ends at the robot's next decision point,
k >= 1 steps later: reward = sum_{j<k} gamma^j r_{t+j}, discount = gamma^k, and the TD target is
reward + discount * max_a Q_target(next_obs, a). With the 0 s timer, or for the moving modes,
k = 1 and this is plain DQN. Episodes end by truncation after ``episode_steps``; the open
transitions are closed there with the final observation and bootstrap (the task has no terminal
state).

Randomness: the worlds and the exploration draws come from the counter-based ``swarmwall.rng``
(training worlds use replication ids from ``TRAIN_REP_BASE`` on, so they never coincide with the
evaluation replications 0..R-1); the network initialisation, dropout and replay sampling use torch
generators seeded from the config seed. Torch's global RNG is never touched, and a checkpoint holds
every generator state, so ``--resume`` ends bit-identical to an uninterrupted run.
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from numba import njit
from torch.nn import functional as F

from swarmwall import rng, runtime
from swarmwall.config import Config
from swarmwall.errors import CheckpointError, UserError
from swarmwall.io import write_csv
from swarmwall.rl.checkpoint import CHECKPOINT_FORMAT, CHECKPOINT_NAME, POLICY_FORMAT, POLICY_NAME, VERSION
from swarmwall.rl.checkpoint import save as save_file
from swarmwall.rl.fused import FusedPolicy
from swarmwall.rl.fused_update import ClipAdam, FusedUpdate
from swarmwall.rl.greedy import GreedyPolicy, _fold, _folded_q
from swarmwall.rl.network import QNetwork, build_network
from swarmwall.rl.policy import make_policy
from swarmwall.rl.replay import ReplayBuffer
from swarmwall.simulation import Metrics, Session, free_actions, run
from swarmwall.world.layouts import initial_state
from swarmwall.world.reward import reward
from swarmwall.world.state import MAX_SWARMS, WorldState, coverage_names

TRAIN_REP_BASE = 2**40
# Sub-keys of the counter RNG and of the torch generator seeds.
_SUB_EXPLORE, _SUB_RANDOM_ACTION = 0, 1
_SEED_INIT, _SEED_SAMPLE, _SEED_DROPOUT = 101, 102, 103
CURVE_NAME = "learning_curve.csv"
EVAL_NAME = "eval.csv"


# --- schedules -------------------------------------------------------------------------------------

def epsilon(rl_cfg, step: int) -> float:
    """Exploration rate at training step ``step`` (0-based): linear from eps_start at step 0 to
    eps_end at step eps_steps, constant after."""
    if step >= rl_cfg.eps_steps:
        return rl_cfg.eps_end
    return rl_cfg.eps_start + (step / rl_cfg.eps_steps) * (rl_cfg.eps_end - rl_cfg.eps_start)


def updates_at(rl_cfg, step: int) -> bool:
    """Whether training step ``step`` (0-based) ends with a gradient update."""
    return step >= rl_cfg.learning_starts


def target_copy_at(rl_cfg, step: int) -> bool:
    """Whether the target network is copied from the online one after training step ``step``
    (0-based): after steps target_every - 1, 2 * target_every - 1, ..., i.e. every target_every
    training steps."""
    return (step + 1) % rl_cfg.target_every == 0


def torch_seed(seed: int, sub: int) -> int:
    """A 63-bit torch generator seed derived from the config seed."""
    return int(rng.key(seed, 0, 0, 0, rng.POLICY, sub)) & (2**63 - 1)


def make_generator(seed: int, sub: int) -> torch.Generator:
    g = torch.Generator()
    g.manual_seed(torch_seed(seed, sub))
    return g


def init_network(cfg: Config) -> QNetwork:
    """The online network's initial weights, seeded from the config seed without touching torch's
    global RNG (it is forked and restored)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(torch_seed(cfg.run.seed, _SEED_INIT))
        return build_network(cfg.rl)


@njit(cache=True)
def _explore_draws(seed, reps, step, n, u_explore, u_action):
    for b in range(reps.shape[0]):
        for i in range(n):
            u_explore[b, i] = rng.uniform(seed, reps[b], step, i, rng.POLICY, _SUB_EXPLORE)
            u_action[b, i] = rng.uniform(seed, reps[b], step, i, rng.POLICY, _SUB_RANDOM_ACTION)


def explore(seed: int, state: WorldState, greedy: np.ndarray, eps: float, n_actions: int) -> np.ndarray:
    """Epsilon-greedy actions (B, N) int8 from greedy ones, random ones uniform over ``n_actions``
    modes; the draws are keyed by (seed, replication, step, robot)."""
    b, n = greedy.shape
    u_explore = np.empty((b, n))
    u_action = np.empty((b, n))
    _explore_draws(np.int64(seed), state.reps, np.int64(state.step), n, u_explore, u_action)
    random_action = np.minimum((u_action * n_actions).astype(np.int8), n_actions - 1)
    return np.where(u_explore < eps, random_action, greedy).astype(np.int8)


def td_loss(net: QNetwork, target: QNetwork, batch: dict[str, torch.Tensor], target_folded: dict | None = None
            ) -> torch.Tensor:
    """Huber loss between Q(obs, action) and reward + discount * max_a Q_target(next_obs, a)
    (``discount`` = gamma^k of the semi-Markov transition). ``target_folded`` (``greedy._fold`` of
    the eval-mode target) computes the target's Q-values in the folded form: the same function in
    fewer operations, since the target only changes at a copy."""
    with torch.no_grad():
        if target_folded is None:
            next_q = target(batch["next_obs"], batch["next_mask"]).max(dim=1).values
        else:
            next_q = _folded_q(target_folded, batch["next_obs"], batch["next_mask"]).max(dim=1).values
        td_target = batch["reward"] + batch["discount"] * next_q
    q = net(batch["obs"], batch["mask"]).gather(1, batch["action"][:, None]).squeeze(1)
    return F.smooth_l1_loss(q, td_target)


# --- training worlds -------------------------------------------------------------------------------

def episode_cases(cfg: Config, episode: int) -> list[int]:
    """The layout of each training world in episode ``episode`` (uniform over ``rl.cases``)."""
    cases = cfg.rl.cases
    out = []
    for j in range(cfg.rl.num_envs):
        u = rng.uniform(cfg.run.seed, TRAIN_REP_BASE + j, episode, 0, rng.EPISODE, 0)
        out.append(int(cases[min(int(u * len(cases)), len(cases) - 1)]))
    return out


def episode_worlds(cfg: Config, episode: int) -> tuple[WorldState, list[int]]:
    """Fresh training worlds of episode ``episode``: one row per world, replication id
    TRAIN_REP_BASE + episode * num_envs + j."""
    w = cfg.world
    cases = episode_cases(cfg, episode)
    n_a, n_b, *more = cfg.swarm_sizes
    rows = [initial_state(c, n_a, n_b, w.arena, w.radius, cfg.run.seed,
                          np.array([TRAIN_REP_BASE + episode * cfg.rl.num_envs + j]), more=more,
                          obstacles=w.obstacles)
            for j, c in enumerate(cases)]
    return concat_states(rows), cases


def concat_states(states: list[WorldState]) -> WorldState:
    if len(states) == 1:
        return states[0]
    s0 = states[0]
    arrays = {f: np.concatenate([getattr(s, f) for s in states])
              for f in ("pos", "heading", "vel", "ctrl", "timer", "moving", "still", "reps", "target", "trips")}
    return WorldState(swarm=s0.swarm, step=s0.step, seed=s0.seed, **arrays)


_STATE_ARRAYS = ("pos", "heading", "vel", "ctrl", "timer", "moving", "still", "swarm", "reps", "target", "trips")


def state_to_tensors(state: WorldState) -> dict:
    return {**{f: torch.from_numpy(getattr(state, f).copy()) for f in _STATE_ARRAYS},
            "step": int(state.step), "seed": int(state.seed)}


def state_from_tensors(d: dict) -> WorldState:
    # checkpoints from before the task hold no target / trips: fresh ones (zeros) are what they had
    return WorldState(**{f: d[f].numpy().copy() for f in _STATE_ARRAYS if f in d or f not in _TASK_ARRAYS},
                      step=int(d["step"]), seed=int(d["seed"]))


_TASK_ARRAYS = ("target", "trips")


# --- evaluation ------------------------------------------------------------------------------------

def evaluate_controller(cfg: Config, controller: str, policy: Callable | None) -> dict[str, dict[str, float]]:
    """Mean coverage ((A + B) / 2: the mean over the swarms) and mixing, over steps 1..eval_steps and
    at the last step, of ``rl.eval_reps`` replications (ids 0..R-1, seed ``run.seed``) of each training case, with one
    torch thread (exactly reproducible)."""
    out = {}
    for case in cfg.rl.cases:
        c = cfg.replace(**{"controller.name": controller, "run.case": case, "run.steps": cfg.rl.eval_steps,
                           "run.reps": cfg.rl.eval_reps})
        with runtime.torch_threads(1):
            roll = run(c, policy=policy)
        cov = np.stack([roll.metric(name)[:, 1:] for name in coverage_names(cfg.n_swarms)], axis=-1).mean(axis=-1)
        mixing = roll.metric("mixing")[:, 1:]
        out[str(case)] = {"coverage": float(cov.mean()), "mixing": float(mixing.mean()),
                          "coverage_final": float(cov[:, -1].mean()), "mixing_final": float(mixing[:, -1].mean())}
        if "trips_a" in roll.names:  # the task: round trips per robot by the end
            trips = sum(roll.metric(n)[:, -1] for n in roll.names if n.startswith("trips_"))
            out[str(case)]["trips"] = float(trips.mean() / c.n_robots)
    return out


CHECK = {"case": 3, "reps": 2, "steps": 200}


def reproduction_check(cfg: Config, policy: Callable) -> dict:
    """A short, exactly reproducible evaluation recorded in a policy's manifest (a test replays it):
    CHECK's case, replications 0..reps-1, seed ``run.seed``; final and mean metrics as float64."""
    case = CHECK["case"] if cfg.task.kind == "crw" else cfg.rl.cases[0]  # the task needs its sites
    c = cfg.replace(**{"controller.name": cfg.rl.controller, "run.case": case, "run.steps": CHECK["steps"],
                       "run.reps": CHECK["reps"]})
    with runtime.torch_threads(1):
        roll = run(c, policy=policy)
    out = {"case": case, "reps": list(range(CHECK["reps"])), "steps": CHECK["steps"], "seed": cfg.run.seed,
           "timer_s": cfg.controller.timer_s}
    for name in roll.names:
        values = roll.metric(name)
        out[f"{name}_final"] = [float(x) for x in values[:, -1]]
        out[f"{name}_mean"] = float(values[:, 1:].mean())
    return out


# --- the training state -----------------------------------------------------------------------------

@dataclass
class OpenTransitions:
    """Every robot's open semi-Markov transition: from its last decision to its next one.

    Attributes (B worlds, N robots, K tokens):
        obs: (B, N, K, 3) float32 and mask: (B, N, K) bool, the observation it decided on.
        act: (B, N) int64, the mode it chose.
        ret: (B, N) float64, sum_j gamma^j r_{t+j} over the steps since the decision.
        disc: (B, N) float64, gamma^k for the k steps since the decision.
        has: (B, N) bool, whether the robot has an open transition.
    """

    obs: np.ndarray
    mask: np.ndarray
    act: np.ndarray
    ret: np.ndarray
    disc: np.ndarray
    has: np.ndarray

    FIELDS = ("obs", "mask", "act", "ret", "disc", "has")

    @classmethod
    def empty(cls, b: int, n: int, k: int) -> OpenTransitions:
        return cls(np.zeros((b, n, k, 3), np.float32), np.zeros((b, n, k), bool), np.zeros((b, n), np.int64),
                   np.zeros((b, n)), np.ones((b, n)), np.zeros((b, n), bool))

    def close(self, which: np.ndarray, tokens: np.ndarray, mask: np.ndarray, replay: ReplayBuffer) -> None:
        """Store the transitions of the robots ``which`` (B, N) bool, ending at ``tokens``/``mask``."""
        if which.any():
            replay.add(self.obs[which], self.mask[which], self.act[which], self.ret[which], tokens[which],
                       mask[which], self.disc[which])

    def start(self, free: np.ndarray, tokens: np.ndarray, mask: np.ndarray, actions: np.ndarray) -> None:
        """Open a transition for every robot in ``free`` (B, N) bool that decided ``actions``."""
        self.obs[free], self.mask[free], self.act[free] = tokens[free], mask[free], actions[free]
        self.ret[free], self.disc[free], self.has[free] = 0.0, 1.0, True

    def accumulate(self, r: np.ndarray, gamma: float) -> None:
        """Add the step's rewards (B, N) float64 to every open transition."""
        self.ret += np.where(self.has, self.disc * r, 0.0)
        self.disc = np.where(self.has, self.disc * gamma, self.disc)

    def pack(self) -> dict[str, torch.Tensor]:
        return {f: torch.from_numpy(getattr(self, f).copy()) for f in self.FIELDS}

    @classmethod
    def unpack(cls, d: dict) -> OpenTransitions:
        return cls(**{f: d[f].numpy().copy() for f in cls.FIELDS})


@dataclass
class EpisodeStats:
    """Sums over the current episode: per-robot mean return, loss and number of updates, mean
    coverage of A and B, mixing (the learning curve's row is made from them)."""

    sums: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def add_step(self, r: np.ndarray, metrics: Metrics) -> None:
        self.sums[0] += r.mean()
        self.sums[3] += coverage_mean(metrics)
        self.sums[4] += metrics["mixing"].mean()

    def add_loss(self, loss: float) -> None:
        self.sums[1] += loss
        self.sums[2] += 1

    def row(self, steps: int) -> dict:
        s = self.sums
        return {"loss": float(s[1] / s[2]) if s[2] else math.nan, "return": float(s[0]),
                "coverage": float(s[3] / steps), "mixing": float(s[4] / steps)}


def coverage_mean(metrics: Metrics) -> float:
    """Mean of the swarms' coverage (A and B, and C, D where the metrics have them) over the worlds."""
    names = [name for name in coverage_names(MAX_SWARMS) if name in metrics]
    return float(np.stack([metrics[name] for name in names], axis=1).mean())


@dataclass
class TrainState:
    """Everything training carries from one step to the next; :meth:`pack` and :meth:`unpack` are
    the checkpoint, so that ``--resume`` continues exactly.

    ``session`` steps the ``num_envs`` training worlds of episode ``episode`` (layouts ``cases``);
    ``step`` counts training steps, ``ep_t`` the steps of the current episode, ``wall_s`` the wall
    seconds of earlier runs; ``curve`` and ``evals`` are the rows of the learning curve and the
    periodic evaluations so far.
    """

    net: QNetwork
    target: QNetwork
    opt: torch.optim.Optimizer
    replay: ReplayBuffer
    gen_sample: torch.Generator
    gen_dropout: torch.Generator
    session: Session
    cases: list[int]
    open: OpenTransitions
    stats: EpisodeStats
    step: int = 0
    episode: int = 0
    ep_t: int = 0
    wall_s: float = 0.0
    curve: list[dict] = field(default_factory=list)
    evals: list[dict] = field(default_factory=list)
    target_folded: dict | FusedPolicy | None = None  # gradient_update's folded target; None = stale
    fused_update: FusedUpdate | None = None  # gradient_update's buffers (rl.update = "simd" or "fused")
    acting: FusedPolicy | None = None  # act's fused policy of ``net``, refolded every step
    clip_adam: ClipAdam | None = None  # gradient_update's clip + Adam step (rl.update = "simd" or "fused")

    @classmethod
    def fresh(cls, cfg: Config) -> TrainState:
        rl = cfg.rl
        net = init_network(cfg)
        target = build_network(rl)
        target.load_state_dict(net.state_dict())
        target.eval()
        gen_dropout = make_generator(cfg.run.seed, _SEED_DROPOUT)
        net.drop.generator = gen_dropout
        worlds, cases = episode_worlds(cfg, 0)
        return cls(net=net, target=target, opt=torch.optim.Adam(net.parameters(), lr=rl.lr, fused=True),
                   replay=ReplayBuffer(rl.buffer_size, cfg.sensing.k),
                   gen_sample=make_generator(cfg.run.seed, _SEED_SAMPLE), gen_dropout=gen_dropout,
                   session=Session(training_config(cfg), extra=False, state=worlds), cases=cases,
                   open=OpenTransitions.empty(worlds.batch, cfg.n_robots, cfg.sensing.k), stats=EpisodeStats())

    def new_episode(self, cfg: Config) -> None:
        """The next episode's worlds; every open transition was closed at the truncation."""
        self.episode += 1
        self.ep_t = 0
        self.stats = EpisodeStats()
        self.open.has[:] = False
        worlds, self.cases = episode_worlds(cfg, self.episode)
        self.session.reset(worlds)

    def pack(self, cfg: Config, wall_s: float) -> dict:
        rl = cfg.rl
        return {
            "format": CHECKPOINT_FORMAT, "version": VERSION, "config": cfg.digest(),
            "net": self.net.state_dict(), "target": self.target.state_dict(), "optim": self.opt.state_dict(),
            "replay": self.replay.state_dict(),
            "rng": {"sample": self.gen_sample.get_state(), "dropout": self.gen_dropout.get_state()},
            "counters": {"step": self.step, "episode": self.episode, "ep_t": self.ep_t, "wall_s": wall_s},
            "world": state_to_tensors(self.session.state), "cases": list(self.cases),
            "pending": self.open.pack(), "ep_stats": torch.from_numpy(self.stats.sums.copy()),
            "curve": json.dumps(self.curve), "evals": json.dumps(self.evals),
            "hidden": rl.hidden, "heads": rl.heads, "dropout": rl.dropout, "steps": self.step,
        }

    def unpack(self, ckpt: dict, cfg: Config) -> None:
        """Restore a loaded checkpoint made with ``cfg``; ``CheckpointError`` (one line) when
        anything is missing or does not fit ``cfg``: every array must have a fresh run's shape and
        dtype, since the kernels trust them."""
        fresh = self._arrays()
        try:
            self._unpack(ckpt, fresh)  # checks the world's arrays before the kernels see them
            _check_arrays({k: v for k, v in self._arrays().items() if not k.startswith("world.")}, fresh)
            if (len(self.cases) != self.session.state.batch or not 0 <= self.ep_t < cfg.rl.episode_steps
                    or not 0 <= self.step <= cfg.rl.total_steps):
                raise ValueError("its counters do not match its config")
            if not isinstance(self.curve, list) or not isinstance(self.evals, list):
                raise ValueError("its learning curve is not a list")
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError, IndexError) as err:
            text = str(err).splitlines()[0][:120] if str(err) else ""
            raise CheckpointError(f"damaged or foreign checkpoint ({type(err).__name__}: {text})") from None

    def _arrays(self) -> dict[str, np.ndarray]:
        out = {f"world.{f}": getattr(self.session.state, f) for f in _STATE_ARRAYS}
        out.update({f"pending.{f}": getattr(self.open, f) for f in OpenTransitions.FIELDS})
        out["ep_stats"] = self.stats.sums
        return out

    def _unpack(self, ckpt: dict, fresh: dict[str, np.ndarray]) -> None:
        world = state_from_tensors(ckpt["world"])
        # before the session's kernels first run on them: they index by the shapes they are given
        _check_arrays({f"world.{f}": getattr(world, f) for f in _STATE_ARRAYS}, fresh)
        self.net.load_state_dict(ckpt["net"])
        self.target.load_state_dict(ckpt["target"])
        self.target_folded = self.fused_update = self.clip_adam = self.acting = None  # rebuilt on use
        self.opt.load_state_dict(ckpt["optim"])
        self.replay.load_state_dict(ckpt["replay"])
        self.gen_sample.set_state(ckpt["rng"]["sample"])
        self.gen_dropout.set_state(ckpt["rng"]["dropout"])
        c = ckpt["counters"]
        self.step, self.episode, self.ep_t, self.wall_s = int(c["step"]), int(c["episode"]), int(c["ep_t"]), \
            float(c["wall_s"])
        self.session.reset(world)
        self.cases = [int(x) for x in ckpt["cases"]]
        self.open = OpenTransitions.unpack(ckpt["pending"])
        self.stats = EpisodeStats(ckpt["ep_stats"].numpy().copy())
        self.curve = json.loads(ckpt["curve"])
        self.evals = json.loads(ckpt["evals"])


def _check_arrays(arrays: dict[str, np.ndarray], fresh: dict[str, np.ndarray]) -> None:
    """ValueError unless every array has the shape and dtype of the fresh run's array of its name."""
    for name, arr in arrays.items():
        want = fresh[name]
        if arr.shape != want.shape or arr.dtype != want.dtype:
            raise ValueError(f"{name} is {arr.dtype}{list(arr.shape)}, the config needs {want.dtype}{list(want.shape)}")


def training_config(cfg: Config) -> Config:
    """``cfg`` with the RL controller ``rl.controller`` (the training worlds always run the hybrid);
    with a task, on its one training layout (whose sites the kernels take)."""
    if cfg.task.kind == "crw":
        return cfg.replace(**{"controller.name": cfg.rl.controller})
    if len(set(cfg.rl.cases)) != 1:
        raise UserError(f"training on the task takes one layout (its nest and food sites): set rl.cases = [N], "
                        f"got {cfg.rl.cases}")
    return cfg.replace(**{"controller.name": cfg.rl.controller, "run.case": cfg.rl.cases[0]})


def gradient_update(ts: TrainState, rl_cfg) -> float:
    """One DQN update on a replay batch (Huber TD loss, clipped gradients); returns the loss.

    ``rl.update = "simd"``: loss and gradients by hand (``rl.fused_update``) with ``rl.gemm``'s
    products, the target's Q-values from its table (``rl.fused_table``); ``"fused"``: by hand with
    torch's products, the target through the fused fp32 kernels; ``"autograd"``: torch autograd,
    the target's forward in the folded torch form. Each way the target is refolded after every
    change of its weights (which resets ``ts.target_folded``) and the same Adam applies the
    clipped gradients. Costs: docs/benchmarks.md."""
    batch = ts.replay.sample(rl_cfg.batch_size, ts.gen_sample)
    if rl_cfg.update != "autograd":  # never runs the network's forward: its train/eval mode is unused
        simd = rl_cfg.update == "simd"
        if ts.target_folded is None:
            ts.target_folded = FusedPolicy(ts.target.eval(), "table" if simd else "fp32")
        if ts.fused_update is None:
            ts.fused_update = FusedUpdate(ts.net, own_gemm=simd)
            ts.clip_adam = ClipAdam(ts.opt, rl_cfg.grad_clip)
        with runtime.threads(numba=1):  # 64 robots: a second thread would only wait at the barrier
            next_q = ts.target_folded.q_values(batch["next_obs"].numpy(), batch["next_mask"].numpy()).max(axis=1)
        value = ts.fused_update.loss_and_grads(batch, next_q)
        norm = ts.clip_adam.clip()
    else:
        if ts.target_folded is None:
            ts.target_folded = _fold(ts.target.eval(), torch.float32)
        ts.net.train()
        loss = td_loss(ts.net, ts.target, batch, ts.target_folded)
        ts.opt.zero_grad(set_to_none=True)
        loss.backward()
        value = float(loss.detach())
        norm = torch.nn.utils.clip_grad_norm_(ts.net.parameters(), rl_cfg.grad_clip)
    if not (math.isfinite(value) and math.isfinite(float(norm))):
        raise TrainingDiverged(f"training diverged at step {ts.step}: the TD loss or its gradient is not finite "
                               f"(rl.lr = {rl_cfg.lr:g}); nothing after the last checkpoint was written")
    if rl_cfg.update != "autograd":
        ts.clip_adam.step()
    else:
        ts.opt.step()
    return value


class TrainingDiverged(UserError):
    """Training produced a non-finite loss, gradient or weight; nothing more is written."""


# --- the run ---------------------------------------------------------------------------------------

def act(ts: TrainState, tokens: np.ndarray, mask: np.ndarray, free: np.ndarray, own_gemm: bool = False) -> np.ndarray:
    """Greedy actions (B, N) int8 of the online network (its eval-mode function) for the robots
    ``free`` (B, N) to decide, 0 for the others (a robot whose timer runs ignores its action).
    Folded afresh (its weights change every update; ``ts.acting`` keeps the fused policy, so the
    network's train/eval mode is never toggled for it) and run through the fused fp32 kernels, the
    network's function at ~60% of the cost of its own forward for one 60-robot world
    (benchmarks/bench_rl.py), with at most one numba thread per world. A robot's action depends on
    its own tokens only: with ``own_gemm`` (``rl.update = "simd"``: the projection through
    ``rl.gemm``) a row rounds alike in any batch; torch's GEMM may round a row by the batch's size,
    as it does by the CPU."""
    if not free.any():  # nothing to fold for
        return np.zeros(free.shape, np.int8)
    if ts.acting is None:
        ts.acting = FusedPolicy(ts.net, "fp32", own_gemm=own_gemm)
    else:
        ts.acting.refold()
    with runtime.row_threads(tokens.shape[0]):
        return free_actions(ts.acting, tokens, mask, free, ts.net.head.out_features)


def _no_mark(part: str) -> None:
    pass


def training_step(cfg: Config, ts: TrainState, mark: Callable[[str], None] = _no_mark) -> tuple[float, dict | None]:
    """One training step (the body of :func:`train`'s loop): act, step the worlds, one gradient
    update, and at an episode's end its learning-curve row (appended to ``ts.curve``, returned)
    and the next episode's worlds. Returns (epsilon, row or None). ``mark(part)`` is called after
    each part (benchmarks time the parts with it)."""
    rl = cfg.rl
    session = ts.session
    # 1. act: every free robot closes its open transition and decides, epsilon-greedy
    tokens, mask = session.observation()
    free = session.state.timer == 0
    ts.open.close(ts.open.has & free, tokens, mask, ts.replay)
    mark("observe, close transitions into the replay")
    eps = epsilon(rl, ts.step)
    greedy = act(ts, tokens, mask, free, own_gemm=rl.update == "simd")
    mark("act: refold + fused greedy actions")
    actions = explore(cfg.run.seed, session.state, greedy, eps, ts.net.head.out_features)
    ts.open.start(free, tokens, mask, actions)
    mark("explore, open transitions")

    # 2. step the worlds; reward every robot; accumulate the open transitions
    before = session.state
    res = session.step(actions)
    mark("step the world (Session.step)")
    r = reward(cfg, res.metrics, res.readings, res.state, before).astype(np.float64)
    ts.open.accumulate(r, rl.gamma)
    ts.stats.add_step(r, res.metrics)
    ts.ep_t += 1
    mark("reward, accumulate")

    # 3. one gradient update, target copy on schedule
    if updates_at(rl, ts.step) and len(ts.replay) >= rl.batch_size:
        ts.stats.add_loss(gradient_update(ts, rl))
    mark("gradient update")
    if target_copy_at(rl, ts.step):
        ts.target.load_state_dict(ts.net.state_dict())
        ts.target_folded = None
    ts.step += 1

    # 4. episode end (truncation): close open transitions with a bootstrap, log, reset
    row = None
    if ts.ep_t == rl.episode_steps:
        tokens, mask = session.observation()
        ts.open.close(ts.open.has, tokens, mask, ts.replay)
        row = {"step": ts.step, "episode": ts.episode, "case": "/".join(map(str, ts.cases)),
               "epsilon": float(eps), **ts.stats.row(ts.ep_t),
               "coverage_final": coverage_mean(res.metrics),
               "mixing_final": float(res.metrics["mixing"].mean())}
        ts.curve.append(row)
        ts.new_episode(cfg)
    mark("target copy, episode end")
    return eps, row


@dataclass
class TrainingProgress:
    """What the progress bar shows, refreshed every ``every`` steps."""

    step: int = 0
    total: int = 0
    epsilon: float = 1.0
    loss: float = math.nan
    ret: float = math.nan
    coverage: float = math.nan
    mixing: float = math.nan
    steps_per_s: float = math.nan
    extra: dict = field(default_factory=dict)


def policy_payload(cfg: Config, net: QNetwork, step: int) -> dict:
    return {"format": POLICY_FORMAT, "version": VERSION, "net": net.state_dict(), "hidden": cfg.rl.hidden,
            "heads": cfg.rl.heads, "dropout": cfg.rl.dropout, "steps": int(step), "config": cfg.digest()}


def save_checkpoint(out: Path, cfg: Config, ts: TrainState, wall_s: float) -> None:
    """The checkpoint, the current policy and both curves, each written atomically; never of a
    network whose weights are not finite."""
    if not all(bool(torch.isfinite(t).all()) for t in ts.net.state_dict().values()):
        raise TrainingDiverged(f"training diverged by step {ts.step}: the network's weights are not finite; "
                               "nothing after the last checkpoint was written")
    save_file(out / CHECKPOINT_NAME, ts.pack(cfg, wall_s))
    save_file(out / POLICY_NAME, policy_payload(cfg, ts.net, ts.step))
    write_csv(out / CURVE_NAME, ts.curve)
    write_csv(out / EVAL_NAME, ts.evals)


def train(cfg: Config, out: Path, resume: dict | None = None, stop_after: int | None = None,
          on_progress: Callable[[TrainingProgress], None] | None = None, progress_every: int = 100,
          log: Callable[[str], None] = lambda s: None, final_eval: bool = True) -> dict:
    """Train (or continue ``resume``, a loaded checkpoint) until ``cfg.rl.total_steps`` or, if
    given, ``stop_after`` more steps; checkpoint to ``out``. Returns a summary dict; with
    ``final_eval`` it holds the greedy evaluation of the final network (``evaluate_controller``),
    except for a run stopped by a signal, which stops right after its checkpoint."""
    rl = cfg.rl
    with runtime.threads(torch=rl.torch_threads):
        ts = TrainState.fresh(cfg)
        if resume is not None:
            ts.unpack(resume, cfg)
        sm_eval = evaluate_controller(cfg, "sm", None) if rl.eval_every <= rl.total_steps else {}
        end = rl.total_steps if stop_after is None else min(rl.total_steps, ts.step + stop_after)
        t0 = time.perf_counter()
        t_last, s_last = t0, ts.step
        prog = TrainingProgress(step=ts.step, total=rl.total_steps)
        last_ev = None
        # Ctrl-C (or SIGTERM) is honoured between steps only, so the checkpoint written on the way out
        # is a consistent state that --resume continues exactly.
        stop = {"flag": False}
        old_handlers = _install_stop_handlers(stop)
        try:
            while ts.step < end and not stop["flag"]:
                eps, row = training_step(cfg, ts)
                if row is not None:
                    prog.loss, prog.ret = row["loss"], row["return"]
                    prog.coverage, prog.mixing = row["coverage"], row["mixing"]

                # periodic evaluation against the SM on fixed seeds; checkpoints
                if ts.step % rl.eval_every == 0 or (ts.step == rl.total_steps and rl.eval_every <= rl.total_steps):
                    if not ts.evals or ts.evals[-1]["step"] != ts.step:
                        ts.net.eval()
                        ev = evaluate_controller(cfg, rl.controller, make_policy(ts.net, rl.eval_precision))
                        last_ev = (ts.step, ev)
                        ts.evals.append(eval_row(ts.step, ev, sm_eval))
                        e = ts.evals[-1]
                        log(f"eval at step {ts.step}: RL coverage {e['rl_coverage']:.3f} mixing "
                            f"{e['rl_mixing']:.3f} | SM coverage {e['sm_coverage']:.3f} mixing {e['sm_mixing']:.3f}")
                if ts.step % rl.checkpoint_every == 0 and ts.step < end:
                    save_checkpoint(out, cfg, ts, ts.wall_s + time.perf_counter() - t0)
                if on_progress is not None and (ts.step % progress_every == 0 or ts.step == end):
                    now = time.perf_counter()
                    prog.step, prog.epsilon = ts.step, eps
                    prog.steps_per_s = (ts.step - s_last) / max(now - t_last, 1e-9)
                    t_last, s_last = now, ts.step
                    on_progress(prog)
        finally:
            _restore_handlers(old_handlers)
        wall = ts.wall_s + time.perf_counter() - t0
        save_checkpoint(out, cfg, ts, wall)
        final_eval = final_eval and not stop["flag"]  # a signal means stop now: the rerun evaluates
        if final_eval and (last_ev is None or last_ev[0] != ts.step):
            ts.net.eval()
            last_ev = (ts.step, evaluate_controller(cfg, rl.controller, make_policy(ts.net, rl.eval_precision)))
        check = reproduction_check(cfg, GreedyPolicy(ts.net)) if final_eval else None
        return {"final_eval": last_ev[1] if final_eval else None, "check": check,
                "step": ts.step, "total_steps": rl.total_steps, "finished": ts.step >= rl.total_steps,
                "interrupted": stop["flag"], "wall_s": wall, "curve": ts.curve, "evals": ts.evals,
                "sm_eval": sm_eval, "net": ts.net}


def _install_stop_handlers(stop: dict) -> dict:
    if threading.current_thread() is not threading.main_thread():
        return {}

    def handler(signum, frame):
        stop["flag"] = True

    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        old[sig] = signal.signal(sig, handler)
    return old


def _restore_handlers(old: dict) -> None:
    for sig, h in old.items():
        signal.signal(sig, h)


def eval_row(step: int, ev: dict, sm: dict) -> dict:
    """One row of eval.csv: RL and SM means over the cases, then per case."""
    row: dict = {"step": step}
    for who, d in (("rl", ev), ("sm", sm)):
        if not d:
            continue
        row[f"{who}_coverage"] = float(np.mean([v["coverage"] for v in d.values()]))
        row[f"{who}_mixing"] = float(np.mean([v["mixing"] for v in d.values()]))
        if all("trips" in v for v in d.values()):
            row[f"{who}_trips"] = float(np.mean([v["trips"] for v in d.values()]))
    for case, v in ev.items():
        row[f"rl_coverage_case{case}"] = v["coverage"]
        row[f"rl_mixing_case{case}"] = v["mixing"]
    return row
