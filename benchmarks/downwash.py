"""What downwash-aware separation costs: every show of a seed suite planned, timed (takeoff and
landing) and checked twice, with the default sphere (``min_distance`` 2 m) and with
``limits.min_vertical_distance`` (default 4 m, an ellipsoid twice as tall), in the same run.
Prints JSON: per variant the shows whose drones all arrived, the shows passing ``check``
(which judges the variant's own limits), the median flight time, and per show the ratio of
the ellipsoid's flight time to the sphere's.

Usage: ``python benchmarks/downwash.py --suite seed-10x5 --runs 10 --seed 0 [--vertical 4]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

from skyform.analysis.suites import suite
from skyform.apf.planner import plan
from skyform.pipeline import fly
from skyform.scenario.model import Scenario


def with_vertical(scn: Scenario, vertical: float | None) -> Scenario:
    """``scn`` with ``limits.min_vertical_distance`` set (validated again, like a file)."""
    data = scn.model_dump()
    data["limits"] = {**data["limits"], "min_vertical_distance": vertical}
    return Scenario.model_validate(data)


def one(scn: Scenario) -> dict:
    t0 = time.perf_counter()
    r = plan(scn, "improved")
    f = fly(r)
    sep = next(c for c in f.report.checks if c.name == "separation")
    return {
        "arrived": int(r.metrics["reached"]) == int(r.metrics["drones"]),
        "plan_safe": bool(r.metrics["safe"]),
        "passes_check": bool(f.report.safe),
        "failed": [c.name for c in f.report.failed()],
        "flight_s": round(float(f.show.duration), 3),
        "show_s": round(float(f.report.extra.get("flight", {}).get("duration_s") or 0.0), 3),
        "check_separation_m": sep.worst,
        "wall_s": round(time.perf_counter() - t0, 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--suite", default="seed-10x5")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--vertical", type=float, default=4.0, help="min_vertical_distance [m]")
    a = ap.parse_args()
    out: dict = {"suite": a.suite, "runs": a.runs, "seed": a.seed, "vertical_m": a.vertical,
                 "load": os.getloadavg()[0]}  # fmt: skip
    rows: dict[str, list[dict]] = {"sphere": [], "ellipsoid": []}
    for scn in suite(a.suite, a.runs, a.seed):
        rows["sphere"].append(one(scn))
        rows["ellipsoid"].append(one(with_vertical(scn, a.vertical)))
    for key, rs in rows.items():
        out[key] = {
            "shows": len(rs),
            "shows_all_arrived": sum(x["arrived"] for x in rs),
            "plans_safe": sum(x["plan_safe"] for x in rs),
            "shows_passing_check": sum(x["passes_check"] for x in rs),
            "failed_checks": sorted({c for x in rs for c in x["failed"]}),
            "median_flight_s": statistics.median(x["flight_s"] for x in rs),
            "min_check_separation_m": min(
                (x["check_separation_m"] for x in rs if x["check_separation_m"] is not None),
                default=None,
            ),
        }
    ratios = [e["flight_s"] / s["flight_s"] for s, e in zip(rows["sphere"], rows["ellipsoid"],
                                                          strict=True)]  # fmt: skip
    out["flight_time_ratio"] = {
        "median": round(statistics.median(ratios), 4),
        "min": round(min(ratios), 4),
        "max": round(max(ratios), 4),
    }
    out["per_show"] = rows
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
