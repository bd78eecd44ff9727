"""A speed cap near walls: the show's clock slowed where a straight stop would come too close to
a solid (docs/method.md, "Return to home", "Braking beside a wall").

On a return-to-home command at ``t`` a drone brakes straight along its velocity ``v(t)`` at
``max_acceleration`` a: its braking set is the segment ``p(t) -> p(t) + v |v| / (2 a)``. Where
the flown curve bends away from a wall, that segment goes on towards it. :func:`brake_for_rth`
slows the show there until, at every moment, the segment keeps ``min_clearance`` plus the
return-to-home check's inflation from every solid and its end stays between the ground and the
ceiling.

**One warp of the clock for every drone.** Old time ``t`` (of the given show) against new time
``tau`` with ``dt/dtau = r(t) = sqrt(x(t))``, ``0 < x <= 1`` piecewise linear in ``t`` on a grid
of :data:`WARP_STEP`. The drones pass the same configurations in the same order, so the flight's
separation and clearance are the given show's; each drone's velocity becomes ``r c'(t)`` (its
stop distance ``x |c'|^2 / (2 a)``) and its acceleration ``x c''(t) + x'(t) c'(t) / 2``. ``x`` is
the largest under the caps such that ``x A + |x'| V / 2 <= a`` on every grid interval (``A``,
``V`` the given curve's largest acceleration and speed there, over all drones), the warp's own
part ``|x'| V / 2`` within :data:`RAMP` of it: a forward and a backward pass, as the speed
profile's (:mod:`skyform.flight.profile`).

**The caps.** At every trigger of the check (:func:`check_triggers`) each drone's stop segment
is traced against the solids (:func:`free_runs`: sphere tracing of the exact clearance, which is
1-Lipschitz, so a step as long as the clearance beyond the need never passes the need): its free
run along ``v`` must reach the stop point, at the need ``min_clearance`` plus the check's
inflation over the trigger's slice plus the check's sampling (:data:`SAMPLE_EPS`). Where it does
not, ``x`` is capped around that moment so that the stop distance, which scales with ``x``, and
the inflation, which scales about with ``sqrt(x)``, fit (:func:`short_stops`); the show is warped
again from the given one and tested again, at most :data:`ROUNDS` times. The check's verdict,
not this search, is the guarantee (docs/method.md).

**Samples.** The new show has the given show's samples, and every warp node where the clock is
slowed, with the exact positions ``c(t)`` and velocities ``r c'(t)``; outside the slowed spans
its pieces are the given ones. Between the new samples it flies their cubic Hermite pieces (the
warp's own curve is of degree 6 there): the pipeline checks the new show as it is, and falls back
to the given one if that check is worse.
"""

from __future__ import annotations

import math

import numpy as np

from skyform.core import curve
from skyform.core.downwash import squash
from skyform.core.jit import njit
from skyform.core.timed import Lights, TimedShow
from skyform.flight.profile import curve_maxima
from skyform.geometry.obstacles import ObstacleArrays, clearance_normal_one
from skyform.safety.rth import (
    BRAKE_STEP,
    SLICES,
    flown_many,
    second_bounds,
    second_pairs,
    slice_bounds,
)
from skyform.scenario.model import Limits

WARP_STEP = 1.0 / 40.0  # [s] grid of x in the given show's time
SAMPLE_EPS = 0.011  # [m] the check's sampled clearance is within 1 cm of the true one
ROUNDS = 12
SAFETY = 0.98  # the rate found for a short trigger, times this
SHARES = (1.0, 0.8, 0.6, 0.4, 0.2)  # shares of the inflation tried for a short stop
RAMP = 0.5  # the warp's own change of speed takes at most this share of max_acceleration
MIN_RATIO = 0.05  # the clock is never slowed below this rate
NODE_STRIDE = 2  # the slowed show's samples: every this many warp nodes
MIN_PIECE = 0.025  # [s] of the given clock: no sample added nearer a given one than this
TRACE_ITERATIONS = 400
TRACE_TOL = 1e-5  # [m]
PAIR_PARTS = 4  # two drones' brakings are judged on this many parts of each check slice
PAIR_EPS = 0.001  # [m] over min_distance, the builder's margin
SIGMA_STEP = 0.05  # [s] sampling of two braking motions for their cap, at most
SIGMA_GAP = 0.005  # [m] the most two braking motions close in between two of those samples


@njit
def free_runs(p, u, length, need, zlo, zhi, oi, of, poly):
    """Per row (k,) how far the segment ``p -> p + s u`` (unit ``u``) keeps clearance >=
    ``need[r]`` from every solid, for s up to ``length[r]`` [m], with the stop point's height
    within [``zlo``, ``zhi[r]``] (the altitude test of the check is the stop point's): -1 when
    ``p`` itself is nearer than ``need``, the full length when the segment is clear; and (k,)
    the clearance of ``p``.

    Sphere tracing: at distance s the clearance c is exact and 1-Lipschitz, so every point of the
    next ``c - need`` is at least ``need`` away; the trace stops at the length, where the margin
    falls below ``TRACE_TOL``, or after ``TRACE_ITERATIONS`` steps (what it traced is clear)."""
    k = p.shape[0]
    m = oi.shape[0]
    out = np.empty(k)
    c0 = np.full(k, np.inf)
    for r in range(k):
        lim = length[r]
        if u[r, 2] < 0.0:  # the stop point must stay at or above zlo
            lim = min(lim, max((p[r, 2] - zlo) / -u[r, 2], 0.0))
        elif u[r, 2] > 0.0:
            lim = min(lim, max((zhi[r] - p[r, 2]) / u[r, 2], 0.0))
        s = 0.0
        for it in range(TRACE_ITERATIONS):
            x = p[r, 0] + s * u[r, 0]
            y = p[r, 1] + s * u[r, 1]
            z = p[r, 2] + s * u[r, 2]
            c = np.inf
            for j in range(m):
                d = clearance_normal_one(oi, of, poly, j, x, y, z)[0]
                if d < c:
                    c = d
            if it == 0:
                c0[r] = c
            g = c - need[r]
            if g < 0.0 and s == 0.0:
                s = -1.0  # the drone itself is nearer than the need
                break
            if g < TRACE_TOL or s >= lim:
                break
            s = min(s + g, lim)
        out[r] = min(s, lim) if s >= 0.0 else -1.0
    return out, c0


def stop_motion(show: TimedShow, v_s: np.ndarray, T: int, amax: float):
    """Second ``T``'s triggers of the check (the midpoints of its :data:`SLICES` slices) and,
    there, every drone's position and velocity on the flown curve, its speed and its stop
    point ``p + v |v| / (2 a)``: (M,), (M, n, 3) twice, (M, n), (M, n, 3)."""
    tm = T + (np.arange(SLICES) + 0.5) / SLICES
    p, v = flown_many(show, tm, v_s)
    w = curve.norm(v)
    return tm, p, v, w, p + v * (w / (2.0 * amax))[..., None]


def seconds_of(show: TimedShow, seconds: np.ndarray | None) -> list[int]:
    """The whole seconds of the flight to test: ``seconds`` within it, or all."""
    S = math.floor(show.duration) + 1
    if seconds is None:
        return list(range(S))
    return [T for T in np.unique(np.asarray(seconds, dtype=np.int64)).tolist() if 0 <= T < S]


def short_stops(
    show: TimedShow,
    obstacles: ObstacleArrays,
    limits: Limits,
    seconds: np.ndarray | None = None,
):
    """Where ``show`` fails the check's braking test, and by how much to slow it there: (k,)
    moments [s] and (k,) rates; over the whole seconds ``seconds`` of the flight, or all.

    At every trigger of the check each drone's stop segment must keep ``min_clearance`` plus
    the check's inflation (its slice's ``lip dt / 2``) plus :data:`SAMPLE_EPS` from every
    solid, and its stop point the check's altitude range. Slowing the clock there by a rate
    rho scales the stop distance by rho^2 and the inflation (the slice's speed) by about rho:
    of the shares f of the inflation (:data:`SHARES`), the rate is the largest ``min(f,
    rho_f)``, ``rho_f`` the square root of the free run with the need at ``f`` over the stop
    distance, times :data:`SAFETY`."""
    v_s = show.curve_velocities()
    amax = float(limits.max_acceleration)
    out = [_stops_second(show, v_s, T, stop_motion(show, v_s, T, amax), obstacles, limits)
           for T in seconds_of(show, seconds)]  # fmt: skip
    return _joined(out)


def _joined(out):
    got = [o for o in out if o is not None]
    if not got:
        return np.zeros(0), np.zeros(0)
    return np.concatenate([g[0] for g in got]), np.concatenate([g[1] for g in got])


def _stops_second(show, v_s, T, motion, obs, limits):
    """:func:`short_stops` over second ``T`` (``motion``: :func:`stop_motion`); None where
    nothing is short. The slices' inflations are computed only where a stop segment comes
    near a solid or the ceiling with the second's (no smaller than any slice's)."""
    tm, p, v, w, s = motion
    amax = float(limits.max_acceleration)
    need_c = float(limits.min_clearance) + SAMPLE_EPS
    n = show.n_drones
    f = np.asarray(SHARES)
    nf = f.size
    lo, hi = np.minimum(p, s), np.maximum(p, s)

    def rows_at(infl):
        nd = need_c + infl
        if obs.m:  # near a solid's bounding cylinder (the clearance is at least the distance)
            dx = np.maximum(np.maximum(lo[..., :1] - obs.x, obs.x - hi[..., :1]), 0.0)
            dy = np.maximum(np.maximum(lo[..., 1:2] - obs.y, obs.y - hi[..., 1:2]), 0.0)
            low = np.maximum(np.hypot(dx, dy) - obs.r, lo[..., 2:3] - obs.h).min(axis=-1)
            near = low <= nd + 1e-6
        else:
            near = np.zeros(w.shape, dtype=bool)
        zhi = float(limits.max_altitude) - infl
        alt = (s[..., 2] < limits.min_altitude - 1e-9) | (s[..., 2] > zhi)
        return np.nonzero((near | alt).reshape(-1))[0], zhi

    vb, ab = second_bounds(show, v_s, float(T), float(T + 1))
    rows, _ = rows_at(np.broadcast_to(vb * (1.0 + ab / amax) / (2.0 * SLICES), w.shape))
    if rows.size == 0:
        return None
    vq, aq = slice_bounds(show, v_s, float(T), float(T + 1), SLICES)
    infl = vq * (1.0 + aq / amax) / (2.0 * SLICES)  # (M, n), the check's own
    rows, zhi = rows_at(infl)
    if rows.size == 0:
        return None
    pr, vr, wr = p.reshape(-1, 3)[rows], v.reshape(-1, 3)[rows], w.reshape(-1)[rows]
    ur = np.where(wr[:, None] > 0, vr / np.where(wr > 0, wr, 1.0)[:, None], 0.0)
    zr = zhi.reshape(-1)[rows]
    lr = (wr * wr) / (2.0 * amax)
    ir = infl.reshape(-1)[rows]
    oi, of, poly = obs.table
    # every row at every share at once (the share 1 first: the test itself)
    run, _ = free_runs(np.repeat(pr, nf, axis=0), np.repeat(ur, nf, axis=0),
                       np.repeat(lr, nf), (need_c + ir[:, None] * f).reshape(-1),
                       float(limits.min_altitude), np.repeat(zr, nf), oi, of,
                       poly)  # fmt: skip
    run = run.reshape(rows.size, nf)
    bad = (run[:, 0] < 0.0) | (run[:, 0] < lr - 1e-9)
    if not bad.any():
        return None
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(run >= 0.0, np.sqrt(np.clip(run / lr[:, None], 0.0, 1.0)), 0.0)
    rho = np.where(lr[:, None] > 0, rho, np.where(run >= 0.0, 1.0, 0.0))
    rate = np.minimum(rho, f[None, :]).max(axis=1)[bad]
    return tm[rows[bad] // n], np.clip(rate * SAFETY, MIN_RATIO, 0.98)


@njit
def pair_rates(pi, vi, pj, vj, pad, base, amax, sz, shares):
    """Per row (m,) the rate by which to slow the clock so that drones i and j, both braking
    from ``pi``/``vi`` and ``pj``/``vj`` at ``amax`` until at rest and then holding, keep
    ``base`` plus the check's sampling of their braking (``BRAKE_STEP``) plus ``f pad[r]``
    apart (z times ``sz``): 1 where they do as they fly, else the largest ``min(f, sqrt(x_f))``
    over the shares f (:data:`SHARES`), 0 where even a drone at rest is too near.

    Slowed by a rate rho, a drone's braking at the moment is ``p + x g(sigma)`` at ``tau = rho
    sigma`` with ``x = rho^2`` and g its braking at full speed (speed ``rho |v|``, time ``rho
    tb``): both drones at one sigma, so their offset is ``dp + x dg(sigma)``, whose squared
    norm is a convex quadratic in x, at least the need at x = 0 (else 0): the x that keep the
    need at sigma are [0, its smaller root] (all x when the root is negative or absent). x_f is
    the least of those over sigma, sampled every ``h`` to the longer braking time (at rest
    after it): between two samples the offset moves by at most ``x |dv| h / 2`` (a braking
    drone's velocity ``u max(|v| - a tau, 0)`` is the shrinkage of v, which is
    non-expansive), which the need includes (``h`` so that it is at most :data:`SIGMA_GAP`)."""
    m = pi.shape[0]
    nf = shares.size
    out = np.ones(m)
    xs = np.empty(nf)
    zf = max(1.0, sz)
    for r in range(m):
        si = math.sqrt(vi[r, 0] ** 2 + vi[r, 1] ** 2 + vi[r, 2] ** 2)
        sj = math.sqrt(vj[r, 0] ** 2 + vj[r, 1] ** 2 + vj[r, 2] ** 2)
        tbi, tbj = si / amax, sj / amax
        tbm = max(tbi, tbj)
        ki = 1.0 / si if si > 0.0 else 0.0
        kj = 1.0 / sj if sj > 0.0 else 0.0
        ux, uy, uz = vi[r, 0] * ki, vi[r, 1] * ki, vi[r, 2] * ki
        wx, wy, wz = vj[r, 0] * kj, vj[r, 1] * kj, vj[r, 2] * kj
        dv = zf * math.sqrt((vi[r, 0] - vj[r, 0]) ** 2 + (vi[r, 1] - vj[r, 1]) ** 2
                            + (vi[r, 2] - vj[r, 2]) ** 2)  # fmt: skip
        dpx, dpy = pi[r, 0] - pj[r, 0], pi[r, 1] - pj[r, 1]
        dpz = (pi[r, 2] - pj[r, 2]) * sz
        c0 = dpx * dpx + dpy * dpy + dpz * dpz
        # the test itself (share 1) on samples SIGMA_STEP apart first; where that cannot
        # confirm it, every share on samples close enough for SIGMA_GAP
        for stage in range(2):
            h = SIGMA_STEP
            f1 = 1
            if stage == 1:
                f1 = nf
                if dv * h > 2.0 * SIGMA_GAP:
                    h = 2.0 * SIGMA_GAP / dv
            # the check's braking pair subtracts at most half its step times the relative
            # speed plus amax times its step (safety.rth.braking_pair); slowed speeds are lower
            slop = 0.5 * BRAKE_STEP * (dv + amax * BRAKE_STEP) + 0.5 * h * dv
            for f in range(nf):
                xs[f] = 1.0
            K = math.ceil(tbm / h) if tbm > 0.0 else 0
            for k in range(K + 1):
                sig = min(k * h, tbm)
                ti, tj = min(sig, tbi), min(sig, tbj)
                gi = si * ti - 0.5 * amax * ti * ti
                gj = sj * tj - 0.5 * amax * tj * tj
                gx = ux * gi - wx * gj
                gy = uy * gi - wy * gj
                gz = (uz * gi - wz * gj) * sz
                A = gx * gx + gy * gy + gz * gz
                B = dpx * gx + dpy * gy + dpz * gz
                for f in range(f1):
                    need = base + slop + shares[f] * pad[r]
                    C = c0 - need * need
                    if C < 0.0:
                        xs[f] = 0.0
                    elif A > 0.0:
                        disc = B * B - A * C
                        if disc > 0.0:
                            root = (-B - math.sqrt(disc)) / A
                            if 0.0 <= root < xs[f]:
                                xs[f] = root
            if xs[0] >= 1.0:
                break
        if xs[0] >= 1.0:
            continue
        best = 0.0
        for f in range(nf):
            best = max(best, min(shares[f], math.sqrt(xs[f])))
        out[r] = best
    return out


def short_pairs(show: TimedShow, limits: Limits, seconds: np.ndarray | None = None):
    """Where two drones' brakings on a return-to-home command come too near each other, and
    by how much to slow the clock there: (k,) moments [s] and (k,) rates; over the whole
    seconds ``seconds`` of the flight, or all of them.

    The check judges two braking drones (their exact motions to rest, then at rest: in
    particular their stop points) at its triggers less both inflations ``lip dt / 2`` over
    the second, and a pair short there again on 2, 4, ... parts of the slice, less the
    inflations over the parts; the builder separates holds from level flights on the quarter
    parts' midpoints, less a quarter of the inflations. So here every pair must keep
    ``min_distance`` + :data:`PAIR_EPS` + a quarter of both inflations + the check's braking
    sampling at the midpoints of the quarters (:data:`PAIR_PARTS`) of the check's slices
    (:func:`pair_rates`). Candidates: the check's own sweep of the braking segments over each
    second (:func:`skyform.safety.rth.second_pairs` on the braking phases alone) at its
    triggers, with the need raised so that a pair it passes there passes at the four quarter
    midpoints around (from a trigger to a quarter midpoint, 3/8 of a slice, each segment end
    moves by at most 3/4 of its inflation)."""
    if show.n_drones < 2:
        return np.zeros(0), np.zeros(0)
    v_s = show.curve_velocities()
    amax = float(limits.max_acceleration)
    out = [_pairs_second(show, v_s, T, stop_motion(show, v_s, T, amax), limits)
           for T in seconds_of(show, seconds)]  # fmt: skip
    return _joined(out)


def _pairs_second(show, v_s, T, motion, limits):
    """:func:`short_pairs` over second ``T`` (``motion``: :func:`stop_motion`); None where
    nothing is short."""
    _, p, v, w, s = motion
    amax = float(limits.max_acceleration)
    dmin = float(limits.min_distance)
    sz = float(limits.vertical_scale)
    n = show.n_drones
    M = SLICES
    dt = 1.0 / M
    vb, ab = second_bounds(show, v_s, float(T), float(T + 1))
    infl = vb * (1.0 + ab / amax) * dt / 2.0
    ps, ss = squash(p, sz), squash(s, sz)
    a = np.ascontiguousarray(np.stack([ps, ss], axis=2))
    b = np.ascontiguousarray(np.stack([ss, ss], axis=2))
    lo = np.zeros((M, n, 2))
    # the most the check's braking sampling and the cap's take off (pair_rates) at the
    # second's largest relative speed
    dv = 2.0 * float(vb.max()) * max(1.0, sz)
    need = dmin + PAIR_EPS + 0.5 * BRAKE_STEP * (dv + amax * BRAKE_STEP) + SIGMA_GAP
    grow = (0.5 * need + infl)[:, None]
    box = np.full((n, 3, 3), np.inf), np.full((n, 3, 3), -np.inf)
    box[0][:, 0] = np.minimum(ps, ss).min(axis=0) - grow  # the braking group's box
    box[1][:, 0] = np.maximum(ps, ss).max(axis=0) + grow
    _, _, shorts, _ = second_pairs(box[0].reshape(-1, 3), box[1].reshape(-1, 3), a, b, lo, lo,
                                   p, v, w / amax, infl, np.zeros(n),
                                   2.0 * infl * max(1.0, sz), need, need, amax, sz,
                                   np.zeros(n, dtype=np.bool_), np.zeros((n, 2)))  # fmt: skip
    if shorts.shape[0] == 0:
        return None
    i = shorts[:, 0].astype(np.int64)
    j = shorts[:, 1].astype(np.int64)
    ms, at = np.unique(shorts[:, 2].astype(np.int64), return_inverse=True)
    q = (np.arange(PAIR_PARTS) + 0.5) / PAIR_PARTS
    tq = (T + (ms[:, None] + q[None, :]) * dt).reshape(-1)  # (|ms| PAIR_PARTS,)
    pq, vq = flown_many(show, tq, v_s)
    rows = (at[:, None] * PAIR_PARTS + np.arange(PAIR_PARTS)[None, :]).reshape(-1)
    ii, jj = np.repeat(i, PAIR_PARTS), np.repeat(j, PAIR_PARTS)
    rate = pair_rates(pq[rows, ii], vq[rows, ii], pq[rows, jj], vq[rows, jj],
                      (infl[ii] + infl[jj]) / PAIR_PARTS, dmin + PAIR_EPS, amax, sz,
                      np.asarray(SHARES))  # fmt: skip
    bad = rate < 1.0
    if not bad.any():
        return None
    return tq[rows[bad]], np.clip(rate[bad] * SAFETY, MIN_RATIO, 0.98)


def interval_bounds(show: TimedShow, v_s: np.ndarray, J: int):
    """(J,) twice: the largest speed and acceleration of any drone over each of the first J
    intervals of :data:`WARP_STEP` (:func:`skyform.safety.rth.slice_bounds`, a second at a
    time)."""
    per = round(1.0 / WARP_STEP)
    S = -(-J // per)
    V = np.zeros(S * per)
    A = np.zeros(S * per)
    for T in range(S):
        vq, aq = slice_bounds(show, v_s, float(T), float(T + 1), per)
        V[T * per : (T + 1) * per] = vq.max(axis=1)
        A[T * per : (T + 1) * per] = aq.max(axis=1)
    return V[:J], A[:J]


def warp_profile(
    cap: np.ndarray, V: np.ndarray, A: np.ndarray, amax: float, ramp: float = math.inf
) -> np.ndarray:
    """The largest x (J,) at the grid nodes with ``x <= cap`` and, on every interval j,
    ``x A_j + |x_{j+1} - x_j| / WARP_STEP * V_j / 2 <= amax`` at the larger of its ends (so
    the warped acceleration ``x c'' + x' c' / 2`` stays within ``amax``) and the warp's own
    part ``|x'| V_j / 2 <= ramp``; a forward and a backward pass. The given show keeps
    ``A <= amax``, so x = 1 is always allowed where nothing caps it. A gentle ramp keeps the
    slice's acceleration, and with it the check's inflation, small where the clock slows."""
    x = np.minimum(cap, 1.0).tolist()
    h = WARP_STEP
    gain = [2.0 * h * amax / vv if vv > 0 else math.inf for vv in V.tolist()]
    loss = [
        2.0 * h * aa / vv if vv > 0 else 0.0 for aa, vv in zip(A.tolist(), V.tolist(), strict=True)
    ]
    step = [2.0 * h * ramp / vv if vv > 0 else math.inf for vv in V.tolist()]
    J = len(x)
    for j in range(J - 1):  # speeding up: x_{j+1} (1 + 2 h A / V) <= x_j + 2 h amax / V
        if math.isfinite(gain[j]):
            x[j + 1] = min(x[j + 1], (x[j] + gain[j]) / (1.0 + loss[j]), x[j] + step[j])
    for j in range(J - 2, -1, -1):
        if math.isfinite(gain[j]):
            x[j] = min(x[j], (x[j + 1] + gain[j]) / (1.0 + loss[j]), x[j + 1] + step[j])
    return np.asarray(x)


def new_times(t: np.ndarray, nodes: np.ndarray, x: np.ndarray, tau_nodes: np.ndarray):
    """The new time of each old time ``t``: on a node interval x is linear, and
    ``tau(t) - tau_j = 2 (t - t_j) / (sqrt(x_j) + sqrt(x(t)))``."""
    j = np.clip(np.searchsorted(nodes, t, side="right") - 1, 0, nodes.size - 2)
    lam = np.clip((t - nodes[j]) / WARP_STEP, 0.0, 1.0)
    xt = x[j] + (x[j + 1] - x[j]) * lam
    return tau_nodes[j] + 2.0 * (t - nodes[j]) / (np.sqrt(x[j]) + np.sqrt(xt)), np.sqrt(xt)


def warp(show: TimedShow, x: np.ndarray, nodes: np.ndarray, v_s: np.ndarray) -> TimedShow:
    """``show`` on the clock ``dt/dtau = sqrt(x)`` (module docstring): its own samples and the
    warp nodes where the clock is slowed, exact positions and velocities ``r c'``."""
    rs = np.sqrt(x)
    tau_nodes = np.concatenate([[0.0], np.cumsum(2.0 * WARP_STEP / (rs[:-1] + rs[1:]))])
    s0 = x < 1.0
    slow = s0.copy()
    slow[:-1] |= s0[1:]
    slow[1:] |= s0[:-1]
    # every NODE_STRIDE-th node, none within MIN_PIECE of a given sample: the .skyc writes
    # times to 1 ms and points to 1 mm, so a piece of h seconds is read back with velocities
    # off by up to 3 mm / h (a 1 ms piece: 3 m/s; its stop point metres off)
    extra = nodes[slow & (nodes < show.duration) & (np.arange(nodes.size) % NODE_STRIDE == 0)]
    at = np.clip(np.searchsorted(show.times, extra), 1, show.times.size - 1)
    gap = np.minimum(extra - show.times[at - 1], show.times[at] - extra)
    extra = extra[gap >= MIN_PIECE]
    t_old = np.unique(np.concatenate([show.times, extra]))
    keep = np.concatenate([[True], np.diff(t_old) > 1e-9])
    t_old = t_old[keep]
    t_old[-1] = show.duration
    tau, r = new_times(t_old, nodes, x, tau_nodes)
    tau[0] = 0.0
    p, v = flown_many(show, t_old, v_s)
    ends = np.isin(t_old, show.times)
    at = np.searchsorted(show.times, t_old[ends])
    p[ends] = show.positions[at]  # the given samples exactly
    v[ends] = v_s[at]
    v *= r[:, None, None]

    def remap(ts):
        ts = np.asarray(ts, dtype=np.float64)
        return new_times(np.clip(ts, 0.0, show.duration), nodes, x, tau_nodes)[0] + np.maximum(
            ts - show.duration, 0.0
        )

    lights = show.lights
    if lights is not None:
        lt = remap(lights.times)
        keep_l = np.concatenate([[True], np.diff(lt) > 0])
        lights = Lights(lt[keep_l], lights.colors[keep_l])
    segs = tuple(
        (nm, float(min(remap(a), tau[-1])), float(min(remap(b), tau[-1])))
        for nm, a, b in show.segments
    )
    return show.with_(times=tau, positions=p, velocities=v, duration=float(tau[-1]),
                      lights=lights, segments=segs, info=dict(show.info))  # fmt: skip


def short_moments(
    show: TimedShow,
    obstacles: ObstacleArrays,
    limits: Limits,
    pairs: bool = True,
    seconds: np.ndarray | None = None,
):
    """Where ``show`` fails the check's braking tests, beside a solid (:func:`short_stops`) or
    beside another drone (:func:`short_pairs`, when ``pairs``, over ``seconds`` or all), and
    the rate to slow it there: (k,) moments [s] and (k,) rates."""
    v_s = show.curve_velocities()
    amax = float(limits.max_acceleration)
    out = []
    for T in seconds_of(show, seconds):
        motion = stop_motion(show, v_s, T, amax)
        out.append(_stops_second(show, v_s, T, motion, obstacles, limits))
        if pairs and show.n_drones > 1:
            out.append(_pairs_second(show, v_s, T, motion, limits))
    return _joined(out)


def brake_for_rth(
    show: TimedShow,
    obstacles: ObstacleArrays | None,
    limits: Limits,
    rounds: int = ROUNDS,
    pairs: bool = True,
) -> TimedShow:
    """``show`` slowed where a straight stop would come too close to a solid, leave the
    altitude range or (``pairs``) come too near another drone's braking (module docstring);
    the same show when nothing is short. ``info["brake"]``: the rounds, the duration before
    and the time added, the slowest rate of the clock and how many tested moments are still
    short (0: the check's braking tests pass at every trigger, against the solids and, for
    the pairs, on the quarters of its slices). The warped show's speeds and acceleration are
    measured on its own pieces; where the resampling took them over a limit, the warp is
    built again with the acceleration budget lowered (:data:`ACC_SHARES`)."""
    obs = obstacles if obstacles is not None else ObstacleArrays.of([])
    found = short_moments(show, obs, limits, pairs)
    before = float(show.duration)
    if found[0].size == 0:
        show.info["brake"] = {"rounds": 0, "duration_s": round(before, 3), "added_s": 0.0,
                              "min_rate": 1.0, "short_left": 0}  # fmt: skip
        return show
    out = show
    for share in ACC_SHARES:
        out = _braked(show, obs, limits, rounds, found, share, pairs)
        sxy, sz, acc = curve_maxima(out.times, out.positions, out.curve_velocities())
        if (sxy <= limits.max_speed_xy and sz <= limits.max_speed_z
                and acc <= limits.max_acceleration):  # fmt: skip
            break
        out.info["brake"]["over_limits"] = True
    return out


ACC_SHARES = (1.0, 0.9, 0.75)  # shares of max_acceleration the warp may use, tried in order


def _braked(show, obs, limits, rounds, found, share, pairs) -> TimedShow:
    """The rounds of :func:`brake_for_rth` with the acceleration budget ``share``."""
    amax = float(limits.max_acceleration) * share
    v_s = show.curve_velocities()
    J = math.ceil(show.duration / WARP_STEP) + 1
    nodes = np.arange(J + 1) * WARP_STEP
    V, A = interval_bounds(show, v_s, J)
    # a lower budget than the given show's own use bounds only the slowed spans (x = 1 elsewhere
    # is the given curve); what the warp makes is measured after
    A = np.minimum(A, amax)
    cap = np.ones(J + 1)
    x = cap.copy()
    tau_nodes = nodes.copy()
    cur = show
    short = 0
    done = 0
    for rnd in range(1, rounds + 1):
        done = rnd
        t_end, r_end = found
        # the short moments of the current show, back on the given show's clock
        t_old = np.interp(t_end, tau_nodes, nodes)
        j = np.clip(np.searchsorted(nodes, t_old, side="right") - 1, 0, J - 1)
        for d in (0, 1):
            jj = np.clip(j + d, 0, J)
            np.minimum.at(cap, jj, np.maximum(x[jj] * r_end**2, MIN_RATIO**2))
        x = warp_profile(cap, V, A, amax, RAMP * amax)
        rs = np.sqrt(x)
        tau_nodes = np.concatenate([[0.0], np.cumsum(2.0 * WARP_STEP / (rs[:-1] + rs[1:]))])
        cur = warp(show, x, nodes, v_s)
        # the pairs where the clock is slowed (elsewhere the pieces are the given ones), and
        # everywhere once nothing is short there
        slowed = np.floor(tau_nodes[x < 1.0]).astype(np.int64)
        near = np.unique(np.concatenate([slowed - 1, slowed, slowed + 1]))
        found = short_moments(cur, obs, limits, pairs, near)
        short = int(found[0].size)
        if short == 0:
            found = short_moments(cur, obs, limits, pairs)
            short = int(found[0].size)
        if short == 0:
            break
    cur.info["brake"] = {
        "rounds": done,
        "duration_s": round(float(show.duration), 3),
        "added_s": round(cur.duration - float(show.duration), 3),
        "min_rate": round(float(np.sqrt(x.min())), 4),
        "short_left": short,
        "acceleration_share": share,
    }
    return cur
