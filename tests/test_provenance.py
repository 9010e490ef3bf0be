"""Results are bound to the plan that made them: a chunk made under another seed or config, a
manifest edited to claim another setup, a config change hidden behind fields that dumps leave out
at their default, and records of the right outer type with wrong inner types are each refused in
one line (``verify``, ``figures``) and repaired or refused by a rerun, never read as this plan's."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from test_damaged_results import CELL_SM, args, cli, tables

CHUNK = f"cells/{CELL_SM}/r00002-00004"


def run(out: Path, *extra: str) -> Path:
    res = cli(args(out, *extra))
    assert res.exit_code == 0, res.output
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    return run(tmp_path_factory.mktemp("ref") / "out")


@pytest.fixture
def copy(reference, tmp_path) -> Path:
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    return out


def refused_by_readers(out: Path, *words: str, figures: bool = True) -> None:
    """``verify`` lists the damage and exits 1; ``figures`` says it in one line and exits 2 (both
    read through ``integrity.damaged_files``)."""
    res = cli(["verify", str(out)])
    assert res.exit_code == 1, res.output
    assert "Traceback" not in res.output
    for w in words:
        assert w in res.output, (w, res.output)
    if figures:
        res = cli(["figures", str(out), "--format", "png"])
        assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output


def repaired(reference: Path, out: Path) -> None:
    res = cli(args(out))
    assert res.exit_code == 0, res.output
    ta, tb = tables(reference), tables(out)
    assert ta.keys() == tb.keys() and all(ta[k].equals(tb[k]) for k in ta)
    assert cli(["verify", str(out)]).exit_code == 0


@pytest.mark.parametrize("other, differs", [(("--seed", "1"), "run.seed"),
                                            (("--set", "sensing.sigma_d=0.1"), "sensing.sigma_d")])
def test_a_chunk_made_by_another_seed_or_config_is_refused_and_redone(reference, copy, tmp_path, other, differs):
    foreign = run(tmp_path / "foreign", *other)
    for suffix in (".parquet", ".json"):
        shutil.copy(foreign / (CHUNK + suffix), copy / (CHUNK + suffix))
    refused_by_readers(copy, "made by another configuration", differs)
    res = cli(args(copy))
    assert res.exit_code == 0 and "failed verification" in res.output and differs in res.output, res.output
    ta, tb = tables(reference), tables(copy)
    assert all(ta[k].equals(tb[k]) for k in ta)
    assert cli(["verify", str(copy)]).exit_code == 0


def _edit(out: Path, change) -> None:
    p = out / "manifest.json"
    m = json.loads(p.read_text())
    change(m)
    p.write_text(json.dumps(m))


EDITS = {
    "config sigma_d 0.5": lambda m: m["config"]["sensing"].__setitem__("sigma_d", 0.5),
    "seed 7": lambda m: m.__setitem__("seed", 7),
    "config seed 7": lambda m: m["config"]["run"].__setitem__("seed", 7),
    "50 steps": lambda m: [c.__setitem__("steps", 50) for c in m["plan"]["cells"]],
    "policy fingerprint": lambda m: m.__setitem__("policy", {"fingerprint": "0123456789abcdef"}),
}


@pytest.mark.parametrize("kind", list(EDITS))
def test_an_edited_manifest_is_refused_then_rebuilt_from_the_chunks(reference, copy, kind):
    _edit(copy, EDITS[kind])
    refused_by_readers(copy, "manifest.json")
    repaired(reference, copy)
    assert json.loads((copy / "manifest.json").read_text())["seed"] == 0


def test_a_cell_whose_chunk_list_was_emptied_is_still_checked(reference, copy):
    _edit(copy, lambda m: m["cells"][CELL_SM].__setitem__("chunks", {}))
    refused_by_readers(copy, "does not list its stored chunk", figures=False)
    # the stored chunks are checked all the same: a damaged one behind the emptied list is caught
    (copy / (CHUNK + ".parquet")).write_bytes(b"garbage")
    refused_by_readers(copy, "r00002-00004.parquet")
    repaired(reference, copy)


@pytest.mark.parametrize("setting", ["controller.nestmate_reset=false", "sensing.line_of_sight=true",
                                     "world.obstacles=[[[4.0, 4.0], [6.0, 4.0], [5.0, 6.0]]]"])
def test_a_setting_left_out_of_dumps_at_its_default_is_not_hidden_by_a_rerun(reference, tmp_path, setting):
    """A run with a field that dumps leave out at its default, then the same command without it: the
    rerun must not keep the first run's rows under a manifest that claims the default."""
    out = run(tmp_path / "out", "--set", setting)
    res = cli(args(out))
    key = setting.split("=")[0]
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output
    assert "different configuration" in res.output and key in res.output, res.output
    res = cli(args(out, "--force"))
    assert res.exit_code == 0, res.output
    ta, tb = tables(reference), tables(out)
    assert all(ta[k].equals(tb[k]) for k in ta)


WRONG_INNER = {
    "meta identity a string": (CHUNK + ".json", lambda d: d.__setitem__("identity", "x")),
    "meta identity a list": (CHUNK + ".json", lambda d: d.__setitem__("identity", [1])),
    "meta files a string": (CHUNK + ".json", lambda d: d.__setitem__("files", "x")),
    "meta reps huge": (CHUNK + ".json", lambda d: d.__setitem__("reps", [2, 1e12])),
    "manifest cell a string": ("manifest.json", lambda d: d["cells"].__setitem__(CELL_SM, "x")),
    "manifest cells a list": ("manifest.json", lambda d: d.__setitem__("cells", [1])),
    "manifest plan reps 1e12": ("manifest.json", lambda d: d["plan"]["cells"][0].__setitem__("reps", 1e12)),
    "manifest chunk_reps 0": ("manifest.json", lambda d: d["plan"].__setitem__("chunk_reps", 0)),
    "manifest runs of strings": ("manifest.json", lambda d: d.__setitem__("runs", ["x"])),
}


@pytest.mark.parametrize("kind", list(WRONG_INNER))
def test_json_of_the_right_outer_type_with_wrong_inner_types_is_one_line(reference, copy, kind):
    rel, change = WRONG_INNER[kind]
    p = copy / rel
    d = json.loads(p.read_text())
    change(d)
    p.write_text(json.dumps(d))
    refused_by_readers(copy, Path(rel).name, figures=kind.startswith("manifest cell"))
    repaired(reference, copy)
