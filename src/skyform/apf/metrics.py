"""Metrics of a plan: reachability, path length, oscillation, separation, clearance, timing.

The keys of :func:`compute_metrics` are the contract of ``skyform run --json``: keys may be
added, never renamed or dropped.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import KDTree

from skyform.geometry.neighbours import closest_pair_series
from skyform.geometry.obstacles import clearance, clearance_to

# Frames per chunk when scanning a whole trajectory (bounds temporary memory).
_CHUNK_POINTS = 2_000_000


NEAR_CELL = 5.0  # [m] the cell grid's side: frames with no pair this close use a k-d tree


def nearest_neighbour_series(trajectory: np.ndarray) -> np.ndarray:
    """Exact smallest pair distance at every frame, (frames,) [m]; inf with fewer than 2 drones.
    A compiled cell grid per frame (:func:`skyform.geometry.neighbours.closest_pair_series`),
    a k-d tree for a frame with no pair within ``NEAR_CELL``."""
    frames, n, _ = trajectory.shape
    if n < 2:
        return np.full(frames, np.inf)
    out, _, _ = closest_pair_series(trajectory, NEAR_CELL)
    for t in np.nonzero(~np.isfinite(out))[0]:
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


def _windows(frames: int, window: int):
    for t0 in range(0, frames, window):
        yield t0, min(frames, t0 + window)


def _max_displacement(block: np.ndarray) -> np.ndarray:
    """(n,) how far each drone gets from where it is in ``block[0]`` over the block [m]."""
    dev = block - block[0]
    return np.sqrt((dev * dev).sum(axis=-1)).max(axis=0)


def _sample_frames(frames: int, k: int = 9) -> np.ndarray:
    return np.unique(np.linspace(0, frames - 1, min(k, frames)).astype(np.intp))


def min_clearance(trajectory: np.ndarray, obstacles, window: int = 16) -> float:
    """Smallest true 3D distance from any drone, at any frame, to any solid obstacle [m].

    Exact, without evaluating every (frame, drone, obstacle): each solid lies inside its bounding
    cylinder (radius r, height h), so a drone's clearance is at least max(d - r, z - h), a
    1-Lipschitz bound. Over a window of frames a drone moves at most its largest displacement D
    from the window's first frame; entries whose bound minus D is not below the best clearance
    found so far cannot hold the minimum and are skipped; the rest are measured exactly at every
    frame of the window.
    """
    if obstacles.m == 0:
        return math.inf
    frames, n, _ = trajectory.shape
    m = obstacles.m
    if frames * n * m <= _CHUNK_POINTS:
        return float(clearance(trajectory.reshape(-1, 3), obstacles).min())
    best = min(float(clearance(trajectory[t], obstacles).min()) for t in _sample_frames(frames))
    ox, oy, r, h = obstacles.x, obstacles.y, obstacles.r, obstacles.h
    for t0, t1 in _windows(frames, window):
        block = trajectory[t0:t1]
        ref = block[0]
        d = np.hypot(ref[:, 0:1] - ox, ref[:, 1:2] - oy)
        bound = np.maximum(d - r, ref[:, 2:3] - h) - _max_displacement(block)[:, None]
        ci, cj = np.nonzero(bound < best + 1e-9)
        if ci.size == 0:
            continue
        pts = block[:, ci].reshape(-1, 3)
        c = clearance_to(pts, obstacles, np.tile(cj, t1 - t0))
        best = min(best, float(c.min()))
    return best


def min_pair_distance(trajectory: np.ndarray, window: int = 8) -> float:
    """Smallest distance between two drones over all frames [m], exact; inf with one drone.

    Like :func:`min_clearance`: over a window where no drone moves more than D from the window's
    first frame, only the pairs (from a k-d tree) closer than best + 2 D there can come closer
    than the best distance found so far; those are measured at every frame of the window.
    """
    frames, n, _ = trajectory.shape
    if n < 2:
        return math.inf
    best = math.inf
    for t in _sample_frames(frames):
        dist, _ = KDTree(trajectory[t]).query(trajectory[t], k=2)
        best = min(best, float(dist[:, 1].min()))
    for t0, t1 in _windows(frames, window):
        block = trajectory[t0:t1]
        reach = best + 2.0 * float(_max_displacement(block).max()) + 1e-9
        pairs = KDTree(block[0]).query_pairs(reach, output_type="ndarray")
        if pairs.size == 0:
            continue
        diff = block[:, pairs[:, 0]] - block[:, pairs[:, 1]]
        best = min(best, float(np.sqrt((diff * diff).sum(axis=-1)).min()))
    return best


def oscillation(trajectory: np.ndarray, min_step: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Heading reversals and total turning angle of each drone's path.

    The heading of a step is the direction of ``trajectory[t + 1] - trajectory[t]``; steps
    shorter than ``min_step`` [m] (a drone standing still) have none and are skipped, so a pause
    between two steps does not hide a turn. For each pair of consecutive steps of a drone the
    turning angle is atan2(|a x b|, a . b) in [0, pi].

    Returns
    -------
    reversals : (n,) int
        Consecutive step pairs that turn by more than 90 degrees (a . b < 0).
    turning : (n,) float
        Sum of the turning angles [rad].
    """
    frames, n, _ = trajectory.shape
    reversals = np.zeros(n, dtype=np.int64)
    turning = np.zeros(n)
    if frames < 3 or n == 0:
        return reversals, turning
    per = max(1, _CHUNK_POINTS // (4 * frames))
    for a in range(0, n, per):
        steps = np.diff(trajectory[:, a : a + per], axis=0)  # (T, c, 3)
        c = steps.shape[1]
        moving = _norm3(steps) > min_step
        # consecutive steps of a drone that both move
        both = moving[:-1] & moving[1:]
        dot, ang = _turn(steps[:-1], steps[1:])
        rev = np.count_nonzero((dot < 0) & both, axis=0)
        turn = np.add.reduce(np.where(both, ang, 0.0), axis=0)
        # a pause between two moving steps (rare): pair the steps either side of it
        resume = moving[1:] & ~moving[:-1]
        if resume.any():
            t_idx = np.arange(moving.shape[0])[:, None]
            last = np.maximum.accumulate(np.where(moving, t_idx, -1), axis=0)
            ti, ci = np.nonzero(resume)
            before = last[ti, ci]  # the last moving step before step ti + 1
            ok = before >= 0
            ti, ci, before = ti[ok] + 1, ci[ok], before[ok]
            d2, a2 = _turn(steps[before, ci], steps[ti, ci])
            rev += np.bincount(ci, d2 < 0, c).astype(rev.dtype)
            turn += np.bincount(ci, a2, c)
        reversals[a : a + c] = rev
        turning[a : a + c] = turn
    return reversals, turning


def _norm3(v: np.ndarray) -> np.ndarray:
    return np.hypot(np.hypot(v[..., 0], v[..., 1]), v[..., 2])


def _turn(u: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """u . w and the angle atan2(|u x w|, u . w) between vectors (..., 3)."""
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    dot = ux * wx + uy * wy + uz * wz
    cross = np.hypot(np.hypot(uy * wz - uz * wy, uz * wx - ux * wz), ux * wy - uy * wx)
    return dot, np.arctan2(cross, dot)


def _num(x: float) -> float | None:
    return None if not math.isfinite(x) else round(float(x), 6)


def compute_metrics(result, plan_safety: bool = True) -> dict:
    """The plan's metrics; with ``plan_safety`` False without the plan's continuous-time verdict
    (:func:`_safety_metrics`: the keys of :data:`PLAN_SAFETY_KEYS` are then absent)."""
    n = int(result.trajectory.shape[1])
    iters = result.iterations
    reached = int(np.count_nonzero(result.reached))
    min_sep = float(np.min(result.min_separation)) if iters >= 0 else math.inf
    if not math.isfinite(min_sep) and n >= 2:
        # no pair ever came within rho_rep: scan every frame (exact, see min_pair_distance)
        min_sep = min_pair_distance(result.trajectory)
    final_d = np.linalg.norm(result.trajectory[-1] - result.goals, axis=1)
    rev, turn = oscillation(result.trajectory)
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
        "min_obstacle_clearance_m": _num(_min_clearance(result)),
        "max_final_goal_distance_m": _num(float(final_d.max())),
        "local_minima": len(result.events),
        "local_minima_by_type": {
            str(k): sum(1 for e in result.events if e.type == k) for k in (0, 1, 2, 3)
        },
        "reversals_per_drone": _num(float(rev.mean())) if n else 0.0,
        "turning_rad": _num(float(turn.mean())) if n else 0.0,
        "min_altitude_m": _num(float(result.trajectory[..., 2].min())),
        "guard_stops": int(result.guard_stops),
        **(_safety_metrics(result) if plan_safety else {}),
    }


PLAN_SAFETY_KEYS = ("safe", "min_separation_continuous_m", "worst_pair",
                    "min_clearance_continuous_m", "worst_clearance", "min_distance_limit_m",
                    "min_clearance_limit_m")  # fmt: skip
"""The keys of the plan's verdict (:func:`skyform.safety.verdict.plan_safety`)."""


def _min_clearance(result) -> float:
    """:func:`min_clearance` at the frames; moving solids where they stand at the plan's clock
    (the frames themselves, not the segments between them)."""
    obs = result.setup.obstacles
    clock = getattr(result, "clock", None)
    if not obs.motions:
        return min_clearance(result.trajectory, obs)
    if clock is None:  # frames without times (a show's): the standing solids only
        fixed = np.nonzero(~obs.moving)[0]
        return min_clearance(result.trajectory, obs.subset(fixed)) if fixed.size else math.inf
    traj = result.trajectory
    fixed = np.nonzero(~obs.moving)[0]
    best = min_clearance(traj, obs.subset(fixed)) if fixed.size else math.inf
    for j in np.nonzero(obs.moving)[0].tolist():
        mo = obs.motions[j]
        assert mo is not None
        tau = np.asarray(clock, dtype=np.float64)[: traj.shape[0]]
        q = np.array(traj, dtype=np.float64, copy=True)
        q[..., :2] -= mo.offset(tau)[:, None, :]
        c = clearance_to(q.reshape(-1, 3), obs, np.full(q.shape[0] * q.shape[1], j))
        c = np.where(np.repeat(mo.active(tau), q.shape[1]), c, math.inf)
        best = min(best, float(c.min()) if c.size else math.inf)
    return best


def _safety_metrics(result) -> dict:
    """The plan's continuous-time verdict (skyform.safety.verdict.plan_safety) and the layer's
    counters."""
    from skyform.safety.verdict import plan_safety

    lim = result.scenario.limits
    obs = result.setup.obstacles
    clock = getattr(result, "clock", None)
    if not obs.motions:
        out = plan_safety(result, lim.min_distance, lim.min_clearance, lim.vertical_scale)
    elif clock is None:  # frames without times (a show's): the moving solids are met only
        # when the show is timed (skyform.show.moving), so the plan judges the standing ones
        from dataclasses import replace

        fixed = np.nonzero(~obs.moving)[0]
        out = plan_safety(replace(result, setup=replace(result.setup, obstacles=obs.subset(fixed))),
                          lim.min_distance, lim.min_clearance, lim.vertical_scale)  # fmt: skip
        if out["worst_clearance"] is not None:
            out["worst_clearance"][1] = int(fixed[out["worst_clearance"][1]])
        out["moving_solids"] = "not judged by the plan: the timed show's check judges them"
        out["safe"] = None  # not known before the show is timed (never reported as safe)
    else:  # moving solids: the standing ones as always, the moving ones on the plan's clock
        from dataclasses import replace

        from skyform.safety.moving import plan_clearance

        still = obs.subset(np.nonzero(~obs.moving)[0])
        out = plan_safety(replace(result, setup=replace(result.setup, obstacles=still)),
                          lim.min_distance, lim.min_clearance, lim.vertical_scale)  # fmt: skip
        fixed = np.nonzero(~obs.moving)[0]
        if out["worst_clearance"] is not None:  # the standing solid's index among all
            out["worst_clearance"][1] = int(fixed[out["worst_clearance"][1]])
        c, i, j, k = plan_clearance(result.trajectory, clock, obs)
        old = out["min_clearance_continuous_m"]
        if i >= 0 and (old is None or c < old):
            out["min_clearance_continuous_m"] = round(c, 6)
            out["worst_clearance"] = [result.setup.names[i], j, k]
        if c < lim.min_clearance - 1e-9:
            out["safe"] = False
    out["safety_interventions"] = int(getattr(result, "safety_interventions", 0))
    out["safety_deflections"] = int(getattr(result, "safety_deflections", 0))
    out["safety_held"] = int(getattr(result, "safety_held", 0))
    return out
