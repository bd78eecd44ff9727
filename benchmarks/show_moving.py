"""A storyboard with moving solids (``examples/show-boat.yaml``: a boat crossing the show area
between two scenes, a corridor closed for a window): planned, timed with its waits, checked;
next to the same show with the boat standing where its path begins (timed the same way, checked
against the moving boat). Prints one JSON object.

    python benchmarks/show_moving.py            # 5 runs, medians
    python benchmarks/show_moving.py --runs 3
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np
import yaml

from skyform import pipeline
from skyform.geometry.obstacles import clearance_to
from skyform.safety.check import check_show
from skyform.show.model import show_from_data
from skyform.show.plan import plan_show

FILE = Path(__file__).resolve().parents[1] / "examples" / "show-boat.yaml"


def dense_clearance(show, obs, step: float = 0.005) -> float:
    """The smallest clearance of any drone from any moving solid at the same instant, sampled
    every ``step`` seconds (independent of the check's bound)."""
    best = float("inf")
    t_all = np.arange(0.0, show.duration, step)
    for j in np.nonzero(obs.moving)[0].tolist():
        mo = obs.motions[j]
        t = t_all[mo.active(t_all)]
        for c0 in range(0, t.size, 2000):
            tt = t[c0 : c0 + 2000]
            q = show.at(tt)
            q[..., :2] -= mo.offset(tt)[:, None, :]
            c = clearance_to(q.reshape(-1, 3), obs, np.full(q.shape[0] * q.shape[1], j))
            best = min(best, float(c.min()))
    return best


def one(data: dict, judge=None) -> dict:
    t0 = time.perf_counter()
    result = plan_show(show_from_data(data, str(FILE), FILE.parent))
    t1 = time.perf_counter()
    fl = pipeline.fly(result)
    t2 = time.perf_counter()
    obs = judge if judge is not None else result.setup.obstacles
    report = fl.report if judge is None else check_show(fl.show, obs, fl.limits)
    clear = next(c for c in report.checks if c.name == "clearance")
    mv = fl.show.info.get("moving_solids", {})
    return {
        "plan_s": t1 - t0,
        "time_and_check_s": t2 - t1,
        "flight_s": float(fl.show.duration),
        "check_safe": report.safe,
        "failed": [c.name for c in report.failed()],
        "min_clearance_bound_m": clear.worst,
        "min_clearance_dense_m": dense_clearance(fl.show, obs),
        "all_arrived": all(r["reached"] == result.setup.starts.shape[0] for r in result.scenes),
        "waited_s": mv.get("waited_s"),
        "waits": {r["record"]: r["wait_s"] for r in mv.get("phases", []) if r["wait_s"] > 0},
        "moving_clear": mv.get("clear"),
    }


def median_of(rows: list[dict]) -> dict:
    out = dict(rows[-1])
    for k in ("plan_s", "time_and_check_s"):
        out[k] = statistics.median(r[k] for r in rows)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    data = yaml.safe_load(FILE.read_text())
    moving = [one(data) for _ in range(a.runs)]
    still = json.loads(json.dumps(data))
    boat = still["obstacles"][0]
    _, x0, y0 = boat.pop("motion")["path"][0]
    boat.update(x=x0, y=y0)  # standing where its path begins
    judge = plan_show(show_from_data(data, str(FILE), FILE.parent)).setup.obstacles
    standing = [one(still, judge) for _ in range(a.runs)]
    m, s = median_of(moving), median_of(standing)
    print(
        json.dumps(
            {
                "runs": a.runs,
                "load": os.getloadavg()[0],
                "moving": m,
                "as_if_standing": s,
                "flight_ratio_moving_over_standing": m["flight_s"] / s["flight_s"],
            }
        )
    )


if __name__ == "__main__":
    main()
