"""Time the complete escape's global path (skyform.apf.subgoal.global_path) and print JSON.

    python benchmarks/subgoal_time.py

Layouts: the built-in pocket traps (from the stuck point of today's improved method to the goal)
and fields of k = 5, 10, 20, 40 random cylinders and cones (seed 0) across a 30 m leg; margin
rho_obs / 2 = 1.5 m, clearance 0.2 m, as the planner calls it. Each figure is the median of 200
calls (wall clock and CPU time of this process) with the grid size and path corners. Other
processes on the machine change the figures: quote medians from one run, with ``uptime``.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from skyform import Cone, Cylinder, load_scenario, plan
from skyform.apf.subgoal import global_path

REPEATS = 200


def timed(f):
    wall, cpu = [], []
    for _ in range(REPEATS):
        t0, c0 = time.perf_counter(), time.process_time()
        out = f()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return out, 1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu))


def field(k: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < k:
        x, y = rng.uniform([3, -8], [27, 8])
        r, h = rng.uniform(0.5, 2.0), rng.uniform(8, 20)
        if np.hypot(x, y) < r + 2 or np.hypot(x - 30, y) < r + 2:
            continue
        out.append(Cylinder(x, y, r, h) if rng.random() < 0.5 else Cone(x, y, r, 2 * h))
    return out


def main() -> None:
    rows = []
    for name in ("pocket-arc3", "pocket-arc5", "pocket-cones"):
        s = load_scenario(name)
        off = s.model_copy(update={"params": s.params.model_copy(update={"subgoal": False})})
        r = plan(off, "improved")
        p = np.array(r.events[-1].position)
        g = r.goals[0]
        obs = r.setup.obstacles
        path, wall, cpu = timed(
            lambda p=p, g=g, obs=obs: global_path(p, g, obs, z=float(p[2]), margin=1.5)
        )
        rows.append(
            {
                "layout": name,
                "obstacles": obs.m,
                "ms": wall,
                "cpu_ms": cpu,
                "corners": None if path is None else len(path),
            }
        )
    for k in (5, 10, 20, 40):
        obs = field(k)
        path, wall, cpu = timed(
            lambda obs=obs: global_path([0, 0, 5], [30, 0, 5], obs, z=5.0, margin=1.5)
        )
        rows.append(
            {
                "layout": f"random-{k}",
                "obstacles": k,
                "ms": wall,
                "cpu_ms": cpu,
                "corners": None if path is None else len(path),
            }
        )
    print(json.dumps({"load": os.getloadavg(), "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
