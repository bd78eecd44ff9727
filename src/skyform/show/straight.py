"""Timed straight-line transitions for thousands of drones (docs/method.md, "Transitions at scale").

Every drone flies a polyline of waypoints (one segment for a straight line, three for an
altitude layer, a few for a detour around a solid), each leg rest to rest with a trapezoidal
speed profile whose breakpoints lie on a common grid of blocks of ``tau`` seconds; a drone may
start late by a whole number of blocks. Sampled every ``dt = tau / 2`` seconds, each block of
two samples holds one quadratic piece of every drone's motion, so the cubic Hermite curve the
show flies between samples (positions and exact velocities) *is* that motion, and the velocities
can be recovered from the positions alone (:func:`block_velocities`).

Safety of two timed motions is checked exactly on each sample interval: the chords between the
samples move linearly, so their closest approach has a closed form
(:func:`skyform.curve.closest_approach`); the true motion of a drone accelerating at ``|acc|``
deviates from its chord by at most ``|acc| dt^2 / 8``, which is subtracted. Candidate pairs come
from a k-d tree per sample with a radius grown by the drones' displacement over the interval,
so no pair is missed and no n x n array is built.

The schedule (:func:`schedule`): synchronised straight lines first (one common progress, the
CAPT case); drones in conflict are then placed one priority class at a time, each at the
smallest start delay (on its own fastest profile) whose timed motion keeps ``min_distance +
MARGIN`` from every drone already placed; drones that no delay places within a budget fly an
altitude layer, and drones whose straight corridor a solid blocks fly the planner's path,
reduced to a few legs, and are delayed like the others.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import KDTree

from skyform.core import curve
from skyform.core.downwash import squash
from skyform.core.jit import njit
from skyform.geometry.neighbours import cross_pairs
from skyform.geometry.obstacles import ObstacleArrays

MARGIN = 0.05  # [m] kept beyond min_distance / min_clearance
FILL = 0.99  # share of each speed / acceleration limit flown
WINDOW = 24  # candidate delays (blocks) tried per drone and round
MAX_ROUNDS = 400
CAP_FACTOR = 3  # delay budget: this many times the longest path flown
GO_FIRST = 4  # times a drone out of delays may go before the placed drones in its way
SENT_BACK = 6  # times a placed drone may be sent back for one


# --- profiles ---------------------------------------------------------------------------------


def line_speed(unit: np.ndarray, vxy: float, vz: float) -> np.ndarray:
    """Largest speed along unit directions ``unit`` (..., 3) under the horizontal and vertical
    speed limits [m/s] (inf for a zero direction)."""
    hxy = np.sqrt(unit[..., 0] ** 2 + unit[..., 1] ** 2)
    hz = np.abs(unit[..., 2])
    with np.errstate(divide="ignore"):
        return np.minimum(np.where(hxy > 0, vxy / hxy, np.inf), np.where(hz > 0, vz / hz, np.inf))


def rest_to_rest_time(delta: np.ndarray, vxy: float, vz: float, acc: float) -> np.ndarray:
    """Minimum rest-to-rest time [s] of straight moves ``delta`` (..., 3) [m]: the trapezoid
    (or triangle) at the direction's speed limit and acceleration ``acc`` [m/s^2]."""
    length = np.sqrt((delta * delta).sum(axis=-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(
            length[..., None] > 0, delta / np.where(length > 0, length, 1)[..., None], 0
        )
    v = line_speed(unit, vxy, vz)
    full = length >= v * v / acc
    with np.errstate(invalid="ignore"):
        t = np.where(full, length / v + v / acc, 2.0 * np.sqrt(length / acc))
    return np.where(length > 0, t, 0.0)


@njit
def _bound_kernel(a, p, vxy, vz, acc):
    vmax = math.sqrt(vxy * vxy + vz * vz)
    worst = 0.0
    arg = -1
    for k in range(p.shape[0]):
        best = math.inf
        for i in range(a.shape[0]):
            dx = p[k, 0] - a[i, 0]
            dy = p[k, 1] - a[i, 1]
            dz = p[k, 2] - a[i, 2]
            length = math.sqrt(dx * dx + dy * dy + dz * dz)
            # a lower bound first (speed <= |(vxy, vz)| in every direction)
            lb = length / vmax if length >= vmax * vmax / acc else 2.0 * math.sqrt(length / acc)
            if lb >= best:
                continue
            if length == 0.0:
                best = 0.0
                break
            hxy = math.sqrt(dx * dx + dy * dy) / length
            hz = abs(dz) / length
            v = math.inf
            if hxy > 0:
                v = vxy / hxy
            if hz > 0:
                v = min(v, vz / hz)
            if length >= v * v / acc:
                t = length / v + v / acc
            else:
                t = 2.0 * math.sqrt(length / acc)
            if t < best:
                best = t
        if best > worst:
            worst = best
            arg = k
    return worst, arg


def lower_bound(drones: np.ndarray, points: np.ndarray, limits) -> float:
    """The transition's lower bound [s]: every point of the new formation must be reached by some
    drone, so max over points (k, 3) of min over drones (n, 3) of the rest-to-rest minimum time
    of the straight move (at the limits' speeds and acceleration)."""
    if points.shape[0] == 0 or drones.shape[0] == 0:
        return 0.0
    w, _ = _bound_kernel(
        np.ascontiguousarray(drones, dtype=np.float64),
        np.ascontiguousarray(points, dtype=np.float64),
        float(limits.max_speed_xy),
        float(limits.max_speed_z),
        float(limits.max_acceleration),
    )
    return float(w)


def fastest_blocks(length: np.ndarray, vcap: np.ndarray, acc: float, tau: float):
    """Quantised fastest trapezoids of legs of ``length`` (...,) [m] at speed cap ``vcap`` and
    acceleration ``acc``: acceleration blocks ``na`` and cruise blocks ``nc`` (ints, the
    deceleration takes ``na`` blocks too), the smallest ``2 na + nc`` of two choices of ``na``."""
    length = np.asarray(length, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        ta_star = np.minimum(vcap / acc, np.sqrt(length / acc))
    best_na = np.zeros(length.shape, dtype=np.int64)
    best_nc = np.zeros(length.shape, dtype=np.int64)
    best = np.full(length.shape, np.iinfo(np.int64).max)
    base = np.maximum(1, np.ceil(ta_star / tau - 1e-9).astype(np.int64))
    for extra in (0, 1):
        na = base + extra
        ta = na * tau
        cap = np.minimum(vcap, acc * ta)
        with np.errstate(invalid="ignore", divide="ignore"):
            tc = np.maximum(0.0, length / cap - ta)
        nc = np.ceil(tc / tau - 1e-9).astype(np.int64)
        # the trapezoid must satisfy length / (ta + tc) <= cap after rounding (float guard)
        nc = np.where(length / ((na + nc) * tau) > cap * (1 + 1e-12), nc + 1, nc)
        tot = 2 * na + nc
        better = tot < best
        best_na = np.where(better, na, best_na)
        best_nc = np.where(better, nc, best_nc)
        best = np.where(better, tot, best)
    zero = length <= 0
    return np.where(zero, 0, best_na), np.where(zero, 0, best_nc)


def common_blocks(length: np.ndarray, vcap: np.ndarray, acc: float, tau: float):
    """One trapezoid shape (na, nc) shared by every leg (synchronised progress): the fewest
    total blocks with ``length_i / (ta + tc) <= vcap_i`` and ``length_i / (ta (ta + tc)) <= acc``
    for every leg."""
    if length.size == 0 or length.max() <= 0:
        return 0, 0
    need_t = float((length / vcap).max())  # ta + tc >= this
    need_a = float(length.max()) / acc  # ta (ta + tc) >= this
    best = None
    na_hi = max(1, math.ceil(math.sqrt(need_a) / tau) + 2)
    for na in range(1, na_hi + 1):
        ta = na * tau
        s = max(need_t, need_a / ta)
        nc = max(0, math.ceil((s - ta) / tau - 1e-9))
        while (na + nc) * tau < s * (1 - 1e-12):
            nc += 1
        if best is None or 2 * na + nc < 2 * best[0] + best[1]:
            best = (na, nc)
    return best


# --- timed motions ------------------------------------------------------------------------------


@dataclass
class Motions:
    """Timed polylines of n drones, legs rest to rest.

    Attributes
    ----------
    way : (n, m + 1, 3) waypoints [m] (drones with fewer legs repeat their last point).
    na, nc : (n, m) acceleration and cruise blocks of each leg.
    start : (n,) start delay [blocks].
    tau : block length [s].
    """

    way: np.ndarray
    na: np.ndarray
    nc: np.ndarray
    start: np.ndarray
    tau: float
    kind: np.ndarray | None = field(default=None)  # (n,) 0 sync, 1 delayed, 2 layered, 3 planned

    @property
    def n(self) -> int:
        return int(self.way.shape[0])

    def blocks(self) -> np.ndarray:
        """(n,) total blocks of each drone's motion after its delay."""
        return (2 * self.na + self.nc).sum(axis=1)

    def end(self) -> np.ndarray:
        """(n,) the block at which each drone comes to rest at its last waypoint."""
        return self.start + self.blocks()

    def positions(self, idx: np.ndarray, j0: int, j1: int, shift: np.ndarray | None = None):
        """Positions (j1 - j0, len(idx), 3) [m] at samples j0..j1-1 (time j dt, dt = tau / 2) of
        drones ``idx``, each started ``shift`` blocks later than its own delay (default 0)."""
        idx = np.asarray(idx, dtype=np.intp)
        st = self.start[idx] if shift is None else self.start[idx] + shift
        out = np.empty((max(0, j1 - j0), idx.size, 3))
        _positions(np.ascontiguousarray(self.way[idx], dtype=np.float64), self.na[idx],
                   self.nc[idx], st.astype(np.int64), float(self.tau), j0, out)  # fmt: skip
        return out

    def positions_reference(self, idx, j0: int, j1: int, shift=None):
        """:meth:`positions` evaluated with numpy (the reference the compiled one is tested
        against)."""
        dt = 0.5 * self.tau
        idx = np.asarray(idx, dtype=np.intp)
        t = (np.arange(j0, j1, dtype=np.float64) * dt)[:, None]
        st = self.start[idx] if shift is None else self.start[idx] + shift
        t0 = st.astype(np.float64)[None, :] * self.tau
        way = self.way[idx]
        out = np.broadcast_to(way[:, 0], (t.shape[0], idx.size, 3)).copy()
        na, nc = self.na[idx], self.nc[idx]
        for leg in range(self.na.shape[1]):
            d = way[:, leg + 1] - way[:, leg]
            length = np.sqrt((d * d).sum(axis=1))
            moving = length > 0
            if not moving.any():
                t0 = t0 + ((2 * na[:, leg] + nc[:, leg]) * self.tau)[None, :]
                continue
            ta = na[:, leg] * self.tau
            tc = nc[:, leg] * self.tau
            with np.errstate(invalid="ignore", divide="ignore"):
                v = np.where(moving, length / (ta + tc), 0.0)
                a = np.where(moving, v / ta, 0.0)
                unit = np.where(moving[:, None], d / np.where(moving, length, 1.0)[:, None], 0.0)
            u = t - t0  # time since the leg's start
            T1, T2 = ta[None], (ta + tc)[None]
            T3 = T2 + T1
            s = np.where(
                u <= 0,
                0.0,
                np.where(
                    u < T1,
                    0.5 * a * u * u,
                    np.where(
                        u < T2,
                        0.5 * a * T1 * T1 + v * (u - T1),
                        np.where(u < T3, length - 0.5 * a * (T3 - u) ** 2, length),
                    ),
                ),
            )
            s = np.where(moving[None], s, 0.0)
            done = (u >= T3) & moving[None]  # the leg flown: exactly at its waypoint
            out = np.where(done[..., None], way[None, :, leg + 1], out + s[..., None] * unit[None])
            t0 = t0 + T3
        return out


@njit
def _positions(way, na, nc, start, tau, j0, out):
    """The trapezoids of :meth:`Motions.positions`, compiled: out[j, i] at time (j0 + j) tau / 2."""
    dt = 0.5 * tau
    for i in range(way.shape[0]):
        for j in range(out.shape[0]):
            t = (j0 + j) * dt
            t0 = start[i] * tau
            x, y, z = way[i, 0, 0], way[i, 0, 1], way[i, 0, 2]
            for leg in range(na.shape[1]):
                dx = way[i, leg + 1, 0] - way[i, leg, 0]
                dy = way[i, leg + 1, 1] - way[i, leg, 1]
                dz = way[i, leg + 1, 2] - way[i, leg, 2]
                length = math.sqrt(dx * dx + dy * dy + dz * dz)
                ta = na[i, leg] * tau
                tc = nc[i, leg] * tau
                t3 = t0 + 2 * ta + tc
                if length > 0:
                    u = t - t0
                    v = length / (ta + tc)
                    a = v / ta
                    if u <= 0:
                        s = 0.0
                    elif u < ta:
                        s = 0.5 * a * u * u
                    elif u < ta + tc:
                        s = 0.5 * a * ta * ta + v * (u - ta)
                    elif u < 2 * ta + tc:
                        w = 2 * ta + tc - u
                        s = length - 0.5 * a * w * w
                    else:  # the leg flown: exactly at its waypoint (no rounding left over)
                        s = -1.0
                        x, y, z = way[i, leg + 1, 0], way[i, leg + 1, 1], way[i, leg + 1, 2]
                    if s >= 0.0:
                        x += s * dx / length
                        y += s * dy / length
                        z += s * dz / length
                t0 = t3
            out[j, i, 0] = x
            out[j, i, 1] = y
            out[j, i, 2] = z


def sample_exact(m: Motions, idx: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Positions (len(times), len(idx), 3) [m] of the exact motions at any times [s] (an
    independent evaluation of the profile formulas; used to check the sampled curve)."""
    idx = np.asarray(idx, dtype=np.intp)
    out = np.empty((times.size, idx.size, 3))
    for col, i in enumerate(idx.tolist()):  # tests and verification only
        t0 = m.start[i] * m.tau
        p = m.way[i, 0].copy()
        res = np.repeat(p[None], times.size, axis=0)
        for leg in range(m.na.shape[1]):
            d = m.way[i, leg + 1] - m.way[i, leg]
            length = float(np.sqrt(d @ d))
            ta, tc = m.na[i, leg] * m.tau, m.nc[i, leg] * m.tau
            if length > 0:
                v = length / (ta + tc)
                a = v / ta
                u = times - t0
                s = np.select(
                    [u <= 0, (u > 0) & (u < ta), (u >= ta) & (u < ta + tc),
                     (u >= ta + tc) & (u < 2 * ta + tc), u >= 2 * ta + tc],
                    [np.zeros_like(u), 0.5 * a * u * u, 0.5 * a * ta * ta + v * (u - ta),
                     length - 0.5 * a * (2 * ta + tc - u) ** 2, np.full_like(u, length)],
                )  # fmt: skip
                res = res + s[:, None] * (d / length)[None]
            t0 += 2 * ta + tc
        out[:, col] = res
    return out


def block_velocities(positions: np.ndarray, dt: float) -> np.ndarray:
    """Velocities (k, n, 3) [m/s] at samples (k, n, 3) [m] ``dt`` apart whose motion is one
    quadratic per block of two intervals (k odd): exact for such motions."""
    p = np.asarray(positions, dtype=np.float64)
    k = p.shape[0]
    if k < 3 or k % 2 == 0:
        raise ValueError(f"block samples need an odd count >= 3, got {k}")
    v = np.empty_like(p)
    p0, p1, p2 = p[0:-2:2], p[1:-1:2], p[2::2]
    v[0:-2:2] = (-3 * p0 + 4 * p1 - p2) / (2 * dt)
    v[1:-1:2] = (p2 - p0) / (2 * dt)
    v[-1] = (p0[-1] - 4 * p1[-1] + 3 * p2[-1]) / (2 * dt)
    v[np.abs(v) < 1e-9] = 0.0
    return v


# --- compiled pair checks on windows of sample intervals ----------------------------------------
#
# A "row" is one timed motion read from a sample array: position at sample j is
# arr[clip(j - sh, 0, h - 1), col] (at rest before its first and after its last sample). Rows of
# the same array differ by ``col`` (the drone) and ``sh`` (its delay in samples, even).

WIN = 4  # sample intervals per window of the pair search (within one set of motions)
WIN_DELAYS = 8  # the same for candidate delays against the placed drones


@njit(inline=True)
def _row(arr, col, sh, j, c):
    h = arr.shape[0]
    jj = min(max(j - sh, 0), h - 1)
    return arr[jj, col, c]


@njit
def _boxes(arr, col, sh, j0, j1, cen, rad):
    """Centre (g, 3) and half diagonal (g,) of the box of each row's samples j0..j1."""
    for g in range(col.shape[0]):
        r2 = 0.0
        for c in range(3):
            lo = math.inf
            hi = -math.inf
            for j in range(j0, j1 + 1):
                x = _row(arr, col[g], sh[g], j, c)
                lo = min(lo, x)
                hi = max(hi, x)
            cen[g, c] = 0.5 * (lo + hi)
            r2 += 0.25 * (hi - lo) * (hi - lo)
        rad[g] = math.sqrt(r2)


@njit
def _acc_max(arr, dt):
    """Largest |acceleration| of the block quadratics of a sample array (h, q, 3)."""
    h = arr.shape[0]
    best = 0.0
    for s in range(0, h - 2, 2):
        for i in range(arr.shape[1]):
            a2 = 0.0
            for c in range(3):
                x = arr[s, i, c] - 2.0 * arr[s + 1, i, c] + arr[s + 2, i, c]
                a2 += x * x
            best = max(best, a2)
    return math.sqrt(best) / (dt * dt)


@njit(inline=True)
def _comp(qarr, qc, qs, farr, fc, fs, j, s, c):
    """One coordinate of a pair on interval j: relative position at j, its change over the
    interval, and the difference of the block second differences (block start s)."""
    a0 = _row(qarr, qc, qs, j, c) - _row(farr, fc, fs, j, c)
    a1 = _row(qarr, qc, qs, j + 1, c) - _row(farr, fc, fs, j + 1, c)
    aq = (
        _row(qarr, qc, qs, s, c) - 2.0 * _row(qarr, qc, qs, s + 1, c) + _row(qarr, qc, qs, s + 2, c)
    )
    af = (
        _row(farr, fc, fs, s, c) - 2.0 * _row(farr, fc, fs, s + 1, c) + _row(farr, fc, fs, s + 2, c)
    )
    return a0, a1 - a0, aq - af


@njit
def _pair_min(qarr, qcol, qsh, farr, fcol, fsh, pg, pf, j0, j1, out, perp=False):
    """For pairs (row pg[e] of q, row pf[e] of f): the least, over sample intervals j0..j1-1, of
    the interval bound (:func:`interval_bound`: the chords' closest approach minus
    |acc_q - acc_f| dt^2 / 8, the accelerations being the block second differences / dt^2),
    into ``out`` (its minimum with what is there). ``perp``: on each interval the larger of
    that and the closest approach of the chord with its component along the relative
    acceleration removed (:func:`skyform.core.curve.across_bound`, its
    quadratic case)."""
    for e in range(pg.shape[0]):
        g = pg[e]
        f = pf[e]
        qc, qs, fc, fs = qcol[g], qsh[g], fcol[f], fsh[f]
        best = out[e]
        for j in range(j0, j1):
            s = j - (j % 2)
            x0, dx, ax = _comp(qarr, qc, qs, farr, fc, fs, j, s, 0)
            y0, dy, ay = _comp(qarr, qc, qs, farr, fc, fs, j, s, 1)
            z0, dz, az = _comp(qarr, qc, qs, farr, fc, fs, j, s, 2)
            dd = dx * dx + dy * dy + dz * dz
            u = 0.0
            if dd > 0:
                u = min(1.0, max(0.0, -(x0 * dx + y0 * dy + z0 * dz) / dd))
            x, y, z = x0 + u * dx, y0 + u * dy, z0 + u * dz
            ww = ax * ax + ay * ay + az * az
            b = math.sqrt(x * x + y * y + z * z) - math.sqrt(ww) / 8.0
            if perp and ww > 0.0 and b < best:
                w = 1.0 / math.sqrt(ww)
                ux, uy, uz = ax * w, ay * w, az * w
                p0 = x0 * ux + y0 * uy + z0 * uz
                pd = dx * ux + dy * uy + dz * uz
                px, py, pz = x0 - p0 * ux, y0 - p0 * uy, z0 - p0 * uz
                qx, qy, qz = dx - pd * ux, dy - pd * uy, dz - pd * uz
                qq = qx * qx + qy * qy + qz * qz
                v = 0.0
                if qq > 0:
                    v = min(1.0, max(0.0, -(px * qx + py * qy + pz * qz) / qq))
                px, py, pz = px + v * qx, py + v * qy, pz + v * qz
                b = max(b, math.sqrt(px * px + py * py + pz * pz))
            if b < best:
                best = b
        out[e] = best


@njit
def _few_pairs(cq, rq, cf, rf, reach):
    """The pairs of :func:`_near_pairs` for a few query rows (each scanned against every
    reference box: linear in the references)."""
    cnt = 0
    for g in range(cq.shape[0]):
        for f in range(cf.shape[0]):
            d = math.sqrt(((cq[g] - cf[f]) ** 2).sum())
            if d - rq[g] - rf[f] < reach:
                cnt += 1
    out = np.empty((cnt, 2), np.intp)
    k = 0
    for g in range(cq.shape[0]):
        for f in range(cf.shape[0]):
            d = math.sqrt(((cq[g] - cf[f]) ** 2).sum())
            if d - rq[g] - rf[f] < reach:
                out[k, 0] = g
                out[k, 1] = f
                k += 1
    return out


FEW = 32  # query rows at most scanned directly against the reference boxes


def _near_pairs(cq, rq, cf, rf, reach: float, same: bool) -> np.ndarray:
    """Pairs (p, 2) of rows whose boxes (centres, half diagonals) come within ``reach``."""
    if cq.shape[0] == 0 or cf.shape[0] == 0:
        return np.empty((0, 2), np.intp)
    if not same and cq.shape[0] <= FEW:
        return _few_pairs(cq, rq, cf, rf, reach)
    radius = reach + float(rq.max()) + float(rf.max())
    if same:
        pairs = KDTree(cq).query_pairs(radius, output_type="ndarray").reshape(-1, 2)
    else:
        sm = KDTree(cq).sparse_distance_matrix(KDTree(cf), radius, output_type="ndarray")
        pairs = np.column_stack([sm["i"], sm["j"]]).astype(np.intp)
    if pairs.shape[0] == 0:
        return pairs.astype(np.intp)
    gap = curve.norm(cq[pairs[:, 0]] - cf[pairs[:, 1]]) - rq[pairs[:, 0]] - rf[pairs[:, 1]]
    return pairs[gap < reach].astype(np.intp)


# --- exact conflicts --------------------------------------------------------------------------


def block_acc(p: np.ndarray, j: int, dt: float) -> np.ndarray:
    """Accelerations (q, 3) [m/s^2] on sample interval j of motions sampled as blocks (p: (k, q,
    3), k odd, one quadratic per block of two intervals): (p0 - 2 p1 + p2) / dt^2 of the block."""
    s = j - (j % 2)
    k = p.shape[0]
    i0, i1, i2 = min(s, k - 1), min(s + 1, k - 1), min(s + 2, k - 1)
    return (p[i0] - 2.0 * p[i1] + p[i2]) / (dt * dt)


def pair_threshold(lo: float, hi: float, a_i, b_i, a_k, b_k) -> np.ndarray:
    """Distance (p,) [m] a pair must keep: ``hi`` (min_distance + margin), or ``lo``
    (min_distance itself) for a pair closer than ``hi`` in the start or the end formation (both
    valid formations: such a pair has no margin to keep)."""
    own = np.minimum(curve.norm(a_i - a_k), curve.norm(b_i - b_k))
    return np.where(own >= hi, hi, lo) - 1e-9


TAU_MAX = 0.2  # [s] the longest block of a timed transition (its sample interval: half of it)


def check_rounding(acc: float) -> float:
    """The most [m] the exact pair check (Claim 2) may lose against a pair's true distance on
    one sample interval, ``|acc_i - acc_k| dt^2 / 8`` with both accelerations at most ``acc``
    [m/s^2] and ``dt <= TAU_MAX / 2``: a construction that keeps ``hi`` plus this passes the
    check wherever its proof holds (docs/method.md, "Layers along the normal")."""
    return 2.0 * acc * (0.5 * TAU_MAX) ** 2 / 8.0


def interval_bound(q0, q1, f0, f1, acc_q, acc_f, dt):
    """Lower bound (p,) [m] of the distance of pairs over one sample interval: the exact closest
    approach of the chords (linear relative motion) minus the relative motion's largest
    deviation from its chord, |acc_q - acc_f| dt^2 / 8 (both quadratic on the interval)."""
    return curve.closest_approach(q0 - f0, q1 - f1) - curve.norm(acc_q - acc_f) * dt * dt / 8.0


def conflicts(pq, pf, lo: float, hi: float, dt: float, ends_q, ends_f=None, perp: bool = False):
    """Pairs whose timed motions come closer than their threshold (:func:`pair_threshold`).

    Parameters
    ----------
    pq : (k, q, 3) [m] query motions sampled every ``dt`` [s] in blocks (k odd).
    pf : (k', f, 3) [m] reference motions (at rest after their last sample), or None: pairs
        within ``pq`` (i < j).
    lo, hi : min_distance and min_distance + margin [m].
    ends_q, ends_f : ((q, 3), (q, 3)) start and end points of each motion [m].
    perp : on each interval also the bound across the relative acceleration (the larger is
        kept; :func:`skyform.core.curve.across_bound`, on one interval a quadratic); set with
        the downwash ellipsoid (a formation's rows exactly ``min_vertical_distance`` apart sit
        at ``min_distance`` in the squashed metric, with no margin for the deviation).

    Returns
    -------
    pairs : (p, 2) int, (query, reference) indices (or (i, j) within pq), unique.
    dist : (p,) lower bound of the closest approach of each pair [m].
    """
    same = pf is None
    ref = pq if same else pf
    ends_f = ends_q if same else ends_f
    if pq.shape[1] == 0 or ref.shape[1] == 0:
        return np.empty((0, 2), np.intp), np.empty(0)
    pq = np.ascontiguousarray(pq, dtype=np.float64)
    ref = pq if same else np.ascontiguousarray(ref, dtype=np.float64)
    k = max(pq.shape[0], ref.shape[0])
    qcol, fcol = np.arange(pq.shape[1]), np.arange(ref.shape[1])
    qsh, fsh = np.zeros_like(qcol), np.zeros_like(fcol)
    slack = (_acc_max(pq, dt) + _acc_max(ref, dt)) * dt * dt / 8.0
    if not same and qcol.size <= FEW < fcol.size:
        # a few query motions: only the references whose box over the whole horizon comes
        # within reach of one of theirs can conflict (every window's box lies inside it)
        cq, rq = np.empty((qcol.size, 3)), np.empty(qcol.size)
        cf, rf = np.empty((fcol.size, 3)), np.empty(fcol.size)
        _boxes(pq, qcol, qsh, 0, k - 1, cq, rq)
        _boxes(ref, fcol, fsh, 0, k - 1, cf, rf)
        keep = np.unique(_few_pairs(cq, rq, cf, rf, hi + slack)[:, 1])
        if keep.size < fcol.size:
            pairs, dist = conflicts(pq, ref[:, keep], lo, hi, dt, ends_q,
                                    (ends_f[0][keep], ends_f[1][keep]), perp)  # fmt: skip
            pairs[:, 1] = keep[pairs[:, 1]]  # keep is sorted: the rows' order holds
            return pairs, dist
    cq, rq = np.empty((qcol.size, 3)), np.empty(qcol.size)
    cf, rf = (cq, rq) if same else (np.empty((fcol.size, 3)), np.empty(fcol.size))
    out_p, out_d = [], []
    for j0 in range(0, max(1, k - 1), WIN):  # windows of WIN sample intervals
        j1 = min(j0 + WIN, max(1, k - 1))
        _boxes(pq, qcol, qsh, j0, j1, cq, rq)
        if not same:
            _boxes(ref, fcol, fsh, j0, j1, cf, rf)
        pairs = _near_pairs(cq, rq, cf, rf, hi + slack, same)
        if pairs.shape[0] == 0:
            continue
        d = np.full(pairs.shape[0], np.inf)
        _pair_min(pq, qcol, qsh, ref, fcol, fsh, pairs[:, 0], pairs[:, 1], j0, j1, d, perp)
        a, b = pairs[:, 0], pairs[:, 1]
        thr = pair_threshold(lo, hi, ends_q[0][a], ends_q[1][a], ends_f[0][b], ends_f[1][b])
        bad = d < thr
        if bad.any():
            out_p.append(pairs[bad])
            out_d.append(d[bad])
    if not out_p:
        return np.empty((0, 2), np.intp), np.empty(0)
    pairs = np.concatenate(out_p)
    dist = np.concatenate(out_d)
    order = np.lexsort((dist, pairs[:, 1], pairs[:, 0]))
    pairs, dist = pairs[order], dist[order]
    first = np.ones(pairs.shape[0], dtype=bool)
    first[1:] = (pairs[1:] != pairs[:-1]).any(axis=1)
    return pairs[first], dist[first]


# --- candidate delays against placed drones ----------------------------------------------------


def candidate_conflicts(base, first, m: int, placed, lo: float, hi: float, dt: float,
                        ends_q, ends_f, perp: bool = False) -> np.ndarray:  # fmt: skip
    """Which of ``m`` start delays of each pending drone conflict with the placed drones.

    Parameters
    ----------
    base : (hb, p, 3) [m] each pending drone's motion started at block 0, sampled every ``dt``
        (at rest at its end after its last sample).
    first : (p,) the first delay tried [blocks]; delays first .. first + m - 1.
    m : delays per drone.
    placed : (h, f, 3) [m] the placed drones' motions (at rest after the last sample).
    lo, hi, dt, perp : as :func:`conflicts`.
    ends_q, ends_f : start and end points of the pending and the placed drones.

    Returns
    -------
    (p, m) bool, True where the delayed motion comes closer than its threshold to a placed
    drone on some interval.
    """
    hb, p, _ = base.shape
    h = placed.shape[0]
    bad = np.zeros((p, m), dtype=bool)
    if p == 0 or placed.shape[1] == 0:
        return bad
    base = np.ascontiguousarray(base, dtype=np.float64)
    placed = np.ascontiguousarray(placed, dtype=np.float64)
    delay = first[:, None] + np.arange(m)[None, :]  # (p, m) blocks
    who = np.repeat(np.arange(p), m)
    qsh = 2 * delay.ravel().astype(np.int64)  # the delays in samples
    horizon = max(h, int(qsh.max()) + hb)
    qa, qb = ends_q[0][who], ends_q[1][who]
    fcol = np.arange(placed.shape[1])
    fsh = np.zeros_like(fcol)
    slack = (_acc_max(base, dt) + _acc_max(placed, dt)) * dt * dt / 8.0
    flat = bad.ravel()
    cf, rf = np.empty((fcol.size, 3)), np.empty(fcol.size)
    for j0 in range(0, horizon - 1, WIN_DELAYS):  # windows of sample intervals
        j1 = min(j0 + WIN_DELAYS, horizon - 1)
        live = np.nonzero(~flat)[0]
        if live.size == 0:
            break
        lcol, lsh = who[live], qsh[live]
        cq, rq = np.empty((live.size, 3)), np.empty(live.size)
        _boxes(base, lcol, lsh, j0, j1, cq, rq)
        _boxes(placed, fcol, fsh, j0, j1, cf, rf)
        pairs = _near_pairs(cq, rq, cf, rf, hi + slack, False)
        if pairs.shape[0] == 0:
            continue
        d = np.full(pairs.shape[0], np.inf)
        _pair_min(base, lcol, lsh, placed, fcol, fsh, pairs[:, 0], pairs[:, 1], j0, j1, d, perp)
        g, other = live[pairs[:, 0]], pairs[:, 1]
        thr = pair_threshold(lo, hi, qa[g], qb[g], ends_f[0][other], ends_f[1][other])
        hit = g[d < thr]
        if hit.size:
            flat[hit] = True
    return bad


# --- geometry of the options ------------------------------------------------------------------


def polyline_clearance(
    way: np.ndarray, obstacles: ObstacleArrays, need: float | None = None
) -> np.ndarray:
    """(n,) lower bound of the clearance [m] along polylines ``way`` (n, m + 1, 3); with
    ``need``, for a test ``< need`` only: legs far from every solid are not probed and the legs
    the probes leave undecided against it are probed again
    (:func:`skyform.show.transitions.segment_clearance`)."""
    from skyform.show.transitions import segment_clearance

    n, m1, _ = way.shape
    if obstacles.m == 0 or n == 0:
        return np.full(n, np.inf)
    a = way[:, :-1].reshape(-1, 3)
    b = way[:, 1:].reshape(-1, 3)
    cl, _ = segment_clearance(a, b, obstacles, need=need, floor=need)
    return cl.reshape(n, m1 - 1).min(axis=1)


def layered_ways(a, b, obstacles: ObstacleArrays, min_distance: float, ceiling: float):
    """Altitude layers (n, 4, 3): up (or down) to a layer, level, down to the point. Layers
    are a greedy colouring of the level flights' conflicts, ``min_distance + 2 MARGIN`` apart
    from above the highest start, point and solid (plus clearance)."""
    top = float(max(a[:, 2].max(), b[:, 2].max()))
    if obstacles.m:
        top = max(top, float(obstacles.h.max()))
    layer = layer_of(a, b, min_distance)
    alt = np.minimum(top + (1 + layer) * (min_distance + 2 * MARGIN), ceiling)
    way = np.stack(
        [a, np.column_stack([a[:, :2], alt]), np.column_stack([b[:, :2], alt]), b], axis=1
    )
    return way


NO_LEVEL = -(1 << 40)  # a drone the greedy levels found no level for


@njit
def greedy_levels(order, pref, level, nb_ptr, nb_idx, below_ptr, below_idx, above_ptr,
                  above_idx, jlo, jhi, gmin, gmax, gap):  # fmt: skip
    """Lattice levels for the drones ``order`` (in that order), into ``level`` (entries already
    set are fixed): each takes the free level nearest its preferred one ``pref`` (upward first)
    less than ``gap`` from no level a neighbour (``nb``, CSR) already holds, at least ``gap``
    above every drone of ``below`` and beneath every drone of ``above`` already placed, within
    [jlo, jhi] (and the global [gmin, gmax]). A drone with no such level gets
    :data:`NO_LEVEL`. Greedy colouring, one pass."""
    stamp = np.zeros(gmax - gmin + 1, np.int64)
    for t in range(order.shape[0]):
        i = order[t]
        lo = max(jlo[i], gmin)
        hi = min(jhi[i], gmax)
        for e in range(below_ptr[i], below_ptr[i + 1]):
            k = below_idx[e]
            if level[k] != NO_LEVEL:
                lo = max(lo, level[k] + gap)
        for e in range(above_ptr[i], above_ptr[i + 1]):
            k = above_idx[e]
            if level[k] != NO_LEVEL:
                hi = min(hi, level[k] - gap)
        for e in range(nb_ptr[i], nb_ptr[i + 1]):
            k = nb_idx[e]
            if level[k] != NO_LEVEL:
                for q in range(max(gmin, level[k] - gap + 1), min(gmax, level[k] + gap - 1) + 1):
                    stamp[q - gmin] = t + 1
        found = NO_LEVEL
        if lo <= hi:
            p = min(max(pref[i], lo), hi)
            for step in range(2 * (hi - lo) + 2):
                if step == 0:
                    j = p
                elif step % 2 == 1:
                    j = p + (step + 1) // 2
                else:
                    j = p - step // 2
                if j < lo or j > hi:
                    continue
                if stamp[j - gmin] != t + 1:
                    found = j
                    break
        level[i] = found
    return level


def layer_of(a: np.ndarray, b: np.ndarray, min_distance: float) -> np.ndarray:
    """A layer (0, 1, ...) per drone such that no two drones of one layer come closer than
    ``min_distance + MARGIN`` horizontally when all fly level, synchronised, from a to b
    (greedy colouring of the conflict graph, most-conflicted drones first)."""
    from skyform.show.transitions import closest_approach

    n = a.shape[0]
    flat_a = np.column_stack([a[:, :2], np.zeros(n)])
    flat_b = np.column_stack([b[:, :2], np.zeros(n)])
    pairs, _, _ = closest_approach(flat_a, flat_b, min_distance + MARGIN)
    layer = np.zeros(n, dtype=np.intp)
    if pairs.shape[0] == 0:
        return layer
    both = np.concatenate([pairs, pairs[:, ::-1]])
    both = both[np.argsort(both[:, 0], kind="stable")]
    start = np.searchsorted(both[:, 0], np.arange(n + 1)).astype(np.int64)
    degree = np.diff(start)
    top = int(degree.max())  # a drone's colour is at most its degree
    # the compiled greedy pass with gap 1 and preferred level 0: each drone, most conflicted
    # first, takes the smallest layer none of its neighbours already holds
    none = np.zeros(n + 1, np.int64)
    empty = np.empty(0, np.int64)
    level = greedy_levels(np.argsort(-degree, kind="stable").astype(np.int64),
                          np.zeros(n, np.int64), np.full(n, NO_LEVEL, np.int64), start,
                          both[:, 1].astype(np.int64), none, empty, none, empty,
                          np.zeros(n, np.int64), np.full(n, top, np.int64), 0, top, 1)  # fmt: skip
    return level.astype(np.intp)


@njit
def _douglas_peucker(p, tol):
    n = p.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    keep[0] = True
    keep[n - 1] = True
    stack = [(0, n - 1)]
    while len(stack):
        i0, i1 = stack.pop()
        if i1 <= i0 + 1:
            continue
        d = p[i1] - p[i0]
        dd = (d * d).sum()
        best, arg = -1.0, -1
        for k in range(i0 + 1, i1):
            w = p[k] - p[i0]
            u = 0.0 if dd == 0 else min(1.0, max(0.0, (w * d).sum() / dd))
            e = w - u * d
            dist = math.sqrt((e * e).sum())
            if dist > best:
                best, arg = dist, k
        if best > tol:
            keep[arg] = True
            stack.append((i0, arg))
            stack.append((arg, i1))
    return keep


def reduce_path(path: np.ndarray, tol: float, obstacles=None, need: float = 0.0,
                max_legs: int = 12) -> np.ndarray:  # fmt: skip
    """A path (k, 3) [m] reduced to at most ``max_legs`` legs (Douglas-Peucker at ``tol``,
    doubled until few enough legs); with ``obstacles``, halved while the reduced legs come
    closer than ``need`` to a solid (down to 1 cm)."""
    p = np.ascontiguousarray(path, dtype=np.float64)
    step = np.concatenate([[True], (np.abs(np.diff(p, axis=0)) > 1e-9).any(axis=1)])
    p = p[step]
    if p.shape[0] <= 2:
        return p
    while True:
        keep = _douglas_peucker(p, tol)
        if keep.sum() - 1 > max_legs:
            tol *= 2
            continue
        out = p[keep]
        if obstacles is None or obstacles.m == 0 or tol < 0.01:
            return out
        if polyline_clearance(out[None], obstacles, need)[0] >= need:
            return out
        tol *= 0.5
        max_legs = 10**9


def side_detours(a: np.ndarray, b: np.ndarray, obstacles: ObstacleArrays, need: float,
                 spacing: float) -> np.ndarray:  # fmt: skip
    """Detours (q, 4, 3) a -> w -> p -> b around the solid each straight line a -> b cuts (its
    bounding circle): w at the line's point nearest the solid's axis, pushed out horizontally
    to ``r + need + spacing + (r - h)`` from the axis (h: the line's own distance, so the lines
    keep their order beside the solid); p back on the line where it has cleared the solid by
    ``need + spacing`` (so the drone reaches its point the way the straight line would). w is
    tried 1, 1.5, 2.25 and 3.4 times farther out until every leg clears every solid by
    ``need``."""
    from skyform.show.transitions import segment_clearance

    q = a.shape[0]
    out = np.stack([a, 0.5 * (a + b), b, b], axis=1)
    if q == 0 or obstacles.m == 0:
        return out
    _, which = segment_clearance(a, b, obstacles)
    which = np.maximum(which, 0)
    cx, cy, r = obstacles.x[which], obstacles.y[which], obstacles.r[which]
    c = np.column_stack([cx, cy])
    dxy = (b - a)[:, :2]
    dd = (dxy * dxy).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(dd > 0, ((c - a[:, :2]) * dxy).sum(axis=1) / np.where(dd > 0, dd, 1), 0.5)
    u = np.clip(u, 0.0, 1.0)
    near = a + u[:, None] * (b - a)
    off = near[:, :2] - c
    h = np.sqrt((off * off).sum(axis=1))
    perp = np.column_stack([-dxy[:, 1], dxy[:, 0]])
    pn = np.sqrt((perp * perp).sum(axis=1))
    perp = np.where(pn[:, None] > 0, perp / np.where(pn > 0, pn, 1)[:, None], [1.0, 0.0])
    side = np.where(h[:, None] > 1e-6, off / np.where(h > 1e-6, h, 1)[:, None], perp)
    base = r + need + spacing + np.maximum(0.0, r - h)
    # where the line has cleared the solid again (64 probes along it)
    from skyform.geometry.obstacles import clearance

    ss = np.linspace(0.0, 1.0, 65)
    probe = a[:, None] + ss[None, :, None] * (b - a)[:, None]
    cl = clearance(probe.reshape(-1, 3), obstacles).min(axis=1).reshape(q, ss.size)
    low = cl < need + spacing
    last = np.where(low.any(axis=1), ss.size - 1 - np.argmax(low[:, ::-1], axis=1), 0)
    u_out = ss[np.minimum(last + 1, ss.size - 1)]
    u_out = np.maximum(u_out, u)
    p_out = a + u_out[:, None] * (b - a)
    todo = np.ones(q, bool)
    for grow in (1.0, 1.5, 2.25, 3.4):
        w = np.column_stack([c + side * (base * grow)[:, None], near[:, 2]])
        cand = np.stack([a, w, p_out, b], axis=1)
        idx = np.nonzero(todo)[0]
        good = polyline_clearance(cand[idx], obstacles, need) >= need
        out[idx] = cand[idx]
        todo[idx[good]] = False
        if not todo.any():
            break
    return out


# --- the schedule -----------------------------------------------------------------------------

KINDS = ("synchronised", "delayed", "detour", "layered", "planned")
SYNC, DELAYED, DETOURED, LAYERED, PLANNED = range(5)


@dataclass
class Transition:
    """A timed transition: ``samples`` (k, n, 3) [m] every ``dt`` [s] (k odd, one quadratic per
    block of two intervals, at rest at both ends), the motions they sample, how each drone flies
    (``kind`` (n,) index into :data:`KINDS`) and what the schedule did (``info``)."""

    samples: np.ndarray | None  # None: the schedule failed
    dt: float
    motions: Motions
    kind: np.ndarray
    info: dict
    late: np.ndarray | None = None  # (n,) bool: drones that stayed, for a later wave
    waves: int = 1

    @property
    def ok(self) -> bool:
        return self.samples is not None

    @property
    def duration(self) -> float:
        if self.samples is None:
            return math.inf
        return float((self.samples.shape[0] - 1) * self.dt)

    @property
    def method(self) -> str:
        moving = (np.abs(self.motions.way[:, -1] - self.motions.way[:, 0]).max(axis=1) > 0) | (
            self.motions.blocks() > 0
        )
        used = self.kind[moving]
        name = KINDS[int(used.max())] if used.size else KINDS[SYNC]
        return name if self.waves == 1 else f"{name}, {self.waves} waves"


def _profile(way: np.ndarray, vxy: float, vz: float, acc: float, tau: float):
    d = np.diff(way, axis=1)
    length = np.sqrt((d * d).sum(axis=2))
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(length[..., None] > 0, d / np.where(length > 0, length, 1)[..., None], 0)
    vcap = line_speed(unit, vxy, vz)
    return fastest_blocks(length, vcap, acc, tau)


class _Plan:
    """The schedule's state: every drone's path, profile, delay and kind."""

    def __init__(self, a, b, tau, vxy, vz, acc, s: float = 1.0, normal=None):
        self.n = a.shape[0]
        self.normal = normal  # the points' plane normal (3,), for the shapes along it
        self.a, self.b = a, b
        self.tau, self.vxy, self.vz, self.acc = tau, vxy, vz, acc
        self.s = s  # the downwash ellipsoid's vertical scale: pairs are checked squashed
        way = np.stack([a, b], axis=1)
        na, nc = _profile(way, vxy, vz, acc, tau)
        self.m = Motions(way, na, nc, np.zeros(self.n, np.int64), tau)
        self.kind = np.full(self.n, DELAYED, dtype=np.intp)

    def set_paths(self, idx: np.ndarray, ways: list[np.ndarray] | np.ndarray, kind: int):
        """Give drones ``idx`` new polylines (each (m_i + 1, 3)), their fastest profiles."""
        ways = [np.asarray(w, dtype=np.float64) for w in ways]
        legs = max([self.m.na.shape[1]] + [w.shape[0] - 1 for w in ways])
        if legs > self.m.na.shape[1]:  # pad every drone with zero legs
            extra = legs - self.m.na.shape[1]
            last = self.m.way[:, -1:]
            self.m.way = np.concatenate([self.m.way, np.repeat(last, extra, axis=1)], axis=1)
            z = np.zeros((self.n, extra), np.int64)
            self.m.na = np.concatenate([self.m.na, z], axis=1)
            self.m.nc = np.concatenate([self.m.nc, z], axis=1)
        for i, w in zip(np.asarray(idx).tolist(), ways, strict=True):  # few drones: fallbacks
            full = np.concatenate([w, np.repeat(w[-1:], legs + 1 - w.shape[0], axis=0)])
            self.m.way[i] = full
        idx = np.asarray(idx, dtype=np.intp)
        na, nc = _profile(self.m.way[idx], self.vxy, self.vz, self.acc, self.tau)
        self.m.na[idx], self.m.nc[idx] = na, nc
        self.m.start[idx] = 0
        self.kind[idx] = kind

    def synchronise(self, idx) -> None:
        """Drones ``idx`` fly each leg in one common window (one trapezoid shape per leg for
        all of them; a zero-length leg is a rest of the window's length)."""
        idx = np.asarray(idx, dtype=np.intp)
        d = np.diff(self.m.way[idx], axis=1)
        length = np.sqrt((d * d).sum(axis=2))
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = np.where(length[..., None] > 0,
                            d / np.where(length > 0, length, 1)[..., None], 0)  # fmt: skip
        vcap = line_speed(unit, self.vxy, self.vz)
        for leg in range(length.shape[1]):
            na, nc = common_blocks(length[:, leg], vcap[:, leg], self.acc, self.tau)
            self.m.na[idx, leg], self.m.nc[idx, leg] = na, nc

    def ends(self, idx):
        """Start and end points of drones ``idx`` as the pair checks see them (squashed by the
        ellipsoid's vertical scale, :mod:`skyform.core.downwash`)."""
        return squash(self.m.way[idx, 0], self.s), squash(self.m.way[idx, -1], self.s)

    def checked(self, idx, zero_start: bool = False):
        """:meth:`sampled` as the pair checks see it: squashed (the ellipsoid made a sphere;
        a linear map, so every chord and deviation bound holds)."""
        return squash(self.sampled(idx, zero_start=zero_start), self.s)

    def sampled(self, idx, zero_start: bool = False, horizon: int | None = None):
        """Samples (h, len(idx), 3) of drones ``idx`` to the last one's rest (or ``horizon``)."""
        idx = np.asarray(idx, dtype=np.intp)
        if zero_start:
            end = self.m.blocks()[idx]
            shift = -self.m.start[idx]
        else:
            end = self.m.end()[idx]
            shift = None
        h = horizon if horizon is not None else 2 * int(end.max(initial=0)) + 1
        return self.m.positions(idx, 0, max(h, 3), shift)


def precedence_edges(way: np.ndarray, idx: np.ndarray, a: np.ndarray, b: np.ndarray,
                     radius: float) -> np.ndarray:  # fmt: skip
    """Rows (e, 3) (i, k, path): drone i should go before drone k, found on the path of
    drone ``path``. For the paths ``way[idx]``
    (polylines (n, m + 1, 3)): i before k when i's path passes within ``radius`` of k's point
    b_k (k waits there once arrived), k before i when it passes k's start a_k (k waits there
    until it leaves). Paths are sampled at most radius / 4 apart (a heuristic for the order:
    safety is verified exactly later)."""
    idx = np.asarray(idx, dtype=np.intp)
    n = np.int64(a.shape[0])
    sub = way[idx]
    seg_a = sub[:, :-1].reshape(-1, 3)
    seg_b = sub[:, 1:].reshape(-1, 3)
    own = np.repeat(idx, sub.shape[1] - 1)
    length = np.sqrt(((seg_b - seg_a) ** 2).sum(axis=1))
    keep = length > 0
    seg_a, seg_b, own, length = seg_a[keep], seg_b[keep], own[keep], length[keep]
    if own.size == 0:
        return np.empty((0, 3), np.intp)
    k = np.ceil(length / (0.25 * radius)).astype(np.int64) + 1
    who = np.repeat(own, k)
    seg = np.repeat(np.arange(own.size), k)
    first = np.concatenate([[0], np.cumsum(k)[:-1]])
    u = (np.arange(who.size) - np.repeat(first, k)) / np.repeat(k - 1, k)
    pts = seg_a[seg] + u[:, None] * (seg_b - seg_a)[seg]
    edges = []
    for ends, before in ((b, True), (a, False)):
        found = cross_pairs(ends, pts, radius)
        assert found is not None  # no cap
        at, other = found
        if at.size == 0:
            continue
        me = who[at]
        key = np.unique((me * n + other)[me != other])  # sorted as the rows (me, other)
        e = np.stack([key // n, key % n], axis=1).astype(np.intp)
        e = e if before else e[:, ::-1]
        src = e[:, 0] if before else e[:, 1]  # whose path made the edge
        edges.append(np.column_stack([e, src]))
    return np.concatenate(edges) if edges else np.empty((0, 3), np.intp)


def precedence_depth(n: int, edges: np.ndarray, rounds: int = 30) -> np.ndarray:
    """Depth (n,) of each drone: the longest chain of ``edges`` (i before k) before it
    (``rounds`` relaxations; a cycle stops growing there)."""
    depth = np.zeros(n)
    if edges.shape[0] == 0:
        return depth
    for _ in range(rounds):
        new = depth.copy()
        np.maximum.at(new, edges[:, 1], depth[edges[:, 0]] + 1)
        if (new == depth).all():
            break
        depth = new
    return depth


def _ranked(edges: np.ndarray, rank: np.ndarray) -> np.ndarray:
    """The edges that agree with the rank (a total order: no cycles)."""
    return edges[rank[edges[:, 0]] < rank[edges[:, 1]]] if edges.shape[0] else edges


def _hold(edges: np.ndarray, pending: np.ndarray) -> np.ndarray:
    """(n,) drones with a pending predecessor."""
    held = np.zeros(pending.size, bool)
    if edges.shape[0]:
        held[edges[pending[edges[:, 0]], 1]] = True
    return held


def _losers(pairs: np.ndarray, rank: np.ndarray) -> np.ndarray:
    """Indices that lose a conflict: of each pair the one of larger ``rank`` (lower priority)."""
    if pairs.shape[0] == 0:
        return np.empty(0, np.intp)
    ri, rk = rank[pairs[:, 0]], rank[pairs[:, 1]]
    return np.unique(np.where(ri > rk, pairs[:, 0], pairs[:, 1]))


def schedule(
    a: np.ndarray,
    b: np.ndarray,
    limits,
    obstacles: ObstacleArrays,
    detour=None,
    first: np.ndarray | None = None,
    tau: float | None = None,
    side: bool = True,
    late: bool = False,
    normal: np.ndarray | None = None,
    pace: str = "common",
    within: float | None = None,
) -> Transition:
    """Time a transition a -> b for every drone (the cheapest safe option per drone).

    Parameters
    ----------
    a, b : (n, 3) [m] positions now and at the end (b == a: the drone stays).
    limits : Limits (speeds, acceleration, min_distance, min_clearance, max_altitude).
    obstacles : ObstacleArrays.
    detour : callable(idx (q,), a (q, 3), b (q, 3)) -> list of (k_i, 3) paths, optional: a path
        around the solids for drones whose straight corridor a solid blocks (the planner).
    first : (n,) bool, optional: drones placed before the others when they conflict (spares
        clearing the way).
    tau : block length [s]; default from the longest move (1/40 of it, 0.02..0.2 s).
    side : try a short detour beside the solid before the planner's path.
    late : a drone past every option stays where it is (at rest for the whole transition,
        checked as such against every drone placed) and is marked in ``late``, to fly in a
        later wave (:func:`waves`), instead of failing the schedule.
    normal : (3,) unit normal of the points' plane, optional: the ladder then also tries the
        shapes across it first and along it first (into a wall square to it), when it is not
        vertical (level first and vertical first are those shapes for a horizontal plane).
    pace : ``common`` (default): the straight lines with one common trapezoid shape (one
        progress for all, the synchronised lines); ``own``: each on its own fastest profile
        from the start (no delay), which is shorter where the common shape is held back by
        lines of other directions and lengths (both are checked by the same exact test).
    within : [s] of flight, optional: another transition at hand flies this long, so no drone
        is placed to end later (a delay that would is treated as past the delay budget: the
        drone takes its next option); the schedule fails at once when its synchronised lines
        alone end later. Deterministic: flight seconds, never the clock.

    Returns
    -------
    Transition; its ``samples`` are None (and ``info["failed"]`` says why) when some drone
    found no safe option.
    """
    from skyform.show.transitions import segment_clearance

    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    n = a.shape[0]
    lo = float(limits.min_distance)
    hi = lo + MARGIN
    need_cl = float(limits.min_clearance) + MARGIN
    vxy, vz = FILL * limits.max_speed_xy, FILL * limits.max_speed_z
    acc = FILL * limits.max_acceleration
    delta = b - a
    length = np.sqrt((delta * delta).sum(axis=1))
    moving = length > 1e-9
    b = np.where(moving[:, None], b, a)
    t_line = rest_to_rest_time(delta, vxy, vz, acc)
    longest = float(t_line.max(initial=0.0))
    if tau is None:  # a multiple of 2 ms: sample times are whole milliseconds
        tau = float(np.clip(round(longest / 40.0 / 0.002) * 0.002, 0.02, TAU_MAX))
    dt = 0.5 * tau
    plan = _Plan(a, b, tau, vxy, vz, acc, float(limits.vertical_scale), _tilted(normal))
    info: dict = {"tau_s": tau, "rounds": 0, "demoted": 0}
    blocked = np.zeros(n, dtype=bool)
    if obstacles.m and moving.any():
        cl, _ = segment_clearance(a[moving], b[moving], obstacles, need=need_cl, floor=need_cl)
        blocked[np.nonzero(moving)[0][cl < need_cl]] = True
    sync = moving & ~blocked
    # synchronised: one trapezoid shape for every straight line (or each its own, at once)
    if sync.any():
        d = delta[sync] / length[sync, None]
        shape = common_blocks if pace == "common" else fastest_blocks
        na_s, nc_s = shape(length[sync], line_speed(d, vxy, vz), acc, tau)
        plan.m.na[sync, 0], plan.m.nc[sync, 0] = na_s, nc_s
        plan.kind[sync] = SYNC if pace == "common" else DELAYED
    info["synchronised_s"] = (
        float((2 * plan.m.na[sync, 0] + plan.m.nc[sync, 0]).max(initial=0)) * tau
    )
    limit = np.iinfo(np.int64).max if within is None else math.floor(within / tau + 1e-9)
    if within is not None:
        info["within_s"] = within
        if info["synchronised_s"] > within:
            info["failed"] = f"the straight lines alone fly longer than {within:g} s"
            return _failed(n, info)
    w0 = np.zeros(n, np.int64)
    stage = np.zeros(n, np.intp)  # STRAIGHT, DETOUR, the LADDER's shapes, FAILED
    if blocked.any():
        idx = np.nonzero(blocked)[0]
        # a short detour beside the solid first, then the planner's path, then the ladder
        ways = side_detours(a[idx], b[idx], obstacles, need_cl, lo)
        ok = polyline_clearance(ways, obstacles, need_cl) >= need_cl
        ok &= side
        if ok.any():
            plan.set_paths(idx[ok], list(ways[ok]), DETOURED)
            plan.synchronise(idx[ok])  # side by side around the solid, as straight lines do
            stage[idx[ok]] = DETOUR
        idx = idx[~ok]
        ok = np.zeros(idx.size, bool)
        if detour is not None and idx.size:
            paths = detour(idx, a[idx], b[idx])
            reduced = [reduce_path(np.vstack([a[i], p, b[i]]), 0.5, obstacles, need_cl)
                       for i, p in zip(idx, paths, strict=True)]  # fmt: skip
            ok = polyline_clearance(_pad(reduced), obstacles, need_cl) >= need_cl
            if ok.any():
                plan.set_paths(idx[ok], [w for w, o in zip(reduced, ok, strict=True) if o], PLANNED)
                stage[idx[ok]] = DETOUR
        if (~ok).any():
            stage[idx[~ok]] = DETOUR
            _next_shape(plan, idx[~ok], stage, obstacles, lo, limits.max_altitude, need_cl, w0)
    info["blocked"] = int(blocked.sum())
    stay_late = np.zeros(n, dtype=bool)
    if (stage == FAILED).any():
        if not late:
            info["failed"] = f"{int((stage == FAILED).sum())} blocked drones found no clear path"
            return _failed(n, info)
        idx = np.nonzero(stage == FAILED)[0]  # nothing is placed yet: they simply stay
        _stay(plan, idx)
        stay_late[idx] = True
        moving[idx] = False
        sync[idx] = False
    # priority: drones that stay, then ``first``, then drones around solids, then by the
    # precedence of paths over starts and points, then the longest
    edges = precedence_edges(plan.m.way, np.nonzero(moving)[0], a, b, hi)
    prio = t_line.copy() - 1e3 * precedence_depth(n, edges)
    prio = np.where(blocked, 5e5 + prio, prio)
    if first is not None:
        prio = np.where(first, 1e6 + prio, prio)
    prio = np.where(moving, prio, 1e9)
    rank = np.empty(n, np.intp)
    rank[np.argsort(-prio, kind="stable")] = np.arange(n)
    # round 0: synchronised straight lines, the detours at once
    pending = np.zeros(n, dtype=bool)
    idx0 = np.arange(n)
    pos = plan.checked(idx0)
    pairs, _ = conflicts(pos, None, lo, hi, dt, plan.ends(idx0), perp=plan.s != 1.0)
    lose = _losers(pairs, rank)
    pending[lose] = True
    info["synchronised_conflicts"] = int(pairs.shape[0])
    order = _ranked(edges, rank)
    while True:  # a drone whose predecessor is pending waits for it
        held = _hold(order, pending) & ~pending & moving
        if not held.any():
            break
        pending |= held
    fast = pending & (sync | (plan.kind == DETOURED))
    if fast.any():
        idx = np.nonzero(fast)[0]
        plan.m.na[idx], plan.m.nc[idx] = _profile(plan.m.way[idx], vxy, vz, acc, tau)
        plan.kind[idx] = DELAYED
    demoted = np.zeros(n, np.intp)
    for rnd in range(MAX_ROUNDS):
        P = np.nonzero(pending)[0]
        if P.size == 0:
            break
        # a delay budget as long as the longest path flown (at least 2 s)
        cap = math.ceil(max(2.0, info["synchronised_s"]) / tau)
        cap = max(cap, int(plan.m.blocks().max())) * CAP_FACTOR
        info["rounds"] = rnd + 1
        held = _hold(order, pending)
        P = P[~held[P]]  # the highest ranked pending drone is never held
        F = np.nonzero(~pending)[0]
        m = int(np.clip(20000 // max(1, P.size), 4, WINDOW))
        base = plan.checked(P, zero_start=True)
        placed = plan.checked(F) if F.size else np.empty((3, 0, 3))
        ends_f = plan.ends(F) if F.size else None
        bad = candidate_conflicts(
            base, w0[P], m, placed, lo, hi, dt, plan.ends(P), ends_f, perp=plan.s != 1.0
        )
        ok = ~bad
        if within is not None:  # no delay that ends past the transition at hand
            late_end = limit - plan.m.blocks()[P]
            ok &= (w0[P][:, None] + np.arange(ok.shape[1])[None, :]) <= late_end[:, None]
        found = ok.any(axis=1)
        dsel = w0[P] + np.argmax(ok, axis=1)
        Q = P[found]
        if Q.size:
            plan.m.start[Q] = dsel[found]
            lose = Q[np.isin(Q, _within(plan, Q, lo, hi, dt, rank))]
            win = Q[~np.isin(Q, lose)]
            pending[win] = False
            w0[lose] = plan.m.start[lose]
        nf = P[~found]
        w0[nf] += m
        over = w0[nf] > cap
        if within is not None:
            over |= w0[nf] > limit - plan.m.blocks()[nf]
        ex = nf[over]
        if ex.size:
            _escalate(plan, ex, pending, w0, stage, demoted, rank, obstacles, lo, hi, dt,
                      limits.max_altitude, need_cl, info)  # fmt: skip
            fresh = precedence_edges(plan.m.way, ex, a, b, hi)
            edges = np.concatenate([edges[~np.isin(edges[:, 2], ex)], fresh])
            order = _ranked(edges, rank)
            if late and (stage[ex] == FAILED).any():
                out = ex[stage[ex] == FAILED]
                _stay(plan, out)
                stay_late[out] = True
                # the placed drones that come too close to them at rest go back to pending
                F = np.nonzero(~pending & ~stay_late)[0]
                if F.size:
                    pairs, _ = conflicts(plan.checked(out), plan.checked(F), lo, hi, dt,
                                         plan.ends(out), plan.ends(F), plan.s != 1.0)  # fmt: skip
                    back = F[np.unique(pairs[:, 1])] if pairs.shape[0] else F[:0]
                    pending[back] = True
                    w0[back] = 0
                    plan.m.start[back] = 0
                pending[out] = False
            if (stage[ex] == FAILED).any() and not late:
                info["failed"] = f"{int((stage[ex] == FAILED).sum())} drones found no safe option"
                info["failed_drones"] = np.nonzero(stage == FAILED)[0].tolist()[:100]
                return _failed(n, info)
    if pending.any():
        info["failed"] = f"{int(pending.sum())} drones unplaced after {MAX_ROUNDS} rounds"
        info["failed_drones"] = np.nonzero(pending)[0].tolist()[:100]
        return _failed(n, info)
    samples = plan.sampled(np.arange(n))
    if samples.shape[0] % 2 == 0:  # pragma: no cover - sampled() gives 2 k + 1
        samples = np.concatenate([samples, samples[-1:]])
    counts = {KINDS[k]: int(((plan.kind == k) & moving_any(plan)).sum()) for k in range(len(KINDS))}
    info["drones_by_method"] = counts
    info["longest_line_s"] = longest
    if stay_late.any():
        info["late"] = int(stay_late.sum())
    return Transition(samples, dt, plan.m, plan.kind.copy(), info, stay_late)


def _stay(plan: _Plan, idx: np.ndarray) -> None:
    """Drones ``idx`` stay at their starts for the whole transition (a later wave moves them)."""
    idx = np.asarray(idx, dtype=np.intp)
    plan.set_paths(idx, list(np.repeat(plan.a[idx, None], 2, axis=1)), SYNC)
    plan.b[idx] = plan.a[idx]


SIDE_STEP = 2.0  # a side shape's offset, in (min_distance + 2 margin)
WAVES = 3  # waves of one transition at most (the drones of a wave that find no option wait)


def waves(a: np.ndarray, b: np.ndarray, limits, obstacles: ObstacleArrays, detour=None,
          first: np.ndarray | None = None, side: bool = True,
          max_waves: int = WAVES, normal: np.ndarray | None = None,
          pace: str = "common", within: float | None = None) -> Transition:  # fmt: skip
    """:func:`schedule` in waves: the drones that find no option stay at rest while the others
    fly (``late=True``); once every drone of the wave is at rest, the next wave flies them from
    there against the others at rest at their points, at the same block length. Fails (as
    :func:`schedule` does) only when drones are left after ``max_waves`` waves.

    The joined transition is one set of timed motions: a drone of wave k starts once wave k - 1
    has ended (its delay counts the earlier waves' blocks), so the samples are the
    concatenation of the waves' samples and stay one quadratic per block. ``within``: as
    :func:`schedule`, for one wave only (later waves end later still)."""
    tr = schedule(a, b, limits, obstacles, detour, first, side=side, late=max_waves > 1,
                  normal=normal, pace=pace,
                  within=within if max_waves == 1 else None)  # fmt: skip
    parts = [tr]
    pos = np.asarray(a, dtype=np.float64)
    while parts[-1].ok and parts[-1].late is not None and parts[-1].late.any():
        late = parts[-1].late
        pos = np.where(late[:, None], pos, np.asarray(b, dtype=np.float64))
        nxt = schedule(pos, b, limits, obstacles, detour, None, tau=tr.motions.tau, side=side,
                       late=len(parts) + 1 < max_waves, normal=normal, pace=pace)  # fmt: skip
        nxt.info["wave"] = len(parts) + 1
        if not nxt.ok:
            nxt.info["earlier_waves"] = [q.info for q in parts]
            return nxt
        parts.append(nxt)
    return parts[0] if len(parts) == 1 else _join(parts)


def _pad_legs(m: Motions, legs: int) -> Motions:
    extra = legs - m.na.shape[1]
    if extra <= 0:
        return m
    z = np.zeros((m.n, extra), np.int64)
    way = np.concatenate([m.way, np.repeat(m.way[:, -1:], extra, axis=1)], axis=1)
    return Motions(way, np.concatenate([m.na, z], axis=1), np.concatenate([m.nc, z], axis=1),
                   m.start.copy(), m.tau, m.kind)  # fmt: skip


def _join(parts: list[Transition]) -> Transition:
    """One transition of consecutive waves (each drone moves in one wave only)."""
    legs = max(p.motions.na.shape[1] for p in parts)
    m = _pad_legs(parts[0].motions, legs)
    m = Motions(m.way.copy(), m.na.copy(), m.nc.copy(), m.start.copy(), m.tau)
    kind = parts[0].kind.copy()
    head = parts[0].samples
    assert head is not None  # every wave joined was scheduled
    samples = [head]
    offset = (head.shape[0] - 1) // 2  # blocks flown so far
    for prev, p in itertools.pairwise(parts):
        assert prev.late is not None and p.samples is not None
        idx = np.nonzero(prev.late)[0]
        q = _pad_legs(p.motions, legs)
        m.way[idx], m.na[idx], m.nc[idx] = q.way[idx], q.na[idx], q.nc[idx]
        m.start[idx] = q.start[idx] + offset
        kind[idx] = p.kind[idx]
        samples.append(p.samples[1:])
        offset += (p.samples.shape[0] - 1) // 2
    info = dict(parts[0].info)
    info["waves"] = [p.info for p in parts[1:]]
    return Transition(np.concatenate(samples), parts[0].dt, m, kind, info, None, len(parts))


def _failed(n: int, info: dict) -> Transition:
    empty = Motions(np.zeros((n, 2, 3)), np.zeros((n, 1), np.int64), np.zeros((n, 1), np.int64),
                    np.zeros(n, np.int64), 1.0)  # fmt: skip
    return Transition(None, 0.0, empty, np.zeros(n, np.intp), info)


def moving_any(plan: _Plan) -> np.ndarray:
    """(n,) whether each drone's path moves at all."""
    return plan.m.blocks() > 0


def _pad(ways: list[np.ndarray]) -> np.ndarray:
    legs = max(w.shape[0] for w in ways)
    return np.stack(
        [np.concatenate([w, np.repeat(w[-1:], legs - w.shape[0], axis=0)]) for w in ways]
    )


def _within(plan: _Plan, Q: np.ndarray, lo, hi, dt, rank) -> np.ndarray:
    """The drones of Q that lose a conflict with a drone of Q (at their chosen delays)."""
    if Q.size < 2:
        return np.empty(0, np.intp)
    pos = plan.checked(Q)
    pairs, _ = conflicts(pos, None, lo, hi, dt, plan.ends(Q), perp=plan.s != 1.0)
    return _losers(Q[pairs], rank) if pairs.shape[0] else np.empty(0, np.intp)


(STRAIGHT, DETOUR, ACROSS_FIRST, NORMAL_FIRST, LEVEL_FIRST, VERTICAL_FIRST, SIDE_LEFT, SIDE_RIGHT,
 LAYER, FAILED) = range(10)  # fmt: skip
# after straight lines (or a planned detour), in this order (the two along the points' normal
# only where it is tilted: into a wall square to it before level and vertical moves)
LADDER = (ACROSS_FIRST, NORMAL_FIRST, LEVEL_FIRST, VERTICAL_FIRST, SIDE_LEFT, SIDE_RIGHT, LAYER)
TILTED = 0.1  # a plane normal with |z| above 1 - this is vertical (its shapes are level/vertical)


def _tilted(normal) -> np.ndarray | None:
    """``normal`` as a unit (3,) array, or None when absent or vertical."""
    if normal is None:
        return None
    nrm = np.asarray(normal, dtype=np.float64)
    nrm = nrm / float(np.linalg.norm(nrm))
    return None if abs(float(nrm[2])) > 1.0 - TILTED else nrm


def _ways(plan: _Plan, idx, shape: int, obstacles, lo, ceiling) -> np.ndarray | None:
    """Polylines (q, 4, 3) of one detour shape for drones ``idx`` (None: the shape does not
    apply, a shape along the points' normal without a tilted normal)."""
    a, b = plan.a[idx], plan.b[idx]
    if shape in (ACROSS_FIRST, NORMAL_FIRST):  # the level / vertical shapes along the normal
        if plan.normal is None:
            return None
        along = ((b - a) @ plan.normal)[:, None] * plan.normal
        mid = b - along if shape == ACROSS_FIRST else a + along
        return np.stack([a, mid, b, b], axis=1)
    if shape == LEVEL_FIRST:  # level at the start's altitude, then vertically
        mid = np.column_stack([b[:, :2], a[:, 2]])
        return np.stack([a, mid, b, b], axis=1)
    if shape == VERTICAL_FIRST:  # vertically to the point's altitude, then level
        mid = np.column_stack([a[:, :2], b[:, 2]])
        return np.stack([a, mid, b, b], axis=1)
    if shape in (SIDE_LEFT, SIDE_RIGHT):  # out to one side (level, across the line), back in
        d = (b - a)[:, :2]
        dn = np.sqrt((d * d).sum(axis=1))
        side = np.where(dn[:, None] > 1e-9, np.column_stack([-d[:, 1], d[:, 0]])
                        / np.where(dn > 1e-9, dn, 1.0)[:, None], [1.0, 0.0])  # fmt: skip
        off = np.column_stack([side, np.zeros(len(idx))]) * SIDE_STEP * (lo + 2 * MARGIN)
        off = off if shape == SIDE_LEFT else -off
        return np.stack([a, a + off, b + off, b], axis=1)
    return layered_ways(a, b, obstacles, lo, ceiling - 0.5)


def _next_shape(plan: _Plan, idx, stage, obstacles, lo, ceiling, need_cl, w0) -> None:
    """Move drones ``idx`` to the next shape of the ladder whose legs clear the solids (its
    delays tried from 0 again); past the last, FAILED."""
    idx = np.asarray(idx, dtype=np.intp)
    left = idx
    for shape in LADDER:
        if left.size == 0:
            break
        here = left[stage[left] < shape]
        if here.size == 0:
            continue
        ways = _ways(plan, here, shape, obstacles, lo, ceiling)
        if ways is None:
            continue
        clear = polyline_clearance(ways, obstacles, need_cl) >= need_cl
        go = here[clear]
        if go.size:
            plan.set_paths(go, list(ways[clear]), LAYERED)
            stage[go] = shape
            w0[go] = 0
        left = left[~np.isin(left, go)]
    stage[left] = FAILED


def _escalate(plan, ex, pending, w0, stage, demoted, rank, obstacles, lo, hi, dt, ceiling,
              need_cl, info) -> None:  # fmt: skip
    """Drones ``ex`` found no delay within the budget. Each first tries to go before the placed
    drones in its way, at no delay on its path (those are placed again; a drone may go first
    GO_FIRST times, be sent back SENT_BACK times); the others take the next detour shape (across
    the points' normal first, along it first, level first, vertical first, out to the left or
    the right, an altitude layer); past the last shape a drone is FAILED."""
    plan.m.start[ex] = 0
    F = np.nonzero(~pending)[0]
    pos = plan.checked(ex)
    if F.size:
        placed = plan.checked(F)
        pairs, _ = conflicts(pos, placed, lo, hi, dt, plan.ends(ex), plan.ends(F), plan.s != 1.0)
        pairs = pairs[np.argsort(pairs[:, 0], kind="stable")]
        cut = np.searchsorted(pairs[:, 0], np.arange(ex.size + 1))
        blockers_of = [F[pairs[cut[k] : cut[k + 1], 1]] for k in range(ex.size)]
    else:
        blockers_of = [np.empty(0, np.intp)] * ex.size
    lose = set(_within(plan, ex, lo, hi, dt, rank).tolist())
    used: set[int] = set()
    up = []
    blocks = plan.m.blocks()
    for k, i in enumerate(ex.tolist()):  # the few drones out of budget
        bl = blockers_of[k]
        can = (
            i not in lose
            and demoted[i] < GO_FIRST
            and (blocks[bl] > 0).all()
            and (demoted[bl] < SENT_BACK).all()
            and not (set(bl.tolist()) & used)
        )
        if can:
            pending[i] = False
            pending[bl] = True
            w0[bl] = 0
            plan.m.start[bl] = 0
            demoted[bl] += 1
            demoted[i] += 1
            used.update(bl.tolist())
            used.add(i)
            info["demoted"] += int(bl.size)
        else:
            up.append(i)
    if up:
        _next_shape(plan, np.asarray(up, np.intp), stage, obstacles, lo, ceiling, need_cl, w0)
