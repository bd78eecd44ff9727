"""Flight timing of the seeded suites: duration against the kinematic minimum.

Plans each show of a suite with the improved method, times it (:func:`skyform.pipeline.fly`,
takeoff, landing and the exported fit included, then checked), and prints one JSON object:
per suite the median and max of ``duration_ratio``, the median ``path_time_ratio``, how many
shows pass ``check``, and the same for ``seed-triangle``. Each ``--without-*`` / ``--share``
option times every plan a second time the other way in the same run (its figures carry the
variant's name as a prefix).

    python benchmarks/flight_timing.py --suite seed-10x5 --runs 100 --baseline
    python benchmarks/flight_timing.py --suite seed-50 --runs 20 --without-elastic
    python benchmarks/flight_timing.py --suite seed-10x5 --runs 100 --share 0.5  # before/after
    python benchmarks/flight_timing.py --suite seed-10x5 --runs 100 --without-shortcut
    python benchmarks/flight_timing.py --suite seed-10x5 --runs 100 --without-formation
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import statistics
import time


@contextlib.contextmanager
def _setting(module, name: str, value):
    keep = getattr(module, name)
    setattr(module, name, value)
    try:
        yield
    finally:
        setattr(module, name, keep)


def _variants(a) -> dict:
    """name -> a function of the plan giving the Flight timed that other way."""
    from skyform.flight import profile as timing
    from skyform.flight import retime
    from skyform.pipeline import TimingOptions, fly

    out = {}
    if a.share is not None:  # another curvature share (profile.CURVE_SHARE), e.g. 0.5 before

        def share(res):
            with _setting(timing, "CURVE_SHARE", a.share):
                return fly(res)

        out["share"] = share
    if a.without_shortcut:  # every planned point flown (no shortcuts, no relaxation)
        out["unshortcut"] = lambda res: fly(res, timing=TimingOptions(shortcut=False))
    if a.without_elastic:  # the shortcuts without the elastic relaxation
        out["unelastic"] = lambda res: fly(res, timing=TimingOptions(elastic=False))
    if a.without_formation:  # the plain shortcuts only (no formation-holding ones)

        def unheld(res):
            with _setting(retime, "FORMATION_COST", -math.inf):
                return fly(res)

        out["unheld"] = unheld
    return out


FIGURES = ("duration_ratio", "path_time_ratio", "formation_error_rms_after_obstacles_m")


def one(scn, variants: dict, baseline: bool = False, method: str = "improved") -> dict:
    from skyform.apf.planner import plan
    from skyform.pipeline import fly

    res = plan(scn, method)
    t0 = time.perf_counter()
    f = fly(res)
    wall = time.perf_counter() - t0
    m = dict(f.report.extra["flight"])
    if baseline:
        # the earlier timing: one shared time law, the re-checked Gaussian of 1 m
        from skyform.flight.metrics import flight_metrics
        from skyform.flight.smooth import time_synchronous

        old = flight_metrics(res, time_synchronous(res, corridor=False))
        m["baseline_duration_ratio"] = old["duration_ratio"]
    for name, timed in variants.items():
        g = timed(res)
        gm = g.report.extra["flight"]
        m |= {f"{name}_{k}": gm[k] for k in FIGURES}
        m[f"{name}_safe"] = g.report.safe
    return {
        "name": scn.name,
        "arrived": int(res.reached.sum()),
        "drones": int(res.reached.size),
        "iterations": res.iterations,
        "safe": f.report.safe,
        "timing_s": round(wall, 3),
        "timing": f.show.info.get("method"),
        **m,
    }


def _figures(rows: list[dict], prefix: str = "") -> dict:
    """Median / max duration_ratio, median path_time_ratio and shows passing, of one variant."""
    dr = [r[f"{prefix}duration_ratio"] for r in rows if r.get(f"{prefix}duration_ratio")]
    pr = [r[f"{prefix}path_time_ratio"] for r in rows if r.get(f"{prefix}path_time_ratio")]
    return {
        f"{prefix}median_duration_ratio": round(statistics.median(dr), 3) if dr else None,
        f"{prefix}max_duration_ratio": round(max(dr), 3) if dr else None,
        f"{prefix}median_path_time_ratio": round(statistics.median(pr), 3) if pr else None,
        f"{prefix}max_path_time_ratio": round(max(pr), 3) if pr else None,
        f"{prefix}shows_passing_check": sum(bool(r.get(f"{prefix}safe")) for r in rows),
    }


def summary(rows: list[dict], variants=()) -> dict:
    extra = {}
    for name in variants:
        extra |= _figures(rows, f"{name}_")
    base = [r["baseline_duration_ratio"] for r in rows if r.get("baseline_duration_ratio")]
    if base:
        extra |= {
            "baseline_median_duration_ratio": round(statistics.median(base), 3),
            "baseline_max_duration_ratio": round(max(base), 3),
        }
    return {
        **extra,
        "shows": len(rows),
        **_figures(rows),
        "median_duration_s": round(statistics.median(r["duration_s"] for r in rows), 2),
        "median_timing_wall_s": round(statistics.median(r["timing_s"] for r in rows), 3),
    }


def main() -> None:
    from skyform import load_scenario
    from skyform.analysis.suites import suite

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="seed-10x5")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rows", action="store_true", help="also print every show")
    ap.add_argument(
        "--baseline", action="store_true", help="also the earlier timing (one time law)"
    )
    ap.add_argument(
        "--share",
        type=float,
        default=None,
        help="also time each plan with this curvature share (profile.CURVE_SHARE; 0.5 before)",
    )
    ap.add_argument(
        "--without-shortcut",
        action="store_true",
        help="also time each plan without the time-indexed shortcuts (before/after)",
    )
    ap.add_argument(
        "--without-elastic",
        action="store_true",
        help="also time each plan with the shortcuts but without the elastic relaxation",
    )
    ap.add_argument(
        "--without-formation",
        action="store_true",
        help="also time each plan with the plain shortcuts only (no formation-holding ones)",
    )
    a = ap.parse_args()
    variants = _variants(a)
    tri = one(load_scenario("seed-triangle"), variants, a.baseline)
    rows = [one(s, variants, a.baseline) for s in suite(a.suite, a.runs, a.seed)]
    out = {
        "machine": platform.machine(),
        "python": platform.python_version(),
        "load": os.getloadavg(),
        "seed-triangle": tri,
        a.suite: summary(rows, variants),
        "args": vars(a),
    }
    if a.rows:
        out["rows"] = rows
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
