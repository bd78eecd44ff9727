"""Re-planning around a lost drone at show scale: the replan's seconds and the check's verdict.

    PYTHONPATH=src python benchmarks/replan.py [--show show-1k] [--runs 9] [--every-drone]

Plans the built-in show (cached in a temporary folder for this run), times and checks it once
(:func:`skyform.pipeline.fly`), then re-plans it for several lost drones and times T
(:func:`skyform.contingency.replan.replan`) and prints one JSON object: the replan's seconds
(median, max), the check's seconds, and how many re-planned shows pass ``check_show``; per run
how many drones stepped aside and how many were slowed (the followers' time law), and how far
the lost drone moved before its descent.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--show", default="show-1k")
    ap.add_argument("--runs", type=int, default=9)
    ap.add_argument("--mode", default="descend", choices=("descend", "hover"))
    ap.add_argument("--every-drone", action="store_true",
                    help="lose every drone at each of the --runs moments")  # fmt: skip
    ap.add_argument("--spares", type=int, default=0,
                    help="the built-in show with this many more drones, dark spares")  # fmt: skip
    args = ap.parse_args()
    from skyform import pipeline
    from skyform.contingency.replan import replan

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "R"
        source = args.show
        if args.spares:
            source = str(Path(tmp) / "show.yaml")
            Path(source).write_text(_with_spares(args.show, args.spares))
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "skyform", "run", source, "--out", str(folder)],
                       check=True, capture_output=True)  # fmt: skip
        plan_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        flight = pipeline.fly(folder)
        fly_s = time.perf_counter() - t0
    show = flight.show
    n = show.n_drones
    lo, hi = show.segment("show") or (0.0, show.duration)
    runs = []
    cases = [
        (round(lo + (hi - lo) * (k + 0.5) / args.runs, 1), show.names[(k * 337 + 11) % n])
        for k in range(args.runs)
    ]
    if args.every_drone:
        cases = [(at, name) for at, _ in cases for name in show.names]
    for at, lost in cases:
        r = replan(show, flight.result.setup.obstacles, flight.limits, lost, at, None, args.mode)
        runs.append({"lost": lost, "at_s": at, "compute_s": round(r.compute_s, 4),
                     "check_s": round(r.report.elapsed_s, 3), "safe": r.safe,
                     "spare": r.info["spare"],
                     "stepped_aside": len(r.info["stepped_aside"]),
                     "slowed": len(r.info.get("slowed", [])),
                     "descent_moved_m": r.info.get("descent_moved_m")})  # fmt: skip
    comp = [r["compute_s"] for r in runs]
    print(json.dumps({
        "show": args.show, "spares": args.spares, "drones": n, "mode": args.mode, "runs": len(runs),
        "replan_s_median": round(statistics.median(comp), 4), "replan_s_max": round(max(comp), 4),
        "check_s_median": round(statistics.median(r["check_s"] for r in runs), 3),
        "passed_check": sum(r["safe"] for r in runs),
        "original_check_s": round(flight.report.elapsed_s, 3),
        "plan_s": round(plan_s, 1), "fly_s": round(fly_s, 1),
        "machine": f"{platform.machine()} {platform.python_version()}", "each": runs,
    }))  # fmt: skip


def _with_spares(name: str, extra: int) -> str:
    """The built-in show's file with ``extra`` more drones in its fleet (dark spares)."""
    import yaml

    from skyform.scenario.load import builtin_text

    data = yaml.safe_load(builtin_text(name))
    data["fleet"] = int(data["fleet"]) + extra
    data["name"] = f"{name}-spares"
    return yaml.safe_dump(data, sort_keys=False)


if __name__ == "__main__":
    main()
