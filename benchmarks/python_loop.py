"""The SM model stepped by a plain per-robot Python loop, the way a Pygame simulator steps it.

For each robot, for each other robot: the K nearest in range, noisy readings, the SM transitions,
then motion, walls and pairwise overlap resolution, then the paper's metrics (coverage, mixing,
robots per state). It follows MODEL.md and the numba kernels operation for operation, reusing only
the counter-based draws (``swarmwall.rng``), the polynomial angle (``fast_atan2``) and the hull
metrics (``metrics.hull``) so that its trajectories are the kernels' bit for bit
(tests/test_python_loop.py); everything else is Python floats and lists.

``python benchmarks/python_loop.py`` times it against ``kernel.rollout.run_block`` on the same
replications (``benchmarks/bench_core.py`` reports the same ratio after the other figures).
"""

from __future__ import annotations

import math
import time

import numpy as np

from swarmwall import rng
from swarmwall.controllers import sm
from swarmwall.metrics.hull import make_scratch, swarm_hull_metrics
from swarmwall.world.sensing import fast_atan2

u64 = np.uint64  # numba returns 64-bit hashes as Python ints; passed back, they must stay unsigned


def wrap(a):
    while a >= math.pi:
        a -= 2.0 * math.pi
    while a < -math.pi:
        a += 2.0 * math.pi
    return a


def sense(w, p, seed, rep, t):
    """[(dist, aoa, same, moving), ...] of every robot, nearest first."""
    x, y, n = w["x"], w["y"], len(w["x"])
    r2 = p.uwb_range * p.uwb_range
    readings = []
    for i in range(n):
        near = []
        for j in range(n):
            if j != i:
                dx = x[j] - x[i]
                dy = y[j] - y[i]
                d2 = dx * dx + dy * dy
                if d2 < r2:
                    near.append((d2, j))
        near.sort()
        base = u64(rng.key(seed, rep, t, i, rng.NOISE, 0))
        lbase = u64(rng.key(seed, rep, t, i, rng.LOSS, 0))
        out = []
        for d2, j in near[:p.k]:
            if p.p_loss > 0.0 and rng.to_unit(u64(rng.derive(lbase, j))) < p.p_loss:
                continue
            h = u64(rng.derive(base, j))
            d = math.sqrt(d2)
            if p.sigma_d > 0.0:
                d += p.sigma_d * rng.to_normal(u64(rng.derive(h, 0)))
            a = fast_atan2(y[j] - y[i], x[j] - x[i]) - w["heading"][i]
            if p.sigma_aoa > 0.0:
                a += p.sigma_aoa * rng.to_normal(u64(rng.derive(h, 1)))
            out.append((max(d, 0.0), wrap(a), w["swarm"][j] == w["swarm"][i], w["moving"][j]))
        readings.append(out)
    return readings


def collision(heading, rd, p):
    best, arg = p.r_avoid, None
    for d, a, _, _ in rd:
        if d < best:
            best, arg = d, a
    if arg is not None and abs(arg) < 0.5 * math.pi:
        return heading + arg + math.pi
    return None


def decide(w, i, rd, p, seed, rep, t):
    """The SM transitions of robot i: (state, timer, heading, speed)."""
    state, timer, heading = w["ctrl"][i], w["timer"][i], w["heading"][i]
    if state == sm.WALLING:
        if p.nestmate_reset and any(same and d < p.r_enc and mov == 1 for d, _, same, mov in rd):
            timer = p.timer_steps
        else:
            timer -= 1
            if timer <= 0:
                state = sm.AVOIDING
        if state == sm.WALLING:
            return state, timer, heading, 0.0
    if state == sm.AVOIDING:
        sx = sy = 0.0
        found = False
        for d, a, same, _ in rd:
            if not same and d < p.safe_dist:
                sx += math.cos(heading + a)
                sy += math.sin(heading + a)
                found = True
        if found and (sx != 0.0 or sy != 0.0):
            ca = collision(heading, rd, p)
            return state, 0, math.atan2(-sy, -sx) if ca is None else ca, p.speed
    if any(not same and d < p.r_enc for d, _, same, _ in rd):
        return sm.WALLING, p.timer_steps, heading, 0.0
    ca = collision(heading, rd, p)
    h = heading if ca is None else ca
    return sm.MOVING, 0, h + p.crw_sigma * rng.normal(seed, rep, t, i, rng.CRW, 0), p.speed


def physics(w, p):
    x, y, vx, vy, hd, n = w["x"], w["y"], w["vx"], w["vy"], w["heading"], len(w["x"])
    lo, hi = p.radius, p.arena - p.radius
    for i in range(n):
        x[i] += vx[i] * p.dt
        y[i] += vy[i] * p.dt
        if lo <= x[i] <= hi and lo <= y[i] <= hi:
            continue
        h = hd[i]
        if (x[i] < lo and vx[i] < 0.0) or (x[i] > hi and vx[i] > 0.0):
            h = math.pi - h
            vx[i] = -vx[i]
        if (y[i] < lo and vy[i] < 0.0) or (y[i] > hi and vy[i] > 0.0):
            h = -h
            vy[i] = -vy[i]
        x[i] = min(max(x[i], lo), hi)
        y[i] = min(max(y[i], lo), hi)
        hd[i] = wrap(h)
    dmin = 2.0 * p.radius
    for _ in range(p.overlap_iters):
        worst = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                dx = x[j] - x[i]
                dy = y[j] - y[i]
                d2 = dx * dx + dy * dy
                if d2 >= dmin * dmin:
                    continue
                d = math.sqrt(d2)
                ux, uy = (dx / d, dy / d) if d > 1e-12 else (1.0, 0.0)
                push = 0.5 * (dmin - d)
                x[i] -= push * ux
                y[i] -= push * uy
                x[j] += push * ux
                y[j] += push * uy
                worst = max(worst, dmin - d)
        for i in range(n):
            x[i] = min(max(x[i], lo), hi)
            y[i] = min(max(y[i], lo), hi)
        if worst == 0.0:
            break


def step(w, p, seed, rep, t, scratch):
    """One step of one replication in place; returns [coverage_a, coverage_b, mixing, n_moving,
    n_walling, n_avoiding]."""
    readings = sense(w, p, seed, rep, t)
    for i, rd in enumerate(readings):
        state, timer, h, v = decide(w, i, rd, p, seed, rep, t)
        h = wrap(h)
        w["ctrl"][i], w["timer"][i], w["heading"][i] = state, timer, h
        w["moving"][i] = 1 if state == sm.MOVING else 0
        w["vx"][i], w["vy"][i] = (v * math.cos(h), v * math.sin(h)) if v != 0.0 else (0.0, 0.0)
    physics(w, p)
    pos = np.column_stack([w["x"], w["y"]])
    cov_a, cov_b, mixing = swarm_hull_metrics(pos, w["swarm_ids"], p.arena * p.arena, scratch)
    return [cov_a, cov_b, mixing] + [float(w["ctrl"].count(s)) for s in range(len(sm.STATES))]


def world(state, b):
    """Row ``b`` of a ``WorldState`` as Python lists."""
    return {"x": state.pos[b, :, 0].tolist(), "y": state.pos[b, :, 1].tolist(),
            "vx": state.vel[b, :, 0].tolist(), "vy": state.vel[b, :, 1].tolist(),
            "heading": state.heading[b].tolist(), "ctrl": state.ctrl[b].tolist(),
            "timer": state.timer[b].tolist(), "moving": state.moving[b].tolist(),
            "swarm": state.swarm.tolist(), "swarm_ids": state.swarm}


def run(state, p, steps):
    """(B, steps, 6) metrics and the final worlds of ``steps`` steps of every row of ``state``."""
    scratch = make_scratch(state.n_robots)
    worlds = [world(state, b) for b in range(state.batch)]
    out = np.array([[step(w, p, state.seed, int(state.reps[b]), state.step + t, scratch) for t in range(steps)]
                    for b, w in enumerate(worlds)])
    return out, worlds


def compare(reps: int = 4, steps: int = 20, robots_per_swarm: int = 30, case: int = 3) -> dict:
    """Agent-steps per second of this loop and of ``run_block`` on the same replications (SM,
    paper metrics), after stepping both once (JIT warm-up)."""
    from swarmwall.config import load_config
    from swarmwall.kernel.rollout import run_block
    from swarmwall.simulation import make_state
    from swarmwall.world.params import kernel_params

    cfg = load_config(None, [f"world.robots_a={robots_per_swarm}", f"world.robots_b={robots_per_swarm}",
                             'controller.name="sm"'])
    p = kernel_params(cfg)
    state = run_block(make_state(cfg, reps, case), p, "sm", 2, extra=False)
    run(state, p, 1)
    t0 = time.perf_counter()
    run(state, p, steps)
    py = time.perf_counter() - t0
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        run_block(state, p, "sm", steps, extra=False)
        times.append(time.perf_counter() - t0)
    agents = reps * 2 * robots_per_swarm * steps
    fast = agents / sorted(times)[2]
    return {"python_loop_agent_steps_per_s": agents / py, "numba_agent_steps_per_s": fast,
            "speedup": fast * py / agents, "reps": reps, "steps": steps}


if __name__ == "__main__":
    import json

    res = compare()
    print(f"plain Python loop: {res['python_loop_agent_steps_per_s']:,.0f} agent-steps/s; numba multi-step "
          f"kernel: {res['numba_agent_steps_per_s']:,.0f} on the same {res['reps']} replications x "
          f"{res['steps']} steps: {res['speedup']:.0f}x")
    print(json.dumps(res))
