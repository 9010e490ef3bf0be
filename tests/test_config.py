"""Configuration: the paper file equals the defaults; bad values and unknown keys are refused."""

import tomllib
from pathlib import Path

import pytest

from swarmwall.config import Config, ConfigError, load_config

ROOT = Path(__file__).resolve().parents[1]


def test_paper_toml_states_every_default():
    cfg = load_config(ROOT / "configs" / "paper.toml")
    assert cfg == Config()
    written = tomllib.loads((ROOT / "configs" / "paper.toml").read_text())
    defaults = Config().to_dict()
    for section, values in written.items():
        for key, value in values.items():
            assert defaults[section][key] == value, f"{section}.{key}"
    # every world and sensing number of MODEL.md is written out explicitly
    for section in ("world", "sensing"):
        assert set(written[section]) == set(defaults[section])


def test_overrides_and_types():
    cfg = load_config(None, ["world.robots_a=12", "sensing.sigma_aoa_deg=2.5", 'controller.name="crw"'])
    assert cfg.world.robots_a == 12 and cfg.n_robots == 42
    assert cfg.sensing.sigma_aoa_deg == 2.5 and cfg.controller.name == "crw"
    assert load_config(None, ["controller.timer_s=3"]).timer_steps == 30
    assert load_config(None, ["controller.name=crw"]).controller.name == "crw"  # bare strings accepted


@pytest.mark.parametrize("override, message", [
    ("world.dt=0", "world.dt"),
    ("world.robots_a=0", "world.robots_a"),
    ("sensing.p_loss=1.5", "sensing.p_loss"),
    ("sensing.colour=1", "unknown key"),
    ("nosuch.key=1", "unknown key"),
    ("world.radius=6", "does not fit"),
    ("world.arena=abc", "world.arena"),
    ("justtext", "section.key=value"),
])
def test_invalid_values_give_one_line_errors(override, message):
    with pytest.raises(ConfigError) as err:
        load_config(None, [override])
    assert message in str(err.value) and "\n" not in str(err.value)


def test_missing_and_broken_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[world\narena=")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_replace_derives_a_validated_config():
    base = Config()
    cfg = base.replace(**{"run.case": 3, "controller.name": "crw", "rl.reward.w_mixing": 2})
    assert (cfg.run.case, cfg.controller.name, cfg.rl.reward.w_mixing) == (3, "crw", 2.0)
    assert base.run.case == 1 and base.controller.name == "sm"  # the original is unchanged
    assert cfg.replace() == cfg and base.replace(**{"run.case": 1}) == base


@pytest.mark.parametrize("changes, key", [({"run.cse": 3}, "run.cse"), ({"run.case": 0}, "run.case"),
                                          ({"nosection.x": 1}, "nosection"), ({"run": 1}, "run"),
                                          ({"run.case.x": 1}, "run.case"), ({"world.radius": "big"}, "world.radius")])
def test_replace_names_the_bad_key(changes, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        Config().replace(**changes)


def test_every_controller_section_is_a_config_section():
    from swarmwall.controllers import CONTROLLERS

    sections = {s.section for s in CONTROLLERS.values() if s.section}
    shared = {"world", "sensing", "controller", "run", "rl", "metrics", "task", "plugins"}
    # every section that is not shared belongs to exactly the controller that names it
    assert sections == set(Config.model_fields) - shared
    for spec in CONTROLLERS.values():
        assert len(spec.marks) == len(spec.states) and spec.description
        assert spec.config is None or spec.config is type(Config().section(spec.section))


@pytest.mark.parametrize("override, message", [
    ("world.arena=inf", "finite"),
    ("world.arena=1e300", "0 < arena <= 10000"),
    ("world.dt=inf", "finite"),
    ("world.dt=1e-300", "0.0001 <= dt <= 10"),
    ("world.speed=inf", "finite"),
    ("world.crw_sigma=1e30", "crw_sigma <= 100"),
    ("sensing.sigma_d=inf", "finite"),
    ("sensing.uwb_range=inf", "finite"),
    ("sensing.sigma_aoa_deg=nan", "finite"),
    ("sensing.safe_dist=inf", "finite"),
    ("controller.timer_s=1e300", "timer_s <= 3600"),
    ("run.reps=1000000000000", "reps <= 1e+06"),
    ("run.steps=1000000000000", "steps <= 1e+08"),
    ("rl.lr=inf", "finite"),
    ("rl.reward.w_coverage=nan", "finite"),
    ("rl.num_envs=1000000000", "num_envs <= 4096"),
    ("rl.hidden=6", "multiple of heads"),
    ("rl.cases=[]", "at least 1"),
    ("minimal.wheels_kin=[nan, 1.0]", "finite"),
])
def test_values_out_of_their_physical_range_are_refused_with_the_range(override, message):
    with pytest.raises(ConfigError) as err:
        load_config(None, [override])
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("content", [bytes(range(256)) * 4, b"\xff\xfe[world]\narena = 5\n", b"\x00\x01\x02"])
def test_binary_or_non_utf8_config_files_give_one_line(tmp_path, content):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(content)
    with pytest.raises(ConfigError) as err:
        load_config(bad)
    assert "\n" not in str(err.value) and str(bad) in str(err.value)
