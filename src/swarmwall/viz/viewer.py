"""The live pygame-ce viewer (``swarmwall view``): watch one replication, poke at it, reset it.

It draws with :class:`swarmwall.viz.scene.Scene` and steps with :class:`~swarmwall.viz.scene.LiveWorld`
(the shared step kernel), so what it shows is exactly what ``simulate`` computes for that seed and
replication 0.

Scripted input (tests, demos, benchmarks) replaces the keyboard: ``Viewer.run(script=...)`` takes,
per frame, a list of inputs, each a key name (``"space"``, ``"."``, ``"right"``, ``"r"``, ``"n"``,
``"+"``, ``"-"``, ``"1"``..``"5"``, ``"c"``, ``"h"``, ``"s"``, ``"p"``, ``"q"``, ``"escape"``), a
``("click", x, y)`` tuple in window pixels, or a ready ``pygame.event.Event``. The text form used by
``swarmwall view --script FILE`` is one line per scripted frame: ``<frame> <input> [<input> ...]``,
inputs as above with clicks written ``click:X,Y``; ``#`` starts a comment.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmwall.config import Config, ConfigError
from swarmwall.controllers import all_controllers, get_controller
from swarmwall.errors import SwarmwallError
from swarmwall.io import atomic_write_bytes
from swarmwall.viz.scene import DrawOptions, LiveWorld, Scene, png_bytes
from swarmwall.world.layouts import LayoutError, all_layouts

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # no banner on stdout

SPEEDS = (1, 2, 4, 8, 16, 32, 64)  # steps per frame

HELP = ("space pause | . step | r reset | n new seed | +/- speed | 1-5 case | l next layout | c controller | "
        "h hulls | s sensing | p screenshot | q quit")


class PolicyUnavailable(SwarmwallError, RuntimeError):
    """The RL controller was asked for but its policy cannot be loaded."""


def load_world(cfg: Config) -> LiveWorld:
    """A :class:`LiveWorld`, turning any failure to load the RL policy (missing extra, no shipped
    checkpoint, damaged file) into :class:`PolicyUnavailable`."""
    policy = None
    if get_controller(cfg.controller.name).needs_policy:
        try:
            policy = resolve_policy(cfg)
        except ImportError as err:
            raise PolicyUnavailable(f"the RL policy is not available ({err}); use --controller sm or crw") from None
        except Exception as err:  # noqa: BLE001 - whatever the loader raises, the viewer keeps running
            raise PolicyUnavailable(f"cannot load the RL policy: {err}") from None
    return LiveWorld(cfg, policy=policy)


def resolve_policy(cfg: Config):
    """The policy of ``cfg.controller.policy`` (None: the shipped one); torch is imported here."""
    from swarmwall.rl.policy import policy_for

    return policy_for(cfg)


@dataclass
class ViewStats:
    frames: int
    steps: int
    seconds: float
    screenshots: list[Path]

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0


def parse_script(text: str) -> dict[int, list]:
    """``<frame> <input> ...`` lines -> {frame: [inputs]} (see the module docstring)."""
    out: dict[int, list] = {}
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        try:
            frame = int(parts[0])
        except ValueError:
            raise ValueError(f"script line {n}: expected '<frame> <input> ...', got {raw.strip()!r}") from None
        if frame < 0:
            raise ValueError(f"script line {n}: frame must be >= 0")
        items: list = []
        for tok in parts[1:]:
            if tok.startswith("click:"):
                try:
                    x, y = (int(v) for v in tok[6:].split(","))
                except ValueError:
                    raise ValueError(f"script line {n}: bad click {tok!r} (want click:X,Y)") from None
                items.append(("click", x, y))
            else:
                _key_event(tok)  # validate now, not mid-run
                items.append(tok)
        out.setdefault(frame, []).extend(items)
    return out


_NAMED = {"space": " ", "period": ".", "plus": "+", "minus": "-", "equals": "="}


def _key_event(name: str):
    import pygame

    if name in ("escape", "esc"):
        return pygame.event.Event(pygame.KEYDOWN, key=pygame.K_ESCAPE, unicode="", mod=0)
    if name == "right":
        return pygame.event.Event(pygame.KEYDOWN, key=pygame.K_RIGHT, unicode="", mod=0)
    ch = _NAMED.get(name, name)
    if len(ch) != 1:
        raise ValueError(f"unknown key {name!r} in script")
    return pygame.event.Event(pygame.KEYDOWN, key=ord(ch.lower()), unicode=ch, mod=0)


def _to_event(item):
    import pygame

    if isinstance(item, pygame.event.EventType):
        return item
    if isinstance(item, tuple) and item and item[0] == "click":
        return pygame.event.Event(pygame.MOUSEBUTTONDOWN, pos=(int(item[1]), int(item[2])), button=1)
    return _key_event(str(item))


class Viewer:
    """The interactive window. ``run()`` until quit; ``handle``/``tick`` expose single frames."""

    def __init__(self, cfg: Config, size: int = 600, panel: int = 260, max_fps: int = 60,
                 shots_dir: Path | str = ".", title: str = "swarmwall"):
        import pygame

        pygame.display.init()
        pygame.font.init()
        self.cfg = cfg
        self.world = load_world(cfg)
        self.scene = Scene(cfg, size, panel)
        self.screen = pygame.display.set_mode(self.scene.size_px)
        pygame.display.set_caption(f"{title}  -  {HELP}")
        self.clock = pygame.time.Clock()
        self.max_fps = max(0, int(max_fps))
        self.shots_dir = Path(shots_dir)
        self.screenshots: list[Path] = []
        self.paused = False
        self.speed = 0  # index into SPEEDS
        self.pending_steps = 0
        self.opts = DrawOptions()
        self.running = True
        self.steps_taken = 0
        self._shot_pending = False
        self._fps = 0.0
        self._last = time.perf_counter()

    # --- state changes --------------------------------------------------------------------------
    def _reconfigure(self, **sets: object) -> None:
        """Switch to a config with ``section.key`` values changed; keeps the old world on failure."""
        cfg = self.cfg.replace(**sets)
        try:
            world = load_world(cfg)
        except PolicyUnavailable as err:
            self.opts.message = str(err)
            raise
        self.cfg, self.world = cfg, world
        if cfg.n_robots != self.scene.cfg.n_robots or cfg.world != self.scene.cfg.world:
            self.scene = Scene(cfg, self.scene.size, self.scene.panel)
        else:
            self.scene.cfg = cfg
        self.opts.selected = None
        self.opts.message = ""

    def reset(self, new_seed: bool = False) -> None:
        if new_seed:
            self._reconfigure(**{"run.seed": self.cfg.run.seed + 1})
        else:
            self.world.reset()

    def set_case(self, case: int) -> None:
        if not any(lay.number == case for lay in all_layouts().values()):
            self.opts.message = f"no layout {case}"
            return
        self._reconfigure(**{"run.case": case})

    def next_layout(self) -> None:
        """The layout with the next number, the installed plug-in ones included (after the last: the first)."""
        numbers = sorted(lay.number for lay in all_layouts().values())
        later = [n for n in numbers if n > self.cfg.run.case]
        self.set_case(later[0] if later else numbers[0])

    def cycle_controller(self) -> None:
        names = list(all_controllers())
        start = names.index(self.cfg.controller.name) if self.cfg.controller.name in names else -1
        errors = []
        for k in range(1, len(names)):
            name = names[(start + k) % len(names)]
            try:
                self._reconfigure(**{"controller.name": name})
                if errors:
                    self.opts.message = "skipped " + errors[0]
                return
            except PolicyUnavailable as err:
                errors.append(f"{name}: {err}")
        self.opts.message = errors[0] if errors else ""

    def screenshot(self) -> Path:
        self.shots_dir.mkdir(parents=True, exist_ok=True)
        c = self.cfg
        path = self.shots_dir / (f"swarmwall-{c.controller.name}-case{c.run.case}-seed{c.run.seed}"
                                 f"-step{self.world.step_index:06d}.png")
        atomic_write_bytes(path, png_bytes(self.screen))
        self.screenshots.append(path)
        self.opts.message = f"saved {path.name}"
        return path

    # --- input ----------------------------------------------------------------------------------
    def handle(self, event) -> None:
        import pygame

        if event.type == pygame.QUIT:
            self.running = False
        elif event.type == pygame.MOUSEBUTTONDOWN and getattr(event, "button", 1) == 1:
            x, y = event.pos
            if self.scene.arena_rect.collidepoint(x, y):
                self.opts.selected = self.scene.pick((x, y), self.world.state.pos[0])
        elif event.type == pygame.KEYDOWN:
            ch = getattr(event, "unicode", "") or ""
            key = event.key
            if key in (pygame.K_ESCAPE, pygame.K_q):
                self.running = False
            elif key == pygame.K_SPACE:
                self.paused = not self.paused
            elif key in (pygame.K_PERIOD, pygame.K_RIGHT) or ch == ".":
                self.paused = True
                self.pending_steps += 1
            elif key == pygame.K_r:
                self.reset(new_seed=False)
            elif key == pygame.K_n:
                self.reset(new_seed=True)
            elif ch in ("+", "=") or key in (pygame.K_PLUS, pygame.K_EQUALS, pygame.K_KP_PLUS):
                self.speed = min(self.speed + 1, len(SPEEDS) - 1)
            elif ch == "-" or key in (pygame.K_MINUS, pygame.K_KP_MINUS):
                self.speed = max(self.speed - 1, 0)
            elif ch and ch in "12345":
                self.set_case(int(ch))
            elif key == pygame.K_l:
                self.next_layout()
            elif key == pygame.K_c:
                self.cycle_controller()
            elif key == pygame.K_h:
                self.opts.hulls = not self.opts.hulls
            elif key == pygame.K_s:
                self.opts.sensing = not self.opts.sensing
            elif key == pygame.K_p:
                self._shot_pending = True  # taken after this frame is drawn, so it shows this frame's toggles

    def _info(self) -> list[tuple[str, str]]:
        c = self.cfg
        state = "paused" if self.paused else f"x{SPEEDS[self.speed]} steps/frame"
        return [("controller", c.controller.name), ("case", str(c.run.case)),
                ("timer", f"{c.controller.timer_s:g} s"), ("seed", str(c.run.seed)),
                ("run", state), ("FPS", f"{self._fps:.0f}")]

    def tick(self, events: Sequence = ()) -> None:
        """One frame: apply ``events``, step (unless paused), draw, flip, wait for the frame cap."""
        import pygame

        for ev in list(pygame.event.get()) + [_to_event(e) for e in events]:
            try:
                self.handle(ev)
            except (ConfigError, LayoutError, PolicyUnavailable) as err:  # e.g. a layout that cannot fit
                self.opts.message = str(err)  # the old world keeps running
            if not self.running:
                return
        n = self.pending_steps if self.paused else SPEEDS[self.speed]
        self.pending_steps = 0
        if n:
            self.world.advance(n)
            self.steps_taken += n
        self.opts.info = self._info()
        w = self.world
        self.scene.draw(self.screen, w.state, w.readings, w.metrics, self.opts, w.history)
        if self._shot_pending:
            self._shot_pending = False
            self.screenshot()
        pygame.display.flip()
        if self.max_fps:
            self.clock.tick(self.max_fps)
        now = time.perf_counter()
        dt = now - self._last
        self._last = now
        if dt > 0:  # smoothed over ~20 frames
            self._fps = 1.0 / dt if self._fps == 0 else 0.95 * self._fps + 0.05 / dt

    def run(self, frames: int = 0, script: Mapping[int, Sequence] | Sequence[Sequence] | None = None) -> ViewStats:
        """Run until quit, or for ``frames`` frames if > 0; ``script`` gives inputs per frame."""
        if script is None:
            plan: Mapping[int, Sequence] = {}
        elif isinstance(script, Mapping):
            plan = script
        else:
            plan = dict(enumerate(script))
        t0 = time.perf_counter()
        f = 0
        while self.running and (frames <= 0 or f < frames):
            self.tick(plan.get(f, ()))
            f += 1
        return ViewStats(f, self.steps_taken, time.perf_counter() - t0, list(self.screenshots))

    def frame_array(self) -> np.ndarray:
        """(H, W, 3) uint8 copy of the current window contents."""
        from swarmwall.viz.scene import surface_to_array

        return surface_to_array(self.screen)

    def close(self) -> None:
        import pygame

        pygame.display.quit()
