"""Assignment benchmark: drones on a ground grid -> a point cloud in the air.

For n = 1,000 / 5,000 / 10,000 drones: a grid 3 m apart at the standby altitude (5 m) to points
drawn uniformly in a box over the same ground area, 60-120 m up (seeded). Each solver available
(lapx's lapjvh, scipy's linear_sum_assignment on the reduced matrix) is timed on the same
instance (one core: run with OMP_NUM_THREADS=1); both must find the same total cost.

    python benchmarks/assignment.py            # one JSON object per line
    python benchmarks/assignment.py --sizes 1000 5000 --solvers lapx scipy
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")

from skyform.show.assign import assign, available_solvers


def instance(n: int, seed: int = 0):
    side = math.ceil(math.sqrt(n))
    ij = np.stack(np.meshgrid(np.arange(side), np.arange(side), indexing="ij"), -1)
    g = ij.reshape(-1, 2)[:n] * 3.0
    g -= g.mean(axis=0)
    a = np.column_stack([g, np.full(n, 5.0)])
    half = side * 1.5
    rng = np.random.default_rng([seed, n])
    b = rng.uniform([-half, -half, 60.0], [half, half, 120.0], size=(n, 3))
    return a, b


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 5000, 10000])
    ap.add_argument("--solvers", nargs="+", default=available_solvers())
    ap.add_argument("--max-scipy", type=int, default=5000, help="largest n for scipy")
    args = ap.parse_args()
    load = os.getloadavg()[0]
    for n in args.sizes:
        a, b = instance(n)
        for solver in args.solvers:
            if solver == "scipy" and n > args.max_scipy:
                continue
            info: dict = {}
            t0 = time.perf_counter()
            x = assign(a, b, solver, info)
            wall = time.perf_counter() - t0
            cost = float(((a - b[x]) ** 2).sum())
            rec = {
                "n": n,
                "solver": solver,
                "seconds": round(wall, 3),
                "cost_m2": round(cost, 3),
                "mean_distance_m": round(float(np.linalg.norm(a - b[x], axis=1).mean()), 3),
                "one_to_one": bool(np.unique(x).size == n),
                "target_s": 2.0 if n <= 1000 else (30.0 if n >= 10000 else None),
                "load_1min": round(load, 2),
            }
            print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main()
