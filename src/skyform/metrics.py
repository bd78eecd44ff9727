"""Metrics of a plan: reachability, path length, separation, clearance, timing.

The keys of :func:`compute_metrics` are the contract of ``skyform run --json``: keys may be
added, never renamed or dropped.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import KDTree

from .obstacles import clearance

# Frames per chunk when scanning a whole trajectory (bounds temporary memory).
_CHUNK_POINTS = 2_000_000


def nearest_neighbour_series(trajectory: np.ndarray) -> np.ndarray:
    """Exact smallest pair distance at every frame, (frames,) [m]; inf with fewer than 2 drones."""
    frames, n, _ = trajectory.shape
    out = np.full(frames, np.inf)
    if n < 2:
        return out
    for t in range(frames):
        d, _ = KDTree(trajectory[t]).query(trajectory[t], k=2)
        out[t] = d[:, 1].min()
    return out


def separation_series(result) -> np.ndarray:
    """Smallest distance between two drones at each iteration [m], exact at every frame."""
    s = np.asarray(result.min_separation, dtype=np.float64)
    if np.isfinite(s).all():
        return s
    exact = s.copy()
    far = ~np.isfinite(s)
    exact[far] = nearest_neighbour_series(result.trajectory[far])
    return exact


def min_clearance(trajectory: np.ndarray, obstacles) -> float:
    """Smallest true 3D distance from any drone, at any frame, to any solid obstacle [m]."""
    if obstacles.m == 0:
        return math.inf
    frames, n, _ = trajectory.shape
    per = max(1, _CHUNK_POINTS // max(1, n * obstacles.m))
    best = math.inf
    for t0 in range(0, frames, per):
        pts = trajectory[t0 : t0 + per].reshape(-1, 3)
        best = min(best, float(clearance(pts, obstacles).min()))
    return best


def _num(x: float) -> float | None:
    return None if not math.isfinite(x) else round(float(x), 6)


def compute_metrics(result) -> dict:
    n = int(result.trajectory.shape[1])
    iters = result.iterations
    reached = int(np.count_nonzero(result.reached))
    min_sep = float(np.min(result.min_separation)) if iters >= 0 else math.inf
    if not math.isfinite(min_sep) and n >= 2:
        min_sep = float(nearest_neighbour_series(result.trajectory).min())
    final_d = np.linalg.norm(result.trajectory[-1] - result.goals, axis=1)
    return {
        "scenario": result.scenario.name,
        "method": result.method.value,
        "drones": n,
        "reached": reached,
        "reachability": reached / n if n else 0.0,
        "iterations": iters,
        "max_iterations": result.scenario.stop.max_iterations,
        "mean_path_length_m": _num(float(result.path_length.mean())),
        "step_time_ms": _num(1e3 * result.planning_time_s / max(iters, 1)),
        "planning_time_s": _num(result.planning_time_s),
        "min_separation_m": _num(min_sep),
        "min_obstacle_clearance_m": _num(min_clearance(result.trajectory, result.setup.obstacles)),
        "max_final_goal_distance_m": _num(float(final_d.max())),
        "local_minima": len(result.events),
        "local_minima_by_type": {
            str(k): sum(1 for e in result.events if e.type == k) for k in (1, 2, 3)
        },
    }
