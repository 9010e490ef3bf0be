"""numba's cache directory follows the package's sources (swarmwall/kernel_cache.py): numba keys a
cached kernel by its own file only, so a kernel inlining a changed module must not be loaded."""

from __future__ import annotations

import os
import subprocess
import sys
import time

from swarmwall import kernel_cache


def test_the_fingerprint_changes_with_any_source_file(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    before = kernel_cache.source_fingerprint(tmp_path)
    assert kernel_cache.source_fingerprint(tmp_path) == before
    (tmp_path / "sub" / "b.py").write_text("y = 3\n")
    assert kernel_cache.source_fingerprint(tmp_path) != before
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    assert kernel_cache.source_fingerprint(tmp_path) == before
    (tmp_path / "c.txt").write_text("not a source")
    assert kernel_cache.source_fingerprint(tmp_path) == before


def test_a_user_cache_dir_is_kept_and_an_unwritable_home_is_left_alone(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    kernel_cache.configure()
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "mine")
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    (tmp_path / "file").write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "file"))  # a file: no directory can be made in it
    kernel_cache.configure()
    assert "NUMBA_CACHE_DIR" not in os.environ
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/dir")  # ignored, as the XDG specification says
    monkeypatch.setenv("HOME", "nohome")  # and no absolute home either: numba's default
    kernel_cache.configure()
    assert "NUMBA_CACHE_DIR" not in os.environ and not (tmp_path / "relative").exists()
    assert not (tmp_path / "nohome").exists()
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert kernel_cache.cache_dir().parent == tmp_path / "home" / ".cache" / "swarmwall"


def test_kernels_are_cached_under_the_source_fingerprint(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    code = "import swarmwall, numba\nfrom swarmwall import rng\nrng.key(1, 2, 3, 4, 5, 6)\n" \
           "print(numba.config.CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    expected = tmp_path / "swarmwall" / f"numba-{kernel_cache.source_fingerprint()}"
    assert out.stdout.strip() == str(expected)
    assert list(expected.rglob("rng.key-*.nbi")), "rng.key was compiled, but not cached under the fingerprint"


def test_cache_dirs_of_other_sources_unused_for_a_month_are_deleted(tmp_path, monkeypatch):
    from numba.core import config

    monkeypatch.setattr(config, "CACHE_DIR", config.CACHE_DIR)  # configure() repoints this process's numba
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    root = tmp_path / "swarmwall"
    old, recent, other = root / "numba-0000000000000000", root / "numba-1111111111111111", root / "keep-me"
    for d in (old, recent, other):
        (d / "sub").mkdir(parents=True)
    month = (kernel_cache.KEEP_DAYS + 1) * 86400
    for d in (old, other):
        os.utime(d, (time.time() - month, time.time() - month))
    os.utime(recent, (time.time() - 86400, time.time() - 86400))
    kernel_cache.configure()
    current = kernel_cache.cache_dir()
    assert current.is_dir() and time.time() - current.stat().st_mtime < 60
    assert not old.exists()
    assert recent.exists() and other.exists()  # used yesterday; not a cache directory
