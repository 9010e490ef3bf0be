"""``swarmwall.robot`` on inputs a robot or a file can hand it: huge and non-finite angles (the same
wrap as the kernel, never a loop), damaged parameter files, and parameters that disagree with the
ONNX policy's metadata."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from swarmwall.config import Config, ConfigError, load_config
from swarmwall.robot import RLController, RobotParams, SMController
from swarmwall.robot.behaviours import wrap_angle
from swarmwall.robot.params import RANGES
from swarmwall.world.sensing import wrap_angle as kernel_wrap

HUGE = [1e12, -1e12, 1e30, -1e30, 1.7e308, -1.7e308, 8 * math.pi + 1e-9, -8 * math.pi - 1e-9, 25 * math.pi,
        2 * math.pi * 1e6 + 0.5, math.pi, -math.pi, 0.0, -0.0, 3.0, -3.2, 5e-324]


def test_wrap_is_the_kernels_bit_for_bit_on_huge_and_non_finite_angles():
    gen = np.random.default_rng(3)
    angles = HUGE + list(gen.uniform(-1e6, 1e6, 300)) + list(gen.normal(0, 1e20, 100)) + list(
        gen.uniform(-30, 30, 300))
    for a in angles:
        w, k = wrap_angle(a), float(kernel_wrap(a))
        assert w == k and math.copysign(1, w) == math.copysign(1, k), a
        assert -math.pi <= w < math.pi
    for a in (math.inf, -math.inf, math.nan):
        assert math.isnan(wrap_angle(a)) and math.isnan(kernel_wrap(a))


def test_huge_headings_and_noise_end_at_once_in_range():
    """These looped for hours (heading 1e30: ~1e29 subtractions), so the check runs in a subprocess
    with a deadline."""
    code = ("import dataclasses, math\n"
            "from swarmwall.robot import RobotParams, SMController, RLController\n"
            "p = RobotParams.from_config()\n"
            "wild = dataclasses.replace(p, crw_sigma=100.0)\n"
            "for params in (p, wild):\n"
            "    for h in (1e12, -1e12, 1e30, -1e30, 1.7e308):\n"
            "        for c in (SMController(params), RLController(params, lambda t, m: 3)):\n"
            "            for _ in range(3):\n"
            "                d = c.step([(0.2, 1e30, 0, 1), (2.0, -1e12, 1, 1)], heading=h)\n"
            "                assert -math.pi <= d.heading < math.pi, (h, d)\n"
            "print('ok')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


@pytest.mark.parametrize("make", [lambda p: SMController(p), lambda p: RLController(p, lambda t, m: 3)])
def test_non_finite_inputs_are_a_clear_error(make):
    c = make(RobotParams.from_config())
    for h in (math.inf, -math.inf, math.nan):
        with pytest.raises(ValueError, match="heading must be a finite angle"):
            c.step([], heading=h)
    for bad in ((math.nan, 0.0, 0, 1), (1.0, math.inf, 0, 1), (-1.0, 0.0, 0, 1), (1.0, 0.0, 2, 1),
                (1.0, 0.0, 0, 0.5), ("x", 0.0, 0, 1), (1.0, 0.0)):
        with pytest.raises(ValueError, match="reading"):
            c.step([bad], heading=0.0)
    assert c.step_index == 0  # nothing was decided
    with pytest.raises(ValueError, match="2\\*\\*63"):
        SMController(RobotParams.from_config(), robot=2**63)


def _bound(path: str, name: str):
    section, key = path.split(".")
    field = Config.model_fields[section].annotation.model_fields[key]
    return next((getattr(m, name) for m in field.metadata if hasattr(m, name)), None)


def _ranges_of_the_config() -> dict:
    """RANGES as the config model states them."""
    out = {}
    for name, (src, *_rest) in RANGES.items():
        if name != "timer_steps":
            ge = _bound(src, "ge")
            out[name] = (src, _bound(src, "gt") if ge is None else ge, ge is not None, _bound(src, "le"))
    longest_timer, shortest_step = _bound("controller.timer_s", "le"), _bound("world.dt", "ge")
    out["timer_steps"] = ("controller.timer_s / world.dt", 0, True, round(longest_timer / shortest_step))
    return out


def test_ranges_are_the_configs():
    assert RANGES == _ranges_of_the_config()
    assert {f.name for f in dataclasses.fields(RobotParams)} == set(RANGES) | {"nestmate_reset"}
    # the extremes the config allows make valid robot parameters
    RobotParams.from_config(load_config(None, ["world.dt=0.0001", "controller.timer_s=3600", "sensing.k=32"]))


@pytest.mark.parametrize("change, match", [
    ({"dt": -1}, "dt = -1 is outside world.dt's range"), ({"speed": math.nan}, "speed = nan"),
    ({"k": 0}, "k = 0 is outside sensing.k's range"), ({"uwb_range": 0}, "uwb_range = 0 is outside"),
    ({"crw_sigma": 1e30}, "crw_sigma = 1e"), ({"timer_steps": -1}, "timer_steps = -1"),
    ({"k": 7.5}, "k must be an integer"), ({"k": True}, "k must be an integer"),
    ({"r_enc": "1.0"}, "r_enc must be a number"), ({"nestmate_reset": "false"}, "true or false"),
    ({"safe_dist": math.inf}, "safe_dist = inf"),
])
def test_bad_parameter_files_are_one_line_naming_the_file(tmp_path, change, match):
    path = tmp_path / "robot_params.json"
    RobotParams.from_config().save(path)
    data = {**json.loads(path.read_text()), **change}
    path.write_text(json.dumps(data))  # json writes NaN / Infinity, which it also reads back
    with pytest.raises(ConfigError, match=match) as err:
        RobotParams.load(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ConfigError, match=match):  # the same check when made in code
        RobotParams(**data)


def test_unreadable_parameter_files(tmp_path):
    path = tmp_path / "p.json"
    for text, match in (("garbage", "not a readable"), ("[1, 2]", "JSON object"), (b"\xff\xfe{", "not a readable"),
                        ('{"dt": 0.1}', "lack speed"), ("{}", "lack dt")):
        path.write_bytes(text if isinstance(text, bytes) else text.encode())
        with pytest.raises(ConfigError, match=match) as err:
            RobotParams.load(path)
        assert str(path) in str(err.value)
    RobotParams.from_config().save(path)
    path.write_text(json.dumps({**json.loads(path.read_text()), "uwb_rnage": 3.0}))
    with pytest.raises(ConfigError, match="unknown keys uwb_rnage"):
        RobotParams.load(path)
    with pytest.raises(ConfigError, match="no such file|not a readable"):
        RobotParams.load(tmp_path / "missing.json")


def test_parameters_that_disagree_with_the_policy_are_refused():
    p = RobotParams.from_config()

    class Policy:  # what OnnxPolicy exposes from its metadata
        k, uwb_range, path = 7, 3.0, "policy.onnx"

        def __call__(self, tokens, mask):
            return 3

    RLController(p, Policy())
    for change in ({"k": 5}, {"uwb_range": 2.5}):
        with pytest.raises(ConfigError, match=f"{next(iter(change))} = .* disagrees with the policy's .*policy.onnx"):
            RLController(dataclasses.replace(p, **change), Policy())


def test_onnx_metadata_is_checked(tmp_path):
    pytest.importorskip("torch")
    onnx = pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    from swarmwall.rl import export as ex
    from swarmwall.robot import OnnxPolicy

    path = tmp_path / "policy.onnx"
    ex.export(None, path)
    pol = OnnxPolicy(path)
    assert (pol.k, pol.uwb_range) == (7, 3.0)
    with pytest.raises(ConfigError, match="disagrees"):
        RLController(RobotParams.from_config(load_config(None, ["sensing.uwb_range=4.0"])), pol)
    model = onnx.load(path)
    for key, value, match in (("k", "0", "k = 0 is outside"), ("uwb_range", "nan", "uwb_range = nan"),
                              ("k", "seven", "no valid k"), ("format", "other", "not a policy exported")):
        bad = onnx.ModelProto()
        bad.CopyFrom(model)
        for prop in bad.metadata_props:
            if prop.key == key:
                prop.value = value
        onnx.save(bad, tmp_path / "bad.onnx")
        with pytest.raises(ConfigError, match=match):
            OnnxPolicy(tmp_path / "bad.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ConfigError, match="not a loadable ONNX model"):
        OnnxPolicy(tmp_path / "junk.onnx")
