"""DQN training: schedules, a tiny run that learns, resume equality, checkpoint safety."""

from __future__ import annotations

import os

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from helpers import tiny_config  # noqa: E402
from swarmwall.config import load_config  # noqa: E402
from swarmwall.rl import checkpoint as ck  # noqa: E402
from swarmwall.rl.train import TrainState, act, epsilon, target_copy_at, train, training_step, updates_at  # noqa: E402

# A small world (8 + 8 robots) and short episodes keep every run here to a few seconds.
SMALL = ["rl.episode_steps=100", "rl.buffer_size=3000",
         "rl.learning_starts=100", "rl.batch_size=32", "rl.hidden=32", "rl.target_every=50",
         "rl.eps_steps=300", "rl.eval_every=1000000", "rl.checkpoint_every=1000000", "controller.timer_s=0.5"]


def small_cfg(*extra: str):
    return tiny_config(*SMALL, *extra, robots=8)


def test_epsilon_schedule_exact():
    rl = load_config().rl
    assert epsilon(rl, 0) == 1.0
    assert epsilon(rl, 25_000) == pytest.approx(0.505, abs=1e-15)
    assert epsilon(rl, 50_000) == 0.01
    assert epsilon(rl, 400_000) == 0.01
    steps = np.arange(0, 60_000, 997)
    want = np.maximum(0.01, 1.0 - 0.99 * steps / 50_000)
    assert np.allclose([epsilon(rl, int(s)) for s in steps], want, rtol=0, atol=1e-12)


def test_target_copy_and_update_timing_exact():
    rl = load_config().rl
    copies = [s for s in range(5000) if target_copy_at(rl, s)]
    assert copies == [999, 1999, 2999, 3999, 4999]  # after every 1,000th training step
    assert not updates_at(rl, rl.learning_starts - 1) and updates_at(rl, rl.learning_starts)


def _params(net):
    return {k: v.clone() for k, v in net.state_dict().items()}


def test_target_network_copied_exactly_on_schedule(tmp_path):
    # target_every = 50: copies after steps 49, 99, 149. A 150-step run ends right after a copy
    # (target == online); a 149-step run ends 49 updates after the last copy (they differ).
    cfg = small_cfg("rl.total_steps=150")
    train(cfg, tmp_path, final_eval=False)
    data = ck.load(tmp_path / ck.CHECKPOINT_NAME, ck.CHECKPOINT_FORMAT)
    for k, v in data["net"].items():
        assert torch.equal(v, data["target"][k]), k
    cfg2 = small_cfg("rl.total_steps=149")
    (tmp_path / "b").mkdir()
    train(cfg2, tmp_path / "b", final_eval=False)
    d2 = ck.load(tmp_path / "b" / ck.CHECKPOINT_NAME, ck.CHECKPOINT_FORMAT)
    assert any(not torch.equal(v, d2["target"][k]) for k, v in d2["net"].items() if v.is_floating_point())


@pytest.mark.parametrize("update", ["simd", "fused", "autograd"])
def test_resume_ends_where_an_uninterrupted_run_does(tmp_path, update):
    cfg = small_cfg("rl.total_steps=260", f'rl.update="{update}"')
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    full = train(cfg, tmp_path / "a", final_eval=False)
    assert full["finished"]
    part = train(cfg, tmp_path / "b", stop_after=137, final_eval=False)  # mid-episode, mid-commitment
    assert part["step"] == 137 and not part["finished"]
    resumed = train(cfg, tmp_path / "b", resume=ck.load(tmp_path / "b" / ck.CHECKPOINT_NAME, ck.CHECKPOINT_FORMAT),
                    final_eval=False)
    assert resumed["finished"] and resumed["step"] == 260
    a = ck.load(tmp_path / "a" / ck.CHECKPOINT_NAME, ck.CHECKPOINT_FORMAT)
    b = ck.load(tmp_path / "b" / ck.CHECKPOINT_NAME, ck.CHECKPOINT_FORMAT)
    for part_name in ("net", "target"):
        for k, v in a[part_name].items():
            assert torch.equal(v, b[part_name][k]), (part_name, k)
    for k in ("obs", "action", "reward", "discount"):
        assert torch.equal(a["replay"][k], b["replay"][k]), k
    assert a["curve"] == b["curve"]
    assert torch.equal(a["rng"]["sample"], b["rng"]["sample"])


def test_acting_for_the_free_robots_alone_gives_their_actions_in_the_whole_batch():
    """``act`` computes the greedy actions of the robots free to decide only; each is what the
    whole batch would give it (simd's projection rounds a row alike in any batch)."""
    cfg = small_cfg('rl.update="simd"', "rl.num_envs=3")
    ts = TrainState.fresh(cfg)
    for _ in range(130):  # past learning_starts: the weights have moved, some robots stand still
        training_step(cfg, ts)
    tokens, mask = ts.session.observation()
    free = ts.session.state.timer == 0
    assert free.any() and not free.all()
    every = act(ts, tokens, mask, np.ones_like(free), own_gemm=True)
    some = act(ts, tokens, mask, free, own_gemm=True)
    np.testing.assert_array_equal(some[free], every[free])
    assert (some[~free] == 0).all()
    assert (act(ts, tokens, mask, np.zeros_like(free), own_gemm=True) == 0).all()


def test_pickled_object_in_checkpoint_is_refused(tmp_path):
    marker = tmp_path / "unpickled"

    class Evil:  # unpickling it would create ``marker``
        def __reduce__(self):
            return (os.mkdir, (str(marker),))

    bad = tmp_path / "evil.pt"
    torch.save({"format": ck.CHECKPOINT_FORMAT, "version": ck.VERSION, "net": Evil()}, bad)
    with pytest.raises(ck.CheckpointError, match="other than tensors"):
        ck.load(bad, ck.CHECKPOINT_FORMAT)
    assert not marker.exists()  # refused before any object was built
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint at all")
    with pytest.raises(ck.CheckpointError, match="not a readable checkpoint"):
        ck.load(junk, ck.CHECKPOINT_FORMAT)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(ck.CheckpointError, match="not a swarmwall"):
        ck.load(foreign, ck.CHECKPOINT_FORMAT)


def test_tiny_runs_lower_td_loss_and_beat_a_random_policy(tmp_path):
    from helpers import policy_return
    from swarmwall.rl.policy import GreedyPolicy
    from swarmwall.rl.replay import ReplayBuffer
    from swarmwall.rl.train import init_network, td_loss

    # At this size one seed's outcome is a coin toss that also depends on the CPU's rounding (on an
    # AVX2 VM seeds 0 and 4 of 0-5 lose to random on case 3 after 4,000 steps, and the one seed this
    # test used to train failed it after 2,000), so the returns are averaged over three seeds.
    gains = {1: [], 3: []}
    for seed in range(3):
        cfg = small_cfg("rl.total_steps=4000", "rl.cases=[3]", "rl.buffer_size=5000", "rl.target_every=100",
                        "rl.eps_steps=1000", "rl.learning_starts=200", f"run.seed={seed}")
        out = tmp_path / str(seed)
        out.mkdir()
        net = train(cfg, out, final_eval=False)["net"].eval()
        data = ck.load(out / ck.CHECKPOINT_NAME, ck.CHECKPOINT_FORMAT)
        target = init_network(cfg)
        target.load_state_dict(data["target"])
        target.eval()
        replay = ReplayBuffer(cfg.rl.buffer_size, cfg.sensing.k)
        replay.load_state_dict(data["replay"])
        batch = replay.sample(2000, torch.Generator().manual_seed(0))
        with torch.no_grad():
            trained = float(td_loss(net, target, batch))
            initial = float(td_loss(init_network(cfg).eval(), target, batch))
        assert trained < 0.5 * initial, seed

        def random_policy(tokens, mask, draws=np.random.Generator(np.random.PCG64(0))):
            return draws.integers(0, 4, tokens.shape[:-2])

        for case in gains:
            greedy = policy_return(cfg, GreedyPolicy(net), case, 4, 200)
            gains[case].append(greedy - policy_return(cfg, random_policy, case, 4, 200))
    for case, g in gains.items():  # case 3 trained on, case 1 not
        assert np.mean(g) > 2.0, (case, g)


def test_paper_toml_states_every_rl_default():
    import tomllib
    from pathlib import Path

    from swarmwall.config import Config

    path = Path(__file__).resolve().parents[1] / "configs" / "paper.toml"
    written = tomllib.loads(path.read_text())["rl"]
    defaults = Config().to_dict()["rl"]
    assert written == defaults
    assert load_config(path).rl == Config().rl


@pytest.mark.parametrize("precision", ["table", "fp32"])
def test_evaluations_run_in_their_precision_and_leave_training_alone(tmp_path, monkeypatch, precision):
    from swarmwall.rl import train as train_mod
    from swarmwall.rl.policy import make_policy

    asked = []

    def recording(net, prec="auto"):
        asked.append(prec)
        return make_policy(net, prec)

    base = ("rl.total_steps=200", "rl.eval_reps=1", "rl.eval_steps=30", "rl.cases=[3]")
    cfg = small_cfg(*base, "rl.eval_every=100", f'rl.eval_precision="{precision}"')
    for d in ("plain", "evals"):
        (tmp_path / d).mkdir()
    plain = train(small_cfg(*base), tmp_path / "plain", final_eval=False)  # no evaluations
    monkeypatch.setattr(train_mod, "make_policy", recording)
    res = train(cfg, tmp_path / "evals", final_eval=False)
    assert asked == [precision, precision] and [e["step"] for e in res["evals"]] == [100, 200]
    assert res["curve"] == plain["curve"]  # the evaluations take nothing from the training's streams
    for k, v in plain["net"].state_dict().items():
        assert torch.equal(v, res["net"].state_dict()[k]), k
    last = train_mod.evaluate_controller(cfg, "rl", make_policy(res["net"], precision))["3"]
    assert res["evals"][-1]["rl_mixing"] == last["mixing"]
