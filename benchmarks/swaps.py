"""Antipodal swaps and crossing flows with the safety layer, against ORCA on the circle.

Prints one JSON object: per case drones arrived, closest continuous approach (linear motion
between iterations, exact), mean path length / straight line, iterations, planning wall time;
and ORCA (RVO2 through ``pyrvo``, the ``bench`` extra) on the 250-drone circle in the same run,
with the ratio of wall times. Cases (docs/method.md "Safety layer"):

- ``circle-250``: 250 drones evenly on a circle of radius 200 m at 20 m, each to its antipode
  (RVO2's Circle example);
- ``sphere-800``: RVO2-3D's Sphere example, a shell of radius 100 m, points closer than 3.5 m
  dropped, each to its antipode;
- ``crossing``: two flows of 5 x 5 drones at right angles through the same square;
- ``corridor``: two files of 10 drones head-on along one line.

Usage: ``python benchmarks/swaps.py [--cases circle-250,crossing] [--no-orca]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
from scipy.spatial import KDTree

from skyform.apf.planner import plan
from skyform.safety.verdict import min_separation_continuous
from skyform.scenario.load import scenario_from_data


def circle(n: int = 250, radius: float = 200.0, z: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    a = 2 * np.pi * np.arange(n) / n
    s = np.stack([radius * np.cos(a), radius * np.sin(a), np.full(n, z)], axis=1)
    g = s.copy()
    g[:, :2] *= -1
    return s, g


def sphere(radius: float = 100.0, spacing: float = 3.5, z0: float = 110.0):
    """RVO2-3D's Sphere example: rings every 0.1 rad of latitude, ``r / 2.5`` points on a ring of
    radius r; then every point closer than ``spacing`` to one kept before it is dropped. Centre
    at ``z0`` (the bottom 10 m up)."""
    pts = []
    for a in np.arange(0.0, np.pi, 0.1):
        z, r = radius * np.cos(a), radius * np.sin(a)
        k = int(np.ceil(r / 2.5))
        if k == 0:
            pts.append([[0.0, 0.0, z]])
            continue
        ph = 2 * np.pi * np.arange(k) / (r / 2.5)
        pts.append(np.stack([r * np.cos(ph), r * np.sin(ph), np.full(k, z)], axis=1))
    p = np.concatenate([np.asarray(q, dtype=float) for q in pts])
    keep = np.ones(len(p), bool)
    tree = KDTree(p)
    for i in range(len(p)):
        if keep[i]:
            for j in tree.query_ball_point(p[i], spacing):
                if j > i:
                    keep[j] = False
    p = p[keep]
    up = np.array([0.0, 0.0, z0])
    return p + up, up - p


def crossing(k: int = 5, spacing: float = 4.0, length: float = 60.0, z: float = 20.0):
    """Flow A along +x, flow B along +y, both k x k (lateral x vertical), through the origin."""
    off = (np.arange(k) - (k - 1) / 2) * spacing
    lat, ver = np.meshgrid(off, off, indexing="ij")
    lat, ver = lat.ravel(), ver.ravel() + z
    ha = length / 2
    sa = np.stack([np.full(lat.size, -ha), lat, ver], axis=1)
    ga = np.stack([np.full(lat.size, ha), lat, ver], axis=1)
    sb = np.stack([lat, np.full(lat.size, -ha), ver], axis=1)
    gb = np.stack([lat, np.full(lat.size, ha), ver], axis=1)
    return np.concatenate([sa, sb]), np.concatenate([ga, gb])


def corridor(k: int = 10, spacing: float = 4.0, length: float = 80.0, z: float = 20.0):
    x = np.arange(k) * spacing
    a = np.stack([-length / 2 - x, np.zeros(k), np.full(k, z)], axis=1)
    b = np.stack([length / 2 + x, np.zeros(k), np.full(k, z)], axis=1)
    return np.concatenate([a, b]), np.concatenate([b[::-1] * [1, 1, 1], a[::-1]])


def scenario(name: str, starts, goals, max_iterations: int, safety: bool = True):
    return scenario_from_data(
        {
            "name": name,
            "drones": [
                {"start": s.tolist(), "goal": g.tolist()}
                for s, g in zip(starts, goals, strict=True)
            ],
            "params": {"safety": safety},
            "stop": {"max_iterations": max_iterations},
        }
    )


def run_case(name: str, starts, goals, max_iterations: int, safety: bool = True) -> dict:
    scn = scenario(name, starts, goals, max_iterations, safety)
    # the layer runs inside the compiled step (stepper.motion_filter): its share of the wall time
    # is not separable; compare with --no-safety for the bare loop's time
    r = plan(scn)
    d, *_ = min_separation_continuous(r.trajectory)
    straight = np.linalg.norm(goals - starts, axis=1)
    return {
        "drones": int(starts.shape[0]),
        "arrived": int(r.reached.sum()),
        "closest_continuous_m": round(d, 4),
        "path_over_straight": round(float(r.path_length.sum() / straight.sum()), 4),
        "iterations": r.iterations,
        "wall_s": round(r.planning_time_s, 3),
        "safety_interventions": r.safety_interventions,
        "safety_deflections": r.safety_deflections,
        "safety_held": r.safety_held,
    }


def _positions(sim, n: int) -> np.ndarray:
    out = np.empty((n, 2))
    for i in range(n):
        v = sim.get_agent_position(i)
        out[i] = v.x, v.y
    return out


def orca_circle(starts, goals) -> dict:
    """RVO2 (pyrvo) with its Circle example's settings (time step 0.25 s, neighbour distance
    15 m, 10 neighbours, horizons 10 s, radius 1.5 m, max speed 2 m/s; preferred velocity toward
    the goal, unit length beyond 1 m). Runs until every agent is within 0.1 m of its goal
    (skyform's default tolerance); ``wall_s`` is that, ``wall_example_s`` the time until all are
    within the radius (the example's own stop), ``do_step_s`` the part spent in ``do_step``."""
    from pyrvo import RVOSimulator

    sim = RVOSimulator(0.25, 15.0, 10, 10.0, 10.0, 1.5, 2.0)
    n = starts.shape[0]
    for p in starts:
        sim.add_agent([float(p[0]), float(p[1])])
    g = goals[:, :2]
    t0 = time.perf_counter()
    steps, in_step, t_example = 0, 0.0, None
    pos = _positions(sim, n)
    traj = [pos]
    while steps < 20000:
        to = g - pos
        dist = np.linalg.norm(to, axis=1)
        if t_example is None and np.all(dist < 1.5):
            t_example = time.perf_counter() - t0
        if np.all(dist < 0.1):
            break
        v = np.where(dist[:, None] > 1.0, to / np.maximum(dist, 1e-12)[:, None], to)
        for i in range(n):
            sim.set_agent_pref_velocity(i, [float(v[i, 0]), float(v[i, 1])])
        a = time.perf_counter()
        sim.do_step()
        in_step += time.perf_counter() - a
        steps += 1
        pos = _positions(sim, n)  # read once per step: the driver's own cost kept to its least
        traj.append(pos)
    wall = time.perf_counter() - t0
    tr = np.array(traj)
    length = np.linalg.norm(np.diff(tr, axis=0), axis=-1).sum(axis=0)
    tr3 = np.concatenate([tr, np.zeros((*tr.shape[:2], 1))], axis=-1)
    best, *_ = min_separation_continuous(tr3)
    straight = np.linalg.norm(goals - starts, axis=1)
    return {
        "drones": n,
        "arrived": int((np.linalg.norm(g - pos, axis=1) < 0.1).sum()),
        "closest_continuous_m": round(best, 4),
        "path_over_straight": round(float(length.sum() / straight.sum()), 4),
        "steps": steps,
        "wall_s": round(wall, 3),
        "wall_example_s": None if t_example is None else round(t_example, 3),
        "do_step_s": round(in_step, 3),
    }


CASES = {
    "circle-250": (circle, 8000),
    "sphere-800": (sphere, 6000),
    "crossing": (crossing, 3000),
    "corridor": (corridor, 4000),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--no-orca", action="store_true")
    ap.add_argument("--no-safety", action="store_true", help="the bare loop, for comparison")
    a = ap.parse_args()
    out: dict = {"load": os.getloadavg()[0], "cases": {}}
    for name in a.cases.split(","):
        make, iters = CASES[name]
        s, g = make()
        out["cases"][name] = run_case(name, s, g, iters, not a.no_safety)
        print(name, json.dumps(out["cases"][name]), file=sys.stderr, flush=True)
    if not a.no_orca and "circle-250" in out["cases"]:
        s, g = circle()
        o = orca_circle(s, g)
        out["orca_circle-250"] = o
        ratio = out["cases"]["circle-250"]["wall_s"] / o["wall_s"]
        out["circle-250_wall_over_orca"] = round(ratio, 3)
        ex = o["wall_example_s"]
        if ex:
            out["circle-250_wall_over_orca_example_stop"] = round(
                out["cases"]["circle-250"]["wall_s"] / ex, 3
            )
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
