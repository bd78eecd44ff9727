"""The independent check of an RTH plan (docs/rth.md, "The check").

It reads the plan as the ``.skyc`` carries it (per drone ``{"version": 1, "entries": [...]}``)
and re-derives, from the execution model alone, what every drone does after an RTH command at a
moment ``t``: it brakes along its velocity at ``max_acceleration`` (a straight segment, exact
kinematics), holds at the stop point for ``preDelay``, flies level to above the target over
``duration`` (any monotone progress), holds ``postDelay``, descends vertically at 1..3 m/s and
stays on the ground. Each phase is a segment in space with a time window after ``t``; the
descent is cut into bands, each passed within a window that holds for every descent speed in
[1, 3] m/s.

Triggers: the midpoints of ``M`` equal slices of every whole second. Between a trigger and any
moment of its slice (half a slice away) every segment end moves by at most ``lip * dt / 2``
with ``lip = |v| (1 + |a| / a_max)`` (the stop point's speed in ``t``; bounds of the flown curve
over the second) and a braking time changes by at most ``|a| / a_max * dt / 2``: distances are
judged less both drones' inflation and windows widened by that slack, so a pass at the triggers
covers every moment of the flight.

Checks: two phases of two drones whose windows overlap stay ``min_distance`` apart (exact
segment distances; candidates by a sweep over the segments' boxes, never n x n); two
braking drones likewise, on their exact braking motions; every phase ``min_clearance`` from
every solid, ``z >= 0`` and ``<= max_altitude``; every level flight within the speed and the
acceleration limits for constant and smoothstep progress; the spots of each second
``min_distance`` apart.

This module does not import the builder (:mod:`skyform.contingency.rth`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import KDTree

from skyform.core import curve
from skyform.core.downwash import squash
from skyform.core.jit import njit
from skyform.core.timed import TimedShow
from skyform.geometry.obstacles import ObstacleArrays, clearance
from skyform.scenario.model import Limits

SLICES = 40  # triggers per second (M)
BANDS = 12  # bands of a descent
V_DOWN = (1.0, 3.0)  # [m/s] the slowest and the fastest descent
BRAKE_STEP = 0.02  # [s] sampling of two braking motions
REFINE_DEPTH = 4  # two braking drones short of min_distance: judged on up to 2^4 parts of a slice
FINE_STEPS = (0.1, 0.02)  # [m] samplings of a segment whose clearance the coarser cannot confirm


@dataclass
class RthReport:
    """The verdict of :func:`check_rth`.

    ``worst_distance`` [m]: the smallest distance of two drones' phases that overlap in time
    (less the inflations), with ``worst_pair`` (names), ``worst_trigger`` (t of the command [s])
    and ``worst_moment`` (when both phases are first active [s]); likewise the clearance, the
    altitude range and the largest speed and acceleration of the level flights.
    """

    safe: bool
    worst_distance: float
    worst_pair: tuple[str, ...]
    worst_trigger: float | None
    worst_moment: float | None
    worst_phases: tuple[str, ...]
    worst_clearance: float
    clearance_drone: str | None
    min_z: float
    max_z: float
    max_speed: float
    max_acceleration: float
    spot_distance: float
    triggers: int
    failures: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def plan_entries(plan) -> list[list[dict]]:
    """Per drone its list of entries, from an object with ``to_json()`` or a sequence of
    ``{"version": 1, "entries": [...]}``."""
    doc = plan.to_json() if hasattr(plan, "to_json") else plan
    return [list(d["entries"]) for d in doc]


def entry_arrays(entries: list[list[dict]], seconds: np.ndarray):
    """The entry that applies at each whole second, per drone: action (S, n) bool (True =
    goTo), target (S, n, 2), duration, preDelay, postDelay (S, n) [s]."""
    n, S = len(entries), seconds.size
    goto = np.zeros((S, n), dtype=bool)
    tgt = np.full((S, n, 2), np.nan)
    dur = np.zeros((S, n))
    pre = np.zeros((S, n))
    post = np.zeros((S, n))
    for i, es in enumerate(entries):
        times = np.array([float(e["time"]) for e in es])
        if times.size == 0:
            continue
        if np.any(np.diff(times) <= 0):
            raise ValueError(f"drone {i}: entry times must increase strictly")
        k = np.searchsorted(times, seconds, side="right") - 1
        for s_idx in np.nonzero(k >= 0)[0].tolist():
            e = es[k[s_idx]]
            if e["action"] == "goTo":
                goto[s_idx, i] = True
                tgt[s_idx, i] = e["target"]
                dur[s_idx, i] = e["duration"]
                pre[s_idx, i] = e.get("preDelay", 0)
                post[s_idx, i] = e.get("postDelay", 0)
    return goto, tgt, dur, pre, post


def segment_distance(p0, p1, q0, q1) -> np.ndarray:
    """Distances between the segments ``p0-p1`` and ``q0-q1`` (each (m, 3)) [m], (m,).

    The closest points: minimise over the square [0, 1]^2; the minimum is either interior
    (the common normal) or on an edge, where it is a point-segment distance; all four edges
    and the interior candidate are evaluated and the smallest taken."""

    def point_seg(x, a, b):
        d = b - a
        dd = np.einsum("ij,ij->i", d, d)
        u = np.where(dd > 0, np.einsum("ij,ij->i", x - a, d) / np.where(dd > 0, dd, 1), 0)
        u = np.clip(u, 0, 1)
        return curve.norm(x - (a + u[:, None] * d))

    best = np.minimum.reduce([point_seg(p0, q0, q1), point_seg(p1, q0, q1),
                              point_seg(q0, p0, p1), point_seg(q1, p0, p1)])  # fmt: skip
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    b = np.einsum("ij,ij->i", d1, d2)
    c = np.einsum("ij,ij->i", d1, r)
    f = np.einsum("ij,ij->i", d2, r)
    den = a * e - b * b
    ok = den > 1e-12 * np.maximum(a * e, 1e-300)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = (b * f - c * e) / np.where(ok, den, 1)
        t = (a * f - b * c) / np.where(ok, den, 1)
    inside = ok & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    if inside.any():
        x = p0[inside] + s[inside, None] * d1[inside]
        y = q0[inside] + t[inside, None] * d2[inside]
        best[inside] = np.minimum(best[inside], curve.norm(x - y))
    return best


def _flown(show: TimedShow, t: float, v_s: np.ndarray):
    """Position and velocity of every drone on the flown curve at ``t``, (n, 3) each."""
    times = show.times
    if t >= times[-1] or show.n_samples < 2:
        return np.asarray(show.positions[-1] if t >= times[-1] else show.positions[0]), \
            np.zeros((show.n_drones, 3))  # fmt: skip
    k = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 2))
    h = times[k + 1] - times[k]
    u = (t - times[k]) / h
    pa, pb, va, vb = show.positions[k], show.positions[k + 1], v_s[k], v_s[k + 1]
    return curve.hermite(pa, pb, va, vb, h, u), curve.hermite_velocity(pa, pb, va, vb, h, u)


def _second_bounds(show: TimedShow, v_s: np.ndarray, t0: float, t1: float):
    """(n,) bounds over [t0, t1] of the speed (velocity control points) and the acceleration
    (ends of each piece: it is linear on a piece)."""
    times = show.times
    n = show.n_drones
    if t0 >= times[-1] or show.n_samples < 2:
        return np.zeros(n), np.zeros(n)
    k0 = max(int(np.searchsorted(times, t0, side="right")) - 1, 0)
    k1 = max(min(int(np.searchsorted(times, t1, side="left")), times.size - 1), k0 + 1)
    p = show.positions[k0 : k1 + 1]
    v = v_s[k0 : k1 + 1]
    h = np.diff(times[k0 : k1 + 1])[:, None, None]
    c0, c1, c2 = curve.velocity_controls(p[:-1], p[1:], v[:-1], v[1:], h)
    sp = np.maximum.reduce([curve.norm(c0), curve.norm(c1), curve.norm(c2)]).max(axis=0)
    a0, a1 = curve.end_accelerations(p[:-1], p[1:], v[:-1], v[1:], h)
    ac = np.maximum(curve.norm(a0), curve.norm(a1)).max(axis=0)
    return sp, ac


def _phases(p, v, goto, tgt, dur, pre, post, amax):
    """Every drone's phases after a command: segment ends (n, F, 3) twice, windows (n, F) lo
    and hi after the command [s], and (n, F) names; F = 3 + BANDS."""
    n = p.shape[0]
    sp = curve.norm(v)
    tb = sp / amax
    s = p + v * (sp / (2 * amax))[:, None]
    g = np.where(goto[:, None], tgt, s[:, :2])
    go = tb + np.where(goto, pre, 0.0)  # the level flight starts
    down = go + np.where(goto, dur + post, 0.0)  # the descent starts
    zs = np.maximum(s[:, 2], 0.0)
    top = np.column_stack([g, s[:, 2]])
    F = 3 + BANDS
    a = np.empty((n, F, 3))
    b = np.empty((n, F, 3))
    lo = np.zeros((n, F))
    hi = np.zeros((n, F))
    a[:, 0], b[:, 0], hi[:, 0] = p, s, go  # braking and hold
    a[:, 1], b[:, 1], lo[:, 1], hi[:, 1] = s, top, go, down  # level flight, hold at the end
    edges = zs[:, None] * (1 - np.arange(BANDS + 1) / BANDS)  # from the top down
    for k in range(BANDS):
        a[:, 2 + k] = np.column_stack([g, edges[:, k]])
        b[:, 2 + k] = np.column_stack([g, edges[:, k + 1]])
        lo[:, 2 + k] = down + (zs - edges[:, k]) / V_DOWN[1]
        hi[:, 2 + k] = down + (zs - edges[:, k + 1]) / V_DOWN[0]
    a[:, 2] = top  # the first band from the stop point's own altitude
    a[:, -1] = b[:, -1] = np.column_stack([g, np.zeros(n)])
    lo[:, -1], hi[:, -1] = down + zs / V_DOWN[1], np.inf
    return a, b, lo, hi, s, tb


PHASE_NAMES = (
    "braking and hold",
    "level flight",
    *(f"descent band {k + 1}" for k in range(BANDS)),
    "on the ground",
)


def check_rth(
    show: TimedShow,
    plan,
    obstacles: ObstacleArrays | None,
    limits: Limits,
    *,
    slices: int = SLICES,
    search_m: float | None = None,
) -> RthReport:
    """Check an RTH plan against the flight, for an RTH command at every moment (module
    docstring).

    Parameters
    ----------
    show : TimedShow
        The flight, ground to ground.
    plan : object with ``to_json()``, or a sequence of ``{"version": 1, "entries": [...]}``
        One per drone, in the order of the drones.
    obstacles : ObstacleArrays or None
    limits : Limits
    slices : int
        Triggers per second (M).
    search_m : float, optional
        Pairs are searched out to this distance (default ``min_distance``): the reported worst
        distance is exact when below it, else inf (nothing closer).

    Returns
    -------
    RthReport
    """
    obs = obstacles if obstacles is not None else ObstacleArrays.of([])
    entries = plan_entries(plan)
    n = show.n_drones
    if len(entries) != n:
        raise ValueError(f"the plan has {len(entries)} drones, the show {n}")
    amax, dmin = float(limits.max_acceleration), float(limits.min_distance)
    vs = limits.vertical_scale  # pairs: the downwash ellipsoid's distance (core.downwash)
    v_s = show.curve_velocities()
    S = math.floor(show.duration) + 2
    seconds = np.arange(S, dtype=np.float64)
    goto_a, tgt_a, dur_a, pre_a, post_a = entry_arrays(entries, seconds)
    fails: list[str] = []
    missing = np.isnan(tgt_a[..., 0]) & goto_a
    no_entry = np.array([[not es or float(es[0]["time"]) > T for es in entries] for T in [0.0]])
    if no_entry.any():
        fails.append("a drone has no entry at t = 0")
    if missing.any():
        fails.append("a goTo entry without a target")
    worst: list[Any] = [np.inf, (), None, None, ()]
    worst_c, worst_c_drone = np.inf, None
    worst_c_at: tuple[float | None, str] = (None, "")
    zmin, zmax = np.inf, -np.inf
    vmax_goto, amax_goto = 0.0, 0.0
    spot_min = np.inf
    dt = 1.0 / slices
    triggers = 0
    names = show.names
    for T in range(S):
        goto, tgt, dur, pre, post = goto_a[T], tgt_a[T], dur_a[T], pre_a[T], post_a[T]
        vb, ab = _second_bounds(show, v_s, float(T), float(T + 1))
        infl = vb * (1 + ab / amax) * dt / 2
        slack = ab / amax * dt / 2 + 1e-6
        lmax = np.zeros(n)
        for m in range(slices):
            t = T + (m + 0.5) * dt
            triggers += 1
            p, v = _flown(show, t, v_s)
            a, b, lo, hi, s, tb = _phases(p, v, goto, np.nan_to_num(tgt), dur, pre, post, amax)
            lmax = np.maximum(lmax, np.hypot(*(s[:, :2] - np.nan_to_num(tgt)).T) + infl)
            zmin = min(zmin, float(s[:, 2].min()))  # at the triggers (docs/rth.md)
            zmax = max(zmax, float((s[:, 2] + infl).max()))
            sub = (show, v_s, t, dt, dmin)
            d, pair = _concurrent(squash(a, vs), squash(b, vs), lo, hi, infl, slack,
                                  max(dmin, search_m or 0.0), p, v, tb, amax, sub, vs)  # fmt: skip
            if d < worst[0]:
                i, x, j, y, when = pair
                worst = [d, (names[i], names[j]), t, t + when, (PHASE_NAMES[x], PHASE_NAMES[y])]
            if obs.m:
                c, who, ph = _clearance(a, b, obs, infl, float(limits.min_clearance))
                if c < worst_c:
                    worst_c, worst_c_drone = c, names[who]
                    worst_c_at = (t, PHASE_NAMES[ph])
        # speeds and accelerations of the level flights, both progress laws
        fly = goto & (dur > 0)
        if fly.any():
            vmax_goto = max(vmax_goto, float((1.5 * lmax[fly] / dur[fly]).max()))
            amax_goto = max(amax_goto, float((6 * lmax[fly] / dur[fly] ** 2).max()))
        if (goto & (dur <= 0) & (lmax > 1e-6)).any():
            vmax_goto = math.inf
        spots = np.where(goto[:, None], np.nan_to_num(tgt), show.at(T)[0, :, :2])
        close = KDTree(spots).query_pairs(dmin, output_type="ndarray")
        if close.shape[0]:
            spot_min = min(spot_min, float(curve.norm(spots[close[:, 0]] - spots[close[:, 1]])
                                           .min()))  # fmt: skip
    if worst[0] < dmin:
        fails.append(f"separation {worst[0]:.3f} m < {dmin} m: {' and '.join(worst[1])} "
                     f"(command at t = {worst[2]:.2f} s, from t = {worst[3]:.2f} s; "
                     f"{worst[4][0]} / {worst[4][1]})")  # fmt: skip
    if worst_c < limits.min_clearance:
        fails.append(
            f"clearance {worst_c:.3f} m < {limits.min_clearance} m: {worst_c_drone} "
            f"(command at t = {worst_c_at[0]:.2f} s; {worst_c_at[1]})"
        )
    if zmin < limits.min_altitude - 1e-9:
        fails.append(f"altitude {zmin:.3f} m below the ground")
    if zmax > limits.max_altitude:
        fails.append(f"altitude {zmax:.3f} m above {limits.max_altitude} m")
    if vmax_goto > limits.max_speed_xy + 1e-9:
        fails.append(f"level flight at {vmax_goto:.3f} m/s > {limits.max_speed_xy} m/s")
    if amax_goto > limits.max_acceleration + 1e-9:
        fails.append(f"level flight accelerates {amax_goto:.3f} m/s^2 > {amax} m/s^2")
    if V_DOWN[1] > limits.max_speed_z + 1e-9:
        fails.append(f"descent at {V_DOWN[1]} m/s > {limits.max_speed_z} m/s")
    if spot_min < dmin:
        fails.append(f"two spots {spot_min:.3f} m apart < {dmin} m")
    if obstacles is not None and any(mo is not None for mo in obstacles.motions):
        # the phases are judged against the solids where they stand at t = 0 only
        fails.append("moving solids: the return-to-home plan is not judged against their motion")
    return RthReport(
        safe=not fails,
        worst_distance=float(worst[0]),
        worst_pair=tuple(worst[1]),
        worst_trigger=worst[2],
        worst_moment=worst[3],
        worst_phases=tuple(worst[4]),
        worst_clearance=float(worst_c),
        clearance_drone=worst_c_drone,
        min_z=float(zmin),
        max_z=float(zmax),
        max_speed=float(vmax_goto),
        max_acceleration=float(amax_goto),
        spot_distance=float(spot_min),
        triggers=triggers,
        failures=fails,
    )


@njit
def box_pairs(lo, hi, group):
    """(c, 2) index pairs of boxes ``lo``/``hi`` (m, 3) that overlap, of different ``group``
    (m,); a sweep along y."""
    m = lo.shape[0]
    order = np.argsort(lo[:, 1])
    out = []
    for p in range(m):
        u = order[p]
        for q in range(p + 1, m):
            w = order[q]
            if lo[w, 1] > hi[u, 1]:
                break
            if group[u] == group[w]:
                continue
            if lo[w, 0] > hi[u, 0] or lo[u, 0] > hi[w, 0]:
                continue
            if lo[w, 2] > hi[u, 2] or lo[u, 2] > hi[w, 2]:
                continue
            out.append((min(u, w), max(u, w)))
    res = np.empty((len(out), 2), np.int64)
    for r in range(len(out)):
        res[r, 0] = out[r][0]
        res[r, 1] = out[r][1]
    return res


def _concurrent(a, b, lo, hi, infl, slack, reach, p, v, tb, amax, sub=None, sz=1.0):
    """The smallest distance (less the inflations) of two drones' phases that overlap in time,
    and (i, phase, j, phase, start of the overlap); two braking phases on their exact motions.
    Candidates: the phases' boxes grown by half of ``reach`` plus the inflation overlap.
    ``sub`` = (show, curve velocities, trigger, slice, need): two braking drones that fall
    short of the need are judged again on halves of the slice (:func:`refine_braking`)."""
    n, F, _ = a.shape
    grow = (0.5 * reach + infl)[:, None, None]
    blo = (np.minimum(a, b) - grow).reshape(-1, 3)
    bhi = (np.maximum(a, b) + grow).reshape(-1, 3)
    pp = box_pairs(blo, bhi, np.repeat(np.arange(n), F))
    best = (np.inf, (0, 0, 0, 0, 0.0))
    if pp.shape[0] == 0:
        return best
    i, x = pp[:, 0] // F, pp[:, 0] % F
    j, y = pp[:, 1] // F, pp[:, 1] % F
    # time overlap, windows widened by both slacks
    w = slack[i] + slack[j]
    both = (lo[i, x] < hi[j, y] + w) & (lo[j, y] < hi[i, x] + w)
    i, x, j, y = i[both], x[both], j[both], y[both]
    if i.size == 0:
        return best
    hh = (x == 0) & (y == 0)
    d = np.empty(i.size)
    if (~hh).any():
        q = ~hh
        d[q] = segment_distance(a[i[q], x[q]], b[i[q], x[q]], a[j[q], y[q]], b[j[q], y[q]])
    if hh.any():
        d[hh] = braking_distance(p, v, tb, amax, i[hh], j[hh], sz=sz)
    d -= infl[i] + infl[j]
    # two columns or spots: vertical segments at the fixed targets, at least the targets'
    # distance apart at every moment (no inflation: the targets do not move with the trigger)
    cc = (x >= 2) & (y >= 2)
    if cc.any():
        d[cc] = np.hypot(*(a[i[cc], x[cc], :2] - a[j[cc], y[cc], :2]).T)
    short = np.nonzero(hh & (d < (sub[4] if sub is not None else -np.inf)))[0]
    if short.size and sub is not None:
        show, v_s, t, dt, need = sub
        d[short] = refine_braking(show, v_s, t, dt, i[short], j[short], infl, amax, need, sz=sz)
    k = int(np.argmin(d))
    when = max(lo[i[k], x[k]], lo[j[k], y[k]])
    return float(d[k]), (int(i[k]), int(x[k]), int(j[k]), int(y[k]), float(when))


def refine_braking(
    show, v_s, t, dt, i, j, infl, amax, need, depth: int = REFINE_DEPTH, sz: float = 1.0
):
    """(m,) the braking pairs ``i``, ``j`` that fall short of ``need`` at the trigger ``t``
    of a slice ``dt`` judged on 2, 4, ... 2^depth equal parts of the slice: at each part's
    midpoint, less the inflations scaled to the part (every moment of a part is within
    ``dt / 2^(r+1)`` of its midpoint, so the inflation ``lip dt / 2`` shrinks by 2^r); a pair
    that passes at some level keeps that level's bound, the others the finest one's."""
    out = np.full(i.size, -np.inf)
    todo = np.arange(i.size)
    for r in range(1, depth + 1):
        parts = 1 << r
        best = np.full(todo.size, np.inf)
        for q in range(parts):
            pq, vq = _flown(show, t - 0.5 * dt + (q + 0.5) * dt / parts, v_s)
            tbq = curve.norm(vq) / amax
            dq = braking_distance(pq, vq, tbq, amax, i[todo], j[todo], sz=sz)
            best = np.minimum(best, dq - (infl[i[todo]] + infl[j[todo]]) / parts)
        out[todo] = best
        todo = todo[best < need]
        if todo.size == 0:
            break
    return out


def braking_distance(p, v, tb, amax, i, j, step: float = BRAKE_STEP, sz: float = 1.0) -> np.ndarray:
    """(m,) a lower bound of the smallest distance of drones i and j, both braking from the
    command (positions ``p``, velocities ``v``) until at rest and then holding.

    The motions are sampled every ``step`` s over [0, max braking time + step]; around a
    sample at tau the distance changes by at most half a step times the two speeds, and a
    braking drone's speed over [tau - step/2, tau + step/2] is at most
    ``max(|v| - a_max (tau - step/2), 0)``: at rest (after both braking times) nothing is
    subtracted, so two drones that stop ``d`` apart are judged ``d`` apart there. With z times
    ``sz`` (the downwash ellipsoid; a squashed speed is no larger, so the same bound holds)."""
    horizon = float(np.maximum(tb[i], tb[j]).max())
    tau = np.arange(0.0, horizon + step, step)[:, None]
    pace = np.maximum(tau - 0.5 * step, 0.0)

    def at(k):
        sp = curve.norm(v[k])
        unit = v[k] / np.where(sp > 0, sp, 1)[:, None]
        tt = np.minimum(tau, tb[k][None])  # (T, m)
        pos = p[k][None] + unit[None] * (sp[None] * tt - 0.5 * amax * tt * tt)[..., None]
        return pos, np.maximum(sp[None] - amax * pace, 0.0)

    (xi, vi), (xj, vj) = at(i), at(j)
    return (curve.norm(squash(xi - xj, sz)) - 0.5 * step * (vi + vj)).min(axis=0)


def _clearance(a, b, obs, infl, need):
    """The smallest clearance of any phase segment to the solids (points at most 1 m apart,
    less half their spacing and the drone's inflation; a segment that falls short of ``need``
    so is sampled again at each spacing of :data:`FINE_STEPS`) and the drone; segments whose
    box is farther than ``need`` + 1 m from every solid's bounding cylinder count as inf."""
    n, F, _ = a.shape
    # a descent's column stands at the fixed target: over a slice its bands lie in the column
    # from the ground to the stop altitude + the inflation, judged without a horizontal one
    a = a.copy()
    a[:, 2, 2] += infl
    pad = np.zeros((n, F))
    pad[:, :2] = infl[:, None]
    af, bf = a.reshape(-1, 3), b.reshape(-1, 3)
    blo, bhi = np.minimum(af, bf), np.maximum(af, bf)
    dx = np.maximum(np.maximum(blo[:, :1] - obs.x, obs.x - bhi[:, :1]), 0.0)
    dy = np.maximum(np.maximum(blo[:, 1:2] - obs.y, obs.y - bhi[:, 1:2]), 0.0)
    far_xy = np.hypot(dx, dy) - obs.r
    far_z = blo[:, 2:3] - obs.h
    lower = np.maximum(far_xy, far_z).min(axis=1) - pad.reshape(-1)
    near = np.nonzero(lower <= need + 1.0)[0]
    if near.size == 0:
        return np.inf, 0, 0
    af, bf = af[near], bf[near]
    c, seg = _sampled_clearance(af, bf, obs, 1.0)
    c = c - pad.reshape(-1)[near[seg]]
    # where the bound is short of the need, the same segments again at 10 cm, then at 2 cm
    # (the bound is then within 1 cm of the true clearance)
    for step in FINE_STEPS:
        short = np.unique(seg[c < need])
        if short.size == 0:
            break
        fine, fseg = _sampled_clearance(af[short], bf[short], obs, step)
        keep = ~np.isin(seg, short)
        c = np.concatenate([c[keep], fine - pad.reshape(-1)[near[short[fseg]]]])
        seg = np.concatenate([seg[keep], short[fseg]])
    k = int(np.argmin(c))
    return float(c[k]), int(near[seg[k]] // F), int(near[seg[k]] % F)


def _sampled_clearance(a, b, obs, step: float):
    """Per sample point of the segments ``a -> b`` (m, 3), points at most ``step`` apart: a
    lower bound of the segment's clearance there (the clearance less half the spacing; it is
    1-Lipschitz) and the segment's index."""
    length = curve.norm(b - a)
    parts = np.maximum(np.ceil(length / step).astype(np.int64), 1)
    seg = np.repeat(np.arange(a.shape[0]), parts + 1)
    first = np.repeat(np.cumsum(parts + 1) - (parts + 1), parts + 1)
    u = (np.arange(seg.size) - first) / parts[seg]
    pts = a[seg] + u[:, None] * (b[seg] - a[seg])
    return clearance(pts, obs).min(axis=1) - 0.5 * (length / parts)[seg], seg
