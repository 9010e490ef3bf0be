"""The command line's manners: one-line parse errors, plain wrapped help, --version, layouts by
name, and plain progress lines when the output is a log rather than a terminal."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from importlib import metadata

import pytest
from rich.console import Console
from typer.testing import CliRunner

from swarmwall import __version__
from swarmwall.cli import build_app, plain_help, short_help
from swarmwall.commands.common import case_number, option_list
from swarmwall.commands.progress import LogProgress, progress_bar
from swarmwall.errors import LayoutError
from swarmwall.world.layouts import LAYOUTS

TINY = ["--set", "world.robots_a=4", "--set", "world.robots_b=4", "--reps", "1"]


def invoke(*args, **kwargs):
    return CliRunner().invoke(build_app(), list(args), **kwargs)


def one_error_line(res) -> str:
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: "), res.output
    return lines[0]


def test_version_is_the_installed_one():
    res = invoke("--version")
    assert res.exit_code == 0 and res.output.strip() == f"swarmwall {__version__}"
    assert __version__ == metadata.version("swarmwall")


@pytest.mark.parametrize("argv, needle", [
    (["simulate", "--steps", "abc", "--out", "x"], "--steps"),
    (["simulate", "--bogus"], "--bogus"),
    (["simulate", "--out"], "--out"),
    (["no-such-command"], "no-such-command"),
    (["simulate", "--case", "nowhere", "--out", "x"], "unknown layout 'nowhere'"),
    (["reproduce", "--out", "x", "--cases", "1,nowhere"], "unknown layout 'nowhere'"),
])
def test_parse_errors_are_one_line_with_exit_2(argv, needle, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    line = one_error_line(invoke(*argv))
    assert needle in line and "╭" not in line


def test_parse_error_of_the_console_script_is_one_line():
    res = subprocess.run([sys.executable, "-m", "swarmwall.cli", "simulate", "--steps", "abc"],
                         capture_output=True, text=True)
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("error: Invalid value for '--steps'"), res.stderr


def test_layouts_by_name_or_number():
    for lay in LAYOUTS.values():
        assert case_number(lay.name) == case_number(str(lay.number)) == lay.number
    assert option_list("1, crossing-trails,uniform", case_number, "cases") == (1, 11, 3)
    with pytest.raises(LayoutError):
        case_number("nowhere")


def test_case_by_name_reaches_the_config(tmp_path):
    res = invoke("simulate", "--case", "crossing-trails", "--set", "task.kind=forage", "--steps", "2",
                 "--out", str(tmp_path / "o"), *TINY)
    assert res.exit_code == 0, res.output
    assert json.loads((tmp_path / "o" / "manifest.json").read_text())["config"]["run"]["case"] == 11


def test_layouts_by_name_in_config_files_and_overrides(tmp_path):
    from swarmwall.commands.common import build_config

    toml = tmp_path / "c.toml"
    toml.write_text('[run]\ncase = "head-on"\n[rl]\ncases = [1, "crossing-trails", "uniform"]\n')
    cfg = build_config(toml, None)
    assert (cfg.run.case, cfg.rl.cases) == (13, [1, 11, 3])
    assert build_config(None, ["run.case=crossing-trails"]).run.case == 11
    assert build_config(None, ['rl.cases=["uniform", 5]']).rl.cases == [3, 5]
    with pytest.raises(LayoutError, match="unknown layout 'nowhere'"):
        build_config(None, ["run.case=nowhere"])


def test_help_has_no_markup_and_fits_the_terminal():
    for argv in (["--help"], *[[c.name or c.callback.__name__, "--help"] for c in build_app().registered_commands]):
        res = invoke(*argv, env={"COLUMNS": "70"}, terminal_width=70)
        assert res.exit_code == 0, (argv, res.output)
        assert "``" not in res.output, argv
        assert max(len(ln) for ln in res.output.splitlines()) <= 70, argv
        assert "<bool>" not in res.output, argv  # a flag takes no value: no type shown
    assert "<int>" in invoke("simulate", "--help").output  # options with a value still show its type


def test_docstrings_become_one_line_paragraphs():
    doc = """Run the ``grid``
    into OUT; then write
    the report.

    Second paragraph
    on two lines."""
    assert plain_help(doc) == "Run the grid into OUT; then write the report.\n\nSecond paragraph on two lines."
    assert short_help(doc) == "Run the grid into OUT."


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def log_lines(console: Console) -> list[str]:
    return console.file.getvalue().splitlines()


def test_log_progress_prints_every_5_percent_or_minute():
    import io

    console = Console(file=io.StringIO(), width=200)
    clock = Clock()
    bar = LogProgress(console, clock=clock)
    task = bar.add_task("sm case 1", total=1000)
    detail = bar.add_task("chunk", total=10, log=False)
    for _ in range(100):  # 1 step per second: a line every 50 steps (5%), none from the detail
        clock.t += 1.0
        bar.advance(task, 1)
        bar.advance(detail, 0.1)
    assert log_lines(console) == ["sm case 1: 50/1000 (5%), elapsed 0:00:50, ETA 0:15:50",
                                  "sm case 1: 100/1000 (10%), elapsed 0:01:40, ETA 0:15:00"]
    clock.t += 61  # slow progress: a line after a minute even below 5%
    bar.advance(task, 1)
    assert log_lines(console)[-1] == "sm case 1: 101/1000 (10%), elapsed 0:02:41, ETA 0:23:53"
    bar.update(task, completed=1000, eta="ETA 0:00:00", extra="cells 3/3")  # the end is always shown
    assert log_lines(console)[-1] == "sm case 1: 1000/1000 (100%), elapsed 0:02:41, ETA 0:00:00, cells 3/3"
    assert len(log_lines(console)) == 4


def test_progress_bar_is_live_on_a_terminal_only():
    import io

    from rich.progress import Progress

    assert isinstance(progress_bar(console=Console(file=io.StringIO(), force_terminal=True)), Progress)
    assert isinstance(progress_bar(console=Console(file=io.StringIO())), LogProgress)


def test_a_log_of_stdout_shows_progress_and_summary(tmp_path):
    log = tmp_path / "log.txt"
    with open(log, "w") as f:
        res = subprocess.run([sys.executable, "-m", "swarmwall.cli", "simulate", "--out", str(tmp_path / "o"),
                              "--steps", "40", *TINY], stdout=f, stderr=subprocess.PIPE, text=True)
    assert res.returncode == 0, res.stderr
    text = log.read_text()
    line = re.compile(r"sm case 1: \d+/40 \(\d+%\), elapsed \d:\d\d:\d\d, ETA \d:\d\d:\d\d")
    progress = [ln for ln in text.splitlines() if line.match(ln)]
    # simulate reports at its ~20 progress marks, rounded to its --save-every of 10 steps: 4 of them here
    assert len(progress) == 4 and progress[-1].startswith("sm case 1: 40/40 (100%)"), text
    assert "agent-steps/s" in text and "results in" in text, text
    assert "\x1b[" not in text  # no terminal control codes in a log
