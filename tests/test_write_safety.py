"""Writes only where asked: no writer follows a link inside an output directory (the lock, the
write probe, cells/, a cell directory, figures/, fixed temporaries), no existing FIFO, device,
link or directory is replaced by an output file, ``--publish`` writes only what it owns and
refuses a directory that holds anything else, ``simulate`` never leaves an older run's file
beside a new run's, and ``render`` refuses a video whose frames x size cannot fit."""

from __future__ import annotations

import json
import os
import shutil
import stat
from pathlib import Path

import pytest
from typer.testing import CliRunner

from swarmwall import io
from swarmwall.cli import build_app
from swarmwall.errors import ExperimentError, UserError
from swarmwall.experiments.publish import publish

TINY = ["--set", "world.robots_a=4", "--set", "world.robots_b=4"]
CELL = "grid-crw-case1-t3-a4-b4"


def cli(argv: list[str]):
    return CliRunner().invoke(build_app(), argv)


def one_error_line(res) -> str:
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: "), res.output
    return lines[0]


def reproduce(out: Path, *extra: str):
    return cli(["reproduce", "--out", str(out), "--controllers", "crw", "--cases", "1", "--timers", "3",
                "--reps", "2", "--steps", "5", "--chunk-reps", "1", "--sweep-step", "0", "--no-figures",
                *TINY, *extra])


def simulate(out: Path, *extra: str):
    return cli(["simulate", "--out", str(out), "--reps", "1", "--steps", "5", *TINY, *extra])


def snapshot(root: Path) -> dict[str, object]:
    """Every entry under ``root``: a file's bytes, a link's target, a FIFO or directory's kind."""
    out: dict[str, object] = {}
    for p in sorted(root.rglob("*")):
        st = p.lstat()
        key = str(p.relative_to(root))
        if stat.S_ISLNK(st.st_mode):
            out[key] = ("link", os.readlink(p))
        elif stat.S_ISREG(st.st_mode):
            out[key] = p.read_bytes()
        else:
            out[key] = stat.S_IFMT(st.st_mode)
    return out


@pytest.fixture
def victim(tmp_path) -> Path:
    v = tmp_path / "victim.txt"
    v.write_text("precious\n")
    return v


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rep") / "out"
    res = reproduce(out)
    assert res.exit_code == 0, res.output
    return out


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A complete run with its report and PNG figures: what --publish copies."""
    out = tmp_path_factory.mktemp("fin") / "out"
    res = cli(["reproduce", "--out", str(out), "--controllers", "sm,crw", "--cases", "1", "--timers", "3",
               "--reps", "2", "--steps", "20", "--sweep-step", "0", "--quick", *TINY])
    assert res.exit_code == 0, res.output
    return out


# -- E: links inside an output directory are never followed ----------------------------------

def test_a_linked_lock_file_is_refused_and_its_target_untouched(tmp_path, victim):
    out = tmp_path / "out"
    out.mkdir()
    (out / io.LOCK_NAME).symlink_to(victim)
    assert "symbolic link" in one_error_line(reproduce(out))
    assert victim.read_text() == "precious\n" and (out / io.LOCK_NAME).is_symlink()


def test_a_lock_file_that_is_a_fifo_is_refused_without_blocking(tmp_path):
    os.mkfifo(tmp_path / io.LOCK_NAME)
    with pytest.raises(UserError, match="FIFO"), io.dir_lock(tmp_path, "testing"):
        pass
    assert stat.S_ISFIFO((tmp_path / io.LOCK_NAME).lstat().st_mode)


def test_the_write_probe_never_opens_a_link(tmp_path, victim):
    out = tmp_path / "out"
    out.mkdir()
    (out / ".write-test").symlink_to(victim)
    res = simulate(out, "--force")
    assert res.exit_code == 0, res.output
    assert victim.read_text() == "precious\n"
    assert not [p for p in out.iterdir() if p.name.startswith(".write-test.")]


def test_a_linked_cells_directory_is_refused(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / "cells").symlink_to(elsewhere, target_is_directory=True)
    for extra in ((), ("--force",)):
        line = one_error_line(reproduce(out, *extra))
        assert "cells" in line and "symbolic link" in line
    assert list(elsewhere.iterdir()) == []


def test_a_linked_cell_directory_is_refused_and_its_target_untouched(reproduced, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(reproduced, out)
    target = tmp_path / "elsewhere"
    shutil.move(out / "cells" / CELL, target)
    (out / "cells" / CELL).symlink_to(target, target_is_directory=True)
    before = snapshot(target)
    for extra in ((), ("--force", "--seed", "3")):
        line = one_error_line(reproduce(out, *extra))
        assert CELL in line and "symbolic link" in line
    assert snapshot(target) == before


def test_links_at_fixed_names_of_figures_and_reports_are_never_written_through(finished, tmp_path, victim):
    out = tmp_path / "out"
    shutil.copytree(finished, out)
    # the temporaries of an earlier writer had fixed names: a link there was written through
    for png in (out / "figures").glob("*.png"):
        (out / "figures" / f".{png.name}.tmp").symlink_to(victim)
    res = cli(["figures", str(out)])
    assert res.exit_code == 0, res.output
    assert victim.read_text() == "precious\n"
    # a linked figures/ directory is refused, and what it points to is untouched
    elsewhere = tmp_path / "elsewhere"
    shutil.move(out / "figures", elsewhere)
    (out / "figures").symlink_to(elsewhere, target_is_directory=True)
    before = snapshot(elsewhere)
    line = one_error_line(cli(["figures", str(out)]))
    assert "figures" in line and "symbolic link" in line
    assert snapshot(elsewhere) == before
    # a report that is a link is refused, not written through
    (out / "figures").unlink()
    shutil.move(elsewhere, out / "figures")
    (out / "report.md").unlink()
    (out / "report.md").symlink_to(victim)
    res = cli(["figures", str(out)])  # the figures are drawn, then the report is refused
    assert res.exit_code == 2 and "report.md" in res.output.splitlines()[-1], res.output
    assert victim.read_text() == "precious\n"


def test_a_linked_output_file_of_simulate_is_refused_before_the_run(tmp_path, victim):
    out = tmp_path / "sim"
    assert simulate(out).exit_code == 0
    for name in ("snapshot.png", "metrics.parquet", "manifest.json"):
        saved = (out / name).read_bytes()
        (out / name).unlink()
        (out / name).symlink_to(victim)
        assert name in one_error_line(simulate(out, "--force"))
        assert victim.read_text() == "precious\n"
        (out / name).unlink()
        (out / name).write_bytes(saved)


def test_writers_create_subdirectories_without_following_links(tmp_path, victim):
    root = tmp_path / "root"
    root.mkdir()
    io.write_json(root / "a" / "b" / "x.json", {"ok": 1}, root=root)  # made when missing
    assert json.loads((root / "a" / "b" / "x.json").read_text()) == {"ok": 1}
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (root / "c").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(UserError, match="symbolic link"):
        io.write_json(root / "c" / "x.json", {"no": 1}, root=root)
    with pytest.raises(UserError, match="symbolic link"):
        io.write_json(root / "c" / "d" / "x.json", {"no": 1}, root=root)
    assert list(elsewhere.iterdir()) == []
    (root / "a" / "b" / "y.json").symlink_to(victim)
    assert not io.remove_file(root / "a" / "b" / "y.json", root=root)  # a link is not removed as a file
    assert (root / "a" / "b" / "y.json").is_symlink() and victim.exists()
    (elsewhere / "z.json").write_text("keep")
    with pytest.raises(UserError, match="symbolic link"):
        io.remove_file(root / "c" / "z.json", root=root)
    assert (elsewhere / "z.json").read_text() == "keep"


# -- G: no FIFO, device, link or directory is replaced by an output file -------------------------

@pytest.mark.parametrize("kind", ["fifo", "link to a fifo", "link to a device", "directory"])
def test_the_atomic_writer_refuses_a_target_that_is_not_a_regular_file(tmp_path, kind):
    target = tmp_path / "out.bin"
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "link to a fifo":
        os.mkfifo(tmp_path / "fifo")
        target.symlink_to(tmp_path / "fifo")
    elif kind == "link to a device":
        target.symlink_to("/dev/null")  # only ever looked at: the writer must not replace the link
    else:
        target.mkdir()
    before = snapshot(tmp_path)
    with pytest.raises(UserError, match="not a regular file"):
        io.atomic_write_bytes(target, b"data")
    assert snapshot(tmp_path) == before  # the target and its kind as they were, no temporary left


def _fifo_and_link(tmp_path: Path, name: str) -> list[Path]:
    fifo = tmp_path / name
    os.mkfifo(fifo)
    link = tmp_path / f"link-{name}"
    link.symlink_to(fifo)
    dev = tmp_path / f"null-{name}"
    dev.symlink_to("/dev/null")
    return [fifo, link, dev]


def test_export_never_replaces_a_fifo_or_a_link(tmp_path):
    for out in _fifo_and_link(tmp_path, "policy.onnx"):
        before = snapshot(tmp_path)
        assert "not a regular file" in one_error_line(cli(["export", "--out", str(out)]))
        assert snapshot(tmp_path) == before


def test_render_never_replaces_a_fifo_or_a_link(tmp_path):
    for out in _fifo_and_link(tmp_path, "video.mp4"):
        before = snapshot(tmp_path)
        assert "not a regular file" in one_error_line(cli(["render", "--out", str(out), "--steps", "2"]))
        assert snapshot(tmp_path) == before


def test_simulate_never_replaces_a_fifo_where_a_result_goes(tmp_path):
    out = tmp_path / "sim"
    assert simulate(out).exit_code == 0
    (out / "metrics.parquet").unlink()
    os.mkfifo(out / "metrics.parquet")
    assert "FIFO" in one_error_line(simulate(out))
    assert stat.S_ISFIFO((out / "metrics.parquet").lstat().st_mode)


# -- F: --publish writes only what it owns --------------------------------------------------

def test_publish_refuses_another_runs_directory(finished, reproduced, tmp_path):
    sim = tmp_path / "sim"
    assert simulate(sim).exit_code == 0
    mine = tmp_path / "mine"
    (mine / "figures").mkdir(parents=True)
    (mine / "figures" / "my_plot.png").write_bytes(b"mine")
    (mine / "report.md").write_text("my report")
    for dest, why in ((reproduced, "cells/"), (sim, "swarmwall simulate"), (mine, "no publication wrote"),
                      (finished / "figures", "no publication wrote")):
        before = snapshot(dest)
        with pytest.raises(ExperimentError, match=why):
            publish(finished, dest)
        assert snapshot(dest) == before
    assert cli(["verify", str(reproduced)]).exit_code == 0


def test_reproduce_refuses_a_bad_publish_directory_before_running(tmp_path, reproduced):
    out = tmp_path / "new"
    assert "--publish is empty" in one_error_line(reproduce(out, "--publish", "", "--figures"))
    line = one_error_line(cli(["reproduce", "--out", str(out), "--controllers", "crw", "--cases", "1",
                               "--reps", "1", "--steps", "5", "--sweep-step", "0", *TINY,
                               "--publish", str(reproduced)]))
    assert "cells/" in line
    assert not out.exists()  # nothing was simulated


def test_republishing_replaces_exactly_the_earlier_publication(finished, tmp_path, victim):
    dest = tmp_path / "paper"
    publish(finished, dest)
    # a publication from before the record (docs/results/paper at first): replaced, README kept
    (dest / "published.json").unlink()
    (dest / "README.md").write_text("kept")
    (dest / "figures" / "someone.png").write_bytes(b"kept")
    publish(finished, dest)
    assert (dest / "README.md").read_text() == "kept" and (dest / "figures" / "someone.png").read_bytes() == b"kept"
    assert (dest / "report.md").read_bytes() == (finished / "report.md").read_bytes()
    # a record naming files outside the publication's names never removes them
    rec = json.loads((dest / "published.json").read_text())
    rel = os.path.relpath(victim, dest)
    (dest / "published.json").write_text(json.dumps({"files": [*rec["files"], rel, "README.md"]}))
    publish(finished, dest)
    assert victim.read_text() == "precious\n" and (dest / "README.md").read_text() == "kept"
    # a file at a published name that no publication recorded is the user's: refused
    (dest / "figures" / "someone.png").unlink()
    png = sorted((finished / "figures").glob("*.png"))[0].name
    rec = json.loads((dest / "published.json").read_text())
    (dest / "published.json").write_text(json.dumps({"files": [f for f in rec["files"] if f != f"figures/{png}"]}))
    before = snapshot(dest)
    with pytest.raises(ExperimentError, match=f"figures/{png}, which no publication wrote"):
        publish(finished, dest)
    assert snapshot(dest) == before


def test_publish_never_writes_through_a_linked_figures_directory(finished, tmp_path):
    dest = tmp_path / "paper"
    publish(finished, dest)
    elsewhere = tmp_path / "elsewhere"
    shutil.move(dest / "figures", elsewhere)
    (dest / "figures").symlink_to(elsewhere, target_is_directory=True)
    before = snapshot(elsewhere)
    with pytest.raises(UserError, match="symbolic link"):
        publish(finished, dest)
    assert snapshot(elsewhere) == before


# -- O: simulate leaves no older run's file beside a new run's ---------------------------------

def test_simulate_into_its_older_output_removes_the_old_positions(tmp_path):
    out = tmp_path / "sim"
    assert simulate(out, "--controller", "sm", "--save-positions").exit_code == 0
    assert (out / "positions.npz").exists()
    for extra in ((), ("--force",)):
        res = simulate(out, "--controller", "crw", *extra)
        assert res.exit_code == 0, res.output
        assert not (out / "positions.npz").exists()
        assert json.loads((out / "manifest.json").read_text())["config"]["controller"]["name"] == "crw"
        assert simulate(out, "--controller", "sm", "--save-positions").exit_code == 0


def test_simulate_with_force_keeps_a_users_file_of_the_same_name(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "positions.npz").write_bytes(b"my own data")
    assert simulate(out, "--force").exit_code == 0
    assert (out / "positions.npz").read_bytes() == b"my own data"


# -- H: render frames x size is bounded up front ----------------------------------------------

def test_render_refuses_a_video_that_cannot_fit_with_the_estimate(tmp_path):
    line = one_error_line(cli(["render", "--out", str(tmp_path / "v.mp4"), "--steps", "100000000", "--every", "1",
                               "--size", "4096"]))
    assert "100,000,001 frames of 6144x4096" in line and "GB (estimate)" in line and "free" in line
    line = one_error_line(cli(["render", "--out", str(tmp_path / "v.gif"), "--steps", "100000000", "--every", "1"]))
    assert "100,000,001 frames of 720x480" in line and "in memory" in line
    assert list(tmp_path.iterdir()) == []


def test_a_log_is_never_appended_through_a_link_or_to_a_fifo(tmp_path):
    """``train --seeds`` appends each seed's train.log: a link or FIFO at its name is refused, its
    target untouched (a regular file is appended to)."""
    from swarmwall.errors import UserError
    from swarmwall.io import open_append

    target = tmp_path / "victim.txt"
    target.write_text("mine")
    (tmp_path / "link.log").symlink_to(target)
    os.mkfifo(tmp_path / "fifo.log")
    for name in ("link.log", "fifo.log"):
        with pytest.raises(UserError, match="not a regular file"):
            open_append(tmp_path / name)
    assert target.read_text() == "mine"
    for line in ("a", "b"):
        with open_append(tmp_path / "train.log") as f:
            f.write(line + "\n")
    assert (tmp_path / "train.log").read_text() == "a\nb\n"
