"""Environments: PettingZoo API and seeding, multi-step determinism, the vector env against
``simulation.run``, the committed-STANDSTILL rule, and the Gymnasium registration."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
gymnasium = pytest.importorskip("gymnasium")

with warnings.catch_warnings():  # pettingzoo.test loads its example envs through a deprecated loader
    warnings.simplefilter("ignore", DeprecationWarning)
    from pettingzoo.test import parallel_api_test, parallel_seed_test

from helpers import tiny_config  # noqa: E402
from swarmwall.config import load_config  # noqa: E402
from swarmwall.controllers import CONTROLLERS, rl  # noqa: E402
from swarmwall.env import GYM_ID, make_vec, parallel_env  # noqa: E402
from swarmwall.simulation import run  # noqa: E402


def small(**sets):
    return tiny_config("run.case=5", *(f"{k.replace('__', '.')}={v}" for k, v in sets.items()), robots=(12, 9))


def test_parallel_api():
    env = parallel_env(small(), max_cycles=25)
    assert env.possible_agents[:2] == ["a_0", "a_1"] and env.possible_agents[12] == "b_0"
    assert len(env.possible_agents) == 21
    parallel_api_test(env, num_cycles=30)
    parallel_seed_test(lambda: parallel_env(small(), max_cycles=25))


def rollout(seed: int, steps: int, cfg=None):
    env = parallel_env(cfg or load_config(), max_cycles=steps)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)  # the same action sequence for every rollout
    trace = []
    for _ in range(steps):
        acts = dict(zip(env.agents, rng.integers(0, 4, len(env.agents)).tolist(), strict=True))
        obs, rew, term, trunc, infos = env.step(acts)
        trace.append((np.stack([obs[a]["tokens"] for a in env.possible_agents]),
                      np.array([rew[a] for a in env.possible_agents]), env.state()))
    assert all(trunc.values()) and env.agents == []
    return trace


def test_determinism_over_200_steps():
    a, b, c = rollout(5, 200), rollout(5, 200), rollout(6, 200)
    for (ta, ra, sa), (tb, rb, sb) in zip(a, b, strict=True):
        np.testing.assert_array_equal(ta, tb)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(sa, sb)
    assert not np.array_equal(a[-1][2], c[-1][2])
    assert not np.array_equal(a[0][2], c[0][2])


def test_reset_without_seed_moves_to_the_next_replication():
    env = parallel_env(small(), max_cycles=5)
    env.reset(seed=9)
    s0 = env.state()
    env.reset()
    s1 = env.state()
    env.reset(seed=9)
    np.testing.assert_array_equal(env.state(), s0)
    assert not np.array_equal(s0, s1)
    # replication 1 of seed 9 is what the vector env's second world shows
    v = make_vec(2, small(), seed=9)
    v.reset()
    np.testing.assert_array_equal(v.state.pos[1].astype(np.float32), s1[:, :2])


@pytest.mark.parametrize("controller", sorted(n for n, spec in CONTROLLERS.items() if not spec.needs_policy))
def test_vector_env_equals_simulate(controller):
    cfg = small(run__steps=60, run__seed=4, controller__name=f'"{controller}"')
    roll = run(cfg, reps=3)
    v = make_vec(3, cfg, controller=None, max_steps=60, autoreset=False)
    obs, info = v.reset()
    seen = [info["metrics"]]
    for _ in range(60):
        obs, rew, term, trunc, info = v.step(None)
        assert rew.shape == (3, 21) and rew.dtype == np.float32
        seen.append(info["metrics"])
    assert v.metric_names == roll.names == list(seen[0])
    for name in roll.names:
        np.testing.assert_array_equal(np.stack([m[name] for m in seen], axis=1), roll.metric(name), err_msg=name)
    np.testing.assert_array_equal(v.state.pos, roll.final.pos)
    assert trunc.all() and not term.any()
    assert obs["tokens"].shape == (3, 21, cfg.sensing.k, 3) and obs["mask"].dtype == bool


def test_vector_env_rl_equals_simulate_with_a_fixed_policy():
    cfg = small(run__steps=40, run__seed=1, controller__name='"rl"')

    def policy(tokens, mask):  # walls when a non-nestmate is sensed, else avoids nestmates
        other = (mask & (tokens[..., 2] == 0)).any(-1)
        return np.where(other, rl.STANDSTILL, rl.AVOID_NESTMATE)

    roll = run(cfg, reps=2, policy=policy)
    v = make_vec(2, cfg, max_steps=100)
    obs, info = v.reset()
    seen = [info["metrics"]]
    for _ in range(40):
        obs, _, _, _, info = v.step(policy(obs["tokens"], obs["mask"]))  # the caller decides
        seen.append(info["metrics"])
    for name in roll.names:
        np.testing.assert_array_equal(np.stack([m[name] for m in seen], axis=1), roll.metric(name), err_msg=name)
    v2 = make_vec(2, cfg, max_steps=100, policy=policy)  # or the env asks the policy
    v2.reset()
    for _ in range(40):
        v2.step(None)
    np.testing.assert_array_equal(v2.state.pos, roll.final.pos)


def test_committed_robots_ignore_their_action():
    v1 = make_vec(1, small(), seed=2, max_steps=200)
    v2 = make_vec(1, small(), seed=2, max_steps=200)
    obs, info = v1.reset()
    v2.reset()
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(60):
        a = rng.integers(0, 4, (1, v1.n_agents))
        committed = info["committed"]
        b = a.copy()
        b[committed] = (a[committed] + 1) % 4  # change only what committed robots were told
        obs, r1, _, _, info = v1.step(a)
        _, r2, _, _, info2 = v2.step(b)
        np.testing.assert_array_equal(v1.state.pos, v2.state.pos)
        np.testing.assert_array_equal(r1, r2)
        checked += int(committed.sum())
    assert checked > 0  # standstills did happen


def test_autoreset_and_bad_actions():
    v = make_vec(2, small(), seed=3, max_steps=3)
    v.reset()
    for _ in range(3):
        obs, _, _, trunc, info = v.step(np.full((2, v.n_agents), rl.RANDOM_WALK))
    assert trunc.all() and "final_obs" in info
    assert list(info["final_reps"]) == [0, 1] and list(v.reps) == [2, 3] and v.episode_step == 0
    with pytest.raises(ValueError, match="shape"):
        v.step(np.zeros((1, v.n_agents), int))
    with pytest.raises(ValueError, match="modes"):
        v.step(np.full((2, v.n_agents), 4))
    with pytest.raises(ValueError, match="needs actions"):
        v.step(None)
    env = parallel_env(small(), max_cycles=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="missing"):
        env.step({"a_0": 1})


def test_rgb_render_and_infos():
    env = parallel_env(small(), max_cycles=4, render_mode="rgb_array")
    obs, infos = env.reset(seed=1)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8 and frame.std() > 0
    assert set(infos["a_0"]) >= {"committed", "mode", "metrics"}
    assert env.metadata["mode_names"][infos["a_0"]["mode"]] in rl.MODES
    assert obs["b_0"]["mask"].dtype == np.int8 and env.observation_space("b_0").contains(obs["b_0"])


def test_gymnasium_make_and_check_env():
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(GYM_ID, cfg=small(), max_steps=10)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")  # token distances are unbounded above
        check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert isinstance(r, float) and np.isclose(r, info["rewards"].mean())
    assert obs["tokens"].shape == (21, 7, 3)
    env.close()


def test_training_example_runs(tmp_path):
    """examples/train_pettingzoo.py end to end, tiny: SB3 DQN learns on the PettingZoo env."""
    pytest.importorskip("stable_baselines3")
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "examples" / "train_pettingzoo.py"
    out = subprocess.run([sys.executable, str(script), "--steps", "40", "--max-cycles", "20", "--eval-steps", "5",
                          "--out", str(tmp_path / "dqn.zip")], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "trained 40 swarm steps" in out.stdout and "SM controller" in out.stdout
    assert (tmp_path / "dqn.zip").stat().st_size > 0
