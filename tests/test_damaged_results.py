"""A results directory with any one file damaged is refused by the readers (one line naming the
file and the repair) and repaired by rerunning ``reproduce`` with the same arguments, ending with
Parquet content identical to an undamaged run. Cleaning never reaches what the runner did not
write."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from swarmwall.cli import build_app

CELL_SM = "grid-sm-case3-t3-a8-b8"
CELL_CRW = "grid-crw-case3-t3-a8-b8"


def args(out: Path, *extra: str) -> list[str]:
    return ["reproduce", "--out", str(out), "--controllers", "sm,crw", "--cases", "3", "--timers", "3",
            "--reps", "4", "--steps", "30", "--chunk-reps", "2", "--sweep-step", "0", "--no-figures",
            "--set", "world.robots_a=8", "--set", "world.robots_b=8", *extra]


def cli(argv: list[str]):
    return CliRunner().invoke(build_app(), argv)


def tables(out: Path) -> dict[str, object]:
    return {str(p.relative_to(out)): pq.read_table(p) for p in sorted((out / "cells").rglob("*.parquet"))}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    ref = tmp_path_factory.mktemp("ref") / "out"
    res = cli(args(ref))
    assert res.exit_code == 0, res.output
    return ref


@pytest.fixture
def copy(reference, tmp_path) -> Path:
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    return out


def _truncate(p: Path) -> None:
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _flip(p: Path) -> None:
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x01
    p.write_bytes(bytes(data))


def _foreign(p: Path) -> None:
    other = Path(str(p).replace(CELL_SM, CELL_CRW))
    shutil.copy(other, p)
    shutil.copy(other.with_suffix(".json"), p.with_suffix(".json"))


DAMAGE = {
    "parquet truncated": (f"cells/{CELL_SM}/r00002-00004.parquet", _truncate),
    "parquet empty": (f"cells/{CELL_SM}/r00002-00004.parquet", lambda p: p.write_bytes(b"")),
    "parquet random bytes": (f"cells/{CELL_SM}/r00002-00004.parquet", lambda p: p.write_bytes(bytes(range(256)) * 9)),
    "parquet one flipped byte": (f"cells/{CELL_SM}/r00002-00004.parquet", _flip),
    "parquet of another cell": (f"cells/{CELL_SM}/r00002-00004.parquet",
                                lambda p: shutil.copy(Path(str(p).replace(CELL_SM, CELL_CRW)), p)),
    "chunk of another cell (parquet + meta)": (f"cells/{CELL_SM}/r00002-00004.parquet", _foreign),
    "meta of the wrong type": (f"cells/{CELL_SM}/r00002-00004.json", lambda p: p.write_text("[1, 2]")),
    "meta not JSON": (f"cells/{CELL_SM}/r00002-00004.json", lambda p: p.write_text("{oops")),
    "manifest []": ("manifest.json", lambda p: p.write_text("[]")),
    "manifest {}": ("manifest.json", lambda p: p.write_text("{}")),
    "manifest not JSON": ("manifest.json", lambda p: p.write_bytes(b"\xff\x00garbage")),
    "snapshot truncated": (f"cells/{CELL_SM}/snapshot.npz", _truncate),
    "snapshot garbage": (f"cells/{CELL_SM}/snapshot.npz", lambda p: p.write_bytes(b"PK\x03\x04 not a zip")),
    "snapshot one flipped byte": (f"cells/{CELL_SM}/snapshot.npz", _flip),
    "a chunk file that is no chunk of the plan": (f"cells/{CELL_SM}/r00004-00006.parquet",
                                                   lambda p: shutil.copy(p.with_name("r00000-00002.parquet"), p)),
}


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_one_damaged_file_is_refused_then_repaired_by_the_same_command(reference, copy, kind):
    rel, damage = DAMAGE[kind]
    damage(copy / rel)
    # the readers refuse, with one line naming the file (or the manifest) and the repair
    for argv in (["verify", str(copy)], ["figures", str(copy), "--format", "png"]):
        res = cli(argv)
        assert res.exit_code != 0, (argv, res.output)
        assert "Traceback" not in res.output
    res = cli(["figures", str(copy), "--format", "png"])
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output
    assert Path(rel).stem in res.output and "swarmwall reproduce" in res.output, res.output
    # the same command repairs it, saying what it redid (a damaged manifest is only rebuilt)
    res = cli(args(copy))
    assert res.exit_code == 0, res.output
    if rel != "manifest.json" and "r00004" not in rel:
        redone = "r00000-00002 of" if "snapshot" in rel else "r00002-00004 of"
        assert "failed verification" in res.output and redone in res.output and Path(rel).stem in res.output
    ta, tb = tables(reference), tables(copy)
    assert ta.keys() == tb.keys()
    assert all(ta[k].equals(tb[k]) for k in ta), kind
    assert cli(["verify", str(copy)]).exit_code == 0


def test_metas_without_checksums_are_unverifiable_and_recomputed_never_sealed(reference, copy):
    """A directory written before checksums existed cannot prove its bytes: a flipped byte in it
    would otherwise be read (and sealed with its checksum by a rerun)."""
    metas = sorted((copy / "cells").rglob("r*.json"))
    for m in metas:
        d = json.loads(m.read_text())
        d.pop("files")
        m.write_text(json.dumps(d))
    _flip(copy / f"cells/{CELL_SM}/r00002-00004.parquet")
    res = cli(["verify", str(copy)])
    assert res.exit_code == 1 and "written before checksums" in res.output, res.output
    res = cli(["figures", str(copy), "--format", "png"])
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output
    res = cli(args(copy))
    assert res.exit_code == 0 and "written before checksums" in res.output, res.output
    assert all("files" in json.loads(m.read_text()) for m in metas)
    ta, tb = tables(reference), tables(copy)
    assert ta.keys() == tb.keys() and all(ta[k].equals(tb[k]) for k in ta)
    assert cli(["verify", str(copy)]).exit_code == 0


def test_cleaning_never_reaches_what_the_runner_did_not_write(reference, copy, tmp_path):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    for name in (".bashrc", "notes.txt", "r00000-00002.parquet", "r00000-00002.json", "snapshot.npz"):
        (outside / name).write_text("keep me")
    (copy / "cells" / "linked-cell").symlink_to(outside, target_is_directory=True)
    (copy / "cells" / CELL_SM / ".my-notes").write_text("keep me")
    (copy / "cells" / CELL_SM / "README").write_text("keep me")
    (copy / "cells" / "not-in-plan").mkdir()
    (copy / "cells" / "not-in-plan" / "mine.txt").write_text("keep me")
    for extra in ((), ("--force",)):
        res = cli(args(copy, *extra))
        assert res.exit_code == 0, res.output
        assert sorted(p.name for p in outside.iterdir()) == sorted(
            [".bashrc", "notes.txt", "r00000-00002.parquet", "r00000-00002.json", "snapshot.npz"])
        assert all(p.read_text() == "keep me" for p in outside.iterdir())
        assert (copy / "cells" / CELL_SM / ".my-notes").exists() and (copy / "cells" / CELL_SM / "README").exists()
        assert (copy / "cells" / "not-in-plan" / "mine.txt").exists()
    # a chunk file replaced by a link is redone as a file; the link's target is untouched
    target = outside / "r00000-00002.parquet"
    chunk = copy / "cells" / CELL_SM / "r00000-00002.parquet"
    chunk.unlink()
    chunk.symlink_to(target)
    res = cli(args(copy))
    assert res.exit_code == 0, res.output
    assert not chunk.is_symlink() and target.read_text() == "keep me"
    ta, tb = tables(reference), tables(copy)
    assert all(ta[k].equals(tb[k]) for k in ta)


@pytest.mark.parametrize("kind", ["parquet one flipped byte", "meta of the wrong type", "manifest []",
                                  "snapshot garbage"])
def test_force_also_repairs(reference, copy, kind):
    rel, damage = DAMAGE[kind]
    damage(copy / rel)
    res = cli(args(copy, "--force"))
    assert res.exit_code == 0, res.output
    ta, tb = tables(reference), tables(copy)
    assert ta.keys() == tb.keys() and all(ta[k].equals(tb[k]) for k in ta)
    assert cli(["verify", str(copy)]).exit_code == 0
