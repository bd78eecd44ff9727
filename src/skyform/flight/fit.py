"""Fewer segments: the timed curve refitted with as few cubic Bézier pieces as a tolerance allows.

A timed show flies the cubic Hermite pieces between its samples (:mod:`skyform.core.curve`). A fleet
pays for every piece (Skybrush's binary trajectory holds at most 65,535 bytes per drone, about
21 bytes per cubic piece, see :func:`skyform.io.export.trajectory_sizes`). :func:`fit_show` keeps a
subset of the samples as *knots*; between two knots ``a < b`` every drone flies the one cubic
Hermite piece with the positions and velocities of the timed curve at ``a`` and ``b``. A knot
interval is accepted when, for every drone,

- its distance from the timed curve is at most ``tolerance_m``, measured at every sample between
  the knots and at the quarter, half and three-quarter points of every timed piece between them;
- and, when ``limits`` are given, its speed (horizontal, vertical), acceleration and altitude
  bounds (:func:`skyform.core.curve.segment_bounds`) stay within those limits (never below the
  ground);

and is made as long as possible greedily (doubling, then bisection). The knots are shared by all
drones, so the result is again a :class:`~skyform.core.timed.TimedShow` with one time base: the
safety check then judges exactly the fitted curve that is exported. Segment boundaries
(takeoff, show, landing, scenes) are always knots.
"""

from __future__ import annotations

import numpy as np

from skyform.core import curve
from skyform.core.curve import hermite
from skyform.core.jit import njit
from skyform.core.timed import TimedShow

_U = np.array([0.25, 0.5, 0.75])


def _interval_ok(p, v, t, a: int, b: int, tol: float, limits) -> bool:
    """Whether the one piece from knot ``a`` to knot ``b`` fits (module docstring): the
    deviation test compiled with an early exit (:func:`_within`, the same points and arithmetic
    as :func:`_interval_ok_numpy`), then the limits."""
    if not _within(p, v, t, a, b, float(tol)):
        return False
    return _limits_ok(p, v, t, a, b, limits)


def _limits_ok(p, v, t, a: int, b: int, limits) -> bool:
    if limits is None:
        return True
    h = t[b] - t[a]
    pa, pb, va, vb = p[a], p[b], v[a], v[b]
    sxy, sz, acc, zmax, zmin = curve.segment_bounds(pa, pb, va, vb, h)
    return not (
        sxy.max() > limits.max_speed_xy
        or sz.max() > limits.max_speed_z
        or acc.max() > limits.max_acceleration
        or zmin.min() < min(limits.min_altitude, float(np.minimum(pa[:, 2], pb[:, 2]).min()))
        or zmax.max() > limits.max_altitude
    )


@njit
def _within(p, v, t, a, b, tol):
    """Every drone's piece a -> b within ``tol`` of the timed curve at the samples a..b and at
    the quarter points of every timed piece between them (stops at the first that is not)."""
    h = t[b] - t[a]
    n = p.shape[1]
    for i in range(n):
        for r in range(a, b + 1):
            for q in range(4):
                if q > 0 and r == b:
                    break
                if q == 0:
                    tr = t[r]
                else:
                    uq = 0.25 * q
                    tr = t[r] + uq * (t[r + 1] - t[r])
                uu = (tr - t[a]) / h
                d2 = 0.0
                for c in range(3):
                    f = hermite(p[a, i, c], p[b, i, c], v[a, i, c], v[b, i, c], h, uu)
                    if q == 0:
                        ref = p[r, i, c]
                    else:
                        hr = t[r + 1] - t[r]
                        pr, vr = p[r, i, c], v[r, i, c]
                        ref = hermite(pr, p[r + 1, i, c], vr, v[r + 1, i, c], hr, uq)
                    d2 += (f - ref) * (f - ref)
                if np.sqrt(d2) > tol:
                    return False
    return True


def _interval_ok_numpy(p, v, t, a: int, b: int, tol: float, limits) -> bool:
    """:func:`_interval_ok` in numpy over all drones at once (the reference)."""
    h = t[b] - t[a]
    pa, pb, va, vb = p[a], p[b], v[a], v[b]
    # the timed curve at the samples a..b and inside each of its pieces
    ts = t[a : b + 1]
    pts = [p[a : b + 1]]
    tt = [ts]
    if b - a >= 1:
        hh = np.diff(ts)[:, None, None]
        for u in _U:
            pts.append(curve.hermite(p[a:b], p[a + 1 : b + 1], v[a:b], v[a + 1 : b + 1], hh, u))
            tt.append(ts[:-1] + u * hh[:, 0, 0])
    ref = np.concatenate(pts)
    uu = ((np.concatenate(tt) - t[a]) / h)[:, None, None]
    fit = curve.hermite(pa[None], pb[None], va[None], vb[None], h, uu)
    if float(curve.norm(fit - ref).max()) > tol:
        return False
    if limits is not None:
        sxy, sz, acc, zmax, zmin = curve.segment_bounds(pa, pb, va, vb, h)
        if (
            sxy.max() > limits.max_speed_xy
            or sz.max() > limits.max_speed_z
            or acc.max() > limits.max_acceleration
            or zmin.min() < min(limits.min_altitude, float(np.minimum(pa[:, 2], pb[:, 2]).min()))
            or zmax.max() > limits.max_altitude
        ):
            return False
    return True


def fit_knots(show: TimedShow, tolerance_m: float, limits=None) -> np.ndarray:
    """Indices of the samples kept as knots (first and last always; segment bounds too)."""
    t = np.asarray(show.times, dtype=np.float64)
    p = np.asarray(show.positions, dtype=np.float64)
    v = show.curve_velocities()
    k = t.size
    if k <= 2:
        return np.arange(k)
    forced = {k - 1}
    for _, t0, t1 in show.segments:
        for x in (t0, t1):
            i = int(np.argmin(np.abs(t - x)))
            if 0 < i < k - 1 and abs(t[i] - x) < 1e-6:
                forced.add(i)
    stops = sorted(forced)
    knots = [0]
    a = 0
    for stop in stops:
        while a < stop:
            # gallop: the longest interval from a that fits, up to the next forced knot
            good, step = a + 1, 1
            bad = None
            while True:
                b = min(a + 2 * step, stop)
                if b <= good:
                    break
                if _interval_ok(p, v, t, a, b, tolerance_m, limits):
                    good, step = b, 2 * step
                    if b == stop:
                        break
                else:
                    bad = b
                    break
            if bad is not None:
                lo, hi = good, bad
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    if _interval_ok(p, v, t, a, mid, tolerance_m, limits):
                        lo = mid
                    else:
                        hi = mid
                good = lo
            knots.append(good)
            a = good
    return np.asarray(knots, dtype=np.intp)


def fit_show(show: TimedShow, tolerance_m: float = 0.05, limits=None) -> TimedShow:
    """``show`` with as few cubic pieces as ``tolerance_m`` [m] allows (module docstring).

    ``info["fit"]`` records the tolerance, the pieces before and after and the largest
    deviation measured.
    """
    if not (tolerance_m > 0):
        raise ValueError(f"tolerance_m must be > 0, got {tolerance_m!r}")
    knots = fit_knots(show, tolerance_m, limits)
    v = show.curve_velocities()
    info = dict(show.info)
    info["fit"] = {
        "tolerance_m": float(tolerance_m),
        "pieces_before": int(show.n_samples - 1),
        "pieces_after": int(knots.size - 1),
    }
    return TimedShow(
        times=show.times[knots],
        positions=show.positions[knots],
        names=show.names,
        colors=show.colors,
        duration=show.duration,
        velocities=v[knots],
        info=info,
        lights=show.lights,
        segments=show.segments,
    )


def deviation(fitted: TimedShow, timed: TimedShow, per_piece: int = 4) -> float:
    """Largest distance between the two shows' flown curves at the timed samples and
    ``per_piece - 1`` points inside each timed piece [m] (to verify a fit)."""
    t = timed.times
    if t.size < 2:
        return float(curve.norm(fitted.at(t) - timed.at(t)).max())
    u = np.arange(per_piece) / per_piece
    ts = np.concatenate([(t[:-1, None] + u * np.diff(t)[:, None]).ravel(), t[-1:]])
    return float(curve.norm(fitted.at(ts) - timed.at(ts)).max())
