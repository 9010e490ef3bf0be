"""``stripes`` (layout 101): the swarms interleaved in vertical stripes across the arena.

The arena is cut into ``STRIPES`` vertical stripes of equal width, given to the swarms in turn
(A, B, A, B, ... with two swarms); each swarm's robots are dealt to its stripes in turn and placed
uniformly inside them, bodies never overlapping (swarmwall's own rejection placement,
``world.layouts.place_in_boxes``, with its counter-keyed draws: a replication depends only on
(seed, replication)). A start that is segregated at a small scale and mixed at a large one: between
the paper's separated strips (case 1) and its uniform mix (case 3).

Install this package next to swarmwall (``pip install -e .``): ``swarmwall layouts`` lists it,
and ``--case stripes`` (or ``--case 101``) starts from it.
"""

from __future__ import annotations

import numpy as np

from swarmwall.world.layouts import Layout, place_in_boxes

STRIPES = 6


def generate(seed, reps, swarm, arena, radius, obstacles):
    n_swarms = int(swarm.max()) + 1
    width = arena / STRIPES
    boxes = np.empty((swarm.shape[0], 4))
    dealt = np.zeros(n_swarms, np.int64)
    for i, s in enumerate(swarm):
        own = list(range(s, STRIPES, n_swarms)) or [s % STRIPES]  # the stripes of swarm s
        k = own[dealt[s] % len(own)]
        dealt[s] += 1
        boxes[i] = (k * width, (k + 1) * width, 0.0, arena)
    return place_in_boxes(seed, reps, boxes, arena, radius, obstacles)


SPEC = Layout(101, "stripes", f"the swarms interleaved in {STRIPES} vertical stripes (A, B, A, ...)",
              generate=generate)
