"""Flight timing of the seeded suites: duration against the kinematic minimum (issue 11).

Plans each show of a suite with the improved method, times it (:func:`skyform.pipeline.fly`,
takeoff, landing and the exported fit included, then checked), and prints one JSON object:
per suite the median and max of ``duration_ratio``, the median ``path_time_ratio``, how many
shows pass ``check``, and the same for ``seed-triangle``.

    python benchmarks/flight_timing.py --suite seed-10x5 --runs 100 --baseline
    python benchmarks/flight_timing.py --suite seed-50 --runs 20 --baseline
    python benchmarks/flight_timing.py --suite seed-10x5 --runs 100 --share 0.5  # before/after
    python benchmarks/flight_timing.py --suite seed-10x5 --runs 100 --without-shortcut
    python benchmarks/flight_timing.py --suite seed-10x5 --runs 100 --without-formation
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time


def one(
    scn,
    method: str = "improved",
    baseline: bool = False,
    share: float | None = None,
    unshortcut: bool = False,
    unheld: bool = False,
) -> dict:
    from skyform.pipeline import fly
    from skyform.planner import plan

    res = plan(scn, method)
    t0 = time.perf_counter()
    f = fly(res)
    m = f.report.extra["flight"]
    if baseline:
        # the timing before issue 11: one shared time law, the re-checked Gaussian of 1 m
        from skyform.flight_metrics import flight_metrics
        from skyform.timing import time_result

        old = flight_metrics(res, time_result(res, corridor=False))
        m = {**m, "baseline_duration_ratio": old["duration_ratio"]}
    if share is not None:
        # the same plan timed with another curvature share (timing.CURVE_SHARE), e.g. 0.5 before
        from skyform import timing

        keep, timing.CURVE_SHARE = timing.CURVE_SHARE, share
        try:
            g = fly(res)
        finally:
            timing.CURVE_SHARE = keep
        gm = g.report.extra["flight"]
        m = {
            **m,
            "share_duration_ratio": gm["duration_ratio"],
            "share_path_time_ratio": gm["path_time_ratio"],
            "share_safe": g.report.safe,
        }
    if unshortcut:
        # the same plan timed without the time-indexed shortcuts (every planned point flown)
        g = fly(res, shortcut=False)
        gm = g.report.extra["flight"]
        m = {
            **m,
            "unshortcut_duration_ratio": gm["duration_ratio"],
            "unshortcut_path_time_ratio": gm["path_time_ratio"],
            "unshortcut_safe": g.report.safe,
        }
    if unheld:
        # the same plan timed with the plain shortcuts only (no formation-holding ones)
        from skyform import retime

        keep, retime.FORMATION_COST = retime.FORMATION_COST, -math.inf
        try:
            g = fly(res)
        finally:
            retime.FORMATION_COST = keep
        gm = g.report.extra["flight"]
        m = {
            **m,
            "unheld_duration_ratio": gm["duration_ratio"],
            "unheld_path_time_ratio": gm["path_time_ratio"],
            "unheld_formation_error_rms_after_obstacles_m": gm[
                "formation_error_rms_after_obstacles_m"
            ],
            "unheld_safe": g.report.safe,
        }
    return {
        "name": scn.name,
        "arrived": int(res.reached.sum()),
        "drones": int(res.reached.size),
        "iterations": res.iterations,
        "safe": f.report.safe,
        "timing_s": round(time.perf_counter() - t0, 3),
        "timing": f.show.info.get("method"),
        **m,
    }


def summary(rows: list[dict]) -> dict:
    dr = [r["duration_ratio"] for r in rows if r["duration_ratio"] is not None]
    pr = [r["path_time_ratio"] for r in rows if r["path_time_ratio"] is not None]
    base = [r["baseline_duration_ratio"] for r in rows if r.get("baseline_duration_ratio")]
    extra = {}
    sh = [r["share_duration_ratio"] for r in rows if r.get("share_duration_ratio")]
    if sh:
        extra = {
            "share_median_duration_ratio": round(statistics.median(sh), 3),
            "share_max_duration_ratio": round(max(sh), 3),
            "share_median_path_time_ratio": round(
                statistics.median(r["share_path_time_ratio"] for r in rows), 3
            ),
            "share_shows_passing_check": sum(r["share_safe"] for r in rows),
        }
    us = [r["unshortcut_duration_ratio"] for r in rows if r.get("unshortcut_duration_ratio")]
    if us:
        extra |= {
            "unshortcut_median_duration_ratio": round(statistics.median(us), 3),
            "unshortcut_max_duration_ratio": round(max(us), 3),
            "unshortcut_median_path_time_ratio": round(
                statistics.median(r["unshortcut_path_time_ratio"] for r in rows), 3
            ),
            "unshortcut_shows_passing_check": sum(r["unshortcut_safe"] for r in rows),
        }
    uh = [r["unheld_duration_ratio"] for r in rows if r.get("unheld_duration_ratio")]
    if uh:
        extra |= {
            "unheld_median_duration_ratio": round(statistics.median(uh), 3),
            "unheld_max_duration_ratio": round(max(uh), 3),
            "unheld_median_path_time_ratio": round(
                statistics.median(r["unheld_path_time_ratio"] for r in rows), 3
            ),
            "unheld_shows_passing_check": sum(r["unheld_safe"] for r in rows),
        }
    if base:
        extra |= {
            "baseline_median_duration_ratio": round(statistics.median(base), 3),
            "baseline_max_duration_ratio": round(max(base), 3),
        }
    return {
        **extra,
        "shows": len(rows),
        "median_duration_ratio": round(statistics.median(dr), 3) if dr else None,
        "max_duration_ratio": round(max(dr), 3) if dr else None,
        "median_path_time_ratio": round(statistics.median(pr), 3) if pr else None,
        "max_path_time_ratio": round(max(pr), 3) if pr else None,
        "shows_passing_check": sum(r["safe"] for r in rows),
        "median_duration_s": round(statistics.median(r["duration_s"] for r in rows), 2),
        "median_timing_wall_s": round(statistics.median(r["timing_s"] for r in rows), 3),
    }


def main() -> None:
    from skyform import load_scenario
    from skyform.suites import suite

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="seed-10x5")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rows", action="store_true", help="also print every show")
    ap.add_argument(
        "--baseline", action="store_true", help="also the timing before issue 11 (one time law)"
    )
    ap.add_argument(
        "--share",
        type=float,
        default=None,
        help="also time each plan with this curvature share (timing.CURVE_SHARE; 0.5 before)",
    )
    ap.add_argument(
        "--without-shortcut",
        action="store_true",
        help="also time each plan without the time-indexed shortcuts (before/after)",
    )
    ap.add_argument(
        "--without-formation",
        action="store_true",
        help="also time each plan with the plain shortcuts only (no formation-holding ones)",
    )
    a = ap.parse_args()
    kw = {
        "baseline": a.baseline,
        "share": a.share,
        "unshortcut": a.without_shortcut,
        "unheld": a.without_formation,
    }
    tri = one(load_scenario("seed-triangle"), **kw)
    rows = [one(s, **kw) for s in suite(a.suite, a.runs, a.seed)]
    out = {
        "machine": platform.machine(),
        "python": platform.python_version(),
        "load": os.getloadavg(),
        "seed-triangle": tri,
        a.suite: summary(rows),
        "args": vars(a),
    }
    if a.rows:
        out["rows"] = rows
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
