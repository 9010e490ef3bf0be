"""CTDE DQN for the RL-FSM hybrid: one Q-network shared by every robot, one replay buffer.

Read top to bottom, :func:`train` is the whole algorithm (CleanRL style); the helpers above it are
small and pure. One training step = one step of the ``num_envs`` training worlds (every free robot
decides, epsilon-greedy) + one gradient update on a batch from the replay buffer.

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

import numba
import numpy as np
import torch
from numba import njit
from torch.nn import functional as F

from swarmwall import rng
from swarmwall.commands.common import UserError
from swarmwall.config import Config
from swarmwall.controllers import RL_ID
from swarmwall.controllers.rl import N_ACTIONS
from swarmwall.rl.checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_NAME,
    POLICY_FORMAT,
    POLICY_NAME,
    VERSION,
    CheckpointError,
)
from swarmwall.rl.checkpoint import save as save_file
from swarmwall.rl.network import QNetwork, build_network
from swarmwall.rl.policy import GreedyPolicy
from swarmwall.rl.replay import ReplayBuffer
from swarmwall.world.layouts import initial_state
from swarmwall.world.params import kernel_params
from swarmwall.world.reward import reward
from swarmwall.world.state import WorldState
from swarmwall.world.step import advance, sense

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


def explore(seed: int, state: WorldState, greedy: np.ndarray, eps: float) -> np.ndarray:
    """Epsilon-greedy actions (B, N) int8 from greedy ones; the draws are keyed by
    (seed, replication, step, robot)."""
    b, n = greedy.shape
    u_explore = np.empty((b, n))
    u_action = np.empty((b, n))
    _explore_draws(np.int64(seed), state.reps, np.int64(state.step), n, u_explore, u_action)
    random_action = np.minimum((u_action * N_ACTIONS).astype(np.int8), N_ACTIONS - 1)
    return np.where(u_explore < eps, random_action, greedy).astype(np.int8)


def td_loss(net: QNetwork, target: QNetwork, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """Huber loss between Q(obs, action) and reward + discount * max_a Q_target(next_obs, a)
    (``discount`` = gamma^k of the semi-Markov transition)."""
    with torch.no_grad():
        next_q = target(batch["next_obs"], batch["next_mask"]).max(dim=1).values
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
    rows = [initial_state(c, w.robots_a, w.robots_b, w.arena, w.radius, cfg.run.seed,
                          np.array([TRAIN_REP_BASE + episode * cfg.rl.num_envs + j]))
            for j, c in enumerate(cases)]
    return concat_states(rows), cases


def concat_states(states: list[WorldState]) -> WorldState:
    if len(states) == 1:
        return states[0]
    s0 = states[0]
    arrays = {f: np.concatenate([getattr(s, f) for s in states])
              for f in ("pos", "heading", "vel", "ctrl", "timer", "moving", "still", "reps")}
    return WorldState(swarm=s0.swarm, step=s0.step, seed=s0.seed, **arrays)


_STATE_ARRAYS = ("pos", "heading", "vel", "ctrl", "timer", "moving", "still", "swarm", "reps")


def state_to_tensors(state: WorldState) -> dict:
    return {**{f: torch.from_numpy(getattr(state, f).copy()) for f in _STATE_ARRAYS},
            "step": int(state.step), "seed": int(state.seed)}


def state_from_tensors(d: dict) -> WorldState:
    return WorldState(**{f: d[f].numpy().copy() for f in _STATE_ARRAYS}, step=int(d["step"]), seed=int(d["seed"]))


# --- evaluation ------------------------------------------------------------------------------------

def evaluate_controller(cfg: Config, controller: str, policy: Callable | None) -> dict[str, dict[str, float]]:
    """Mean coverage ((A + B) / 2) and mixing, over steps 1..eval_steps and at the last step, of
    ``rl.eval_reps`` replications (ids 0..R-1, seed ``run.seed``) of each training case, with one
    torch thread (exactly reproducible)."""
    from swarmwall.rl.policy import torch_threads
    from swarmwall.simulation import run

    out = {}
    for case in cfg.rl.cases:
        c = cfg.model_copy(update={
            "controller": cfg.controller.model_copy(update={"name": controller}),
            "run": cfg.run.model_copy(update={"case": case, "steps": cfg.rl.eval_steps, "reps": cfg.rl.eval_reps}),
        })
        with torch_threads(1):
            roll = run(c, policy=policy)
        m = roll.metrics[:, 1:, :3]
        cov = m[..., :2].mean(axis=-1)
        out[str(case)] = {"coverage": float(cov.mean()), "mixing": float(m[..., 2].mean()),
                          "coverage_final": float(cov[:, -1].mean()), "mixing_final": float(m[:, -1, 2].mean())}
    return out


CHECK = {"case": 3, "reps": 2, "steps": 200}


def reproduction_check(cfg: Config, policy: Callable) -> dict:
    """A short, exactly reproducible evaluation recorded in a policy's manifest (a test replays it):
    CHECK's case, replications 0..reps-1, seed ``run.seed``; final and mean metrics as float64."""
    from swarmwall.rl.policy import torch_threads
    from swarmwall.simulation import run

    c = cfg.model_copy(update={
        "controller": cfg.controller.model_copy(update={"name": "rl"}),
        "run": cfg.run.model_copy(update={"case": CHECK["case"], "steps": CHECK["steps"], "reps": CHECK["reps"]}),
    })
    with torch_threads(1):
        roll = run(c, policy=policy)
    m = roll.metrics
    out = {"case": CHECK["case"], "reps": list(range(CHECK["reps"])), "steps": CHECK["steps"], "seed": cfg.run.seed,
           "timer_s": cfg.controller.timer_s}
    for j, name in enumerate(roll.names):
        out[f"{name}_final"] = [float(x) for x in m[:, -1, j]]
        out[f"{name}_mean"] = float(m[:, 1:, j].mean())
    return out


def policy_return(cfg: Config, policy: Callable, case: int, reps: int, steps: int) -> float:
    """Mean per-robot undiscounted return of ``policy`` over ``steps`` steps of ``reps``
    replications (ids 0..reps-1) of ``case``, with the training reward."""
    w = cfg.world
    p = kernel_params(cfg)
    state = initial_state(case, w.robots_a, w.robots_b, w.arena, w.radius, cfg.run.seed, reps)
    readings = sense(state, p)
    total = np.zeros((state.batch, state.n_robots))
    for _ in range(steps):
        tokens, mask = readings.tokens(p.uwb_range)
        actions = np.asarray(policy(tokens, mask), np.int8).reshape(state.batch, state.n_robots)
        state, metrics = advance(state, readings, p, RL_ID, actions)
        readings = sense(state, p)
        total += reward(cfg, metrics, readings, state)
    return float(total.mean())


# --- the run ---------------------------------------------------------------------------------------

@dataclass
class Progress:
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


def write_curve(out: Path, rows: list[dict], name: str) -> None:
    from swarmwall.experiments.store import atomic_write_bytes

    if not rows:
        return
    cols = list(rows[0])
    lines = [",".join(cols)] + [",".join(_fmt(r[c]) for c in cols) for r in rows]
    atomic_write_bytes(out / name, ("\n".join(lines) + "\n").encode())


def _fmt(v) -> str:
    return repr(float(v)) if isinstance(v, float) else str(v)


def train(cfg: Config, out: Path, resume: dict | None = None, stop_after: int | None = None,
          on_progress: Callable[[Progress], None] | None = None, progress_every: int = 100,
          log: Callable[[str], None] = lambda s: None, final_eval: bool = True) -> dict:
    """Train (or continue ``resume``, a loaded checkpoint) until ``cfg.rl.total_steps`` or, if
    given, ``stop_after`` more steps; checkpoint to ``out``. Returns a summary dict; with
    ``final_eval`` it holds the greedy evaluation of the final network (``evaluate_controller``)."""
    rl = cfg.rl
    p = kernel_params(cfg)
    seed = cfg.run.seed
    threads = torch.get_num_threads()
    nb_threads = numba.get_num_threads()
    torch.set_num_threads(rl.torch_threads)
    # The training worlds are a handful of rows: numba's thread pool costs more than it gives
    # (30x slower for one row on this shared 2-core machine), so the kernels run on one thread.
    numba.set_num_threads(min(nb_threads, rl.num_envs))
    try:
        # networks, optimizer, replay, generators
        net = init_network(cfg)
        target = build_network(rl)
        target.load_state_dict(net.state_dict())
        target.eval()
        opt = torch.optim.Adam(net.parameters(), lr=rl.lr, fused=True)
        replay = ReplayBuffer(rl.buffer_size, cfg.sensing.k)
        gen_sample = make_generator(seed, _SEED_SAMPLE)
        gen_dropout = make_generator(seed, _SEED_DROPOUT)
        net.drop.generator = gen_dropout
        policy = GreedyPolicy(net, fold=False)  # acts with the network's own forward
        n = cfg.n_robots
        k = cfg.sensing.k
        # run state: counters, the worlds, every robot's open transition, episode statistics
        step, episode, ep_t, wall_before = 0, 0, 0, 0.0
        state, cases = episode_worlds(cfg, 0)
        b = state.batch
        p_obs = np.zeros((b, n, k, 3), np.float32)
        p_mask = np.zeros((b, n, k), bool)
        p_act = np.zeros((b, n), np.int64)
        p_ret = np.zeros((b, n))
        p_disc = np.ones((b, n))
        p_has = np.zeros((b, n), bool)
        ep_stats = np.zeros(5)  # return sum (per robot mean), loss sum, updates, coverage sum, mixing sum
        curve: list[dict] = []
        evals: list[dict] = []
        if resume is not None:
            try:
                net.load_state_dict(resume["net"])
                target.load_state_dict(resume["target"])
                opt.load_state_dict(resume["optim"])
                replay.load_state_dict(resume["replay"])
                gen_sample.set_state(resume["rng"]["sample"])
                gen_dropout.set_state(resume["rng"]["dropout"])
                c = resume["counters"]
                step, episode, ep_t = (int(c[k]) for k in ("step", "episode", "ep_t"))
                wall_before = float(c["wall_s"])
                # every array must have the shape and dtype of a fresh run's: the kernels trust them
                fresh = {f"world.{f}": getattr(state, f) for f in _STATE_ARRAYS}
                fresh.update({"pending.obs": p_obs, "pending.mask": p_mask, "pending.act": p_act,
                              "pending.ret": p_ret, "pending.disc": p_disc, "pending.has": p_has,
                              "ep_stats": ep_stats})
                state = state_from_tensors(resume["world"])
                cases = [int(x) for x in resume["cases"]]
                pend = resume["pending"]
                p_obs, p_mask, p_act = (pend[k].numpy().copy() for k in ("obs", "mask", "act"))
                p_ret, p_disc, p_has = (pend[k].numpy().copy() for k in ("ret", "disc", "has"))
                ep_stats = resume["ep_stats"].numpy().copy()
                curve = json.loads(resume["curve"])
                evals = json.loads(resume["evals"])
                loaded = {f"world.{f}": getattr(state, f) for f in _STATE_ARRAYS}
                loaded.update({"pending.obs": p_obs, "pending.mask": p_mask, "pending.act": p_act,
                               "pending.ret": p_ret, "pending.disc": p_disc, "pending.has": p_has,
                               "ep_stats": ep_stats})
                for name, want in fresh.items():
                    if loaded[name].shape != want.shape or loaded[name].dtype != want.dtype:
                        raise ValueError(f"{name} is {loaded[name].dtype}{list(loaded[name].shape)}, "
                                         f"the config needs {want.dtype}{list(want.shape)}")
                if len(cases) != b or not (0 <= ep_t < rl.episode_steps) or not (0 <= step <= rl.total_steps):
                    raise ValueError("its counters do not match the config")
                if not isinstance(curve, list) or not isinstance(evals, list):
                    raise ValueError("its learning curve is not a list")
            except (KeyError, TypeError, ValueError, RuntimeError, AttributeError, IndexError) as err:
                raise CheckpointError(f"damaged or foreign checkpoint ({type(err).__name__}: "
                                      f"{str(err).splitlines()[0][:120] if str(err) else ''})") from None
        sm_eval = evaluate_controller(cfg, "sm", None) if rl.eval_every <= rl.total_steps else {}

        def checkpoint(wall: float) -> None:
            if not all(bool(torch.isfinite(t).all()) for t in net.state_dict().values()):
                raise TrainingDiverged(f"training diverged by step {step}: the network's weights are not "
                                       "finite; nothing after the last checkpoint was written")
            save_file(out / CHECKPOINT_NAME, {
                "format": CHECKPOINT_FORMAT, "version": VERSION, "config": cfg.digest(),
                "net": net.state_dict(), "target": target.state_dict(), "optim": opt.state_dict(),
                "replay": replay.state_dict(),
                "rng": {"sample": gen_sample.get_state(), "dropout": gen_dropout.get_state()},
                "counters": {"step": step, "episode": episode, "ep_t": ep_t, "wall_s": wall},
                "world": state_to_tensors(state), "cases": list(cases),
                "pending": {"obs": torch.from_numpy(p_obs.copy()), "mask": torch.from_numpy(p_mask.copy()),
                            "act": torch.from_numpy(p_act.copy()), "ret": torch.from_numpy(p_ret.copy()),
                            "disc": torch.from_numpy(p_disc.copy()), "has": torch.from_numpy(p_has.copy())},
                "ep_stats": torch.from_numpy(ep_stats.copy()),
                "curve": json.dumps(curve), "evals": json.dumps(evals),
                "hidden": rl.hidden, "heads": rl.heads, "dropout": rl.dropout, "steps": step,
            })
            save_file(out / POLICY_NAME, policy_payload(cfg, net, step))
            write_curve(out, curve, CURVE_NAME)
            write_curve(out, evals, EVAL_NAME)

        end = rl.total_steps if stop_after is None else min(rl.total_steps, step + stop_after)
        t0 = time.perf_counter()
        t_last, s_last = t0, step
        prog = Progress(step=step, total=rl.total_steps)
        readings = sense(state, p)
        last_ev = None
        # Ctrl-C (or SIGTERM) is honoured between steps only, so the checkpoint written on the way out
        # is a consistent state that --resume continues exactly.
        stop = {"flag": False}
        old_handlers = _install_stop_handlers(stop)
        try:
            while step < end and not stop["flag"]:
                # 1. act: every free robot closes its open transition and decides, epsilon-greedy
                tokens, mask = readings.tokens(p.uwb_range)
                free = state.timer == 0
                done = p_has & free
                if done.any():
                    replay.add(p_obs[done], p_mask[done], p_act[done], p_ret[done], tokens[done], mask[done],
                               p_disc[done])
                eps = epsilon(rl, step)
                net.eval()
                actions = explore(seed, state, policy(tokens, mask), eps)
                p_obs[free], p_mask[free], p_act[free] = tokens[free], mask[free], actions[free]
                p_ret[free], p_disc[free], p_has[free] = 0.0, 1.0, True

                # 2. step the worlds; reward every robot; accumulate the open transitions
                state, metrics = advance(state, readings, p, RL_ID, actions)
                readings = sense(state, p)
                r = reward(cfg, metrics, readings, state).astype(np.float64)
                p_ret += np.where(p_has, p_disc * r, 0.0)
                p_disc = np.where(p_has, p_disc * rl.gamma, p_disc)
                ep_stats[0] += r.mean()
                ep_stats[3] += metrics[:, :2].mean()
                ep_stats[4] += metrics[:, 2].mean()
                ep_t += 1

                # 3. one gradient update (Huber TD loss, clipped gradients), target copy on schedule
                if updates_at(rl, step) and len(replay) >= rl.batch_size:
                    batch = replay.sample(rl.batch_size, gen_sample)
                    net.train()
                    loss = td_loss(net, target, batch)
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    norm = torch.nn.utils.clip_grad_norm_(net.parameters(), rl.grad_clip)
                    loss_value = float(loss.detach())
                    if not (math.isfinite(loss_value) and math.isfinite(float(norm))):
                        raise TrainingDiverged(
                            f"training diverged at step {step}: the TD loss or its gradient is not finite "
                            f"(rl.lr = {rl.lr:g}); nothing after the last checkpoint was written")
                    opt.step()
                    ep_stats[1] += loss_value
                    ep_stats[2] += 1
                if target_copy_at(rl, step):
                    target.load_state_dict(net.state_dict())
                step += 1

                # 4. episode end (truncation): close open transitions with a bootstrap, log, reset
                if ep_t == rl.episode_steps:
                    tokens, mask = readings.tokens(p.uwb_range)
                    if p_has.any():
                        replay.add(p_obs[p_has], p_mask[p_has], p_act[p_has], p_ret[p_has], tokens[p_has],
                                   mask[p_has], p_disc[p_has])
                    row = {"step": step, "episode": episode, "case": "/".join(map(str, cases)),
                           "epsilon": float(eps),
                           "loss": float(ep_stats[1] / ep_stats[2]) if ep_stats[2] else math.nan,
                           "return": float(ep_stats[0]), "coverage": float(ep_stats[3] / ep_t),
                           "mixing": float(ep_stats[4] / ep_t),
                           "coverage_final": float(metrics[:, :2].mean()), "mixing_final": float(metrics[:, 2].mean())}
                    curve.append(row)
                    prog.loss, prog.ret = row["loss"], row["return"]
                    prog.coverage, prog.mixing = row["coverage"], row["mixing"]
                    episode += 1
                    ep_t = 0
                    ep_stats[:] = 0.0
                    p_has[:] = False
                    state, cases = episode_worlds(cfg, episode)
                    readings = sense(state, p)

                # 5. periodic evaluation against the SM on fixed seeds; checkpoints
                if step % rl.eval_every == 0 or (step == rl.total_steps and rl.eval_every <= rl.total_steps):
                    if not evals or evals[-1]["step"] != step:
                        net.eval()
                        ev = evaluate_controller(cfg, "rl", GreedyPolicy(net))
                        last_ev = (step, ev)
                        evals.append(eval_row(step, ev, sm_eval))
                        log(f"eval at step {step}: RL coverage {evals[-1]['rl_coverage']:.3f} mixing "
                            f"{evals[-1]['rl_mixing']:.3f} | SM coverage {evals[-1]['sm_coverage']:.3f} "
                            f"mixing {evals[-1]['sm_mixing']:.3f}")
                if step % rl.checkpoint_every == 0 and step < end:
                    checkpoint(wall_before + time.perf_counter() - t0)
                if on_progress is not None and (step % progress_every == 0 or step == end):
                    now = time.perf_counter()
                    prog.step, prog.epsilon = step, eps
                    prog.steps_per_s = (step - s_last) / max(now - t_last, 1e-9)
                    t_last, s_last = now, step
                    on_progress(prog)
        finally:
            _restore_handlers(old_handlers)
        interrupted = stop["flag"]
        wall = wall_before + time.perf_counter() - t0
        checkpoint(wall)
        if final_eval and (last_ev is None or last_ev[0] != step):
            net.eval()
            last_ev = (step, evaluate_controller(cfg, "rl", GreedyPolicy(net)))
        check = reproduction_check(cfg, GreedyPolicy(net)) if final_eval else None
        return {"final_eval": last_ev[1] if final_eval else None, "check": check,
                "step": step, "total_steps": rl.total_steps, "finished": step >= rl.total_steps,
                "interrupted": interrupted, "wall_s": wall, "curve": curve, "evals": evals,
                "sm_eval": sm_eval, "net": net}
    finally:
        torch.set_num_threads(threads)
        numba.set_num_threads(nb_threads)


class TrainingDiverged(UserError):
    """Training produced a non-finite loss, gradient or weight; nothing more is written."""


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
    for case, v in ev.items():
        row[f"rl_coverage_case{case}"] = v["coverage"]
        row[f"rl_mixing_case{case}"] = v["mixing"]
    return row
