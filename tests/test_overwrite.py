"""No silent overwrite: a command writes only into a directory that is missing, empty or its own
output; anything else needs --force; a reproduce or sweep directory is never written by another
command."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from swarmwall.cli import build_app

TINY = ["--set", "world.robots_a=4", "--set", "world.robots_b=4"]


def cli(argv: list[str]):
    return CliRunner().invoke(build_app(), argv)


def simulate(out: Path, *extra: str):
    return cli(["simulate", "--out", str(out), "--reps", "1", "--steps", "5", *TINY, *extra])


def reproduce(out: Path, *extra: str):
    return cli(["reproduce", "--out", str(out), "--controllers", "crw", "--cases", "1", "--reps", "1", "--steps", "5",
                "--sweep-step", "0", "--no-figures", *TINY, *extra])


def one_error_line(res) -> str:
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: "), res.output
    return lines[0]


@pytest.fixture
def reproduced(tmp_path) -> Path:
    out = tmp_path / "repro"
    assert reproduce(out).exit_code == 0
    return out


def test_other_commands_never_write_into_a_reproduce_directory(reproduced):
    before = {p: p.read_bytes() for p in reproduced.rglob("*") if p.is_file()}
    for extra in ((), ("--force",)):
        assert "never writes there" in one_error_line(simulate(reproduced, *extra))
        res = cli(["sweep", "--param", "sensing.sigma_d", "--values", "0.1", "--out", str(reproduced),
                   "--controllers", "crw", "--reps", "1", "--steps", "5", *TINY, *extra])
        assert "never writes there" in one_error_line(res)
    assert {p: p.read_bytes() for p in reproduced.rglob("*") if p.is_file()} == before
    assert cli(["verify", str(reproduced)]).exit_code == 0


def test_a_directory_holding_something_else_needs_force(tmp_path):
    other = tmp_path / "mine"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    assert "--force" in one_error_line(simulate(other))
    assert "--force" in one_error_line(reproduce(other))
    assert "--force" in one_error_line(cli(["train", "--out", str(other), "--steps", "1"]))
    assert sorted(p.name for p in other.iterdir()) == ["thesis.tex"]
    assert simulate(other, "--force").exit_code == 0
    assert (other / "thesis.tex").read_text() == "precious"


def test_a_command_may_rewrite_its_own_output(tmp_path):
    out = tmp_path / "sim"
    assert simulate(out).exit_code == 0
    assert simulate(out, "--seed", "3").exit_code == 0
    assert json.loads((out / "manifest.json").read_text())["seed"] == 3
    # but another command's output is not simulate's to replace
    assert "simulate" in one_error_line(reproduce(out))
