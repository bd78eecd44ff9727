"""Time one planning iteration at n = 10, 100, 1000, 10000 drones (and the scalar reference).

    python benchmarks/step_time.py            # a table and the targets
    python benchmarks/step_time.py --json     # a JSON list, one object per n

The scene is :func:`skyform.suites.large_formation` (seed 0): a leader and n - 1 followers in a
block (slots 3.2 m apart) flying into a field of 20 cylinders and cones that begins 2 m ahead of
the block, method ``improved``, the paper's parameters. After a warm-up of 20 iterations (into the
obstacle field, where the front drones already feel the obstacles), the planner is copied; each
repeat times the same 10 iterations from that copy, and the time of one iteration is the median
over repeats of (block time / 10). A block spans a k-d tree rebuild of the Verlet neighbour list,
so its cost is counted, amortised, not hidden by the median. (What the local-minimum escapes
cost over a whole show, stuck drones and all, is the ``step_time_ms`` of ``skyform compare``.)
Beside the wall-clock median (``step_ms``) each row has the median CPU time of this process
(``cpu_step_ms``, less sensitive to other processes on the machine) and the fastest block
(``best_step_ms``).

The scalar reference (``tests/reference.py``, plain Python, imported by path) is timed in the same
run at n = 10 and 100: a reference step computes ``reference.total`` for every drone (at the
current positions, toward the final goals) and moves each drone ``d`` along its force.

Peak memory at n = 10000 is measured in a separate pass (tracemalloc slows numpy down): the peak
of Python/numpy allocations traced by ``tracemalloc`` while the planner is built and runs 10
iterations, and the process's maximum resident set size (``resource.getrusage``).

Other processes on the machine change the figures; quote medians from one run, and ratios.
"""

from __future__ import annotations

import argparse
import copy
import gc
import importlib.util
import json
import math
import platform
import resource
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from skyform.planner import Planner  # noqa: E402
from skyform.scenario import scenario_from_data  # noqa: E402
from skyform.suites import large_formation  # noqa: E402

SIZES = (10, 100, 1000, 10000)
REFERENCE_SIZES = (10, 100)
OBSTACLES = 20
BLOCK = 10
WARMUP = 20
TARGETS = {"n10_ms": 0.1, "n10000_ms": 25.0, "per_drone_ratio_10000_1000": 1.5}


def load_reference():
    spec = importlib.util.spec_from_file_location("reference", ROOT / "tests" / "reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def scenario(n: int):
    return scenario_from_data(large_formation(n, OBSTACLES, seed=0), f"<formation {n}>")


def time_planner(n: int, repeats: int) -> dict:
    pl = Planner(scenario(n), "improved")
    for _ in range(WARMUP):
        pl.step()
    snapshot = copy.deepcopy(pl)  # every repeat times the same BLOCK iterations from here
    times, cpu = [], []
    gc.disable()
    try:
        for _ in range(repeats):
            pl = copy.deepcopy(snapshot)
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(BLOCK):
                pl.step()
            times.append((time.perf_counter() - t0) / BLOCK)
            cpu.append((time.process_time() - c0) / BLOCK)
    finally:
        gc.enable()
    rho = pl.obstacle_field.rho
    return {
        "step_ms": 1e3 * statistics.median(times),
        "cpu_step_ms": 1e3 * statistics.median(cpu),
        "best_step_ms": 1e3 * min(times),
        "active_entries": int(np.count_nonzero(rho <= pl.params.rho_obs)),
        "pairs": int(pl.neighbours.pairs(pl.p).i.size),
        "layout": "dense" if pl.obstacle_field.dense else "sparse",
    }


def time_reference(n: int, ref, repeats: int) -> float:
    pl = Planner(scenario(n), "improved")
    for _ in range(20):
        pl.step()
    prm = pl.params.model_dump()
    o = pl.obs
    spec = [
        ("cone" if c else "cylinder", float(x), float(y), float(r), float(h))
        for x, y, r, h, c in zip(o.x, o.y, o.r, o.h, o.cone, strict=True)
    ]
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


def run() -> list[dict]:
    ref = load_reference()
    rows = []
    for n in SIZES:
        repeats = {10: 200, 100: 100, 1000: 30, 10000: 10}[n]
        row = {"n": n, **time_planner(n, repeats)}
        row["reference_step_ms"] = (
            time_reference(n, ref, 5 if n <= 10 else 3) if n in REFERENCE_SIZES else None
        )
        row["per_drone_us"] = 1e3 * row["step_ms"] / n
        rows.append(row)
    rows[-1].update(peak_memory(SIZES[-1]))
    for r in rows:
        for k in ("step_ms", "cpu_step_ms", "best_step_ms", "reference_step_ms", "per_drone_us"):
            if r[k] is not None:
                r[k] = round(r[k], 4)
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print a JSON list")
    args = ap.parse_args(argv)
    rows = run()
    if args.json:
        print(json.dumps(rows))
        return
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    print(
        f"{'n':>6} {'step ms':>10} {'cpu ms':>9} {'best ms':>9} {'us/drone':>9} "
        f"{'reference ms':>13} {'active':>7} {'pairs':>6}"
    )
    for r in rows:
        ref = "-" if r["reference_step_ms"] is None else f"{r['reference_step_ms']:.3f}"
        print(
            f"{r['n']:>6} {r['step_ms']:>10.4f} {r['cpu_step_ms']:>9.4f} {r['best_step_ms']:>9.4f} "
            f"{r['per_drone_us']:>9.3f} {ref:>13} {r['active_entries']:>7} {r['pairs']:>6}"
        )
    by_n = {r["n"]: r for r in rows}
    ratio = by_n[10000]["per_drone_us"] / by_n[1000]["per_drone_us"]
    print(
        f"targets: n=10 {by_n[10]['step_ms']:.4f} ms (<= {TARGETS['n10_ms']}), "
        f"n=10000 {by_n[10000]['step_ms']:.2f} ms (<= {TARGETS['n10000_ms']}), "
        f"per-drone 10000/1000 {ratio:.2f} (<= {TARGETS['per_drone_ratio_10000_1000']})"
    )
    last = rows[-1]
    print(
        f"peak memory at n=10000: {last['peak_memory_mib']} MiB traced, "
        f"{last['max_rss_mib']} MiB max RSS"
    )


if __name__ == "__main__":
    main()
