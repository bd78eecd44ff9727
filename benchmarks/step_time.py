"""Time one planning iteration at n = 10, 100, 1000, 10000 drones (and the scalar reference).

    python benchmarks/step_time.py            # a table and the targets
    python benchmarks/step_time.py --json     # one JSON object: machine, versions, rows, targets

The scene is :func:`skyform.analysis.suites.large_formation` (seed 0): a leader and n - 1 followers
in a
block (slots 3.2 m apart) flying into a field of 20 cylinders and cones, method ``improved``, the
paper's parameters. Two windows per n:

* **interacting** (the figure the targets are about): the planner first flies until the block is
  among the obstacles and deformed by them (until at least 5 % of the drones have a neighbour
  within rho_rep and some drone an obstacle within rho_obs, at most 3000 iterations), then each
  repeat times BLOCK iterations from a copy of that state; beside the time, the mean neighbour
  pairs (within rho_rep) and active drone-obstacle entries (rho <= rho_obs) over the timed
  iterations, both > 0 at n >= 100;
* **free flight**: the first BLOCK iterations from the start (no pair, no obstacle in range).

Each is timed both ways: ``step_ms`` by ``Planner.step()`` (one compiled call per iteration,
what the benchmark of earlier versions timed) and ``run_ms`` by ``Planner._run`` (BLOCK
iterations in one compiled call, what ``plan`` does). The time of one iteration is the median
over repeats of (block time / BLOCK).

The scalar reference (``tests/reference.py``, plain Python, imported by path) is timed at n = 10
and 100 at the interacting state: a reference step computes ``reference.total`` for every drone
and moves each drone ``d`` along its force.

``compile_s`` is the first call's cost in a fresh process with an empty cache (a subprocess with
NUMBA_CACHE_DIR pointing at a new temporary folder); ``cached_import_s`` the same with the cache
filled (what every later process pays). Peak memory at n = 10000 is measured in a separate pass.

Other processes on the machine change the figures; quote medians from one run, and ratios.
"""

from __future__ import annotations

import argparse
import copy
import gc
import importlib.util
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from skyform.analysis.suites import large_formation  # noqa: E402
from skyform.apf.planner import Planner  # noqa: E402
from skyform.scenario.load import scenario_from_data  # noqa: E402

SIZES = (10, 100, 1000, 10000)
REFERENCE_SIZES = (10, 100)
OBSTACLES = 20
BLOCK = 10
TARGETS = {"n10_ms": 0.02, "n10000_ms": 5.0, "per_drone_ratio_10000_1000": 1.3}


def load_reference():
    spec = importlib.util.spec_from_file_location("reference", ROOT / "tests" / "reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def scenario(n: int):
    return scenario_from_data(large_formation(n, OBSTACLES, seed=0), f"<formation {n}>")


def interacting(n: int) -> Planner:
    """A planner flown until the block interacts (see the module's docstring)."""
    pl = Planner(scenario(n), "improved")
    need = max(1, int(0.05 * n)) if n > 1 else 0
    for _ in range(3000):
        pl.step()
        _, pairs, active = pl.last_stats
        if pairs / 2 >= need and active > 0:
            break
    return pl


def _time(snapshot: Planner, repeats: int, compiled_block: bool) -> dict:
    times, cpu, pairs, active = [], [], [], []
    gc.disable()
    try:
        for _ in range(repeats):
            pl = copy.deepcopy(snapshot)
            if compiled_block:
                stats = np.zeros((pl.iteration + BLOCK, 3))
                t0, c0 = time.perf_counter(), time.process_time()
                pl._run(BLOCK, np.empty((0, pl.n, 3)), np.empty(0), stats)
                dt, dc = time.perf_counter() - t0, time.process_time() - c0
                st = stats[snapshot.iteration : pl.iteration]
                pairs.append(st[:, 1].mean() / 2)
                active.append(st[:, 2].mean())
            else:
                t0, c0 = time.perf_counter(), time.process_time()
                for _ in range(BLOCK):
                    pl.step()
                dt, dc = time.perf_counter() - t0, time.process_time() - c0
            times.append(dt / BLOCK)
            cpu.append(dc / BLOCK)
    finally:
        gc.enable()
    out = {"ms": 1e3 * statistics.median(times), "cpu_ms": 1e3 * statistics.median(cpu)}
    if compiled_block:
        out["pairs"] = statistics.mean(pairs)
        out["active"] = statistics.mean(active)
    return out


def time_planner(n: int, repeats: int) -> dict:
    snap = interacting(n)
    run = _time(snap, repeats, True)
    step = _time(snap, repeats, False)
    free = Planner(scenario(n), "improved")
    free_run = _time(free, repeats, True)
    return {
        "run_ms": run["ms"],
        "cpu_run_ms": run["cpu_ms"],
        "step_ms": step["ms"],
        "mean_pairs": round(run["pairs"], 2),
        "mean_active_entries": round(run["active"], 2),
        "window_start_iteration": snap.iteration,
        "free_flight_run_ms": free_run["ms"],
        "free_flight_pairs": round(free_run["pairs"], 2),
        "free_flight_active_entries": round(free_run["active"], 2),
    }


def time_reference(n: int, ref, repeats: int) -> float:
    pl = interacting(n)
    prm = pl.params.model_dump()
    spec = [(o.kind, o.x, o.y, o.radius, o.height) for o in pl.obs.shapes]
    # final goals: a follower sits exactly on its moving slot at the end of an iteration, and the
    # reference (like the paper) has no d rho_g/dX at rho_g = 0
    pos, goals = pl.p.tolist(), pl.setup.goals.tolist()
    step = prm["step"]

    def ref_step(pos):
        new = []
        for i in range(len(pos)):
            _, f = ref.total(i, pos, goals, spec, prm, "improved")
            norm = math.sqrt(sum(c * c for c in f))
            s = step / norm if norm > 0 else 0.0
            new.append([a + s * b for a, b in zip(pos[i], f, strict=True)])
        return new

    pos = ref_step(pos)  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        pos = ref_step(pos)
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def peak_memory(n: int) -> dict:
    gc.collect()
    tracemalloc.start()
    pl = Planner(scenario(n), "improved")
    for _ in range(10):
        pl.step()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    return {
        "peak_memory_mib": round(peak / 2**20, 1),
        "max_rss_mib": round(rss / 1024, 1),
        "memory_method": "tracemalloc peak over building the planner and 10 iterations; "
        "max_rss from resource.getrusage (the whole process)",
    }


def compile_times() -> dict:
    """First-call cost with an empty numba cache, then with the cache filled (subprocesses)."""
    code = (
        "import time; t = time.perf_counter();"
        "from skyform import load_scenario, plan; plan(load_scenario('seed-triangle'));"
        "print(time.perf_counter() - t)"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    with tempfile.TemporaryDirectory() as d:
        env["NUMBA_CACHE_DIR"] = d
        out = []
        for _ in range(2):
            r = subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, text=True
            )
            out.append(float(r.stdout.strip().splitlines()[-1]))
    return {"compile_s": round(out[0], 2), "cached_import_s": round(out[1], 2)}


def run() -> dict:
    ref = load_reference()
    rows = []
    for n in SIZES:
        repeats = {10: 200, 100: 100, 1000: 30, 10000: 7}[n]
        row = {"n": n, **time_planner(n, repeats)}
        row["reference_step_ms"] = (
            time_reference(n, ref, 5 if n <= 10 else 3) if n in REFERENCE_SIZES else None
        )
        row["per_drone_us"] = 1e3 * row["run_ms"] / n
        rows.append(row)
    rows[-1].update(peak_memory(SIZES[-1]))
    for r in rows:
        for k, v in r.items():
            if isinstance(v, float):
                r[k] = round(v, 5)
    by_n = {r["n"]: r for r in rows}
    ratio = by_n[10000]["per_drone_us"] / by_n[1000]["per_drone_us"]
    import numba

    return {
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "numba": numba.__version__,
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(),
            "load_average": os.getloadavg(),
        },
        **compile_times(),
        "rows": rows,
        "targets": {
            "n10_ms": [by_n[10]["run_ms"], TARGETS["n10_ms"]],
            "n10000_ms": [by_n[10000]["run_ms"], TARGETS["n10000_ms"]],
            "per_drone_ratio_10000_1000": [round(ratio, 3), TARGETS["per_drone_ratio_10000_1000"]],
        },
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    res = run()
    if args.json:
        print(json.dumps(res))
        return
    m = res["machine"]
    print(
        f"python {m['python']}, numpy {m['numpy']}, numba {m['numba']}, {m['processor']}, "
        f"{m['cpus']} cpus, load {m['load_average']}"
    )
    print(
        f"first call (empty cache) {res['compile_s']} s, later processes {res['cached_import_s']} s"
    )
    print(
        f"{'n':>6} {'run ms':>9} {'step ms':>9} {'us/drone':>9} {'pairs':>9} {'active':>8} "
        f"{'free ms':>9} {'reference ms':>13}"
    )
    for r in res["rows"]:
        ref = "-" if r["reference_step_ms"] is None else f"{r['reference_step_ms']:.3f}"
        print(
            f"{r['n']:>6} {r['run_ms']:>9.4f} {r['step_ms']:>9.4f} {r['per_drone_us']:>9.3f} "
            f"{r['mean_pairs']:>9.1f} {r['mean_active_entries']:>8.1f} "
            f"{r['free_flight_run_ms']:>9.4f} {ref:>13}"
        )
    for k, (got, want) in res["targets"].items():
        print(f"target {k}: {got} (<= {want})")
    last = res["rows"][-1]
    print(
        f"peak memory at n=10000: {last['peak_memory_mib']} MiB traced, "
        f"{last['max_rss_mib']} MiB max RSS"
    )


if __name__ == "__main__":
    main()
