import os

# Tests run headless and must not depend on the developer's display or thread settings.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

# Before any test module imports torch: importing the package applies its thread policy
# (swarmwall.runtime), exactly as for the CLI and library users.
import swarmwall  # noqa: E402, F401
