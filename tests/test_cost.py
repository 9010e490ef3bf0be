"""The cost model behind reproduce's ETA: the weights order cells as their cost does, and the
measured rates take over from the priors (synthetic timings, nothing is timed here)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from swarmwall.config import load_config
from swarmwall.experiments import cost
from swarmwall.experiments.plan import Chunk, build_plan, sweep_sizes


@pytest.fixture(scope="module")
def plan():
    return build_plan(load_config(None), sweep=sweep_sizes(10))


def first_chunk(plan, kind, controller, a=30, b=30):
    cell = next(c for c in plan.cells if c.kind == kind and c.controller == controller
                and c.robots_a == a and c.robots_b == b)
    return plan.chunks(cell)[0]


def test_weights_order(plan):
    sm, rl, crw = (first_chunk(plan, "grid", c) for c in ("sm", "rl", "crw"))
    assert cost.units(rl) > 3 * cost.units(sm)
    assert cost.units(crw) == pytest.approx(cost.units(sm))
    # affine in replications (a per-step cost whatever the chunk's size), proportional to steps
    u = [cost.units(Chunk(sm.cell, 0, n)) for n in (0, 10, 20)]
    assert u[0] > 0 and u[2] - u[1] == pytest.approx(u[1] - u[0])
    assert cost.units(Chunk(rl.cell, 0, 0)) > cost.units(Chunk(sm.cell, 0, 0))
    longer = Chunk(replace(sm.cell, steps=2 * sm.cell.steps), sm.start, sm.stop)
    assert cost.units(longer) == pytest.approx(2 * cost.units(sm))
    # convex in the robot count: each doubling adds more than twice what the previous one added
    sizes = [cost.units(first_chunk(plan, "sweep", "sm", n, n)) for n in (10, 20, 40, 80)]
    steps = np.diff(sizes)
    assert np.all(steps > 0) and np.all(steps[1:] > 2 * steps[:-1])
    assert cost.part(rl) == "grid/rl" and cost.part(first_chunk(plan, "sweep", "sm", 10, 10)) == "sweep/sm"


def test_rates_converge_to_the_measured_ones(plan):
    # True seconds per unit differ from the priors' assumption (all parts at one rate) by a
    # factor per part, with noise; the remaining time predicted after each completed chunk must
    # approach the true remaining time.
    true = {"grid/sm": 2e-6, "grid/crw": 1.5e-6, "sweep/sm": 4e-6, "grid/rl": 3e-5, "sweep/rl": 5e-5}
    rng = np.random.default_rng(0)
    chunks = sorted(plan.all_chunks(), key=lambda ch: (ch.cell.controller == "rl", ch.cell.kind != "grid"))
    tracker = cost.RateTracker()
    left = cost.units_by_part(chunks)
    assert tracker.remaining_s(left) is None  # nothing measured yet
    errors = []
    for i, ch in enumerate(chunks):
        p, u = cost.part(ch), cost.units(ch)
        tracker.add(p, u, u * true[p] * rng.uniform(0.9, 1.1))
        left[p] -= u
        rest = chunks[i + 1:]
        if rest:
            actual = sum(cost.units(c) * true[cost.part(c)] for c in rest)
            errors.append(abs(tracker.remaining_s(left) / actual - 1))
    for p, r in true.items():
        assert tracker.rate(p) == pytest.approx(r, rel=0.05)
    # once every part has a measured chunk, the estimate is within the noise
    first_of_last_part = next(i for i, ch in enumerate(chunks) if cost.part(ch) == "sweep/rl")
    assert max(errors[first_of_last_part:]) < 0.1
    assert errors[0] > errors[first_of_last_part]


def test_rate_fallbacks_and_running_chunk():
    t = cost.RateTracker()
    t.add("grid/rl", 100.0, 10.0)
    assert t.rate("sweep/rl") == pytest.approx(0.1)  # same controller, other part
    t.add("grid/sm", 100.0, 1.0)
    assert t.rate("sweep/crw") == pytest.approx(11.0 / 200.0)  # everything measured
    # a running chunk of a part without completed chunks sets that part's rate
    assert t.rate("sweep/sm", running=("sweep/sm", 10.0, 5.0)) == pytest.approx(0.5)
    assert t.remaining_s({"sweep/sm": 20.0, "grid/sm": 0.0}, running=("sweep/sm", 10.0, 5.0)) == pytest.approx(10.0)
