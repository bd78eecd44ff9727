"""The text of big files, timed against the per-sample Python loops it replaced (same run).

Prints one JSON object: seconds for the ``.skyc`` points of ``--drones`` drones of ``--points``
points each (:func:`skyform.io.export.points_json` against an f-string per point) and for
``trajectory.csv`` of ``--frames`` frames (:func:`skyform.io.results.write_trajectory_csv`
against an f-string per row), with their ratios; each the median of ``--repeat`` runs.

    PYTHONPATH=src python benchmarks/text_formats.py
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from skyform.io.export import points_json
from skyform.io.results import write_trajectory_csv


def _xyz(a) -> str:
    return f"[{a[0]:.3f},{a[1]:.3f},{a[2]:.3f}]"


def points_loop(times, p, c1, c2, straight) -> str:
    """The former writer: one f-string per point."""
    parts = [f"[{times[0]:.3f},{_xyz(p[0])},[]]"]
    for k in range(1, len(times)):
        ctl = "[]" if straight[k - 1] else f"[{_xyz(c1[k - 1])},{_xyz(c2[k - 1])}]"
        parts.append(f"[{times[k]:.3f},{_xyz(p[k])},{ctl}]")
    return "[" + ",".join(parts) + "]"


def csv_loop(path: Path, trajectory: np.ndarray, names) -> None:
    """The former writer: one f-string per row (coordinates as the repr of 6 decimals)."""
    frames, n, _ = trajectory.shape
    it = np.repeat(np.arange(frames), n)
    drone = np.tile(np.arange(n), frames)
    flat = trajectory.reshape(-1, 3)
    name_arr = np.asarray(names, dtype=object)[drone]
    with open(path, "w", newline="") as fh:
        fh.write("iteration,drone,name,x,y,z\n")
        for s in range(0, flat.shape[0], 200_000):
            e = s + 200_000
            xyz = (np.round(flat[s:e, c], 6).tolist() for c in range(3))
            rows = zip(it[s:e].tolist(), drone[s:e].tolist(), name_arr[s:e].tolist(), *xyz,
                       strict=True)  # fmt: skip
            fh.writelines(f"{a},{b},{c},{x!r},{y!r},{z!r}\n" for a, b, c, x, y, z in rows)


def _median(fn, repeat: int) -> float:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drones", type=int, default=200)
    ap.add_argument("--points", type=int, default=1000)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--csv-drones", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    k, d = args.points, args.drones
    t = np.round(np.arange(k) * 0.2, 3)
    p = rng.normal(0, 50, (k, d, 3))
    c1 = rng.normal(0, 50, (k - 1, d, 3))
    c2 = rng.normal(0, 50, (k - 1, d, 3))
    st = rng.random((k - 1, d)) < 0.4
    for i in range(d):  # the same text, to the last digit
        assert points_json(t, p[:, i], c1[:, i], c2[:, i], st[:, i]) == points_loop(
            t, p[:, i], c1[:, i], c2[:, i], st[:, i]
        )
    out: dict = {"load_before": [round(x, 2) for x in os.getloadavg()]}
    loop = _median(lambda: [points_loop(t, p[:, i], c1[:, i], c2[:, i], st[:, i])
                            for i in range(d)], args.repeat)  # fmt: skip
    new = _median(lambda: [points_json(t, p[:, i], c1[:, i], c2[:, i], st[:, i])
                           for i in range(d)], args.repeat)  # fmt: skip
    out["skyc_points"] = {"drones": d, "points": k, "loop_s": round(loop, 3),
                          "template_s": round(new, 3), "ratio": round(loop / new, 2)}  # fmt: skip
    traj = rng.normal(0, 40, (args.frames, args.csv_drones, 3))
    names = [f"d{i:05d}" for i in range(args.csv_drones)]
    with tempfile.TemporaryDirectory() as tmp:
        a, b = Path(tmp) / "a.csv", Path(tmp) / "b.csv"
        loop = _median(lambda: csv_loop(a, traj, names), args.repeat)
        new = _median(lambda: write_trajectory_csv(b, traj, names), args.repeat)
    out["trajectory_csv"] = {"rows": args.frames * args.csv_drones, "loop_s": round(loop, 3),
                             "numpy_s": round(new, 3), "ratio": round(loop / new, 2)}  # fmt: skip
    out["load_after"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
