"""The clearance of a timed show from solids that move: drone and solid at the same instant.

On a sample piece [t_s, t_s+1] a drone flies the cubic p(t) of :mod:`skyform.core.curve`; a moving
solid stands translated by its offset o(t) (:class:`skyform.geometry.motion.Motion`), linear
between its breakpoints (the motion's knots and its window's ends). The clearance of the drone
from the moved solid is the clearance of q(t) = p(t) - o(t) from the solid where its packed
geometry stands. Each piece is cut at the breakpoints inside it, so on every sub-interval o is
linear and q is the cubic minus a straight line: q strays from its chord exactly as far as p
strays from its own, at most ``H^2 / 8 max|a|`` on a sub-interval of length H. The clearance is
1-Lipschitz, so on the chord it is at least ``(c_a + c_b - L) / 2`` (ends c_a, c_b, chord length
L), minus that deviation: a lower bound over the whole sub-interval, refined where it is below
the limit (:func:`skyform.geometry.obstacles.clearance_lower_bound`), violations too, so that
their worst value is tight. Sub-intervals where the
solid is absent are skipped; both ends of a window count as present. docs/method.md, "Moving
obstacles".
"""

from __future__ import annotations

import math

import numpy as np

from skyform.core import curve
from skyform.geometry.obstacles import ObstacleArrays, clearance_lower_bound, clearance_to

# [m] sub-intervals whose cheap bound (horizontal distance to the bounding circle) is above
# REPORT_FACTOR x the limit plus this are not computed exactly (their cheap bound is kept)
NEAR = 1.0
TIGHT = (
    1e-3  # [m] a violation's sub-intervals are refined until the bound is this close to the ends
)


def sub_intervals(t: np.ndarray, motion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pieces of the sample times ``t`` (k,) cut at the motion's breakpoints, keeping those
    where the solid is present: (piece (q,), u_a (q,), u_b (q,)), parameters in [0, 1] of the
    piece."""
    bp = motion.breakpoints()
    bp = bp[(bp > t[0]) & (bp < t[-1])]
    edges = np.unique(np.concatenate([t, bp]))
    a, b = edges[:-1], edges[1:]
    keep = motion.active(0.5 * (a + b))
    a, b = a[keep], b[keep]
    seg = np.clip(np.searchsorted(t, a, side="right") - 1, 0, t.size - 2)
    h = t[seg + 1] - t[seg]
    ua = np.clip((a - t[seg]) / h, 0.0, 1.0)
    ub = np.clip((b - t[seg]) / h, 0.0, 1.0)
    return seg, ua, ub


def moving_clearance(t, p, v, acc, obs: ObstacleArrays, limit: float, report: float,
                     depth: int = 3, chunk: int = 1_000_000):  # fmt: skip
    """Lower bounds of every drone's clearance from every moving solid of ``obs`` over the flown
    curve (sample times ``t`` (k,), positions ``p`` and spline velocities ``v`` (k, n, 3), the
    largest acceleration ``acc`` (k - 1, n) of each piece).

    Returns (rows, best): rows of (drone, obstacle, piece, lower bound, time) arrays where the
    bound is below ``limit``; best = (smallest bound, drone, obstacle, time) (inf, -1, -1, 0
    without moving solids). Bounds below ``report`` are refined until tight (TIGHT, or the
    refinement's depth); those above ``report`` + NEAR may be the cheap one."""
    rows: list[tuple[np.ndarray, ...]] = []
    best = (math.inf, -1, -1, 0.0)
    n = p.shape[1]
    found: list[tuple[np.ndarray, ...]] = []
    if t.size < 2 or n == 0:
        return rows, best
    for j in np.nonzero(obs.moving)[0].tolist():
        mo = obs.motions[j]
        assert mo is not None
        seg_all, ua_all, ub_all = sub_intervals(t, mo)
        per = max(1, chunk // n)
        for c0 in range(0, seg_all.size, per):
            sl = slice(c0, c0 + per)
            seg = np.repeat(seg_all[sl], n)
            ua, ub = np.repeat(ua_all[sl], n), np.repeat(ub_all[sl], n)
            drone = np.tile(np.arange(n), seg_all[sl].size)
            h = t[seg + 1] - t[seg]
            pa, pb, va, vb = p[seg, drone], p[seg + 1, drone], v[seg, drone], v[seg + 1, drone]
            a_max = acc[seg, drone]

            def at(item, u, pa=pa, pb=pb, va=va, vb=vb, h=h, seg=seg, ua=ua, ub=ub, mo=mo):
                uu = ua[item, None] + u * (ub[item, None] - ua[item, None])
                q = curve.hermite(
                    pa[item, None], pb[item, None], va[item, None], vb[item, None],
                    h[item, None, None], uu[..., None],
                )  # fmt: skip
                tt = t[seg[item], None] + uu * h[item, None]
                q[..., :2] -= mo.offset(tt.reshape(-1)).reshape(*tt.shape, 2)
                return q

            def dev(item, du, h=h, ua=ua, ub=ub, a_max=a_max):
                span = du * (ub[item] - ua[item]) * h[item]
                return span * span / 8.0 * a_max[item]

            # the cheap bound first: the horizontal distance to the bounding circle, on the chord
            ends = at(np.arange(seg.size), np.array([[0.0, 1.0]]) + np.zeros((seg.size, 1)))
            cheap = np.hypot(ends[..., 0] - obs.x[j], ends[..., 1] - obs.y[j]) - obs.r[j]
            length = curve.norm(ends[:, 1] - ends[:, 0])
            e = dev(np.arange(seg.size), np.ones(seg.size))
            lb = np.minimum(0.5 * (cheap[:, 0] + cheap[:, 1] - length) - e, cheap.min(axis=1))
            u = np.where(cheap[:, 0] <= cheap[:, 1], 0.0, 1.0)
            close = np.nonzero(lb < report + NEAR)[0]
            if close.size:

                def at_c(item, uu, close=close, at=at):
                    return at(close[item], uu)

                def dev_c(item, du, close=close, dev=dev):
                    return dev(close[item], du)

                lb_c, u_c = clearance_lower_bound(
                    at_c,
                    np.full(close.size, j),
                    dev_c,
                    obs,
                    max(limit, report),
                    depth=depth,
                    tight=TIGHT,
                )
                lb[close], u[close] = lb_c, u_c
            when = t[seg] + (ua + u * (ub - ua)) * h
            k = int(np.argmin(lb))
            if lb[k] < best[0]:
                best = (float(lb[k]), int(drone[k]), j, float(when[k]))
            bad = lb < limit
            if bad.any():
                found.append((drone[bad], np.full(int(bad.sum()), j), seg[bad], lb[bad], when[bad]))
    if found:
        # one row per (drone, obstacle, piece): the smallest bound of its sub-intervals
        d, o, sg, val, tm = (np.concatenate(c) for c in zip(*found, strict=True))
        order = np.lexsort((val, sg, o, d))
        d, o, sg, val, tm = d[order], o[order], sg[order], val[order], tm[order]
        first = np.ones(d.size, dtype=bool)
        first[1:] = (d[1:] != d[:-1]) | (o[1:] != o[:-1]) | (sg[1:] != sg[:-1])
        rows.append((d[first], o[first], sg[first], val[first], tm[first]))
    return rows, best


def segment_bounds(traj: np.ndarray, tau: np.ndarray, obs: ObstacleArrays, j: int) -> np.ndarray:
    """Lower bounds of the clearance from moving solid ``j`` of frames ``traj`` (k, n, 3) flown
    as straight segments, frame k at time ``tau[k]``: (k - 1, n) one per segment ((1, n) at the
    frame itself when k = 1), inf where the solid is absent (:func:`plan_clearance`)."""
    mo = obs.motions[j]
    assert mo is not None
    k1, n = traj.shape[0], traj.shape[1]
    off = mo.offset(tau)
    q = np.array(traj, dtype=np.float64, copy=True)
    q[..., :2] -= off[:, None, :]
    c = clearance_to(q.reshape(-1, 3), obs, np.full(k1 * n, j)).reshape(k1, n)
    on = mo.active(tau)
    if k1 == 1:
        return np.where(on[:, None], c, np.inf)
    length = np.linalg.norm(np.diff(q, axis=0), axis=2)
    lb = np.minimum(0.5 * (c[:-1] + c[1:] - length), np.minimum(c[:-1], c[1:]))
    bp = mo.breakpoints()
    inside = (np.searchsorted(bp, tau[1:], side="left")
              - np.searchsorted(bp, tau[:-1], side="right")) > 0  # fmt: skip
    step = np.linalg.norm(np.diff(off, axis=0), axis=1)
    lb = lb - np.where(inside, 0.5 * mo.speed * np.diff(tau) + 0.5 * step, 0.0)[:, None]
    touch = on[:-1] | on[1:] | inside
    return np.where(touch[:, None], lb, np.inf)


def plan_clearance(traj: np.ndarray, clock: np.ndarray, obs: ObstacleArrays):
    """The plan's clearance from its moving solids, flown as straight segments between
    iterations on the planner's clock (frame k at ``clock[k]``): (lower bound, drone, obstacle,
    frame), (inf, -1, -1, -1) without moving solids.

    On a segment q = p - o is straight where o is (no breakpoint inside): the chord bound
    (c_a + c_b - L) / 2 holds; a segment with a breakpoint inside also loses half the solid's
    largest displacement over it (o strays at most that far from its chord). A window is
    taken as open over every segment that touches it."""
    best = (math.inf, -1, -1, -1)
    k1, n = traj.shape[0], traj.shape[1]
    tau = np.asarray(clock, dtype=np.float64)[:k1]
    if k1 == 0 or n == 0 or tau.size < k1:
        return best
    for j in np.nonzero(obs.moving)[0].tolist():
        lb = segment_bounds(traj, tau, obs, j)
        r, i = np.unravel_index(int(np.argmin(lb)), lb.shape)
        if lb[r, i] < best[0]:
            best = (float(lb[r, i]), int(i), j, int(r))
    return best
