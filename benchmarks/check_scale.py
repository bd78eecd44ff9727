"""How long timing and the safety check take for big shows. Prints one JSON object.

    PYTHONPATH=src python benchmarks/check_scale.py [--drones 10000] [--seconds 60]
    PYTHONPATH=src python benchmarks/check_scale.py --result DIR [--export]

With ``--result DIR`` (a folder of ``skyform run --out``, e.g. of ``show-10k``) it runs what
``skyform check DIR`` runs instead, phase by phase (load, timing, takeoff and landing, fit,
check, flight metrics), and prints each phase's wall time, the verdict, the closest pair and
clearance, the process's peak RSS and the load average before and after; ``--export`` also
writes the ``.skyc`` (the CSV ZIP above 5,000 drones, Skybrush's limit per file) to a temporary
folder and times that.

The show: drones on a square grid (3.5 m spacing) at 20 m fly to a grid rotated by 90 degrees
and lifted to 40 m, each along a straight line with a smooth start and stop; three cylinders
stand beside the grid. The planned trajectory for the timing benchmark is the same motion
at 0.1 m per iteration.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def grid_show(n: int, seconds: float, rate: float = 5.0):
    from skyform.core.timed import TimedShow

    side = int(np.ceil(np.sqrt(n)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 3.5
    start = np.column_stack([g, np.full(n, 20.0)])
    c = g.mean(axis=0)
    rot = np.column_stack([c[0] - (g[:, 1] - c[1]), c[1] + (g[:, 0] - c[0])])
    goal = np.column_stack([rot, np.full(n, 40.0)])
    t = np.arange(round(seconds * rate) + 1) / rate
    u = t / t[-1]
    s = u * u * u * (10 - 15 * u + 6 * u * u)  # smooth start and stop
    pos = start[None] + s[:, None, None] * (goal - start)[None]
    return TimedShow(t, pos, tuple(f"d{i:05d}" for i in range(n)), ("#ffffff",) * n, t[-1])


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _rss_gb() -> float:
    import resource

    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20, 3)


def _worst_by_segment(rep, show) -> dict:
    """{segment: {check: [violation intervals, worst]}} of the listed violations."""
    out: dict = {}
    kind = {c.name: c.kind for c in rep.checks}
    for v in rep.violations:
        seg = next((nm for nm, a, b in show.segments if a <= v.time <= b), "between")
        row = out.setdefault(seg, {}).setdefault(v.check, [0, None])
        row[0] += 1
        pick = min if kind.get(v.check) == "min" else max
        row[1] = v.worst if row[1] is None else pick(row[1], v.worst)
    return out


def result_benchmark(folder: str, export: bool) -> dict:
    """``skyform check FOLDER`` (pipeline.fly) phase by phase, then optionally the export."""
    from skyform import pipeline
    from skyform.flight.fit import fit_show
    from skyform.flight.metrics import flight_metrics
    from skyform.flight.takeoff import with_takeoff_and_landing
    from skyform.safety.check import check_show

    out: dict = {"result": folder, "load_before": _load(), "phases_s": {}}
    ph = out["phases_s"]

    def done(name, t0):
        ph[name] = round(time.perf_counter() - t0, 2)
        print(f"{name}: {ph[name]} s, peak RSS {_rss_gb()} GB", file=sys.stderr, flush=True)

    t_all = time.perf_counter()
    t0 = time.perf_counter()
    res = pipeline.load(folder)
    done("load", t0)
    lim = res.scenario.limits
    t0 = time.perf_counter()
    timed = pipeline.time_plan(
        res, lim, timing=pipeline.TimingOptions(ground=False, fit_tolerance_m=None)
    )
    done("timing", t0)
    t0 = time.perf_counter()
    timed = with_takeoff_and_landing(timed, res, lim)
    done("takeoff_landing", t0)
    t0 = time.perf_counter()
    show = fit_show(timed, pipeline.DEFAULT_FIT_TOLERANCE_M, lim)
    done("fit", t0)
    t0 = time.perf_counter()
    rep = check_show(show, res.setup.obstacles, lim)
    done("check", t0)
    if not rep.safe:  # what `skyform check` does then: the timed curve, tighter fits
        t0 = time.perf_counter()
        show, rep = pipeline._fit_and_check(timed, res, lim, pipeline.DEFAULT_FIT_TOLERANCE_M, None)
        done("fit_and_check_again", t0)
        out["fit"] = show.info.get("fit")
    print(*rep.summary_lines(5), sep="\n", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    fm = flight_metrics(res, show)
    done("flight_metrics", t0)
    out["total_s"] = round(time.perf_counter() - t_all, 2)
    sep = next(c for c in rep.checks if c.name == "separation")
    clr = next(c for c in rep.checks if c.name == "clearance")
    out.update(
        drones=rep.drones,
        samples_timed=int(timed.n_samples),
        pieces=int(show.n_samples - 1),
        flight_s=round(show.duration, 2),
        safe=rep.safe,
        failed=[c.name for c in rep.failed()],
        min_separation_m=sep.worst,
        min_clearance_m=clr.worst,
        limits={"min_distance": lim.min_distance, "min_clearance": lim.min_clearance},
        timing=timed.info.get("method"),
        segments=[[nm, round(a, 1), round(b, 1)] for nm, a, b in show.segments],
        takeoff=(show.info.get("ground") or {}).get("takeoff"),
        landing=(show.info.get("ground") or {}).get("landing"),
        worst_by_segment=_worst_by_segment(rep, show),
        duration_ratio=fm.get("duration_ratio"),
    )
    if export:
        import tempfile

        from skyform.io import export as ex

        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            ex.check_sizes(show)
            paths = ex.write_skyc(show, Path(tmp) / "show.skyc", lim, title=res.scenario.name)
            done("export_write", t0)
            out["export_files"] = [p.name for p in paths]
            out["export_bytes"] = sum(p.stat().st_size for p in paths)
    out["max_rss_gb"] = _rss_gb()
    out["load_after"] = _load()
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--drones", type=int, default=10_000)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument(
        "--timing",
        action="store_true",
        help="also time time_synchronous and the pipeline on a plan",
    )
    ap.add_argument("--result", help="a result folder: time `skyform check` on it, phase by phase")
    ap.add_argument("--export", action="store_true", help="with --result: also write the show file")
    args = ap.parse_args()
    if args.result:
        print(json.dumps(result_benchmark(args.result, args.export)))
        return
    from skyform.geometry.obstacles import Cylinder
    from skyform.safety.check import check_show
    from skyform.scenario.model import Limits

    show = grid_show(args.drones, args.seconds)
    side = np.sqrt(args.drones) * 3.5
    obs = [Cylinder(-10, side / 2, 3, 30), Cylinder(side + 10, side / 2, 3, 30),
           Cylinder(side / 2, -10, 3, 60)]  # fmt: skip
    lim = Limits(max_speed_xy=20, max_speed_z=5, max_acceleration=10)
    t0 = time.perf_counter()
    rep = check_show(show, obs, lim)
    out = {
        "drones": args.drones,
        "samples": int(show.n_samples),
        "show_s": float(show.duration),
        "check_s": round(time.perf_counter() - t0, 3),
        "safe": rep.safe,
        "failed": [c.name for c in rep.failed()],
        "min_separation_m": next(c.worst for c in rep.checks if c.name == "separation"),
    }
    if args.timing:
        from flight_helpers import hand_result
        from skyform.flight.smooth import time_synchronous

        longest = float(np.linalg.norm(show.positions[-1] - show.positions[0], axis=1).max())
        frames = round(longest / 0.1) + 1
        u = np.linspace(0, 1, frames)[:, None, None]
        traj = show.positions[0][None] + u * (show.positions[-1] - show.positions[0])[None]
        res = hand_result(traj, obstacles=[
            {"type": "cylinder", "x": o.x, "y": o.y, "radius": o.radius, "height": o.height}
            for o in obs
        ])  # fmt: skip
        t0 = time.perf_counter()
        timed = time_synchronous(res)
        out["timing_frames"] = frames
        out["timing_s"] = round(time.perf_counter() - t0, 3)
        out["timed_duration_s"] = timed.duration
        t0 = time.perf_counter()
        rep2 = check_show(timed, obs, Limits())
        out["timed_check_s"] = round(time.perf_counter() - t0, 3)
        out["timed_safe"] = rep2.safe
        # the whole pipeline of `skyform check`: timing, takeoff and landing, fit, check
        from skyform.pipeline import fly

        t0 = time.perf_counter()
        f = fly(res)
        out["pipeline_s"] = round(time.perf_counter() - t0, 3)
        out["pipeline_safe"] = f.report.safe
        out["pipeline_failed"] = [c.name for c in f.report.failed()]
        out["pipeline_pieces"] = int(f.show.n_samples - 1)
        out["pipeline_flight_s"] = f.show.duration
    print(json.dumps(out))


if __name__ == "__main__":
    main()
