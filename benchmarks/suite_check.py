"""Seed suites with and without the safety layer: reachability, the plan's own verdict, and
``skyform check`` at the default limits (2 m, 0.2 m) on the timed show. Prints JSON.

Usage: ``python benchmarks/suite_check.py --suite seed-10x5 --runs 20 --seed 0``
"""

from __future__ import annotations

import argparse
import json
import os

from skyform.analysis.suites import suite
from skyform.apf.planner import plan
from skyform.flight.smooth import time_synchronous
from skyform.safety.check import check_show
from skyform.scenario.model import Limits


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--suite", default="seed-10x5")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--methods", default="traditional,improved")
    ap.add_argument("--layer-only", action="store_true", help="skip the bare loop")
    a = ap.parse_args()
    out = {"suite": a.suite, "runs": a.runs, "seed": a.seed, "load": os.getloadavg()[0]}
    for safety in (True,) if a.layer_only else (True, False):
        for method in a.methods.split(","):
            rows = []
            for scn in suite(a.suite, a.runs, a.seed):
                scn = scn.model_copy(
                    update={"params": scn.params.model_copy(update={"safety": safety})}
                )
                r = plan(scn, method)
                m = r.metrics
                show = time_synchronous(r)
                rep = check_show(show, r.setup.obstacles, Limits())
                rows.append(
                    {
                        "reached": m["reached"],
                        "drones": m["drones"],
                        "plan_safe": m["safe"],
                        "min_sep_cont": m["min_separation_continuous_m"],
                        "check_passed": rep.safe,
                        "check_failed": [c.name for c in rep.failed()],
                        "interventions": m["safety_interventions"],
                        "held": m["safety_held"],
                        "planning_s": m["planning_time_s"],
                    }
                )
            key = f"{method}{'' if safety else '_no_safety'}"
            out[key] = {
                "reachability": sum(x["reached"] for x in rows) / sum(x["drones"] for x in rows),
                "shows_all_arrived": sum(x["reached"] == x["drones"] for x in rows),
                "plans_safe": sum(x["plan_safe"] for x in rows),
                "shows_passing_check": sum(x["check_passed"] for x in rows),
                "min_sep_cont": min(x["min_sep_cont"] or 1e9 for x in rows),
                "checks_failed": sorted({c for x in rows for c in x["check_failed"]}),
                "interventions_per_show": sum(x["interventions"] for x in rows) / len(rows),
                "held_per_show": sum(x["held"] for x in rows) / len(rows),
                "planning_s_mean": sum(x["planning_s"] for x in rows) / len(rows),
            }
            print(key, json.dumps(out[key]), flush=True)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
