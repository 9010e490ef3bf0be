"""The documentation: the site builds with warnings as errors, the generated reference pages are
current, every tutorial script runs (at a tiny size), and the entry pages stay short."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
BIN = Path(sys.executable).parent


def _gen_reference():
    spec = importlib.util.spec_from_file_location("gen_reference", DOCS / "gen_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_generated_reference_pages_are_current():
    stale = _gen_reference().stale()
    assert not stale, f"stale generated pages {[p.name for p in stale]}: run python docs/gen_reference.py"


def test_the_site_builds_strictly(tmp_path):
    if importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("mkdocstrings") is None:
        pytest.skip("mkdocs and mkdocstrings are not installed (the dev extra installs them)")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "PYTHONPATH": str(ROOT / "src")}
    res = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(tmp_path / "site")],
                         cwd=ROOT, capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    for page in ("index.html", "get-started/index.html", "reference/cli/index.html", "reference/api/index.html",
                 "tutorials/compare-controllers/index.html", "archive/benchmarks-history/index.html"):
        assert (tmp_path / "site" / page).is_file(), page
    api = (tmp_path / "site" / "reference" / "api" / "index.html").read_text()
    assert "swarmwall.simulation.Session" in api  # mkdocstrings rendered the docstrings


def run_tutorial(script: str, tmp_path: Path, **env: str) -> str:
    """Run docs/tutorials/``script`` in ``tmp_path`` with the CLI of this environment on PATH."""
    full = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",
            "PYTHONPATH": str(ROOT / "src"), **env}
    cmd = ["bash", str(DOCS / "tutorials" / script)] if script.endswith(".sh") else [sys.executable,
                                                                                     str(DOCS / "tutorials" / script)]
    res = subprocess.run(cmd + list(env.pop("ARGS", "").split()), cwd=tmp_path, capture_output=True, text=True,
                         env=full)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return res.stdout


def test_tutorial_compare_controllers(tmp_path):
    out = run_tutorial("compare_controllers.sh", tmp_path, REPS="2", STEPS="20")
    rows = [ln.split() for ln in out.splitlines() if ln.split()[:1] and ln.split()[0] in
            ("sm", "crw", "potential", "minimal") and len(ln.split()) == 4]
    assert [r[0] for r in rows] == ["crw", "minimal", "potential", "sm"], out
    assert all(0 <= float(x) <= 100 for r in rows for x in r[1:]), out


def test_tutorial_sweep(tmp_path):
    out = run_tutorial("sweep_parameter.sh", tmp_path, REPS="2", STEPS="20")
    assert (tmp_path / "runs" / "noise" / "sweep.png").stat().st_size > 0
    assert "sensing.sigma_d" in out and out.count("| sm") + out.count("| crw") >= 8, out


@pytest.mark.skipif(importlib.util.find_spec("torch") is None, reason="needs the rl extra (torch)")
def test_tutorial_train_and_evaluate(tmp_path):
    tiny = ("--set rl.episode_steps=50 --set rl.buffer_size=500 --set rl.learning_starts=20 --set rl.batch_size=8 "
            "--set rl.hidden=16 --set rl.eps_steps=50 --set rl.eval_every=1000000 --set rl.checkpoint_every=1000000 "
            "--set rl.eval_reps=1 --set rl.eval_steps=10 --set rl.cases=[1,3] --set world.robots_a=6 "
            "--set world.robots_b=6")
    run_tutorial("train_and_evaluate.sh", tmp_path, TRAIN_STEPS="40", REPS="2", STEPS="20", SET=tiny, SEEDS="0-1",
                 JOBS="1")
    seeds = tmp_path / "runs" / "seeds"
    assert all((seeds / f"seed-{s}" / "policy.pt").is_file() for s in range(2))
    assert (seeds / "eval" / "evaluate_seeds.json").is_file()


def test_tutorial_foraging(tmp_path):
    out = run_tutorial("foraging.sh", tmp_path, REPS="2", STEPS="30")
    for name in ("sm", "crw", "sm-timer-only"):
        assert (tmp_path / "runs" / "forage" / name / "metrics.parquet").is_file(), name
    assert out.count("round trips per robot") == 3, out


@pytest.mark.skipif(any(importlib.util.find_spec(m) is None for m in ("supersuit", "stable_baselines3", "torchrl")),
                    reason="needs the examples and marl extras (supersuit, stable-baselines3, torchrl)")
def test_tutorial_rl_libraries(tmp_path):
    out = run_tutorial("rl_libraries.py", tmp_path, ARGS="--steps 128")
    assert "SB3 PPO, 128 steps" in out and "TorchRL rollout: observation tensor (20, 60, 7, 4)" in out, out


def test_entry_pages_are_short_and_keep_the_two_commands():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) < 80 and "make run" in readme and "make test" in readme
    assert len((DOCS / "benchmarks.md").read_text().splitlines()) < 200


def test_no_command_in_the_docs_writes_outside_the_clone():
    for page in DOCS.rglob("*.md"):
        if "archive" in page.parts:
            continue
        for n, line in enumerate(page.read_text().splitlines(), 1):
            if "--out /" in line or "--out ~" in line:
                pytest.fail(f"{page.relative_to(ROOT)}:{n} writes outside the clone: {line.strip()}")



def test_the_version_moves_with_the_changelog():
    import re
    import tomllib

    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    changelog = (ROOT / "CHANGELOG.md").read_text()
    releases = re.findall(r"^## \[(\d+\.\d+\.\d+)\] - \d{4}-\d\d-\d\d$", changelog, re.M)
    assert "## [Unreleased]" in changelog and releases, "CHANGELOG.md follows Keep a Changelog"
    assert releases[0] == version, f"pyproject.toml says {version}, the changelog's latest release {releases[0]}"
