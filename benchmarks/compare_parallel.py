"""``skyform compare`` in one process and on a local Dask cluster. Prints one JSON object.

    PYTHONPATH=src python benchmarks/compare_parallel.py [--runs 40] [--workers 2]

Runs ``skyform compare --suite seed-10x5 --runs N --json`` as a user would (a fresh process
each time, so interpreter start, imports and the cluster's start are in the figures) with
``--workers 1`` (in this process) and ``--workers W``, checks both print the same figures
(timings aside), and reports the wall times, the speed-up, and the parallel efficiency
(speed-up / W).

It also predicts how many workers a 16-core machine needs to finish ``--runs 1000`` within 10
minutes: wall = 1000 x (seconds per show, every column, timing and check, start-up counted in)
/ (W x efficiency), twice: ``from_wall`` with the wall time per show and the speed-up measured
here (on a busy machine both are inflated by other work, so it errs high), and ``from_cpu``
with the CPU seconds per show (what a dedicated core takes) and the CPU efficiency (in-process
CPU / W-worker CPU: what the workers spend beyond the plans - start-up, imports, moving tasks).
On a quiet machine the two agree. ``cores_used_*`` (CPU seconds / wall seconds) tell how busy
the machine was: about 1 in process and W with W workers when it is idle.
A shared machine makes every figure noisy: ``uptime`` before and after is in the output.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TIMINGS = {"step_time_ms", "planning_time_s"}
CPU: dict[int, float] = {}


def uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())


def strip(x):
    """The figures without the timings (which depend on where they ran)."""
    if isinstance(x, dict):
        return {k: strip(v) for k, v in x.items() if k not in TIMINGS}
    return x


def compare(runs: int, workers: int, suite: str) -> tuple[float, dict]:
    env = {
        **os.environ,
        "PYTHONPATH": str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""),
    }
    cmd = [sys.executable, "-m", "skyform", "compare", "--suite", suite, "--runs", str(runs),
           "--workers", str(workers), "--json"]  # fmt: skip
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {r.stderr.strip()}")
    # the worker processes are reaped by skyform, so their CPU time is in its children's
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    CPU[workers] = cpu
    return wall, json.loads(r.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--suite", default="seed-10x5")
    ap.add_argument("--target-runs", type=int, default=1000)
    ap.add_argument("--target-minutes", type=float, default=10.0)
    ap.add_argument("--target-cores", type=int, default=16)
    a = ap.parse_args()

    load_before = uptime()
    t_one, s_one = compare(a.runs, 1, a.suite)
    t_par, s_par = compare(a.runs, a.workers, a.suite)
    load_after = uptime()

    columns = (
        len(s_one["methods"])
        + len(set(s_one.get("ablations", {})) - set(s_one["methods"]))
        + len(s_one.get("paper_only", {}))
    )
    per_show = t_one / a.runs  # every column of one show, start-up included [s]
    speedup = t_one / t_par
    efficiency = speedup / a.workers
    budget = 60 * a.target_minutes

    def needed(per_show_s: float, eff: float) -> int:
        return math.ceil(a.target_runs * per_show_s / (min(1.0, eff) * budget))

    # from the wall clock (this machine's load included: errs high on a busy machine) and from
    # the CPU time (what dedicated cores take: the extra CPU the workers spend - start-up,
    # imports, moving tasks - counted as lost efficiency)
    cpu_per_show = CPU[1] / a.runs
    cpu_eff = CPU[1] / CPU[a.workers] if CPU[a.workers] > 0 else 0.0
    out = {
        "command": f"skyform compare --suite {a.suite} --runs {a.runs} --json",
        "columns": columns,
        "in_process_s": round(t_one, 2),
        f"workers_{a.workers}_s": round(t_par, 2),
        "speedup": round(speedup, 3),
        "target_speedup": 1.7,
        "efficiency": round(efficiency, 3),
        "same_figures": strip(s_one) == strip(s_par),
        # CPU seconds used / wall seconds: about 1 in process and about W with W workers on an
        # idle machine; less means the machine's cores were busy with other work
        "cores_used_in_process": round(CPU[1] / t_one, 2),
        f"cores_used_workers_{a.workers}": round(CPU[a.workers] / t_par, 2),
        "cpu_s_in_process": round(CPU[1], 1),
        f"cpu_s_workers_{a.workers}": round(CPU[a.workers], 1),
        "per_show_s": round(per_show, 4),
        "per_plan_s": round(per_show / max(columns, 1), 4),
        "prediction": {
            "runs": a.target_runs,
            "minutes": a.target_minutes,
            "cores": a.target_cores,
            "from_wall": {
                "per_show_s": round(per_show, 4),
                "efficiency": round(min(1.0, efficiency), 3),
                "workers_needed": needed(per_show, efficiency),
            },
            "from_cpu": {
                "per_show_cpu_s": round(cpu_per_show, 4),
                "efficiency": round(min(1.0, cpu_eff), 3),
                "workers_needed": needed(cpu_per_show, cpu_eff),
            },
            "assumes": "wall = runs x per-show seconds / (workers x efficiency)",
        },
        "cores_here": os.cpu_count(),
        "uptime_before": load_before,
        "uptime_after": load_after,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
