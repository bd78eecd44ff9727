"""From iterations to seconds: timed trajectories under speed and acceleration limits.

The planner gives positions per *iteration*. A drone flies *time*. :func:`time_synchronous` turns a
:class:`~skyform.apf.planner.PlanResult` into a :class:`TimedShow` in four steps (docs/method.md,
"Timing"):

1. **Smoothing, re-checked.** Every drone's sequence of iteration positions is smoothed by a
   Gaussian along the iterations (APF paths zig-zag at the scale of one step). The smoothed
   frames are checked against the raw ones, frame by frame: no pair of drones within the guard
   distance and no drone-obstacle clearance within it may get worse than the raw plan's by more
   than ``tolerance_m``. Where it would, that drone is put back on its raw path over a window
   around the offending frames (with a linear blend at the window's edges), and the check is
   repeated until nothing is worse.
2. **A common path parameter.** All drones share one parameter ``s`` (the iteration index, made
   continuous by a Catmull-Rom cubic through each drone's frames), so every iteration takes the
   same time for every drone and the spacing the planner had at each iteration holds in time.
3. **A speed profile ``s(t)``** as fast as the limits allow: per iteration, the largest
   horizontal and vertical rate of any drone caps ``ds/dt``; the acceleration
   ``P'' (ds/dt)^2 + P' d2s/dt2`` of every drone stays within the limit by a forward and a
   backward pass over the iterations (time-optimal path parameterisation with a conservative
   split of the acceleration budget). The show starts and ends at rest.
4. **Samples** at ``rate_hz``; what flies between samples is the C2 cubic spline through them
   (:mod:`skyform.core.curve`). Its speeds and accelerations are measured, and if they exceed a
   limit
   the profile is recomputed with that limit scaled down, so the output respects the limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skyform.core import curve
from skyform.core.curve import CHUNK_POINTS, frame_distances
from skyform.core.jit import njit
from skyform.core.timed import TimedShow
from skyform.scenario.model import Limits

CURVE_SHARE = 0.95  # share of the acceleration limit that curvature may take at full speed


# --- 2./3. the common path parameter and the speed profile -----------------------------------


def tangents(q: np.ndarray) -> np.ndarray:
    """Catmull-Rom tangents dP/ds at the frames (s = iteration) [m per iteration]."""
    m = np.empty_like(q)
    m[1:-1] = 0.5 * (q[2:] - q[:-2])
    m[0] = q[1] - q[0]
    m[-1] = q[-1] - q[-2]
    return m


PER_DRONE_MAX = 500  # up to this many drones the profile keeps every drone's own curvature
# and speed per segment (the transition bound of speed_profile); above, the largest over drones


def _knot_bounds(
    q: np.ndarray, m: np.ndarray, per_drone: bool | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per iteration segment, over all drones: the largest |dP/ds| horizontally, vertically and in
    3D (bounds from the control points), and the largest |d2P/ds2| (exact: it is linear). With
    ``per_drone`` (default: up to PER_DRONE_MAX drones) the 3D |dP/ds| and |d2P/ds2| are
    returned per drone, (segs, n)."""
    segs = q.shape[0] - 1
    n = q.shape[1]
    if per_drone is None:
        per_drone = 1 < n <= PER_DRONE_MAX  # one drone: its own bounds are the largest
    bxy, bz = np.empty(segs), np.empty(segs)
    b3, a = (np.empty((segs, n)) if per_drone else np.empty(segs) for _ in range(2))
    per = max(1, CHUNK_POINTS // max(1, n))
    for k0 in range(0, segs, per):
        k1 = min(segs, k0 + per)
        pa, pb, va, vb = q[k0:k1], q[k0 + 1 : k1 + 1], m[k0:k1], m[k0 + 1 : k1 + 1]
        c = curve.velocity_controls(pa, pb, va, vb, 1.0)
        bxy[k0:k1] = np.max([np.hypot(x[..., 0], x[..., 1]).max(axis=1) for x in c], axis=0)
        bz[k0:k1] = np.max([np.abs(x[..., 2]).max(axis=1) for x in c], axis=0)
        v3 = np.max([curve.norm(x) for x in c], axis=0)
        a0, a1 = curve.end_accelerations(pa, pb, va, vb, 1.0)
        ac = np.maximum(curve.norm(a0), curve.norm(a1))
        b3[k0:k1] = v3 if per_drone else v3.max(axis=1)
        a[k0:k1] = ac if per_drone else ac.max(axis=1)
    return bxy, bz, b3, a


def _div(num: float, den: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.inf)


@dataclass(frozen=True)
class Profile:
    """A speed profile over the path parameter: ``x = (ds/dt)^2`` at grid nodes ``s_j = j ds``,
    linear in ``s`` between nodes (constant ``d2s/dt2``), and the node times."""

    ds: float
    x: np.ndarray  # (J,) [1/s^2]
    t: np.ndarray  # (J,) [s]

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def s_at(self, times: np.ndarray) -> np.ndarray:
        """Path parameter at the given times (clipped to the path)."""
        times = np.asarray(times, dtype=np.float64)
        j = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, self.t.size - 2)
        dt = np.clip(times - self.t[j], 0.0, self.t[j + 1] - self.t[j])
        sd = np.sqrt(self.x[j])
        acc = (self.x[j + 1] - self.x[j]) / (2 * self.ds)
        s = j * self.ds + sd * dt + 0.5 * acc * dt * dt
        return np.clip(s, j * self.ds, (j + 1) * self.ds)

    def sdot_at(self, times: np.ndarray) -> np.ndarray:
        """ds/dt at the given times (0 outside the path)."""
        times = np.asarray(times, dtype=np.float64)
        j = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, self.t.size - 2)
        dt = np.clip(times - self.t[j], 0.0, self.t[j + 1] - self.t[j])
        acc = (self.x[j + 1] - self.x[j]) / (2 * self.ds)
        out = np.sqrt(self.x[j]) + acc * dt
        return np.where((times <= 0) | (times >= self.t[-1]), 0.0, np.maximum(out, 0.0))


TRANSITION_PIECES = 4  # pieces of the per-drone transition bound on [0, X] (see below)


def _transition_lines(b3, a, seg_of, am, ds, node_cap):
    """Per grid interval j, a concave piecewise-linear bound ``h_j(x) <= g_j(x) = min_i (am_j +
    b_i x) / (A_i + b_i)`` for x in [0, X_j], X_j the larger node cap of the interval (x never
    exceeds it there): returns (K / X_j, and the intercepts and slopes of the pieces k of
    [X_j k / K, X_j (k + 1) / K], flat at j K + k), K = TRANSITION_PIECES; for 1-D bounds
    (None, intercepts, slopes), one line per interval.

    With one bound per segment (1-D ``b3``, ``a``: the largest over drones) it is one line, that
    of the largest A and b together (the combined bound, below every drone's). With one per
    drone (2-D, (segs, n)) g is the minimum of n lines, concave, so it lies above the polygon
    through its values at x = X_j k / K: the polygon is the bound (exact at its corners, never
    above g), at or above the combined line (a drone that curves and one that moves fast are no
    longer taken as the same drone)."""
    bi_seg = b3 / (2 * ds)
    nint = seg_of.size
    if b3.ndim == 1:
        bi, den = bi_seg[seg_of], (a + bi_seg)[seg_of]
        return None, (am / den).tolist(), (bi / den).tolist()
    den_seg = a + bi_seg  # (segs, n)
    xcap = np.maximum(node_cap[:-1], node_cap[1:])
    fin = np.isfinite(xcap) & (xcap > 0)
    xc = np.where(fin, xcap, 1.0)
    pieces = TRANSITION_PIECES
    gk = np.empty((nint, pieces + 1))
    n = den_seg.shape[1]
    per = max(1, CHUNK_POINTS // max(1, n * (pieces + 1)))
    for j0 in range(0, nint, per):
        j1 = min(nint, j0 + per)
        sg = seg_of[j0:j1]
        d = den_seg[sg]  # (J, n)
        xs = xc[j0:j1, None] * (np.arange(pieces + 1) / pieces)[None, :]  # (J, K + 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            lines = (am[j0:j1, None, None] + bi_seg[sg][:, None, :] * xs[..., None]) / d[:, None, :]
        gk[j0:j1] = np.where(d[:, None, :] > 0, lines, np.inf).min(axis=2)
    width = xc / pieces
    slope = np.maximum(np.diff(gk, axis=1), 0.0) / width[:, None]
    icpt = gk[:, :-1] - slope * (xc[:, None] * (np.arange(pieces) / pieces)[None, :])
    # without a finite cap: the combined line
    comb_d = (a.max(axis=1) + bi_seg.max(axis=1))[seg_of]
    icpt = np.where(fin[:, None], icpt, (am / comb_d)[:, None])
    slope = np.where(fin[:, None], slope, (bi_seg.max(axis=1)[seg_of] / comb_d)[:, None])
    # x -> piece k = floor(x * pieces / X): the scale per interval (0 without a finite cap)
    scale = np.where(fin, pieces / xc, 0.0)
    return scale.tolist(), icpt.ravel().tolist(), slope.ravel().tolist()


def speed_profile(
    bxy: np.ndarray,
    bz: np.ndarray,
    b3: np.ndarray,
    a: np.ndarray,
    max_speed_xy: float,
    max_speed_z: float,
    max_acceleration: float | np.ndarray,
    curve_share: float | None = None,
    sub: int = 2,
) -> Profile:
    """Fastest ``s(t)`` under the limits, from the per-segment bounds of :func:`_knot_bounds`.

    On segment k every drone's velocity is ``P' ds/dt`` and its acceleration
    ``P'' (ds/dt)^2 + P' d2s/dt2``, so with ``x = (ds/dt)^2`` and ``w = d2s/dt2`` it suffices that
    ``sqrt(x) bxy <= v_xy``, ``sqrt(x) bz <= v_z`` and ``a x + b3 |w| <= a_max`` (``b3`` and
    ``a`` one value per segment, the largest over drones, or (segs, n): every drone's own, see
    :func:`_transition_lines`). ``x`` is capped
    at ``curve_share * a_max / a`` (default :data:`CURVE_SHARE`) so that some acceleration is
    always left to change speed. ``max_acceleration`` may be one value per segment (the local
    fill of :func:`time_path`). A forward pass (accelerating from rest) and a backward pass
    (braking to rest) over ``sub`` grid
    nodes per segment give the fastest such profile.
    """
    segs = bxy.size
    if segs == 0:
        return Profile(1.0, np.zeros(1), np.zeros(1))
    if curve_share is None:
        curve_share = CURVE_SHARE
    amax_seg = np.broadcast_to(np.asarray(max_acceleration, dtype=np.float64), (segs,))
    a_top = a.max(axis=1) if a.ndim == 2 else a
    cap = np.minimum(
        np.minimum(_div(max_speed_xy, bxy) ** 2, _div(max_speed_z, bz) ** 2),
        np.where(a_top > 0, curve_share * amax_seg / np.where(a_top > 0, a_top, 1.0), np.inf),
    )
    ds = 1.0 / sub
    seg_of = np.repeat(np.arange(segs), sub)  # grid interval -> segment
    node_cap = np.empty(segs * sub + 1)
    node_cap[:-1] = cap[seg_of]
    node_cap[-1] = cap[-1]
    knots = np.arange(sub, segs * sub, sub)
    node_cap[knots] = np.minimum(cap[:-1], cap[1:])
    am = amax_seg[seg_of]
    # speeding up over one grid interval j, every drone i needs (acceleration of its curve
    # A_i x + |P'_i| |w|, w = (x_{j+1} - x_j) / (2 ds), at the larger x):
    # x_{j+1} <= (amax + b_i x_j) / (A_i + b_i), b_i = |P'_i| / (2 ds); braking the same with
    # j and j + 1 swapped. The bound is g(x) = min_i of those lines (c + s x)
    x_l, c_l, s_l = _transition_lines(b3, a, seg_of, am, ds, node_cap)
    cap_l = node_cap.tolist()
    nodes = len(cap_l)
    x = [0.0] * nodes
    if x_l is None:
        for j in range(nodes - 1):
            x[j + 1] = min(cap_l[j + 1], c_l[j] + s_l[j] * x[j])
        x[-1] = 0.0
        for j in range(nodes - 2, -1, -1):
            x[j] = min(x[j], c_l[j] + s_l[j] * x[j + 1])
    else:
        pieces = TRANSITION_PIECES
        top = pieces - 1
        for j in range(nodes - 1):
            xv = x[j]
            i = j * pieces + min(int(xv * x_l[j]), top)
            x[j + 1] = min(cap_l[j + 1], c_l[i] + s_l[i] * xv)
        x[-1] = 0.0
        for j in range(nodes - 2, -1, -1):
            xv = x[j + 1]
            i = j * pieces + min(int(xv * x_l[j]), top)
            x[j] = min(x[j], c_l[i] + s_l[i] * xv)
    x[0] = 0.0
    xa = np.asarray(x)
    r = np.sqrt(xa)
    with np.errstate(divide="ignore"):
        dt = 2 * ds / (r[:-1] + r[1:])
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return Profile(ds, xa, t)


def moving_frames(q: np.ndarray) -> np.ndarray:
    """The frames without those where no drone moved since the previous one (they take no
    time and would make the path parameter stand still)."""
    if q.shape[0] < 2:
        return q
    keep = np.concatenate([[True], frame_distances(q[1:], q[:-1]).max(axis=1) > 1e-9])
    return q if keep.all() else q[keep]


def path_profile(
    frames: np.ndarray,
    max_speed_xy: float,
    max_speed_z: float,
    max_acceleration: float,
    curve_share: float | None = None,
) -> Profile:
    """The fastest common speed profile of (F, n, 3) frames (no smoothing, no sampling)."""
    q = moving_frames(np.asarray(frames, dtype=np.float64))
    if q.shape[0] < 2:
        return speed_profile(*(np.empty(0),) * 4, max_speed_xy, max_speed_z, max_acceleration)
    bounds = _knot_bounds(q, tangents(q))
    return speed_profile(
        *bounds, max_speed_xy, max_speed_z, max_acceleration, curve_share=curve_share
    )


def _sample_path(q, m, profile: Profile, times: np.ndarray) -> np.ndarray:
    s = profile.s_at(times)
    segs = q.shape[0] - 1
    k = np.clip(np.floor(s).astype(np.intp), 0, segs - 1)
    lam = np.ascontiguousarray(s - k, dtype=np.float64)
    return _hermite_rows(
        np.ascontiguousarray(q, dtype=np.float64), np.ascontiguousarray(m, dtype=np.float64),
        k.astype(np.int64), lam,
    )  # fmt: skip


@njit
def _hermite_rows(q, m, k, lam):
    """(len(k), n, 3): :func:`skyform.core.curve.hermite` of piece ``k[r]`` (h = 1) at
    ``lam[r]``."""
    out = np.empty((k.shape[0], q.shape[1], 3))
    for r in range(k.shape[0]):
        a = k[r]
        u = lam[r]
        u2 = u * u
        u3 = u2 * u
        c0 = 2 * u3 - 3 * u2 + 1
        c1 = (u3 - 2 * u2 + u) * 1.0
        c2 = -2 * u3 + 3 * u2
        c3 = (u3 - u2) * 1.0
        for i in range(q.shape[1]):
            for c in range(3):
                out[r, i, c] = (
                    c0 * q[a, i, c] + c1 * m[a, i, c] + c2 * q[a + 1, i, c] + c3 * m[a + 1, i, c]
                )
    return out


def _sample_velocity(q, m, profile: Profile, times: np.ndarray, stretch: float) -> np.ndarray:
    """dP/ds ds/dt of the profile at the (stretched) times [m/s]."""
    ts = times * stretch
    s = profile.s_at(ts)
    segs = q.shape[0] - 1
    k = np.clip(np.floor(s).astype(np.intp), 0, segs - 1)
    lam = np.ascontiguousarray(s - k, dtype=np.float64)
    rate = np.ascontiguousarray(profile.sdot_at(ts) * stretch, dtype=np.float64)
    return _hermite_velocity_rows(
        np.ascontiguousarray(q, dtype=np.float64), np.ascontiguousarray(m, dtype=np.float64),
        k.astype(np.int64), lam, rate,
    )  # fmt: skip


@njit
def _hermite_velocity_rows(q, m, k, lam, rate):
    """(len(k), n, 3): :func:`skyform.core.curve.hermite_velocity` of piece ``k[r]`` (h = 1) at
    ``lam[r]``, times ``rate[r]``."""
    out = np.empty((k.shape[0], q.shape[1], 3))
    for r in range(k.shape[0]):
        a = k[r]
        u = lam[r]
        u2 = u * u
        c0 = 6 * u2 - 6 * u
        c1 = 3 * u2 - 4 * u + 1
        c2 = -6 * u2 + 6 * u
        c3 = 3 * u2 - 2 * u
        for i in range(q.shape[1]):
            for c in range(3):
                dp = (
                    c0 * q[a, i, c] / 1.0 + c1 * m[a, i, c] + c2 * q[a + 1, i, c] / 1.0
                    + c3 * m[a + 1, i, c]
                )  # fmt: skip
                out[r, i, c] = dp * rate[r]
    return out


def curve_maxima(
    times: np.ndarray, positions: np.ndarray, velocities: np.ndarray, per_interval: bool = False
):
    """Largest horizontal speed, vertical speed and acceleration on the flown curve
    (bounds, see :func:`skyform.core.curve.segment_bounds`; the same arithmetic, compiled); with
    ``per_interval`` also the acceleration bound of every sample interval, (k - 1,) the largest
    over drones."""
    if positions.shape[0] < 2:
        return (0.0, 0.0, 0.0, np.zeros(0)) if per_interval else (0.0, 0.0, 0.0)
    t = np.ascontiguousarray(times, dtype=np.float64)
    p = np.ascontiguousarray(positions, dtype=np.float64)
    v = np.ascontiguousarray(velocities, dtype=np.float64)
    sxy, sz, acc_iv = _curve_maxima(t, p, v)
    acc = float(acc_iv.max())
    return (float(sxy), float(sz), acc, acc_iv) if per_interval else (float(sxy), float(sz), acc)


@njit
def _bounds_axis(pa, pb, va, vb, h):
    c1 = 3.0 * (pb - pa) / h - va - vb
    d = (pb - pa) / (h * h)
    a0 = 6.0 * d - (4.0 * va + 2.0 * vb) / h
    a1 = -6.0 * d + (2.0 * va + 4.0 * vb) / h
    return c1, a0, a1


@njit
def _curve_maxima(t, p, v):
    sxy = 0.0
    sz = 0.0
    acc_iv = np.zeros(t.shape[0] - 1)
    for s in range(t.shape[0] - 1):
        h = t[s + 1] - t[s]
        acc = 0.0
        for i in range(p.shape[1]):
            cx, ax0, ax1 = _bounds_axis(p[s, i, 0], p[s + 1, i, 0], v[s, i, 0], v[s + 1, i, 0], h)
            cy, ay0, ay1 = _bounds_axis(p[s, i, 1], p[s + 1, i, 1], v[s, i, 1], v[s + 1, i, 1], h)
            cz, az0, az1 = _bounds_axis(p[s, i, 2], p[s + 1, i, 2], v[s, i, 2], v[s + 1, i, 2], h)
            sxy = max(sxy, np.hypot(v[s, i, 0], v[s, i, 1]), np.hypot(cx, cy),
                      np.hypot(v[s + 1, i, 0], v[s + 1, i, 1]))  # fmt: skip
            sz = max(sz, abs(v[s, i, 2]), abs(cz), abs(v[s + 1, i, 2]))
            n0 = np.sqrt(ax0 * ax0 + ay0 * ay0 + az0 * az0)
            n1 = np.sqrt(ax1 * ax1 + ay1 * ay1 + az1 * az1)
            acc = max(acc, n0, n1)
        acc_iv[s] = acc
    return sxy, sz, acc_iv


def _curve_maxima_numpy(times, positions, velocities, per_interval: bool = False):
    """:func:`curve_maxima` by :func:`skyform.core.curve.segment_bounds` in chunks (the
    reference)."""
    k, n, _ = positions.shape
    if k < 2:
        return (0.0, 0.0, 0.0, np.zeros(0)) if per_interval else (0.0, 0.0, 0.0)
    h_all = np.diff(times)
    per = max(1, CHUNK_POINTS // max(1, n))
    sxy = sz = acc = 0.0
    acc_iv = np.zeros(k - 1)
    for s0 in range(0, k - 1, per):
        s1 = min(k - 1, s0 + per)
        h = h_all[s0:s1, None, None]
        b = curve.segment_bounds(
            positions[s0:s1], positions[s0 + 1 : s1 + 1], velocities[s0:s1],
            velocities[s0 + 1 : s1 + 1], h,
        )  # fmt: skip
        acc_iv[s0:s1] = b[2].reshape(s1 - s0, -1).max(axis=1)
        sxy, sz, acc = (
            max(sxy, float(b[0].max())),
            max(sz, float(b[1].max())),
            max(acc, float(b[2].max())),
        )
    return (sxy, sz, acc, acc_iv) if per_interval else (sxy, sz, acc)


LOCAL_FILL = True  # lower the acceleration fill only around the samples that exceed it
LOCAL_ROUNDS = 6  # rounds of the local fill; if the curve still exceeds a limit, the timing is
# redone with the fill of the whole show lowered (as without the local fill)


def _lower_locally(f_loc: np.ndarray, ratio: np.ndarray, prof: Profile, ts: np.ndarray) -> None:
    """Lower ``f_loc`` (per path segment) in place where the sampled curve's acceleration
    exceeds its limit: for every sample interval i with ``ratio[i] > 1`` (measured / limit),
    the segments the path parameter passes from sample i - 1 to i + 2 (the spline's
    acceleration there depends on its neighbours) get ``f_loc / ratio * 0.99``."""
    bad = np.nonzero(ratio > 1.0)[0]
    if bad.size == 0:
        return
    last = ts.size - 1
    s0 = prof.s_at(ts[np.clip(bad - 1, 0, last)])
    s1 = prof.s_at(ts[np.clip(bad + 2, 0, last)])
    segs = f_loc.size
    k0 = np.clip(np.floor(s0).astype(np.intp), 0, segs - 1)
    k1 = np.clip(np.ceil(s1).astype(np.intp), 1, segs)
    factor = np.ones(segs)
    for a, b, r in zip(k0.tolist(), k1.tolist(), ratio[bad].tolist(), strict=True):
        factor[a:b] = np.minimum(factor[a:b], 0.99 / r)
    f_loc *= factor


def time_path(q: np.ndarray, lim, rate_hz: float, fill: float, exact: bool = False):
    """Rest-to-rest timing of (F, n, 3) frames along one common path parameter: sample times,
    positions and velocities within the limits, and a dict of how (the fill rounds).

    Velocities are the clamped C2 spline's through the samples, or with ``exact`` those of the
    profile itself (C1 pieces; used where a motion must end exactly at rest, as a landing)."""
    q = moving_frames(q)
    m = tangents(q) if q.shape[0] > 1 else np.zeros_like(q)
    bounds = _knot_bounds(q, m) if q.shape[0] > 1 else (np.empty(0),) * 4
    segs = q.shape[0] - 1
    # the local fill up to PER_DRONE_MAX drones (a bigger show is timed as before: each extra
    # round samples and measures every drone)
    local = LOCAL_FILL and segs > 0 and q.shape[1] <= PER_DRONE_MAX
    out = _fill_rounds(q, m, bounds, lim, rate_hz, fill, exact, LOCAL_ROUNDS if local else 0)
    if out is None:
        # the local fill did not converge: the whole show's fill, as without it
        out = _fill_rounds(q, m, bounds, lim, rate_hz, fill, exact, 0)
    return out


def _fill_rounds(q, m, bounds, lim, rate_hz, fill, exact, local_rounds):
    """The rounds of :func:`time_path`: profile, sample, measure the flown curve, lower the
    fill where it exceeds a limit. With ``local_rounds`` > 0 the acceleration fill is lowered
    only around the excess (:func:`_lower_locally`) for that many rounds, and None is returned
    if the curve still exceeds a limit then; with 0 the fill of the whole show is lowered
    (at most 7 rounds, the last one returned whatever it measures)."""
    f_xy = f_z = f_a = float(fill)
    segs = q.shape[0] - 1
    f_loc = np.ones(max(segs, 0))
    info: dict = {}
    rounds = local_rounds if local_rounds > 0 else 7
    for rnd in range(1, rounds + 1):
        pos = vel = None  # the previous round's samples go before the next are made (memory)
        amax = lim.max_acceleration * f_a * (f_loc if local_rounds > 0 else 1.0)
        prof = speed_profile(*bounds, lim.max_speed_xy * f_xy, lim.max_speed_z * f_z, amax)
        k = math.ceil(prof.duration * rate_hz - 1e-9) + 1
        times = np.arange(k, dtype=np.float64) / rate_hz
        if q.shape[0] > 1:
            # the profile slowed by less than one sample period so that it ends on a sample:
            # the motion then ends at rest exactly where the clamped spline does
            stretch = prof.duration / times[-1] if k > 1 else 0.0
            pos = _sample_path(q, m, prof, times * stretch)
        else:
            stretch = 0.0
            pos = q[:1].copy()
        if exact and q.shape[0] > 1 and k > 1:
            vel = _sample_velocity(q, m, prof, times, stretch)
            vel[0] = vel[-1] = 0.0
        else:
            vel = curve.spline_velocities(times, pos)
        sxy, sz, acc, acc_iv = curve_maxima(times, pos, vel, per_interval=True)
        r_xy, r_z, r_a = sxy / lim.max_speed_xy, sz / lim.max_speed_z, acc / lim.max_acceleration
        info = {
            "rounds": rnd,
            "fill_xy": f_xy,
            "fill_z": f_z,
            "fill_acceleration": f_a,
            "profile_duration_s": prof.duration,
            "max_speed_xy": sxy,
            "max_speed_z": sz,
            "max_acceleration": acc,
        }
        if local_rounds > 0:
            info["fill_acceleration_local_min"] = float(f_loc.min())
        if max(r_xy, r_z, r_a) <= 1.0:
            return times, pos, vel, info
        f_xy = f_xy / r_xy * 0.995 if r_xy > 1 else f_xy
        f_z = f_z / r_z * 0.995 if r_z > 1 else f_z
        if r_a > 1:
            if local_rounds > 0:
                _lower_locally(f_loc, acc_iv / lim.max_acceleration, prof, times * stretch)
            else:
                f_a = f_a / r_a * 0.99
    if local_rounds > 0:
        return None
    return times, pos, vel, info


def time_frames(
    frames: np.ndarray,
    limits: Limits | None = None,
    *,
    names: tuple[str, ...] | list[str] | None = None,
    colors: tuple[str, ...] | list[str] | None = None,
    rate_hz: float = 5.0,
    fill: float = 0.97,
    segment: str | None = "show",
) -> TimedShow:
    """Rest-to-rest timing of one moving phase.

    Parameters
    ----------
    frames : (k, n, 3) positions [m] that every drone passes in order (e.g. a plan's
        iterations, or a transition's key frames); all drones share one path parameter, so the
        spacing of any frame holds at the same instant for every drone.
    limits : Limits, optional
        Speeds and acceleration to keep (default: the defaults).
    names, colors : per drone (default ``d0, d1, ...`` and white).
    rate_hz : samples per second.
    fill : fraction of each limit aimed at.
    segment : the name of the one segment covering the phase (None: no segment).

    Returns
    -------
    TimedShow
        Starting and ending at rest at ``frames[0]`` and ``frames[-1]``; frames where no drone
        moves take no time.
    """
    q = np.asarray(frames, dtype=np.float64)
    if q.ndim != 3 or q.shape[2] != 3 or q.shape[0] < 1:
        raise ValueError(f"frames must have shape (k, n, 3), got {q.shape}")
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
    lim = limits if limits is not None else Limits()
    n = q.shape[1]
    times, pos, vel, prof = time_path(q, lim, rate_hz, fill)
    return TimedShow(
        times=times,
        positions=pos,
        names=tuple(names) if names is not None else tuple(f"d{i}" for i in range(n)),
        colors=tuple(colors) if colors is not None else ("#ffffff",) * n,
        duration=float(times[-1]),
        velocities=vel,
        info={"profile": prof, "rate_hz": float(rate_hz)},
        segments=((segment, 0.0, float(times[-1])),) if segment else (),
    )
