"""The plan's verdict in continuous time: exact closest approaches of drones moving straight
between iterations, and a rigorous lower bound of their clearance from solids."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import KDTree

from skyform.core.downwash import squash
from skyform.core.jit import njit
from skyform.geometry.obstacles import ObstacleArrays, clearance, clearance_normal_one


# --- continuous-time measurements --------------------------------------------------------------
@njit
def _closest_linear(traj, t0, t1, ci, ck, best, bi, bk, bt, sz):
    """Closest approach of drones ci[e], ck[e] moving linearly between consecutive frames
    t0..t1 (segments t0 -> t0+1, ..., t1-1 -> t1), with z times ``sz`` (the downwash
    ellipsoid's squash, 1 for a sphere); updates best (1,) and its pair/frame."""
    for t in range(t0, t1):
        for e in range(ci.shape[0]):
            i, k = ci[e], ck[e]
            r0x = traj[t, i, 0] - traj[t, k, 0]
            r0y = traj[t, i, 1] - traj[t, k, 1]
            r0z = (traj[t, i, 2] - traj[t, k, 2]) * sz
            vx = (traj[t + 1, i, 0] - traj[t + 1, k, 0]) - r0x
            vy = (traj[t + 1, i, 1] - traj[t + 1, k, 1]) - r0y
            vz = (traj[t + 1, i, 2] - traj[t + 1, k, 2]) * sz - r0z
            v2 = vx * vx + vy * vy + vz * vz
            u = 0.0
            if v2 > 0.0:
                u = -(r0x * vx + r0y * vy + r0z * vz) / v2
                u = min(max(u, 0.0), 1.0)
            x, y, z = r0x + u * vx, r0y + u * vy, r0z + u * vz
            d = math.sqrt(x * x + y * y + z * z)
            if d < best[0]:
                best[0] = d
                bi[0], bk[0], bt[0] = i, k, t


def min_separation_continuous(
    traj: np.ndarray, window: int = 16, vscale: float = 1.0
) -> tuple[float, int, int, int]:
    """Exact smallest distance between two drones over a plan flown as straight segments between
    consecutive frames (all drones together), and where: ``(distance, i, k, frame)``, the frame
    the segment starts at. ``(inf, -1, -1, -1)`` for fewer than two drones. ``vscale`` < 1: the
    downwash ellipsoid's distance (z times ``vscale``, :mod:`skyform.core.downwash`; the squash
    maps straight segments to straight segments, so the closest approach stays exact).

    Pairs from a k-d tree per window of frames: a pair closer than the best so far ``U``
    anywhere in a window was within ``U + 2 D`` at its first frame (``D`` the largest
    displacement of any drone from that frame within the window). Never an n x n matrix.
    """
    traj = np.ascontiguousarray(traj, dtype=np.float64)
    f, n = traj.shape[0], traj.shape[1]
    if n < 2:
        return math.inf, -1, -1, -1
    first = squash(traj[0], vscale)
    dd, ii = KDTree(first).query(first, k=2)
    best = np.array([float(dd[:, 1].min())])
    bi, bk, bt = np.array([-1]), np.array([-1]), np.array([-1])
    j = int(np.argmin(dd[:, 1]))
    bi[0], bk[0], bt[0] = min(j, int(ii[j, 1])), max(j, int(ii[j, 1])), 0
    if f == 1:
        return float(best[0]), int(bi[0]), int(bk[0]), 0
    for a in range(0, f - 1, window):
        b = min(a + window, f - 1)
        disp = traj[a : b + 1] - traj[a]
        dmax = float(np.sqrt(np.max(np.einsum("tij,tij->ti", disp, disp))))
        # (a squashed displacement is no longer than dmax: the radius still covers every pair)
        pr = KDTree(squash(traj[a], vscale)).query_pairs(best[0] + 2 * dmax, output_type="ndarray")
        pr = pr.reshape(-1, 2)
        if pr.shape[0]:
            ci = pr[:, 0].astype(np.int64)
            ck = pr[:, 1].astype(np.int64)
            _closest_linear(traj, a, b, ci, ck, best, bi, bk, bt, float(vscale))
    return float(best[0]), int(bi[0]), int(bk[0]), int(bt[0])


@njit
def _segment_clearance(traj, oi, of, poly, floor, best, bi, bj, bt, loose):
    """Lower bound of the clearance of every drone's straight segment from every solid; only
    segments whose Lipschitz bound falls below ``floor`` are minimised (golden section: the
    distance to a convex solid is convex along a line; the result is the bracket's value minus
    the bracket's length, so a rigorous lower bound)."""
    f, n, m = traj.shape[0], traj.shape[1], oi.shape[0]
    gr = (math.sqrt(5.0) - 1.0) / 2.0
    for t in range(f - 1):
        for i in range(n):
            ax, ay, az = traj[t, i, 0], traj[t, i, 1], traj[t, i, 2]
            ux = traj[t + 1, i, 0] - ax
            uy = traj[t + 1, i, 1] - ay
            uz = traj[t + 1, i, 2] - az
            L = math.sqrt(ux * ux + uy * uy + uz * uz)
            for j in range(m):
                ca = clearance_normal_one(oi, of, poly, j, ax, ay, az)[0]
                cb = clearance_normal_one(oi, of, poly, j, ax + ux, ay + uy, az + uz)[0]
                low = 0.5 * (ca + cb - L)
                if low >= min(floor, best[0]):
                    if low < loose[0]:  # not resolved: its chord bound stands for it
                        loose[0] = low
                        loose[1], loose[2], loose[3] = i, j, t
                    continue
                lo, hi = 0.0, 1.0
                x1 = hi - gr * (hi - lo)
                x2 = lo + gr * (hi - lo)
                f1 = clearance_normal_one(
                    oi, of, poly, j, ax + x1 * ux, ay + x1 * uy, az + x1 * uz
                )[0]
                f2 = clearance_normal_one(
                    oi, of, poly, j, ax + x2 * ux, ay + x2 * uy, az + x2 * uz
                )[0]
                for _ in range(60):
                    if f1 <= f2:
                        hi, x2, f2 = x2, x1, f1
                        x1 = hi - gr * (hi - lo)
                        f1 = clearance_normal_one(
                            oi, of, poly, j, ax + x1 * ux, ay + x1 * uy, az + x1 * uz
                        )[0]
                    else:
                        lo, x1, f1 = x1, x2, f2
                        x2 = lo + gr * (hi - lo)
                        f2 = clearance_normal_one(
                            oi, of, poly, j, ax + x2 * ux, ay + x2 * uy, az + x2 * uz
                        )[0]
                v = min(f1, f2, ca, cb) - L * (hi - lo)
                if v < best[0]:
                    best[0] = v
                    bi[0], bj[0], bt[0] = i, j, t


def min_clearance_continuous(
    traj: np.ndarray, obstacles, floor: float = math.inf
) -> tuple[float, int, int, int]:
    """A rigorous lower bound of the smallest clearance [m] of any drone's straight segment from
    any solid, and where: ``(clearance, drone, obstacle, frame)``. Only values below ``floor``
    are resolved exactly; above it the result may be a looser bound that is still >= floor.
    ``(inf, -1, -1, -1)`` without obstacles."""
    o = ObstacleArrays.of(obstacles)
    if o.m == 0 or traj.shape[1] == 0:
        return math.inf, -1, -1, -1
    traj = np.ascontiguousarray(traj, dtype=np.float64)
    best = np.array([math.inf])
    bi, bj, bt = np.array([-1]), np.array([-1]), np.array([-1])
    if traj.shape[0] == 1:
        c = clearance(traj[0], o)
        idx = np.unravel_index(int(np.argmin(c)), c.shape)
        return float(c[idx]), int(idx[0]), int(idx[1]), 0
    loose = np.array([math.inf, -1.0, -1.0, -1.0])
    _segment_clearance(traj, *o.table, float(floor), best, bi, bj, bt, loose)
    if loose[0] < best[0]:  # nothing resolved (all above floor): the smallest chord bound
        return float(loose[0]), int(loose[1]), int(loose[2]), int(loose[3])
    return float(best[0]), int(bi[0]), int(bj[0]), int(bt[0])


def plan_safety(
    result, min_distance: float, min_clearance: float, vertical_scale: float = 1.0
) -> dict:
    """The plan's verdict, flown as straight segments between iterations: ``safe``, the closest
    pair (the downwash ellipsoid's distance with ``vertical_scale`` < 1) and clearance in
    continuous time, and where the worst are."""
    traj = result.trajectory
    names = result.setup.names
    d, i, k, t = min_separation_continuous(traj, vscale=vertical_scale)
    c, ci, cj, ct = min_clearance_continuous(traj, result.setup.obstacles, floor=min_clearance)
    ground = float(traj[..., 2].min()) if traj.size else 0.0
    safe = (d >= min_distance - 1e-9) and (c >= min_clearance - 1e-9) and ground >= -1e-12
    out = {
        "safe": bool(safe),
        "min_separation_continuous_m": None if not math.isfinite(d) else round(d, 6),
        "worst_pair": None if i < 0 else [names[i], names[k], t],
        "min_clearance_continuous_m": None if not math.isfinite(c) else round(c, 6),
        "worst_clearance": None if ci < 0 else [names[ci], cj, ct],
        "min_distance_limit_m": float(min_distance),
        "min_clearance_limit_m": float(min_clearance),
    }
    return out
