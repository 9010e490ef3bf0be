"""A metric and a layout of another package (examples/metric-layout-plugin), found through their
entry points the way installed ones are, run through the kernels, ``simulate`` and ``reproduce``;
and the kernels' range check of a controller's state codes."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from numba import njit
from typer.testing import CliRunner

from helpers import tiny_config
from swarmwall import config as config_module
from swarmwall import metrics as metric_registry
from swarmwall.cli import build_app
from swarmwall.config import load_config
from swarmwall.controllers import CONTROLLERS, register
from swarmwall.controllers.api import ControllerSpec, go
from swarmwall.errors import LayoutError, MetricError, StateCodeError
from swarmwall.simulation import Session, make_state
from swarmwall.world import layouts

PLUGIN = Path(__file__).resolve().parents[1] / "examples" / "metric-layout-plugin"
runner = CliRunner()
WITH_METRIC = 'metrics.plugins=["radius_same"]'


def fake_install(site: Path) -> None:
    """What ``pip install`` of the example leaves for importlib.metadata (as tests/test_plugins.py)."""
    info = site / "swarmwall_stripes-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: swarmwall-stripes\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text("[swarmwall.metrics]\nradius_same = swarmwall_radius_same\n\n"
                                           "[swarmwall.layouts]\nstripes = swarmwall_stripes\n")


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    site = tmp_path_factory.mktemp("site")
    fake_install(site)
    sys.path[:0] = [str(PLUGIN), str(site)]
    metric_registry._loaded_plugins = False
    layouts._loaded_plugins = False
    try:
        yield
    finally:
        del sys.path[:2]
        metric_registry.METRICS.pop("radius_same", None)
        layouts.LAYOUTS.pop("stripes", None)
        config_module._PLUGIN_SECTIONS.pop("radius_same", None)
        metric_registry._loaded_plugins = layouts._loaded_plugins = False
        for mod in ("swarmwall_radius_same", "swarmwall_stripes"):
            sys.modules.pop(mod, None)


def invoke(*args, code=0):
    res = runner.invoke(build_app(), [str(a) for a in args])
    assert res.exit_code == code, res.output
    return res


def radius_same_numpy(pos: np.ndarray, swarm: np.ndarray, radius: float) -> float:
    """The example metric of one world (N, 2) computed directly."""
    d2 = ((pos[:, None] - pos[None]) ** 2).sum(-1)
    near = d2 < radius * radius
    np.fill_diagonal(near, False)
    mates = near & (swarm[:, None] == swarm[None])
    has = near.any(1)
    return float((mates.sum(1)[has] / near.sum(1)[has]).mean()) if has.any() else np.nan


def test_listed_with_their_origin(plugin):
    out = invoke("metrics").output
    block = out[out.index("radius_same:"):]
    assert "computed when metrics.plugins names it" in block and "radius_same.radius" in block
    assert "swarmwall-stripes 0.1.0 (entry point radius_same = swarmwall_radius_same)" in block
    assert "knn_same: " in out and "built in (extra)" in out
    out = invoke("layouts").output
    assert "101 stripes: the swarms interleaved" in out and "its own generator" in out
    assert "swarmwall-stripes 0.1.0 (entry point stripes = swarmwall_stripes)" in out
    assert "1 strips: " in out and "from:    swarmwall" in out


def test_the_metric_is_a_column_with_the_direct_value_and_changes_nothing_else(plugin):
    cfg = tiny_config("run.case=3", "run.seed=4", "radius_same.radius=1.5", robots=10)
    plain = Session(cfg, 3).run(25, save_every=1)
    roll = Session(cfg.replace(**{"metrics.plugins": ["radius_same"]}), 3).run(25, save_every=1)
    assert roll.names == plain.names + ["radius_same"]
    np.testing.assert_array_equal(roll.metrics[..., :-1], plain.metrics)  # the rest bit for bit
    np.testing.assert_array_equal(roll.positions, plain.positions)
    want = [[radius_same_numpy(roll.positions[b, f], roll.swarm, 1.5) for f in range(len(roll.frames))]
            for b in range(3)]
    np.testing.assert_allclose(roll.metric("radius_same"), want, rtol=1e-12)
    assert 0.0 < np.nanmin(want) and np.nanmax(want) <= 1.0


def test_its_block_loop_equals_its_steps(plugin):
    cfg = tiny_config("run.case=5", "run.seed=2", "sensing.p_loss=0.1", WITH_METRIC)
    block = Session(cfg, 2).run(20)
    stepped = Session(cfg, 2)
    rows = [stepped.metrics["radius_same"]] + [stepped.step().metrics["radius_same"] for _ in range(20)]
    np.testing.assert_array_equal(np.stack(rows, 1), block.metric("radius_same"))


def test_an_unknown_or_built_in_metric_is_one_line(plugin, tmp_path):
    with pytest.raises(MetricError, match="unknown metric 'nope'.*radius_same"):
        Session(tiny_config('metrics.plugins=["nope"]'), 1)
    with pytest.raises(MetricError, match="'gap' is a built-in metric"):
        Session(tiny_config('metrics.plugins=["gap"]'), 1)
    res = invoke("simulate", "--reps", 1, "--steps", 2, "--out", tmp_path / "x", "--set",
                 'metrics.plugins=["nope"]', code=2)
    assert res.output.startswith("error: unknown metric 'nope'") and res.output.count("\n") == 1


def test_the_layout_interleaves_the_swarms_from_seed_and_replication(plugin):
    cfg = tiny_config("run.case=101", "run.seed=7", robots=12)
    state = make_state(cfg, np.array([0, 3]))
    again = make_state(cfg, np.array([3]))
    np.testing.assert_array_equal(state.pos[1], again.pos[0])  # replication 3 alone = within a batch
    assert not np.array_equal(state.pos[0], state.pos[1])
    stripe = (state.pos[..., 0] // (cfg.world.arena / 6)).astype(int)
    assert ((stripe % 2) == state.swarm[None]).all()  # A in stripes 0, 2, 4; B in 1, 3, 5
    assert len(np.unique(stripe[0])) == 6
    assert layouts.get_layout("stripes").number == 101


def test_the_viewer_steps_through_to_the_plug_in_layout(plugin, tmp_path):
    pytest.importorskip("pygame")
    from swarmwall.viz.viewer import Viewer

    v = Viewer(load_config(None, ["run.case=5", "world.robots_a=6", "world.robots_b=6"]), size=240, panel=160,
               max_fps=0, shots_dir=tmp_path)
    try:
        numbers = sorted(lay.number for lay in layouts.all_layouts().values())
        assert 101 in numbers
        seen = []
        v.tick(["space"])  # paused: each switch shows its initial layout
        for _ in range(len(numbers)):  # every layout by number from 5 on, then round to the first
            v.tick(["l"])
            seen.append(v.cfg.run.case)
            if v.cfg.run.case == 101:
                assert v.world.step_index == 0
                stripe = (v.world.state.pos[0, :, 0] // (v.cfg.world.arena / 6)).astype(int)
                assert ((stripe % 2) == v.world.state.swarm).all()
        assert seen == [n for n in numbers if n > 5] + [n for n in numbers if n <= 5]
    finally:
        v.close()


def test_a_layout_that_overlaps_its_robots_is_refused(plugin):
    def overlapping(seed, reps, swarm, arena, radius, obstacles):
        return np.full((len(reps), len(swarm), 2), arena / 2), np.zeros((len(reps), len(swarm)))

    layouts.register(layouts.Layout(9001, "pile", "every robot at the centre", generate=overlapping))
    try:
        with pytest.raises(LayoutError, match=r"layout 9001 \(pile\) placed robots 0 and 1 .* overlapping"):
            make_state(tiny_config("run.case=9001"), 1)
    finally:
        layouts.LAYOUTS.pop("pile")


def test_simulate_with_both(plugin, tmp_path):
    invoke("simulate", "--case", "stripes", "--reps", 2, "--steps", 30, "--out", tmp_path / "s",
           "--set", "world.robots_a=10", "--set", "world.robots_b=10", "--set", WITH_METRIC)
    t = pq.read_table(tmp_path / "s" / "metrics.parquet").to_pandas()
    assert {"radius_same", "knn_same", "mixing"} <= set(t.columns)
    assert t["radius_same"].between(0, 1).all() and t["case"].eq(101).all()


def test_reproduce_a_cell_with_both(plugin, tmp_path):
    invoke("reproduce", "--out", tmp_path / "r", "--controllers", "sm", "--cases", 101, "--timers", 3,
           "--reps", 2, "--steps", 30, "--sweep-step", 0, "--set", "world.robots_a=10", "--set",
           "world.robots_b=10", "--set", WITH_METRIC)
    (chunk,) = (tmp_path / "r").glob("cells/*case101*/r*.parquet")
    t = pq.read_table(chunk).to_pandas()
    assert "radius_same" in t.columns and t["radius_same"].between(0, 1).all()


def test_a_chunk_is_bound_to_the_plug_ins_code(plugin):
    from swarmwall.experiments.plan import build_plan, chunk_identity, identity_difference

    base = tiny_config(WITH_METRIC)
    plan = build_plan(base, controllers=("sm",), cases=(1, 101), timers=(3.0,), n_reps=2, steps=5)
    by_case = {c.case: c for c in plan.cells}
    one = chunk_identity(plan, plan.chunks(by_case[1])[0], None)
    ident = chunk_identity(plan, plan.chunks(by_case[101])[0], None)
    assert "layout" not in one and ident["layout"]["source"].startswith("swarmwall-stripes")
    (rec,) = ident["metrics"]
    assert rec["name"] == "radius_same" and rec["params"] == {"radius": 1.0} and len(rec["code"]) == 16
    assert identity_difference(ident, ident) is None
    assert "plug-in layout" in identity_difference({**ident, "layout": {**ident["layout"], "code": "0"}}, ident)
    other = {**ident, "metrics": [{**rec, "code": "0" * 16}]}
    assert "plug-in metric" in identity_difference(other, ident)
    plain = build_plan(tiny_config(), controllers=("sm",), cases=(1,), timers=(3.0,), n_reps=2, steps=5)
    assert "metrics" not in chunk_identity(plain, plain.all_chunks()[0], None)  # built-in digests unchanged


@njit(inline="always", cache=True, error_model="numpy")
def _bad_decide(b, i, rep, seed, step, state, timer, heading, beacon, action, vel0, nbr, dist, aoa, same, mov, valid,
                wp, cp):
    """Code 2 (of two states) for robot 0 from step 3 on, -1 for robot 1 from step 5 on."""
    code = 2 if i == 0 and step >= 3 else (-1 if i == 1 and step >= 5 else 0)
    return go(code, 0, heading, 0.0, 0)


@pytest.fixture
def bad_controller():
    register(ControllerSpec("badcodes", ("a", "b"), (None, None), needs_policy=False, decide=_bad_decide,
                            description="returns state codes out of range"))
    try:
        yield
    finally:
        CONTROLLERS.pop("badcodes")


def test_a_state_code_out_of_range_is_reported(bad_controller, tmp_path):
    # the block loop (the per-step kernels share its counting stage and check; compiling them for
    # this controller too would only add to the suite's time)
    cfg = tiny_config('controller.name="badcodes"')
    with pytest.raises(StateCodeError, match=r"outside 0..1 at step 4 of replication 0 \(codes 2 remain\)"):
        Session(cfg, 1).run(4)
    with pytest.raises(StateCodeError, match=r"outside 0..1 at step 4 of replication 0 \(codes -1, 2 remain\)"):
        Session(cfg, 1).run(10)
    res = invoke("simulate", "--controller", "badcodes", "--reps", 1, "--steps", 10, "--out", tmp_path / "b",
                 "--set", "world.robots_a=6", "--set", "world.robots_b=6", code=2)
    assert res.output.startswith("error: controller 'badcodes': its decide returned a state code outside 0..1")
    assert res.output.count("\n") == 1


def test_load_config_names_the_metric_section(plugin):
    metric_registry.get_metric("radius_same")
    cfg = load_config(None, ["radius_same.radius=0.5", WITH_METRIC])
    assert cfg.section("radius_same").radius == 0.5
    assert "plugins" not in load_config(None).to_dict()["metrics"]  # a config without it dumps as before
