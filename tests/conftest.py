import os

# Tests run headless and must not depend on the developer's display or thread settings.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

# Before any test module imports torch: importing the package applies its thread policy
# (swarmwall.runtime), exactly as for the CLI and library users.
import pytest  # noqa: E402

import swarmwall  # noqa: E402, F401

# Shared plain helpers (tiny_config, standin_policy, hand_state, ...) are in tests/helpers.py: test
# modules import them, and Ray workers receive them by value.


@pytest.fixture
def no_simulation(monkeypatch):
    """Make any simulation fail: every stepper goes through ``simulation.Session`` (its reset and
    its step) into the Python entry points of the kernels; all of them raise here."""
    import swarmwall.kernel.measure as measure
    import swarmwall.kernel.rollout as kernels
    import swarmwall.kernel.sense as sensing
    import swarmwall.simulation as sim

    def boom(*args, **kwargs):
        raise AssertionError("this must read stored results only, never simulate")

    monkeypatch.setattr(sim.Session, "reset", boom)
    monkeypatch.setattr(sim.Session, "_advance", boom)
    for name in ("sense", "advance", "state_metrics"):
        monkeypatch.setattr(sim, name, boom)
    for module, name in ((kernels, "advance"), (kernels, "step"), (kernels, "run_block"), (sensing, "sense"),
                         (measure, "state_metrics")):
        monkeypatch.setattr(module, name, boom)


def pytest_configure(config):
    """With pytest-xdist, warm numba's cache before the workers start (tests/warm_kernels.py says
    why): its two parts at once, one per process. A part that fails only costs the compile it would
    have saved; the tests that need its kernels compile them and report any error themselves."""
    import subprocess
    import sys
    from pathlib import Path

    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    script = Path(__file__).with_name("warm_kernels.py")
    parts = [subprocess.Popen([sys.executable, str(script), part], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL) for part in ("core", "rest")]
    for proc in parts:
        try:
            proc.wait(timeout=1200)
        except subprocess.TimeoutExpired:  # never hold the suite up: its tests compile what is missing
            proc.kill()
