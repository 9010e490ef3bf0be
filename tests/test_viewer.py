"""The live viewer, headless (SDL_VIDEODRIVER=dummy, set in conftest): scripted keys, robot counts
read back from the pixels, and agreement of what it shows with ``simulation.run``."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pygame")
ndimage = pytest.importorskip("scipy.ndimage")

from swarmwall.config import load_config  # noqa: E402
from swarmwall.simulation import run  # noqa: E402
from swarmwall.viz.scene import SWARM_RGB, LiveWorld  # noqa: E402
from swarmwall.viz.viewer import SPEEDS, Viewer, parse_script  # noqa: E402


def count_robots(frame: np.ndarray, rect, rgb) -> int:
    """Blobs of exactly colour ``rgb`` (4-connected) inside the arena rectangle of an (H, W, 3) frame."""
    x, y, w, h = rect
    crop = frame[y:y + h, x:x + w]
    mask = np.all(crop == np.array(rgb, np.uint8), axis=-1)
    labels, n = ndimage.label(mask)
    return n


@pytest.fixture
def viewer(tmp_path):
    cfg = load_config(None, ["run.seed=3", 'controller.name="sm"'])
    v = Viewer(cfg, size=480, panel=220, max_fps=0, shots_dir=tmp_path)
    yield v
    v.close()


def test_scripted_session(viewer, tmp_path):
    v = viewer
    n_a, n_b = v.cfg.world.robots_a, v.cfg.world.robots_b
    start = v.world.state.pos.copy()
    for _ in range(5):
        v.tick()
    assert v.world.step_index == 5

    v.tick(["space"])  # pause: no steps from now on
    paused_at = v.world.step_index
    for _ in range(20):
        v.tick()
    assert v.world.step_index == paused_at
    v.tick(["."])
    v.tick(["right"])
    assert v.world.step_index == paused_at + 2  # single steps while paused
    v.tick(["space"])
    assert v.world.step_index == paused_at + 3

    v.tick(["+", "+"])
    assert SPEEDS[v.speed] == 4
    before = v.world.step_index
    v.tick()
    assert v.world.step_index == before + 4
    v.tick(["-", "-", "-"])  # clamps at the slowest speed
    assert SPEEDS[v.speed] == 1

    v.tick(["space", "r"])  # reset, same seed: the initial layout again
    assert v.world.step_index == 0
    np.testing.assert_array_equal(v.world.state.pos, start)
    v.tick(["n"])  # new seed: another layout
    assert v.cfg.run.seed == 4 and v.world.step_index == 0
    assert not np.array_equal(v.world.state.pos, start)

    v.tick(["2"])
    assert v.cfg.run.case == 2 and v.world.step_index == 0
    v.tick(["c"])  # sm -> rl when a policy loads, else skipped (with a message) to crw
    assert v.cfg.controller.name in ("rl", "crw")
    if v.cfg.controller.name == "crw":
        assert "rl" in v.opts.message
    assert v.world.step_index == 0  # still paused since the reset
    v.tick(["space"])
    for _ in range(200):  # a few hundred frames in all, running
        v.tick()
    assert v.world.step_index == 201
    frame = v.frame_array()
    rect = tuple(v.scene.arena_rect)
    assert count_robots(frame, rect, SWARM_RGB[0]) == n_a
    assert count_robots(frame, rect, SWARM_RGB[1]) == n_b

    v.tick(["h", "s"])
    assert not v.opts.hulls and v.opts.sensing
    frame2 = v.frame_array()
    assert count_robots(frame2, rect, SWARM_RGB[0]) == n_a  # toggles never hide robots

    v.tick(["p"])
    shots = list(tmp_path.glob("*.png"))
    assert len(shots) == 1 and shots[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    v.tick(["q"])
    assert not v.running


def test_click_selects_robot_and_shows_its_neighbours(viewer):
    v = viewer
    v.tick(["space"])
    i = 7
    px = v.scene.to_px(v.world.state.pos[0, i]) + v.scene.arena_rect.topleft
    v.tick([("click", int(round(px[0])), int(round(px[1])))])
    assert v.opts.selected == i
    with_sel = v.frame_array()
    v.tick([("click", v.scene.arena_rect.left + 1, v.scene.arena_rect.top + 1)])  # empty spot
    assert v.opts.selected is None
    assert not np.array_equal(with_sel, v.frame_array())  # the selection was drawn


def test_run_with_text_script_and_quit(tmp_path):
    cfg = load_config(None, ['controller.name="crw"'])
    plan = parse_script("# pause, step twice, resume, quit\n2 space\n3 . period\n4 space\n9 q\n")
    v = Viewer(cfg, size=240, panel=200, max_fps=0, shots_dir=tmp_path)
    try:
        stats = v.run(frames=100, script=plan)
    finally:
        v.close()
    assert stats.frames == 10  # quit on frame 9
    assert stats.steps == 2 + 2 + 5  # frames 0-1, two single steps, frames 4-8 (q stops frame 9)


def test_bad_script_lines():
    with pytest.raises(ValueError, match="line 1"):
        parse_script("x space")
    with pytest.raises(ValueError, match="unknown key"):
        parse_script("1 spacebar")
    with pytest.raises(ValueError, match="click"):
        parse_script("1 click:3")


def test_live_world_is_the_simulated_world():
    cfg = load_config(None, ["run.steps=40", "run.seed=11", "run.case=3"])
    roll = run(cfg, reps=1)
    w = LiveWorld(cfg)
    seen = [w.metrics]
    for _ in range(40):
        w.advance(1)
        seen.append(w.metrics)
    assert w.metric_names == roll.names == list(seen[0])
    for name in roll.names:
        np.testing.assert_array_equal([m[name] for m in seen], roll.metric(name)[0], err_msg=name)
    np.testing.assert_array_equal(w.state.pos, roll.final.pos)


def test_rl_controller_shows_modes(monkeypatch, tmp_path):
    """With a policy available (a fixed one stands in for the trained network) the viewer runs the
    RL hybrid and counts robots per mode in the panel."""
    from swarmwall.controllers import rl
    from swarmwall.viz import viewer as viewer_mod

    def policy(tokens, mask):
        other = (mask & (tokens[..., 2] == 0)).any(-1)
        return np.where(other, rl.STANDSTILL, rl.RANDOM_WALK)

    monkeypatch.setattr(viewer_mod, "resolve_policy", lambda cfg: policy)
    cfg = load_config(None, ['controller.name="rl"', "run.case=3"])
    v = Viewer(cfg, size=240, panel=200, max_fps=0, shots_dir=tmp_path)
    try:
        v.run(frames=30)
        modes = v.world.state.ctrl[0]
        assert set(np.unique(modes)) <= {rl.STANDSTILL, rl.RANDOM_WALK}
        assert (modes == rl.STANDSTILL).any()
        frame = v.frame_array()
        rect = tuple(v.scene.arena_rect)
        assert count_robots(frame, rect, SWARM_RGB[0]) == cfg.world.robots_a
    finally:
        v.close()


def test_view_command(tmp_path):
    from typer.testing import CliRunner

    from swarmwall.cli import build_app

    script = tmp_path / "s.txt"
    script.write_text("3 space\n4 p\n5 q\n")
    runner = CliRunner()
    r = runner.invoke(build_app(), ["view", "--controller", "crw", "--script", str(script), "--frames", "50",
                                    "--size", "200", "--shots", str(tmp_path / "shots")])
    assert r.exit_code == 0, r.output
    assert "6 frames" in r.output and len(list((tmp_path / "shots").glob("*.png"))) == 1
    bad = runner.invoke(build_app(), ["view", "--controller", "rl", "--policy", str(tmp_path / "none.pt"),
                                      "--frames", "1"])
    assert bad.exit_code == 2 and bad.output.startswith("error:") and bad.output.count("\n") == 1
    script.write_text("1 nokey\n")
    bad = runner.invoke(build_app(), ["view", "--script", str(script), "--frames", "1"])
    assert bad.exit_code == 2 and "unknown key" in bad.output
