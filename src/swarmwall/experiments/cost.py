"""Expected cost of the chunks of a plan, and its correction by what a run has measured: the
whole-run ETA of ``swarmwall reproduce``.

A chunk's *cost units* (SM agent-steps at low density) are
``steps x (per_step(controller) + reps x robots x per_agent(controller) x (1 + robots / DENSITY_ROBOTS))``:

- ``per_agent`` is the controller's cost per agent-step relative to SM (``RELATIVE``). An RL robot
  that is free to decide queries the Q-network, which costs several SM steps; CRW is as cheap as SM.
- The size term: sensing and overlap resolution scan the robots within range of each robot, and
  in the fixed arena their number grows with the robot count, so the cost per agent-step grows
  with it too (the paper's size sweep spans 20 to 200 robots per world).
- ``per_step`` (``STEP``) is what a step of a chunk costs whatever its size: kernel launches, and
  for RL the policy call's Python and torch overhead. It dominates the size sweep's 2-replication
  chunks of few robots.

The numbers are priors: RL's 5.5 from docs/reproduction.md's measured paper-scale run (grid SM
~76 s, RL ~420 s per cell); the size and per-step terms from a least-squares fit of the size-sweep
cells of one ``--quick`` run (docs/benchmarks.md: a step costs 0.18 ms for SM = 166 SM agent-steps,
1.6 ms for RL = 75 RL agent-steps; density 74 robots for SM) and of the paper-scale SM sweep (0.5 s
at 20 robots to 10 s at 200, density ~160), rounded. They only need the right order: a
:class:`RateTracker` measures seconds per unit in every *part* of the run (``"grid/sm"``,
``"sweep/rl"``, ...) as chunks complete, and the ETA of a part uses its own measured rate as soon as
it has one, the same controller's rate from another part before that, and the rate of everything
measured so far (which already includes the relative cost) otherwise.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from swarmwall.experiments.plan import Chunk

RELATIVE = {"sm": 1.0, "crw": 1.0, "rl": 5.5}
DEFAULT_RELATIVE = 1.0
STEP = {"sm": 150.0, "crw": 150.0, "rl": 400.0}
DEFAULT_STEP = 150.0
DENSITY_ROBOTS = 100.0


def part(chunk: Chunk) -> str:
    """The part of the run a chunk belongs to, e.g. ``"grid/sm"`` (the manifest's timing keys)."""
    return f"{chunk.cell.kind}/{chunk.cell.controller}"


def units(chunk: Chunk) -> float:
    """Expected cost of ``chunk`` in SM agent-steps at low density (see the module docstring)."""
    c = chunk.cell
    robots = c.robots_a + c.robots_b
    per_agent = RELATIVE.get(c.controller, DEFAULT_RELATIVE) * (1.0 + robots / DENSITY_ROBOTS)
    return c.steps * (STEP.get(c.controller, DEFAULT_STEP) + (chunk.stop - chunk.start) * robots * per_agent)


def units_by_part(chunks: Iterable[Chunk]) -> dict[str, float]:
    out: dict[str, float] = {}
    for ch in chunks:
        out[part(ch)] = out.get(part(ch), 0.0) + units(ch)
    return out


class RateTracker:
    """Seconds per cost unit, measured per part; the ETA of what is left.

    ``add(part, units, seconds)`` records a completed chunk; ``running`` (in :meth:`rate` and
    :meth:`remaining_s`) is the chunk being simulated, as (part, units done so far, seconds so far),
    counted with the completed ones so that a part's first long chunk corrects the estimate while
    it runs.
    """

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.units: dict[str, float] = {}

    def add(self, part: str, units: float, seconds: float) -> None:
        self.seconds[part] = self.seconds.get(part, 0.0) + seconds
        self.units[part] = self.units.get(part, 0.0) + units

    def _totals(self, running: tuple[str, float, float] | None) -> tuple[dict[str, float], dict[str, float]]:
        sec, un = dict(self.seconds), dict(self.units)
        if running is not None and running[1] > 0:
            p, u, s = running
            sec[p] = sec.get(p, 0.0) + s
            un[p] = un.get(p, 0.0) + u
        return sec, un

    def rate(self, part: str, running: tuple[str, float, float] | None = None) -> float | None:
        """Seconds per unit for ``part``: its own measurement, else its controller's in other parts,
        else everything measured; None before anything is."""
        sec, un = self._totals(running)
        ctrl = part.split("/", 1)[-1]
        for keys in ([part], [p for p in un if p.split("/", 1)[-1] == ctrl], list(un)):
            u = sum(un[p] for p in keys if p in un)
            if u > 0:
                return sum(sec[p] for p in keys if p in sec) / u
        return None

    def remaining_s(self, left: Mapping[str, float], running: tuple[str, float, float] | None = None) -> float | None:
        """Expected seconds for ``left`` (units still to do, by part); None while nothing is measured."""
        total = 0.0
        for p, u in left.items():
            if u <= 0:
                continue
            r = self.rate(p, running)
            if r is None:
                return None
            total += u * r
        return total
