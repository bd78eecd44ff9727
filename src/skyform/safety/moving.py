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
from skyform.core.jit import njit
from skyform.geometry.obstacles import (
    ObstacleArrays,
    clearance_lower_bound,
    clearance_normal_one,
    clearance_to,
)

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


CELL_CAP = 4096  # cells a window's branch and bound keeps at once (more: taken at their bound)
EVAL_CAP = 200_000  # clearance evaluations per item; beyond it, the open cells at their bound


@njit
def offset_at(times, offs, t):
    """The offset (dx, dy) of a motion with knots ``times`` (K,) and offsets ``offs`` (K, 2) at
    ``t`` [s]: piecewise linear, held at the ends (zero without knots)."""
    K = times.shape[0]
    if K == 0:
        return 0.0, 0.0
    if t <= times[0]:
        return offs[0, 0], offs[0, 1]
    if t >= times[K - 1]:
        return offs[K - 1, 0], offs[K - 1, 1]
    k = np.searchsorted(times, t, side="right") - 1
    w = (t - times[k]) / (times[k + 1] - times[k])
    return (offs[k, 0] + w * (offs[k + 1, 0] - offs[k, 0]),
            offs[k, 1] + w * (offs[k + 1, 1] - offs[k, 1]))  # fmt: skip


@njit
def window_clearance(a, b, pad, t0, t1, times, offs, oi, of, poly, j, need, tight):
    """Lower bounds of the clearance of the segments ``a[k] -> b[k]`` (k, 3), less ``pad[k]``,
    from moving solid ``j`` at every instant of the windows ``[t0[k], t1[k]]`` [s] (``t1`` may
    be inf; an empty window gives inf): a drone somewhere on the segment at an unknown moment
    of its window (docs/method.md, "Return to home", "Moving solids").

    The solid stands at offset o(tau) (knots ``times``, ``offs``), so the clearance of x at
    tau is that of q = x - o(tau) from the solid where it is packed, and over the window the
    q are the segment minus the polyline of the offsets (held at the ends). Per leg of the
    polyline, a branch and bound over (u along the segment, w along the leg): on a cell the
    clearance is at least its value at the centre less half the cell's extent in q (``du L_x +
    dw L_o`` over 2; the clearance is 1-Lipschitz). A cell is taken at that bound when it is at
    least ``need``, or within ``tight`` of the smallest value seen at a centre, or smaller
    than ``tight``; else it is cut in two along its longer side. The minimum of the bounds of
    a partition is a lower bound of the minimum. Returns (bounds (k,), the time of each
    one's worst cell (k,))."""
    k = a.shape[0]
    out = np.full(k, np.inf)
    when = np.zeros(k)
    K = times.shape[0]
    cells = np.empty((CELL_CAP, 4))
    for it in range(k):
        lo, hi = t0[it], t1[it]
        if not hi >= lo:
            continue
        # the offsets' polyline over [lo, hi]: its ends (held) and the knots inside
        ts = [lo]
        for q in range(K):
            if times[q] > lo and times[q] < hi:
                ts.append(times[q])
        ts.append(hi if hi < np.inf else max(lo, times[K - 1] if K else lo))
        lx = math.sqrt((b[it, 0] - a[it, 0]) ** 2 + (b[it, 1] - a[it, 1]) ** 2
                       + (b[it, 2] - a[it, 2]) ** 2)  # fmt: skip
        best_c = np.inf  # the smallest value at a centre
        res = np.inf
        res_t = lo
        evals = 0
        for g in range(len(ts) - 1):
            ta, tb = ts[g], ts[g + 1]
            oax, oay = offset_at(times, offs, ta)
            obx, oby = offset_at(times, offs, tb)
            lo_ = math.sqrt((obx - oax) ** 2 + (oby - oay) ** 2)
            top = 0
            cells[0, 0], cells[0, 1], cells[0, 2], cells[0, 3] = 0.0, 1.0, 0.0, 1.0
            top = 1
            while top > 0:
                top -= 1
                u0, u1, w0, w1 = cells[top, 0], cells[top, 1], cells[top, 2], cells[top, 3]
                u, w = 0.5 * (u0 + u1), 0.5 * (w0 + w1)
                x = a[it, 0] + u * (b[it, 0] - a[it, 0]) - (oax + w * (obx - oax))
                y = a[it, 1] + u * (b[it, 1] - a[it, 1]) - (oay + w * (oby - oay))
                z = a[it, 2] + u * (b[it, 2] - a[it, 2])
                c = clearance_normal_one(oi, of, poly, j, x, y, z)[0] - pad[it]
                evals += 1
                best_c = min(best_c, c)
                ext_u, ext_w = (u1 - u0) * lx, (w1 - w0) * lo_
                lb = c - 0.5 * (ext_u + ext_w)
                done = (lb >= need or lb >= best_c - tight or ext_u + ext_w <= tight
                        or top + 2 > CELL_CAP or evals >= EVAL_CAP)  # fmt: skip
                if done:
                    if lb < res:
                        res, res_t = lb, ta + w * (tb - ta)
                    continue
                if ext_u >= ext_w:
                    cells[top, 0], cells[top, 1], cells[top, 2], cells[top, 3] = u0, u, w0, w1
                    cells[top + 1, 0], cells[top + 1, 1] = u, u1
                    cells[top + 1, 2], cells[top + 1, 3] = w0, w1
                else:
                    cells[top, 0], cells[top, 1], cells[top, 2], cells[top, 3] = u0, u1, w0, w
                    cells[top + 1, 0], cells[top + 1, 1] = u0, u1
                    cells[top + 1, 2], cells[top + 1, 3] = w, w1
                top += 2
        out[it] = res
        when[it] = res_t
    return out, when
