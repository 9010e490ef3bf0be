"""The one pygame drawing routine of a live world, shared by the viewer, the video renderer and the
environments' ``render()``; and :class:`LiveWorld`, the one-replication ``Session`` that the viewer
and the video draw.

Nothing here simulates on its own: :class:`LiveWorld` steps a ``simulation.Session``, as
``simulation.run`` does, so replication ``rep`` under seed ``s`` is the same trajectory whether it
is watched, filmed or simulated in a batch.

Picture: a square arena of ``size`` pixels on the left (world y points up), a text panel of
``panel`` pixels on the right. Robots are discs in their swarm colour (A orange, B dark grey; C
blue, D green with more swarms) with a grey heading tick pointing out of the disc and a coloured
centre dot for their controller state (no dot for the plain moving / random-walk state); obstacles
are light grey polygons. Robot discs are drawn a pixel or so smaller than their true radius so that
touching robots stay separate blobs of pixels (tests count robots that way); nothing else in the
arena is drawn in an exact swarm colour. With the forage task the arena also shows each swarm's nest
(filled disc) and food site (ring) in its hull-edge colour, and a fading trace of the robots' last
:data:`TRAIL_LEN` drawn positions (docs/tasks.md).
"""

from __future__ import annotations

import io
import os
import textwrap
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from swarmwall.config import Config
from swarmwall.controllers import get_controller
from swarmwall.metrics.hull import clip_convex
from swarmwall.simulation import Policy, Session
from swarmwall.viz.draw import COLOURS, hull_polygon
from swarmwall.world.layouts import PAPER_ARENA, obstacle_polygons
from swarmwall.world.params import task_sites
from swarmwall.world.state import SWARM_LETTERS, Readings, WorldState

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # no banner on stdout


def _rgb(hex_colour: str) -> tuple[int, int, int]:
    h = hex_colour.lstrip("#")
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)


SWARM_RGB = tuple(_rgb(c) for c in COLOURS)  # exact body colours: A orange #f28e2b, B #222222, C, D
BACKGROUND = (252, 252, 250)
PANEL_BG = (238, 238, 236)
ARENA_EDGE = (90, 90, 90)
TEXT = (30, 30, 30)
MUTED = (110, 110, 110)
TICK = (120, 120, 120)
# darker orange / mid grey / darker blue / darker green: never an exact body colour
HULL_EDGE = ((201, 110, 20), (120, 120, 120), (30, 80, 140), (40, 110, 50))
HULL_FILL = ((242, 142, 43, 38), (34, 34, 34, 26), (47, 109, 181, 34), (58, 158, 69, 34))
MIX_FILL = (176, 122, 161, 120)  # the intersection of two hulls (every pair of swarms), purple
RANGE_RING = (78, 121, 167, 40)
SELECT = (0, 150, 136)
LINK_SAME = (89, 161, 79)
LINK_OTHER = (225, 87, 89)
OBSTACLE = (168, 168, 168)

HISTORY = ("coverage_a", "coverage_b", "mixing")  # the metrics of the panel's sparkline
TRAIL_LEN = 60  # drawn frames of the task's fading trace


class LiveWorld:
    """One replication of ``cfg`` stepped by a :class:`~swarmwall.simulation.Session`, for drawing.

    ``readings`` are always those of the current ``state``; they are what the robots decide from at
    the next step (sensing is keyed by (seed, rep, step), so showing them changes nothing).
    ``metrics`` maps each name of ``metric_names`` to its value in the current state;
    ``history`` keeps :data:`HISTORY` of the last ``history_len`` steps.
    """

    def __init__(self, cfg: Config, rep: int = 0, policy: Policy | None = None, history_len: int = 1000):
        self.cfg = cfg
        self.rep = int(rep)
        self.session = Session(cfg, np.array([self.rep], np.int64), policy)
        self.policy = self.session.policy
        self.metric_names = list(self.session.names)  # as in ``simulation.run``
        self._hist = np.zeros((history_len, len(HISTORY)))
        self._n_hist = 0
        self._record()

    @property
    def state(self) -> WorldState:
        return self.session.state

    @property
    def readings(self) -> Readings:
        return self.session.readings

    @property
    def metrics(self) -> dict[str, float]:
        return {name: float(v[0]) for name, v in self.session.metrics.items()}

    def reset(self) -> None:
        self.session.reset()
        self._n_hist = 0
        self._record()

    def _record(self) -> None:
        cap = len(self._hist)
        if self._n_hist == cap:
            self._hist[:-1] = self._hist[1:]
            self._n_hist -= 1
        m = self.session.metrics
        self._hist[self._n_hist] = [m[name][0] for name in HISTORY]
        self._n_hist += 1

    @property
    def history(self) -> np.ndarray:
        """(T, 3) :data:`HISTORY` (coverage A, coverage B, mixing) of the most recent steps, oldest first."""
        return self._hist[: self._n_hist]

    @property
    def step_index(self) -> int:
        return self.state.step

    def advance(self, n: int = 1) -> None:
        """Take ``n`` steps."""
        for _ in range(n):
            self.session.step()
            self._record()


@dataclass
class DrawOptions:
    hulls: bool = True
    sensing: bool = False
    selected: int | None = None
    info: list[tuple[str, str]] = field(default_factory=list)  # extra panel lines (label, value)
    message: str = ""  # a one-line notice at the bottom of the panel (errors, "paused", ...)


def agent_name(i: int, swarm: np.ndarray) -> str:
    """PettingZoo-style name of robot ``i``: a_k for the k-th robot of A, b_k for B, c_k, d_k."""
    s = int(swarm[i])
    return f"{SWARM_LETTERS[s]}_{i - int((swarm < s).sum())}"


class Scene:
    """Draws a world on a pygame surface of :attr:`size_px` = (size + panel, size) pixels."""

    def __init__(self, cfg: Config, size: int = 480, panel: int = 240):
        import pygame

        if not pygame.font.get_init():
            pygame.font.init()
        self.cfg = cfg
        self.size = int(size)
        self.panel = int(panel)
        self.margin = max(4, self.size // 60)
        self.arena_px = self.size - 2 * self.margin
        self.scale = self.arena_px / cfg.world.arena  # pixels per metre
        self.arena_rect = pygame.Rect(self.margin, self.margin, self.arena_px, self.arena_px)
        # Two bodies at the minimum centre distance 2r, their centres rounded to whole pixels (up to
        # sqrt(2)/2 each), keep a background pixel between them if body < r * scale - 1.21.
        self.body_px = max(2, int(np.floor(cfg.world.radius * self.scale - 1.25)))
        self.overlay = pygame.Surface((self.arena_px, self.arena_px), pygame.SRCALPHA)
        fs = max(11, self.size // 32)
        self.font = pygame.font.Font(None, fs + 4)
        self.small = pygame.font.Font(None, fs)
        self._text_cache: dict[tuple, object] = {}
        self._scratch = (np.empty((2 * cfg.n_robots + 8, 2)), np.empty((2 * cfg.n_robots + 8, 2)))
        self.sites = task_sites(cfg) if cfg.task.kind != "crw" else None  # (nests, foods) (S, 2), m
        self._trail: list[np.ndarray] = []  # pixel positions (N, 2) of the last drawn frames, oldest first

    @property
    def size_px(self) -> tuple[int, int]:
        return self.size + self.panel, self.size

    def new_surface(self):
        import pygame

        return pygame.Surface(self.size_px)

    # --- coordinates ----------------------------------------------------------------------------
    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """World metres (..., 2) -> pixel coordinates (..., 2) relative to the arena overlay."""
        xy = np.asarray(xy, float)
        out = np.empty(xy.shape)
        out[..., 0] = xy[..., 0] * self.scale
        out[..., 1] = (self.cfg.world.arena - xy[..., 1]) * self.scale
        return out

    def to_world(self, px: tuple[int, int]) -> np.ndarray:
        """Window pixel (x, y) -> world metres (2,)."""
        x = (px[0] - self.margin) / self.scale
        y = self.cfg.world.arena - (px[1] - self.margin) / self.scale
        return np.array([x, y])

    def pick(self, px: tuple[int, int], pos: np.ndarray) -> int | None:
        """The robot under window pixel ``px`` (within its body plus a few pixels), or None."""
        w = self.to_world(px)
        d = np.hypot(pos[:, 0] - w[0], pos[:, 1] - w[1])
        i = int(np.argmin(d))
        return i if d[i] * self.scale <= self.body_px + 4 else None

    # --- drawing --------------------------------------------------------------------------------
    def _text(self, s: str, font, colour=TEXT):
        key = (s, id(font), colour)
        surf = self._text_cache.get(key)
        if surf is None:
            if len(self._text_cache) > 512:  # values change every frame; keep the cache bounded
                self._text_cache.clear()
            surf = font.render(s, True, colour)
            self._text_cache[key] = surf
        return surf

    def _hulls(self, pos: np.ndarray, swarm: np.ndarray):
        """(hull of each swarm, the intersections of the hulls of every pair of swarms)."""
        polys = [hull_polygon(pos[swarm == s]) for s in range(self.cfg.n_swarms)]
        inters = []
        out, tmp = self._scratch
        for s in range(len(polys)):
            for t in range(s + 1, len(polys)):
                if len(polys[s]) and len(polys[t]):
                    m = clip_convex(polys[s], len(polys[s]), polys[t], len(polys[t]), out, tmp)
                    if m >= 3:
                        inters.append(out[:m].copy())
        return polys, inters

    def draw(self, surface, state: WorldState, readings: Readings | None, metrics: Mapping[str, float],
             opts: DrawOptions, history: np.ndarray | None = None, b: int = 0) -> None:
        """Draw row ``b`` of ``state`` onto ``surface`` (at least :attr:`size_px`).

        Args:
            readings: the readings of ``state`` (needed to show a selected robot's neighbours).
            metrics: name -> value in ``state`` (fractions); the panel shows "coverage_a",
                "coverage_b" and "mixing".
            history: (T, 3) :data:`HISTORY` over recent steps, for the panel's sparkline.
        """
        import pygame

        cfg = self.cfg
        pos = state.pos[b]
        heading = state.heading[b]
        ctrl = state.ctrl[b]
        swarm = state.swarm
        surface.fill(BACKGROUND)
        # from the current config: the viewer swaps the config when the case changes
        for poly in obstacle_polygons(cfg.run.case, cfg.world.arena, cfg.world.obstacles):
            pygame.draw.polygon(surface, OBSTACLE, (self.to_px(np.asarray(poly)) + self.arena_rect.topleft).tolist())
        ov = self.overlay
        ov.fill((0, 0, 0, 0))
        ppos = self.to_px(pos)
        if opts.hulls:
            polys, inters = self._hulls(pos, swarm)
            for s in range(len(polys)):
                if len(polys[s]):
                    pygame.draw.polygon(ov, HULL_FILL[s], self.to_px(polys[s]).tolist())
            for inter in inters:
                pygame.draw.polygon(ov, MIX_FILL, self.to_px(inter).tolist())
        if self.sites is not None:
            self._draw_task(ov, ppos, swarm)
        if opts.sensing:
            rr = max(1, int(round(cfg.sensing.uwb_range * self.scale)))
            for x, y in ppos:
                pygame.draw.circle(ov, RANGE_RING, (x, y), rr, 1)
        surface.blit(ov, self.arena_rect.topleft)
        ox, oy = self.arena_rect.topleft
        if opts.hulls:
            for s in range(len(polys)):
                if len(polys[s]):
                    pts = (self.to_px(polys[s]) + (ox, oy)).tolist()
                    pygame.draw.polygon(surface, HULL_EDGE[s], pts, 1)
        pygame.draw.rect(surface, ARENA_EDGE, self.arena_rect.inflate(2, 2), 1)

        sel = opts.selected if opts.selected is not None and 0 <= opts.selected < len(pos) else None
        if sel is not None and readings is not None:
            self._draw_selection(surface, sel, ppos + (ox, oy), readings, b)

        marks = get_controller(cfg.controller.name).marks  # centre-dot colour per state code
        r = self.body_px
        tip = 2 * r + 2
        width = 2 if r >= 3 else 1
        cx = ppos[:, 0] + ox
        cy = ppos[:, 1] + oy
        tx = cx + tip * np.cos(heading)
        ty = cy - tip * np.sin(heading)
        for i in range(len(pos)):  # ticks first: a body drawn later is never cut by a neighbour's tick
            pygame.draw.line(surface, TICK, (cx[i], cy[i]), (tx[i], ty[i]), width)
        for i in range(len(pos)):
            c = (cx[i], cy[i])
            pygame.draw.circle(surface, SWARM_RGB[swarm[i]], c, r)
            mark = marks[ctrl[i]] if ctrl[i] < len(marks) else None
            if mark is not None and r >= 3:
                pygame.draw.circle(surface, mark, c, max(1, r // 2))
        if sel is not None:
            pygame.draw.circle(surface, SELECT, (cx[sel], cy[sel]), r + 3, 2)
        self._draw_panel(surface, state, readings, metrics, opts, history, sel, marks, b)

    def _draw_task(self, ov, ppos: np.ndarray, swarm: np.ndarray) -> None:
        """Nests, food sites and the fading trace, on the arena overlay."""
        import pygame

        self._trail = [*self._trail[-(TRAIL_LEN - 1):], ppos.copy()]
        for age, frame in enumerate(reversed(self._trail)):
            alpha = int(140 * (1 - age / TRAIL_LEN))
            for (x, y), s in zip(frame, swarm, strict=True):
                ov.set_at((int(x), int(y)), (*HULL_EDGE[int(s)], alpha))
        nests, foods = self.sites
        rr = max(2, int(round(self.cfg.task.radius * self.cfg.world.arena / PAPER_ARENA * self.scale)))
        for s in range(len(nests)):
            edge = HULL_EDGE[s]
            pygame.draw.circle(ov, (*edge, 60), self.to_px(nests[s]).tolist(), rr)
            pygame.draw.circle(ov, (*edge, 200), self.to_px(nests[s]).tolist(), rr, 2)
            pygame.draw.circle(ov, (*edge, 200), self.to_px(foods[s]).tolist(), rr, 2)
            pygame.draw.circle(ov, (*edge, 200), self.to_px(foods[s]).tolist(), max(1, rr // 4))

    def _draw_selection(self, surface, i: int, ppos: np.ndarray, readings: Readings, b: int) -> None:
        import pygame

        cfg = self.cfg
        c = (ppos[i, 0], ppos[i, 1])
        rr = max(1, int(round(cfg.sensing.uwb_range * self.scale)))
        pygame.draw.circle(surface, (78, 121, 167), c, rr, 1)
        pygame.draw.circle(surface, (200, 200, 200), c, max(1, int(round(cfg.sensing.r_enc * self.scale))), 1)
        for k in range(readings.nbr.shape[2]):
            if readings.valid[b, i, k]:
                j = readings.nbr[b, i, k]
                colour = LINK_SAME if readings.same[b, i, k] else LINK_OTHER
                pygame.draw.line(surface, colour, c, (ppos[j, 0], ppos[j, 1]), 2)

    def _draw_panel(self, surface, state, readings, metrics, opts, history, sel, marks, b) -> None:
        import pygame

        cfg = self.cfg
        x0 = self.size
        pygame.draw.rect(surface, PANEL_BG, pygame.Rect(x0, 0, self.panel, self.size))
        pad = 8
        y = pad
        line_h = self.font.get_linesize()
        small_h = self.small.get_linesize()

        def put(label: str, value: str = "", font=None, colour=TEXT) -> None:
            nonlocal y
            f = font or self.font
            surface.blit(self._text(label, f, colour), (x0 + pad, y))
            if value:
                v = self._text(value, f, colour)
                surface.blit(v, (x0 + self.panel - pad - v.get_width(), y))
            y += f.get_linesize()

        put("coverage A", f"{100 * metrics['coverage_a']:5.1f} %", colour=HULL_EDGE[0])
        put("coverage B", f"{100 * metrics['coverage_b']:5.1f} %")
        for s in range(2, cfg.n_swarms):
            put(f"coverage {SWARM_LETTERS[s].upper()}", f"{100 * metrics[f'coverage_{SWARM_LETTERS[s]}']:5.1f} %",
                colour=HULL_EDGE[s])
        put("mixing" if cfg.n_swarms == 2 else "mixing (mean)", f"{100 * metrics['mixing']:5.1f} %",
            colour=(140, 80, 130))
        if cfg.n_swarms > 2:
            put("mixing (max)", f"{100 * metrics['mixing_max']:5.1f} %", colour=(140, 80, 130))
        put("step", f"{state.step}")
        if "trips_a" in metrics:
            put("trips A / B", f"{metrics['trips_a']:.0f} / {metrics['trips_b']:.0f}")
        for label, value in opts.info:
            put(label, value)
        if history is not None and len(history) >= 2:
            y += 4
            h = max(30, self.size // 8)
            rect = pygame.Rect(x0 + pad, y, self.panel - 2 * pad, h)
            pygame.draw.rect(surface, (250, 250, 250), rect)
            pygame.draw.rect(surface, (200, 200, 200), rect, 1)
            t = len(history)
            xs = rect.left + np.linspace(0, rect.width - 1, t)
            for col, colour in ((0, HULL_EDGE[0]), (1, (60, 60, 60)), (2, (140, 80, 130))):
                ys = rect.bottom - 1 - np.clip(history[:, col], 0, 1) * (rect.height - 2)
                pygame.draw.lines(surface, colour, False, np.stack([xs, ys], 1).tolist(), 1)
            y += h + 2
            put(f"last {t} steps (0-100 %)", font=self.small, colour=MUTED)
        y += 4
        states = get_controller(cfg.controller.name).states
        for s in range(cfg.n_swarms):
            pygame.draw.circle(surface, SWARM_RGB[s], (x0 + pad + 5, y + small_h // 2), 5)
            surface.blit(self._text(f"swarm {SWARM_LETTERS[s].upper()} ({int((state.swarm == s).sum())})", self.small),
                         (x0 + pad + 14, y))
            y += small_h
        for c, name in enumerate(states):
            n = int((state.ctrl[b] == c).sum())
            mark = marks[c]
            if mark is not None:
                pygame.draw.circle(surface, mark, (x0 + pad + 5, y + small_h // 2), 3)
            surface.blit(self._text(f"{name}: {n}", self.small), (x0 + pad + 14, y))
            y += small_h
        if sel is not None:
            y += 4
            self._panel_robot(surface, x0 + pad, y, state, readings, sel, states, b)
        if opts.message:  # wrapped to the panel width (at most 5 lines), bottom-aligned
            avg = max(1, self.small.size("abcdefghij")[0] // 10)
            lines = textwrap.wrap(opts.message, max(10, (self.panel - 2 * pad) // avg))[:5]
            yb = self.size - pad - len(lines) * small_h
            for text in lines:
                surface.blit(self._text(text, self.small, (170, 40, 40)), (x0 + pad, yb))
                yb += small_h
        del line_h

    def _panel_robot(self, surface, x, y, state, readings, i, states, b) -> None:
        h = self.small.get_linesize()
        code = int(state.ctrl[b, i])
        name = states[code] if code < len(states) else str(code)
        lines = [f"{agent_name(i, state.swarm)}: {name}, timer {int(state.timer[b, i])}",
                 f"moving bit {int(state.moving[b, i])}, still {int(state.still[b, i])}"]
        if readings is not None:
            lines.append("  d m    aoa deg  swarm  mov")
            for k in range(readings.nbr.shape[2]):
                if readings.valid[b, i, k]:
                    lines.append(f"  {readings.dist[b, i, k]:4.2f}  {np.degrees(readings.aoa[b, i, k]):7.1f}"
                                 f"  {'same ' if readings.same[b, i, k] else 'other'}  {readings.moving[b, i, k]}")
        for s in lines:
            if y + h > self.size - 20:
                break
            surface.blit(self._text(s, self.small), (x, y))
            y += h


def surface_to_array(surface) -> np.ndarray:
    """(H, W, 3) uint8 RGB copy of a pygame surface."""
    import pygame

    return np.ascontiguousarray(pygame.surfarray.array3d(surface).transpose(1, 0, 2))


def png_bytes(surface) -> bytes:
    import pygame

    buf = io.BytesIO()
    pygame.image.save(surface, buf, "png")
    return buf.getvalue()
