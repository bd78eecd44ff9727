"""What downwash-aware separation costs: every show of a seed suite planned, timed (takeoff and
landing) and checked twice, with the default sphere (``min_distance`` 2 m) and with
``limits.min_vertical_distance`` (default 4 m, an ellipsoid twice as tall), in the same run.
Prints JSON: per variant the shows whose drones all arrived, the shows passing ``check``
(which judges the variant's own limits), the median flight time, and per show the ratio of
the ellipsoid's flight time to the sphere's.

``--show NAME`` does the same for a built-in show (``show-hello``): planned, timed (its
default straight transitions), and checked with each variant's limits; ``--set PATH=VALUE``
changes the show first (both variants fly the changed show).

Usage: ``python benchmarks/downwash.py --suite seed-10x5 --runs 10 --seed 0 [--vertical 4]``
       ``python benchmarks/downwash.py --show show-hello``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from typing import Any

import yaml

from skyform.analysis.suites import suite
from skyform.apf.planner import plan
from skyform.pipeline import fly
from skyform.safety.check import check_show
from skyform.scenario.errors import ScenarioError
from skyform.scenario.load import builtin_text
from skyform.scenario.model import Scenario


def with_vertical(scn: Scenario, vertical: float | None) -> Scenario | str:
    """``scn`` with ``limits.min_vertical_distance`` set (validated again, like a file), or
    why it is refused (a formation whose own slots break the ellipsoid, say)."""
    data = scn.model_dump()
    data["limits"] = {**data["limits"], "min_vertical_distance": vertical}
    try:
        return Scenario.model_validate(data)
    except (ScenarioError, ValueError) as e:
        return str(e)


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


def fly_show(data: dict) -> dict:
    """A show file's data planned, timed and checked against its own limits."""
    from skyform.show import plan_show, show_from_data, time_show

    t0 = time.perf_counter()
    try:
        show = show_from_data(data)
    except (ScenarioError, ValueError) as e:
        return {"refused": str(e)}
    result = plan_show(show)
    timed = time_show(result)
    report = check_show(timed, result.setup.obstacles, show.spec.limits)
    sep = next(c for c in report.checks if c.name == "separation")
    return {
        "passes_check": bool(report.safe),
        "failed": [c.name for c in report.failed()],
        "flight_s": round(float(timed.duration), 3),
        "scenes": {f["name"]: f["duration_s"] for f in timed.info["scenes"]},
        "check_separation_m": sep.worst,
        "vertical_violations": sum(bool(v.vertical) for v in report.pairs),
        "wall_s": round(time.perf_counter() - t0, 2),
    }


def override(data: dict, assignments: list[str]) -> dict:
    """``data`` with each ``dotted.path=value`` (list indices as numbers, the value as YAML)
    set, e.g. ``scenes.0.formation.count=60``."""
    for a in assignments:
        path, _, value = a.partition("=")
        keys = path.split(".")
        node: Any = data
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        last = keys[-1]
        if isinstance(node, list):
            node[int(last)] = yaml.safe_load(value)
        else:
            node[last] = yaml.safe_load(value)
    return data


def main_show(name: str, vertical: float, assignments: list[str]) -> None:
    data = override(yaml.safe_load(builtin_text(name)), assignments)
    lim = dict(data.get("limits") or {})
    out: dict = {"show": name, "set": assignments, "vertical_m": vertical,
                 "load": os.getloadavg()[0]}  # fmt: skip
    out["sphere"] = fly_show(data)
    out["ellipsoid"] = fly_show({**data, "limits": {**lim, "min_vertical_distance": vertical}})
    s, e = out["sphere"], out["ellipsoid"]
    if "flight_s" in s and "flight_s" in e:
        out["flight_time_ratio"] = round(e["flight_s"] / s["flight_s"], 4)
    print(json.dumps(out, indent=1))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--suite", default="seed-10x5")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--vertical", type=float, default=4.0, help="min_vertical_distance [m]")
    ap.add_argument("--show", default=None, help="a built-in show instead of a suite")
    ap.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                    help="change the show file, e.g. scenes.0.formation.count=60")  # fmt: skip
    a = ap.parse_args()
    if a.show:
        main_show(a.show, a.vertical, a.set)
        return
    out: dict = {"suite": a.suite, "runs": a.runs, "seed": a.seed, "vertical_m": a.vertical,
                 "load": os.getloadavg()[0]}  # fmt: skip
    rows: dict[str, list[dict]] = {"sphere": [], "ellipsoid": []}
    refused = []
    for k, scn in enumerate(suite(a.suite, a.runs, a.seed)):
        ell = with_vertical(scn, a.vertical)
        if isinstance(ell, str):
            refused.append({"show": k, "why": ell})
            continue
        rows["sphere"].append(one(scn))
        rows["ellipsoid"].append(one(ell))
    # the shows the ellipsoid refuses at load (their starts or goals break it): not planned
    out["refused"] = refused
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
