"""The built-in show-1k (1,000 drones, four scenes, four obstacles): plan, time and check.

Target: plan + time + check <= 60 s on the development machine, and the show passes
the check. Prints one JSON object.

    python benchmarks/show_1k.py
"""

from __future__ import annotations

import json
import os
import time

from skyform.safety.check import check_show
from skyform.scenario.model import Limits
from skyform.show import load_show, plan_show, time_show


def main() -> None:
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    show = load_show("show-1k")
    t1 = time.perf_counter()
    result = plan_show(show)
    t2 = time.perf_counter()
    timed = time_show(result)
    t3 = time.perf_counter()
    lim = Limits.from_scenario(
        result.scenario.limits,
        min_distance=result.scenario.limits.min_distance,
        min_clearance=result.scenario.limits.min_clearance,
    )
    report = check_show(timed, result.setup.obstacles, lim)
    t4 = time.perf_counter()
    print(
        json.dumps(
            {
                "show": "show-1k",
                "drones": show.n,
                "scenes": len(show.scenes),
                "load_s": round(t1 - t0, 2),
                "plan_s": round(t2 - t1, 2),
                "time_s": round(t3 - t2, 2),
                "check_s": round(t4 - t3, 2),
                "total_s": round(t4 - t0, 2),
                "target_s": 60.0,
                "safe": report.safe,
                "duration_s": round(timed.duration, 1),
                "min_separation_m": report.checks[0].worst,
                "transitions": [r["transition"] for r in result.scenes],
                "load_1min": round(load, 2),
            }
        )
    )


if __name__ == "__main__":
    main()
