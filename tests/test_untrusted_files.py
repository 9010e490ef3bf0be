"""Policy files and checkpoints with a plausible but wrong payload: one error path, one line, in
every command that loads them; a diverging training run stops without writing a NaN policy."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

from typer.testing import CliRunner  # noqa: E402

from swarmwall.cli import build_app  # noqa: E402
from swarmwall.rl import checkpoint as ck  # noqa: E402
from swarmwall.rl import train as train_mod  # noqa: E402
from swarmwall.rl.policy import load_network, shipped_policy_path  # noqa: E402

SMALL = ["world.robots_a=8", "world.robots_b=8", "rl.episode_steps=50", "rl.buffer_size=500",
         "rl.learning_starts=20", "rl.batch_size=16", "rl.hidden=16", "rl.target_every=50",
         "rl.eps_steps=100", "rl.eval_every=1000000", "rl.checkpoint_every=1000000", "controller.timer_s=0.5"]


def _policy(tmp_path, **changes):
    data = ck.load(shipped_policy_path(), ck.POLICY_FORMAT)
    data.update(changes)
    path = tmp_path / "p.pt"
    ck.save(path, data)
    return path


@pytest.mark.parametrize("changes, message", [
    ({"heads": 0}, "heads"),
    ({"hidden": 10**9}, "hidden"),
    ({"hidden": 130}, "multiple of heads"),
    ({"dropout": "x"}, "dropout"),
    ({"config": 3}, "config is not a JSON object"),
    ({"config": "[1, 2]"}, "config is not a JSON object"),
    ({"config": "{not json"}, "config is not a JSON object"),
    ({"net": {"embed.weight": torch.zeros(2, 2)}}, "do not match"),
    ({"net": 5}, "do not match"),
])
def test_wrong_policy_payloads_give_the_same_one_line_error_everywhere(tmp_path, changes, message):
    path = _policy(tmp_path, **changes)
    with pytest.raises(ck.CheckpointError, match=message):
        load_network(path)
    app = build_app()
    runner = CliRunner()
    outs = []
    for args in (["simulate", "--out", str(tmp_path / "o"), "--controller", "rl", "--reps", "1", "--steps", "2"],
                 ["evaluate", "--reps", "1", "--steps", "2"]):
        res = runner.invoke(app, args + ["--policy", str(path)])
        assert res.exit_code == 2, (args, res.output)
        lines = [ln for ln in res.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], res.output
        outs.append(lines[0])
    assert outs[0] == outs[1]


@pytest.fixture(scope="module")
def good_checkpoint(tmp_path_factory):
    from swarmwall.config import load_config

    run = tmp_path_factory.mktemp("run")
    cfg = load_config(None, SMALL + ["rl.total_steps=60"])
    train_mod.train(cfg, run, stop_after=30, final_eval=False)
    return ck.load(run / ck.CHECKPOINT_NAME, ck.CHECKPOINT_FORMAT)


def _broken(data, how):
    data = dict(data)
    if how == "shapes":
        world = dict(data["world"])
        world["pos"] = torch.zeros(1, 3, 2)
        data["world"] = world
    elif how == "dtype":
        world = dict(data["world"])
        world["timer"] = world["timer"].double()
        data["world"] = world
    elif how == "no counters":
        del data["counters"]
    elif how == "bad step":
        data["counters"] = dict(data["counters"], step="many")
    elif how == "negative step":
        data["counters"] = dict(data["counters"], step=-4)
    elif how == "config not json":
        data["config"] = "{{{"
    elif how == "config invalid":
        data["config"] = json.dumps({"world": {"dt": -1}})
    elif how == "weights":
        data["net"] = {k: v[..., :1] if v.ndim else v for k, v in data["net"].items()}
    return data


@pytest.mark.parametrize("how", ["shapes", "dtype", "no counters", "bad step", "negative step",
                                 "config not json", "config invalid", "weights"])
def test_resume_on_a_bad_checkpoint_gives_one_line(tmp_path, good_checkpoint, how, monkeypatch):
    good = good_checkpoint
    # the kernels index by the shapes they are given: no damaged world may reach them
    real_reset = train_mod.Session.reset
    good_pos, good_timer = good["world"]["pos"].numpy(), good["world"]["timer"].numpy()

    def checked_reset(self, state=None):
        assert state is None or (state.pos.shape == good_pos.shape and state.pos.dtype == good_pos.dtype
                                 and state.timer.dtype == good_timer.dtype), "damaged world simulated"
        return real_reset(self, state)

    monkeypatch.setattr(train_mod.Session, "reset", checked_reset)
    bad_dir = tmp_path / "bad"
    bad_dir.mkdir()
    ck.save(bad_dir / ck.CHECKPOINT_NAME, _broken(good, how))
    res = CliRunner().invoke(build_app(), ["train", "--resume", str(bad_dir), "--quiet"])
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2, res.output
    assert lines and lines[-1].startswith("error: ") and "Traceback" not in res.output, res.output


@pytest.mark.parametrize("update", ["simd", "fused", "autograd"])
def test_diverging_training_stops_without_writing_a_nan_policy(tmp_path, monkeypatch, update):
    from swarmwall.rl.fused_update import FusedUpdate

    def nan_loss(net, target, batch, target_folded=None):
        return train_mod.F.smooth_l1_loss(net(batch["obs"], batch["mask"])[:, 0] * float("nan"),
                                          batch["reward"])

    real = FusedUpdate.loss_and_grads

    def nan_grads(self, batch, next_q):
        real(self, batch, next_q)
        for g in self.grads.values():
            g.fill_(float("nan"))
        return float("nan")

    monkeypatch.setattr(train_mod, "td_loss", nan_loss)
    monkeypatch.setattr(FusedUpdate, "loss_and_grads", nan_grads)
    res = CliRunner().invoke(build_app(), ["train", "--out", str(tmp_path), "--quiet", "--steps", "60"]
                             + sum((["--set", s] for s in [*SMALL, f'rl.update="{update}"']), []))
    assert res.exit_code == 2, res.output
    assert "training diverged" in res.output
    assert not (tmp_path / ck.POLICY_NAME).exists() and not (tmp_path / ck.CHECKPOINT_NAME).exists()
