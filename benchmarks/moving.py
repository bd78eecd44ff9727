"""Obstacles that move: the ``moving-10`` suite (one to three cylinders crossing the path of a
seed-10x5 formation) planned, timed on the planner's clock and checked, next to the static
``seed-10x5`` suite timed as usual. Prints one JSON object.

    python benchmarks/moving.py            # 10 cases of each, seed 0
    python benchmarks/moving.py --runs 3
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

from skyform import pipeline
from skyform.analysis.suites import suite
from skyform.apf.planner import plan


def run(name: str, runs: int, seed: int) -> dict:
    rows = []
    for scn in suite(name, runs, seed):
        t0 = time.perf_counter()
        r = plan(scn)
        t1 = time.perf_counter()
        f = pipeline.fly(r)
        t2 = time.perf_counter()
        clear = next(c for c in f.report.checks if c.name == "clearance")
        seg = f.show.segment("show") or (0.0, f.show.duration)
        rows.append(
            {
                "case": scn.name,
                "moving": int(r.setup.obstacles.moving.sum()),
                "all_arrived": bool(r.reached.all()),
                "check_safe": f.report.safe,
                "failed": [c.name for c in f.report.failed()],
                "min_clearance_m": clear.worst,
                "show_s": seg[1] - seg[0],
                "plan_s": t1 - t0,
                "time_and_check_s": t2 - t1,
            }
        )
    return {
        "cases": runs,
        "all_arrived": sum(x["all_arrived"] for x in rows),
        "passing_check": sum(x["check_safe"] and x["all_arrived"] for x in rows),
        "moving_solids": sum(x["moving"] for x in rows),
        "min_clearance_m": min(x["min_clearance_m"] for x in rows),
        "median_show_s": statistics.median(x["show_s"] for x in rows),
        "median_plan_s": statistics.median(x["plan_s"] for x in rows),
        "median_time_and_check_s": statistics.median(x["time_and_check_s"] for x in rows),
        "rows": rows,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    out = {"runs": a.runs, "seed": a.seed, "load": os.getloadavg()[0]}
    for name in ("moving-10", "seed-10x5"):
        out[name] = run(name, a.runs, a.seed)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
