"""The independent check of an RTH plan (docs/method.md, "Return to home").

It reads the plan as the ``.skyc`` carries it (per drone ``{"version": 1, "entries": [...]}``)
and re-derives, from the execution model alone, what every drone does after an RTH command at a
moment ``t``: it brakes along its velocity at ``max_acceleration`` (a straight segment, exact
kinematics; the braking's window ends when at rest), holds at the stop point for ``preDelay``
(a phase of its own), flies level to above the target over
``duration`` (any monotone progress), holds ``postDelay``, descends vertically at 1..3 m/s and
stays on the ground. Each phase is a segment in space with a time window after ``t``; the
descent is cut into bands, each passed within a window that holds for every descent speed in
[1, 3] m/s.

Triggers: the midpoints of ``M`` equal slices of every whole second. Between a trigger and any
moment of its slice (half a slice away) every segment end moves by at most ``lip * dt / 2``
with ``lip = |v| (1 + |a| / a_max)`` (the stop point's speed in ``t``; bounds of the flown curve
over the second, or for the clearance and the ceiling over the trigger's own slice,
:func:`slice_bounds`) and a braking time changes by at most ``|a| / a_max * dt / 2``: distances
are judged less both drones' inflation and windows widened by that slack, so a pass at the
triggers covers every moment of the flight.

Checks: two phases of two drones whose windows overlap stay ``min_distance`` apart (exact
segment distances; one second at once, compiled: candidates by a sweep over three boxes per
drone over the second, never n x n, and triggers skipped where the distance at an earlier one,
less how far the segment ends can move in between, stays clear; a pair short at a trigger is
judged again on 2, 4, 8, 16 parts of its slice, the inflations and slacks scaled to the part);
two drones braking or holding likewise, on their exact braking motions; every phase
``min_clearance`` from every solid, ``z >= 0`` and ``<= max_altitude``; every level flight
within the speed and the acceleration limits for constant and smoothstep progress; the spots
of each second ``min_distance`` apart.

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
from skyform.geometry.swept import offsets_during
from skyform.safety.moving import TIGHT, window_clearance
from skyform.scenario.model import Limits

SLICES = 40  # triggers per second (M)
BANDS = 12  # bands of a descent
V_DOWN = (1.0, 3.0)  # [m/s] the slowest and the fastest descent
BRAKE_STEP = 0.02  # [s] sampling of two braking motions
REFINE_DEPTH = 4  # two phases short of min_distance: judged on up to 2^4 parts of a slice
BRAKE, HOLD, LEVEL, BAND0 = 0, 1, 2, 3  # the phases' order (PHASE_NAMES)
REFINE_ABOVE = 0.1  # [m] a moving solid's clearance is refined while below min_clearance + this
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
        """The fields for JSON: tuples as lists, a figure without a value (one drone: no pair,
        no other spot) as None."""
        return {k: (list(v) if isinstance(v, tuple)
                    else None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in self.__dict__.items()}  # fmt: skip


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


def flown_many(show: TimedShow, t: np.ndarray, v_s: np.ndarray):
    """Positions and velocities of every drone on the flown curve at the times ``t`` (k,),
    (k, n, 3) each (at rest at the end after the flight)."""
    times = show.times
    k = t.size
    if show.n_samples < 2:
        p = np.repeat(np.asarray(show.positions[:1], dtype=np.float64), k, axis=0)
        return p, np.zeros_like(p)
    tc = np.clip(t, 0.0, times[-1])
    q = np.clip(np.searchsorted(times, tc, side="right") - 1, 0, times.size - 2)
    h = (times[q + 1] - times[q])[:, None, None]
    u = ((tc - times[q]) / (times[q + 1] - times[q]))[:, None, None]
    pa, pb, va, vb = show.positions[q], show.positions[q + 1], v_s[q], v_s[q + 1]
    p = curve.hermite(pa, pb, va, vb, h, u)
    v = curve.hermite_velocity(pa, pb, va, vb, h, u)
    v[t >= times[-1]] = 0.0
    return p, v


def second_bounds(show: TimedShow, v_s: np.ndarray, t0: float, t1: float):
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


def slice_bounds(show: TimedShow, v_s: np.ndarray, t0: float, t1: float, parts: int):
    """(parts, n) twice: bounds of the speed and the acceleration over each of ``parts`` equal
    slices of [t0, t1], from each piece's part within the slice: the acceleration is linear
    on a piece, so its largest norm there is at an end of the part (exact); the velocity is
    quadratic, so its norm is at most the largest of its three Bézier control points over
    the part, ``v(a)``, ``v(a) + (b - a) acc(a) / 2`` and ``v(b)``."""
    times = show.times
    n = show.n_drones
    if t0 >= times[-1] or show.n_samples < 2:
        return np.zeros((parts, n)), np.zeros((parts, n))
    k0 = max(int(np.searchsorted(times, t0, side="right")) - 1, 0)
    k1 = max(min(int(np.searchsorted(times, t1, side="left")), times.size - 1), k0 + 1)
    tt = times[k0 : k1 + 1]
    edges = t0 + np.arange(parts + 1) * ((t1 - t0) / parts)
    last = tt.size - 2
    a = np.clip(np.searchsorted(tt, edges[:-1], side="right") - 1, 0, last)
    b = np.maximum(np.clip(np.searchsorted(tt, edges[1:], side="left") - 1, 0, last), a)
    vs = np.zeros((parts, n))
    acc = np.zeros((parts, n))
    for d in range(int((b - a).max()) + 1):
        k = np.minimum(a + d, b)  # (parts,) a piece each slice meets
        q = k0 + k
        h = (times[q + 1] - times[q])[:, None, None]
        lo = np.clip(np.maximum(edges[:-1], times[q]), times[q], times[q + 1])
        hi = np.clip(np.minimum(edges[1:], times[q + 1]), times[q], times[q + 1])
        hi = np.maximum(hi, lo)
        pa, pb = show.positions[q], show.positions[q + 1]
        va, vb = v_s[q], v_s[q + 1]
        ends = []
        for t in (lo, hi):
            u = ((t - times[q]) / (times[q + 1] - times[q]))[:, None, None]
            vel = curve.hermite_velocity(pa, pb, va, vb, h, u)
            ac = ((12 * u - 6) * (pa - pb) + (6 * u - 4) * h * va + (6 * u - 2) * h * vb) / h**2
            ends.append((vel, ac))
        (v0, a0), (v1, a1) = ends
        mid = v0 + ((hi - lo) / 2)[:, None, None] * a0
        sp = np.maximum.reduce([curve.norm(v0), curve.norm(mid), curve.norm(v1)])
        vs = np.maximum(vs, sp)
        acc = np.maximum(acc, np.maximum(curve.norm(a0), curve.norm(a1)))
    return vs, acc


@njit
def phases_at(p, v, goto, tgt, dur, pre, post, amax, bands, v_slow, v_fast):
    """Every drone's phases after a command at each trigger: segment ends (M, n, F, 3) twice,
    windows (M, n, F) lo and hi after the command [s], the stop points (M, n, 3) and the
    braking times (M, n); F = 4 + ``bands``, in the order of :data:`PHASE_NAMES` (positions
    ``p`` and velocities ``v`` (M, n, 3); the entry (n,) of the second): the braking (the
    segment to the stop point, until at rest), the hold (the stop point, from then until the
    level flight starts), the level flight, the descent's bands, on the ground."""
    M, n = p.shape[0], p.shape[1]
    F = 4 + bands
    a = np.empty((M, n, F, 3))
    b = np.empty((M, n, F, 3))
    lo = np.zeros((M, n, F))
    hi = np.zeros((M, n, F))
    s = np.empty((M, n, 3))
    tb = np.empty((M, n))
    for m in range(M):
        for i in range(n):
            sp = math.sqrt(v[m, i, 0] ** 2 + v[m, i, 1] ** 2 + v[m, i, 2] ** 2)
            t = sp / amax
            f = sp / (2.0 * amax)
            for c in range(3):
                s[m, i, c] = p[m, i, c] + v[m, i, c] * f
            tb[m, i] = t
            if goto[i]:
                gx, gy = tgt[i, 0], tgt[i, 1]
                go = t + pre[i]  # the level flight starts
                down = go + dur[i] + post[i]  # the descent starts
            else:
                gx, gy = s[m, i, 0], s[m, i, 1]
                go = t
                down = t
            sz = s[m, i, 2]
            zs = max(sz, 0.0)
            for c in range(3):  # braking, hold
                a[m, i, BRAKE, c] = p[m, i, c]
                b[m, i, BRAKE, c] = s[m, i, c]
                a[m, i, HOLD, c] = b[m, i, HOLD, c] = s[m, i, c]
                a[m, i, LEVEL, c] = s[m, i, c]  # level flight, hold at the end
            hi[m, i, BRAKE] = t
            lo[m, i, HOLD], hi[m, i, HOLD] = t, go
            b[m, i, LEVEL, 0], b[m, i, LEVEL, 1], b[m, i, LEVEL, 2] = gx, gy, sz
            lo[m, i, LEVEL], hi[m, i, LEVEL] = go, down
            for k in range(bands):  # the descent's bands, from the top down
                z1 = zs * (1.0 - k / bands)
                z2 = zs * (1.0 - (k + 1) / bands)
                a[m, i, BAND0 + k, 0], a[m, i, BAND0 + k, 1], a[m, i, BAND0 + k, 2] = gx, gy, z1
                b[m, i, BAND0 + k, 0], b[m, i, BAND0 + k, 1], b[m, i, BAND0 + k, 2] = gx, gy, z2
                lo[m, i, BAND0 + k] = down + (zs - z1) / v_fast
                hi[m, i, BAND0 + k] = down + (zs - z2) / v_slow
            a[m, i, BAND0, 2] = sz  # the first band from the stop point's own altitude
            for c in range(2):
                a[m, i, F - 1, c] = b[m, i, F - 1, c] = b[m, i, LEVEL, c]
            a[m, i, F - 1, 2] = b[m, i, F - 1, 2] = 0.0
            lo[m, i, F - 1], hi[m, i, F - 1] = down + zs / v_fast, np.inf
    return a, b, lo, hi, s, tb


@njit
def group_boxes(a, b):
    """(n, 3, 3) twice: per drone the box over all triggers of each group of its phases
    (braking and hold; level flight; descent bands and spot), lower and upper corners."""
    M, n, F = a.shape[0], a.shape[1], a.shape[2]
    lo = np.full((n, 3, 3), np.inf)
    hi = np.full((n, 3, 3), -np.inf)
    for m in range(M):
        for i in range(n):
            for x in range(F):
                g = 0 if x <= HOLD else (1 if x == LEVEL else 2)
                for c in range(3):
                    u, w = a[m, i, x, c], b[m, i, x, c]
                    lo[i, g, c] = min(lo[i, g, c], u, w)
                    hi[i, g, c] = max(hi[i, g, c], u, w)
    return lo, hi


PHASE_NAMES = (
    "braking",
    "hold",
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
        distance is exact when below it, else inf or a distance above it (nothing closer).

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
    reach = max(dmin, search_m or 0.0)
    v_s = show.curve_velocities()
    S = math.floor(show.duration) + 2
    seconds = np.arange(S, dtype=np.float64)
    goto_a, tgt_a, dur_a, pre_a, post_a = entry_arrays(entries, seconds)
    fails: list[str] = []
    missing = np.isnan(tgt_a[..., 0]) & goto_a
    if any(not es or float(es[0]["time"]) > 0.0 for es in entries):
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
    names = show.names
    M = slices
    # the solids that stand still (as packed) and the moving ones (at the same instant)
    moving = np.nonzero(obs.moving)[0].tolist()
    standing = obs if not moving else ObstacleArrays.of(
        [obs.shapes[j] for j in range(obs.m) if not obs.moving[j]])  # fmt: skip
    for T in range(S):
        goto, dur, pre, post = goto_a[T], dur_a[T], pre_a[T], post_a[T]
        tgt = np.nan_to_num(tgt_a[T])
        vb, ab = second_bounds(show, v_s, float(T), float(T + 1))
        infl = vb * (1 + ab / amax) * dt / 2
        slack = ab / amax * dt / 2 + 1e-6
        # the clearance and the ceiling: each trigger's own slice (docs/method.md)
        vq, aq = slice_bounds(show, v_s, float(T), float(T + 1), M)
        infl_q = vq * (1 + aq / amax) * dt / 2  # (M, n)
        tm = T + (np.arange(M) + 0.5) * dt
        p, v = flown_many(show, tm, v_s)  # (M, n, 3)
        a, b, lo, hi, s, tb = phases_at(p, v, goto, tgt, dur, pre, post, amax, BANDS,
                                        V_DOWN[0], V_DOWN[1])  # fmt: skip
        F = a.shape[2]
        box_lo, box_hi = group_boxes(a, b)
        lmax = (np.hypot(*(s[..., :2] - tgt).transpose(2, 0, 1)) + infl).max(axis=0)
        zmin = min(zmin, float(s[..., 2].min()))  # at the triggers (docs/method.md)
        zmax = max(zmax, float((s[..., 2] + infl_q).max()))
        d, rec, shorts, others = _second_worst(a, b, lo, hi, p, v, tb, infl, slack, reach, dmin,
                                               amax, vs, goto, tgt, box_lo, box_hi)  # fmt: skip
        if others.shape[0]:  # other phases short of min_distance: finer parts of the slice
            ent = (goto, tgt, dur, pre, post)
            for m in np.unique(others[:, 4]).astype(np.int64).tolist():
                q = others[:, 4] == m
                r4 = others[q, :4].astype(np.int64)
                dq = refine_pairs(show, v_s, float(tm[m]), dt, r4, ent, infl, slack, amax, dmin,
                                  vs)  # fmt: skip
                k = int(np.argmin(dq))
                if dq[k] < d:
                    d, rec = float(dq[k]), (*(int(c) for c in r4[k]), int(m))
        if shorts.shape[0]:  # braking pairs short of min_distance: finer parts of the slice
            for m in np.unique(shorts[:, 2]).astype(np.int64).tolist():
                q = shorts[:, 2] == m
                i, j = shorts[q, 0].astype(np.int64), shorts[q, 1].astype(np.int64)
                dq = refine_braking(show, v_s, float(tm[m]), dt, i, j, infl, amax, dmin, sz=vs)
                k = int(np.argmin(dq))
                if dq[k] < d:
                    d, rec = float(dq[k]), (int(i[k]), 0, int(j[k]), 0, int(m))
        if d < worst[0]:
            i, x, j, y, m = rec
            when = max(lo[m, i, x], lo[m, j, y])
            worst = [d, (names[i], names[j]), float(tm[m]), float(tm[m] + when),
                     (PHASE_NAMES[x], PHASE_NAMES[y])]  # fmt: skip
        if obs.m:
            # drones whose phases over the second come within reach of a solid's bounding
            # cylinder, then every phase of theirs at every trigger (the moving solids where
            # their motion puts them during each phase's window: below)
            need_c = float(limits.min_clearance)
            ulo, uhi = box_lo.min(axis=1), box_hi.max(axis=1)  # (n, 3)
            dx = np.maximum(np.maximum(ulo[:, :1] - obs.x, obs.x - uhi[:, :1]), 0.0)
            dy = np.maximum(np.maximum(ulo[:, 1:2] - obs.y, obs.y - uhi[:, 1:2]), 0.0)
            low = np.maximum(np.hypot(dx, dy) - obs.r, ulo[:, 2:3] - obs.h).min(axis=1)
            idx = np.nonzero(low - infl <= need_c + 1.0)[0]
            if idx.size and standing.m:
                k = idx.size
                c, who, ph = _clearance(a[:, idx].reshape(M * k, F, 3),
                                        b[:, idx].reshape(M * k, F, 3), standing,
                                        np.ascontiguousarray(infl_q[:, idx]).reshape(-1),
                                        need_c)  # fmt: skip
                if c < worst_c:
                    worst_c, worst_c_drone = c, names[idx[who % k]]
                    worst_c_at = (float(tm[who // k]), PHASE_NAMES[ph])
            if moving:
                _, (c, who, ph, t_cmd, jm, t_at) = moving_second(
                    show, v_s, T, (goto, tgt, dur, pre, post), obs, limits, slices
                )
                if c < worst_c:
                    worst_c, worst_c_drone = c, names[who]
                    worst_c_at = (t_cmd, f"{PHASE_NAMES[ph]}; obstacles[{jm}] moving, "
                                         f"where it is at t = {t_at:.2f} s")  # fmt: skip
        # speeds and accelerations of the level flights, both progress laws
        fly = goto & (dur > 0)
        if fly.any():
            vmax_goto = max(vmax_goto, float((1.5 * lmax[fly] / dur[fly]).max()))
            amax_goto = max(amax_goto, float((6 * lmax[fly] / dur[fly] ** 2).max()))
        if (goto & (dur <= 0) & (lmax > 1e-6)).any():
            vmax_goto = math.inf
        spots = np.where(goto[:, None], tgt, show.at(T)[0, :, :2])
        if n > 1:  # the nearest other spot of every spot
            gap, _ = KDTree(spots).query(spots, k=2)
            spot_min = min(spot_min, float(gap[:, 1].min()))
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
        triggers=S * slices,
        failures=fails,
    )


def _second_worst(
    a, b, lo, hi, p, v, tb, infl, slack, reach, need, amax, sz, goto, tgt, box_lo, box_hi
):
    """One second's smallest distance of two drones' phases that overlap in time (less the
    inflations), its record (i, phase, j, phase, trigger), and (c, 4) the braking pairs that
    fall short of ``need`` (i, j, trigger, bound) for :func:`refine_braking` (not in the
    distance).

    Candidates: per drone three boxes over all the second's triggers (``box_lo``/``box_hi``
    (n, 3, 3), :func:`group_boxes`), its braking and hold, its level flight, its descent and
    spot, squashed and grown by half of ``reach`` plus the inflation (a sweep,
    :func:`second_pairs`)."""
    sa, sb = squash(a, sz), squash(b, sz)
    grow = (0.5 * reach + infl)[:, None, None]
    blo = squash(box_lo, sz) - grow  # squashing scales z by sz > 0: boxes stay boxes
    bhi = squash(box_hi, sz) + grow
    # from one trigger to the next a segment end moves by at most the inflation's double
    step = 2.0 * infl * max(1.0, sz)
    best, rec, shorts, others = second_pairs(
        blo.reshape(-1, 3), bhi.reshape(-1, 3), np.ascontiguousarray(sa),
        np.ascontiguousarray(sb), lo, hi, p, v, tb, infl, slack, step, reach, need, amax, sz,
        goto, tgt,
    )  # fmt: skip
    return float(best), tuple(int(r) for r in rec), shorts, others


@njit(inline=True)
def seg_dist(p0, p1, q0, q1) -> float:
    """Distance between the segments p0-p1 and q0-q1 (3D, degenerate ones allowed) [m]: the
    closest points of the unit square of parameters (the interior stationary point, else an
    edge: a point-segment distance)."""
    d1x, d1y, d1z = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    d2x, d2y, d2z = q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2]
    rx, ry, rz = p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    c = d1x * rx + d1y * ry + d1z * rz
    b = d1x * d2x + d1y * d2y + d1z * d2z
    best = np.inf
    den = a * e - b * b
    # the four edges (an end of one segment against the other segment), then the interior
    # stationary point where the segments are not parallel and it lies in the square
    for k in range(5):
        if k == 0:  # p0 against q: t = f / e
            s, t = 0.0, (min(max(f / e, 0.0), 1.0) if e > 0.0 else 0.0)
        elif k == 1:  # p1 against q: t = (f + b) / e
            s, t = 1.0, (min(max((f + b) / e, 0.0), 1.0) if e > 0.0 else 0.0)
        elif k == 2:  # q0 against p: s = -c / a
            s, t = (min(max(-c / a, 0.0), 1.0) if a > 0.0 else 0.0), 0.0
        elif k == 3:  # q1 against p: s = (b - c) / a
            s, t = (min(max((b - c) / a, 0.0), 1.0) if a > 0.0 else 0.0), 1.0
        else:
            if not den > 1e-12 * max(a * e, 1e-300):
                break
            s, t = (b * f - c * e) / den, (a * f - b * c) / den
            if not (0.0 <= s <= 1.0 and 0.0 <= t <= 1.0):
                break
        dx = rx + d1x * s - d2x * t
        dy = ry + d1y * s - d2y * t
        dz = rz + d1z * s - d2z * t
        dd = math.sqrt(dx * dx + dy * dy + dz * dz)
        if dd < best:
            best = dd
    return best


@njit
def second_pairs(blo, bhi, a, b, lo, hi, p, v, tb, infl, slack, step, reach, need, amax, sz,
                 goto, tgt):  # fmt: skip
    """The smallest distance (less both inflations) of two drones' phases whose windows,
    widened by both slacks, overlap at some trigger of the second.

    ``blo``/``bhi`` (3 n, 3): per drone the boxes of its three groups of phases (braking and
    hold; level flight; descent bands and spot) over the second; a sweep along x pairs
    the groups of two drones whose boxes meet. Each pair of their phases is then judged at
    every trigger, except those that the distance at an earlier trigger bounds below
    ``reach``: segment ends move by at most ``step`` (n,) from one trigger to the next. Two
    descents or spots of two ``goTo`` drones: their targets' distance (vertical segments at
    targets that do not move with the trigger; their spots are on the ground for ever, so
    their windows always overlap). Two braking phases: the larger of their sets' distance and
    :func:`braking_pair` on their exact motions. Returns the distance, (i, phase, j, phase,
    trigger) and (c, 4) the braking pairs short of ``need`` (i, j, trigger, bound)."""
    M, F = a.shape[0], a.shape[2]
    G = blo.shape[0]
    order = np.argsort(blo[:, 0])
    best = np.inf
    rec = np.zeros(5, np.int64)
    shorts = []
    others = []
    for oi in range(G):
        u = order[oi]
        for oj in range(oi + 1, G):
            w = order[oj]
            if blo[w, 0] > bhi[u, 0]:
                break
            i, gu = u // 3, u % 3
            j, gw = w // 3, w % 3
            if i == j:
                continue
            if blo[w, 1] > bhi[u, 1] or blo[u, 1] > bhi[w, 1]:
                continue
            if blo[w, 2] > bhi[u, 2] or blo[u, 2] > bhi[w, 2]:
                continue
            if gu > gw:  # i's group first in the order of the phases
                i, j, gu, gw = j, i, gw, gu
            if gu == 2 and gw == 2 and goto[i] and goto[j]:
                dd = math.hypot(tgt[i, 0] - tgt[j, 0], tgt[i, 1] - tgt[j, 1])
                if dd < best:
                    best = dd
                    rec[0], rec[1], rec[2], rec[3], rec[4] = i, F - 1, j, F - 1, 0
                continue
            x0, x1 = (0, 2) if gu == 0 else ((2, 3) if gu == 1 else (3, F))
            y0, y1 = (0, 2) if gw == 0 else ((2, 3) if gw == 1 else (3, F))
            pad = infl[i] + infl[j]
            rate = step[i] + step[j]
            wid = slack[i] + slack[j]
            for x in range(x0, x1):
                for y in range(y0, y1):
                    if x <= HOLD and y <= HOLD and x + y > 0:
                        # braking and hold against braking and hold: the braking pair below
                        # (the two segments to the stop points, the exact motions until at
                        # rest and then at rest)
                        continue
                    m = 0
                    while m < M:
                        d_set = seg_dist(a[m, i, x], b[m, i, x], a[m, j, y], b[m, j, y]) - pad
                        if (x == 0 and y == 0) or (
                            lo[m, i, x] < hi[m, j, y] + wid and lo[m, j, y] < hi[m, i, x] + wid
                        ):
                            dd = d_set
                            if x == 0 and y == 0:
                                if d_set < reach:
                                    dd = max(
                                        d_set,
                                        braking_pair(
                                            p[m, i],
                                            v[m, i],
                                            tb[m, i],
                                            p[m, j],
                                            v[m, j],
                                            tb[m, j],
                                            amax,
                                            BRAKE_STEP,
                                            sz,
                                        )
                                        - pad,
                                    )
                                if dd < need:  # judged again on finer parts of the slice
                                    shorts.append((i, j, m, dd))
                                    dd = np.inf
                            elif dd < need:  # likewise (refine_pairs)
                                others.append((float(i), float(x), float(j), float(y),
                                               float(m), dd))  # fmt: skip
                                dd = np.inf
                            if dd < best:
                                best = dd
                                rec[0], rec[1], rec[2], rec[3], rec[4] = i, x, j, y, m
                        spare = d_set - reach
                        m = m + 1 if spare < 0.0 else curve.next_index(m, spare, rate, M)
    out = np.empty((len(shorts), 4))
    for r in range(len(shorts)):
        out[r, 0], out[r, 1], out[r, 2], out[r, 3] = shorts[r]
    rest = np.empty((len(others), 6))
    for r in range(len(others)):
        rest[r, 0], rest[r, 1], rest[r, 2], rest[r, 3], rest[r, 4], rest[r, 5] = others[r]
    return best, rec, out, rest


@njit
def braking_pair(pi, vi, tbi, pj, vj, tbj, amax, step, sz) -> float:
    """A lower bound of the smallest distance of two drones both braking from the command
    (positions ``p``, velocities ``v``, braking times ``tb``) until at rest and then holding
    (:func:`braking_distance`)."""
    si = math.sqrt(vi[0] * vi[0] + vi[1] * vi[1] + vi[2] * vi[2])
    sj = math.sqrt(vj[0] * vj[0] + vj[1] * vj[1] + vj[2] * vj[2])
    ui = vi / si if si > 0.0 else vi * 0.0
    uj = vj / sj if sj > 0.0 else vj * 0.0
    horizon = max(tbi, tbj)
    count = math.ceil((horizon + step) / step)
    best = np.inf
    for k in range(count):
        tau = k * step
        pace = max(tau - 0.5 * step, 0.0)
        ti = min(tau, tbi)
        tj = min(tau, tbj)
        gi = si * ti - 0.5 * amax * ti * ti
        gj = sj * tj - 0.5 * amax * tj * tj
        dx = pi[0] + ui[0] * gi - pj[0] - uj[0] * gj
        dy = pi[1] + ui[1] * gi - pj[1] - uj[1] * gj
        dz = (pi[2] + ui[2] * gi - pj[2] - uj[2] * gj) * sz
        dd = math.sqrt(dx * dx + dy * dy + dz * dz)
        # around the sample the distance changes by at most half a step times the relative
        # speed there: at most both speeds, or the relative speed at the sample plus what two
        # decelerations of at most amax change it by in half a step each
        wi = max(si - amax * tau, 0.0)
        wj = max(sj - amax * tau, 0.0)
        rx, ry = ui[0] * wi - uj[0] * wj, ui[1] * wi - uj[1] * wj
        rz = (ui[2] * wi - uj[2] * wj) * sz
        rel = math.sqrt(rx * rx + ry * ry + rz * rz) + amax * step
        both = max(si - amax * pace, 0.0) + max(sj - amax * pace, 0.0)
        dd -= 0.5 * step * min(both, rel)
        if dd < best:
            best = dd
    return best


@njit
def braking_pairs(p, v, tb, amax, i, j, step, sz):
    """(m,) :func:`braking_pair` of the pairs ``i``, ``j``."""
    out = np.empty(i.size)
    for r in range(i.size):
        a, c = i[r], j[r]
        out[r] = braking_pair(p[a], v[a], tb[a], p[c], v[c], tb[c], amax, step, sz)
    return out


def refine_braking(
    show, v_s, t, dt, i, j, infl, amax, need, depth: int = REFINE_DEPTH, sz: float = 1.0
):
    """(m,) the braking pairs ``i``, ``j`` that fall short of ``need`` at the trigger ``t``
    of a slice ``dt`` judged on 2, 4, ... 2^depth equal parts of the slice: at each part's
    midpoint, less the inflations scaled to the part (every moment of a part is within
    ``dt / 2^(r+1)`` of its midpoint, so the inflation ``lip dt / 2`` shrinks by 2^r); a pair
    that passes at some level keeps that level's bound, the others the finest one's."""
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)

    def part(todo: np.ndarray, parts: int, q: int) -> np.ndarray:
        pq, vq = _flown(show, t - 0.5 * dt + (q + 0.5) * dt / parts, v_s)
        tbq = curve.norm(vq) / amax
        dq = braking_distance(pq, vq, tbq, amax, i[todo], j[todo], sz=sz)
        return dq - (infl[i[todo]] + infl[j[todo]]) / parts

    return by_parts(i.size, need, depth, part)


def refine_pairs(show, v_s, t, dt, rec, entry, infl, slack, amax, need, sz: float = 1.0,
                 depth: int = REFINE_DEPTH):  # fmt: skip
    """(m,) the phase pairs ``rec`` (m, 4: i, phase, j, phase) that fall short of ``need`` at
    the trigger ``t`` of a slice ``dt`` with overlapping windows, judged on 2, 4, ... 2^depth
    equal parts of the slice (as :func:`refine_braking`): at each part's midpoint the phases
    from the model again (``entry``: the second's goto, target, duration, preDelay,
    postDelay), the distance less the inflations scaled to the part, the windows widened by
    the slacks scaled to the part (every moment of a part is within ``dt / 2^(r+1)`` of its
    midpoint: a segment end moves by at most ``lip dt / 2^(r+1)``, a braking time by at most
    ``|a| / a_max dt / 2^(r+1)``); a part whose windows miss each other is clear. A pair that
    passes at some level keeps that level's bound, the others the finest one's."""
    goto, tgt, dur, pre, post = entry
    i, x, j, y = (np.ascontiguousarray(rec[:, c]) for c in range(4))

    def part(todo: np.ndarray, parts: int, q: int) -> np.ndarray:
        idx = np.unique(np.concatenate([i[todo], j[todo]]))
        pi, pj = np.searchsorted(idx, i[todo]), np.searchsorted(idx, j[todo])
        pq, vq = _flown(show, t - 0.5 * dt + (q + 0.5) * dt / parts, v_s)
        a, b, lo, hi, _, _ = phases_at(pq[None, idx], vq[None, idx], goto[idx], tgt[idx],
                                       dur[idx], pre[idx], post[idx], amax, BANDS,
                                       V_DOWN[0], V_DOWN[1])  # fmt: skip
        dq = pair_distances(squash(a[0], sz), squash(b[0], sz), lo[0], hi[0], pi, x[todo], pj,
                            y[todo], (slack[i[todo]] + slack[j[todo]]) / parts)  # fmt: skip
        return dq - (infl[i[todo]] + infl[j[todo]]) / parts

    return by_parts(i.size, need, depth, part)


def by_parts(count: int, need: float, depth: int, part) -> np.ndarray:
    """(count,) bounds refined on 2, 4, ... 2^depth equal parts of a slice: at level r the
    least over its parts q of ``part(todo, 2^r, q)`` (the bounds of the rows ``todo`` on part
    q); a row that reaches ``need`` at some level keeps that level's bound and is not refined
    further, the others the finest level's (-inf where never judged)."""
    out = np.full(count, -np.inf)
    todo = np.arange(count)
    for r in range(1, depth + 1):
        parts = 1 << r
        best = np.full(todo.size, np.inf)
        for q in range(parts):
            best = np.minimum(best, part(todo, parts, q))
        out[todo] = best
        todo = todo[best < need]
        if todo.size == 0:
            break
    return out


@njit
def pair_distances(a, b, lo, hi, i, x, j, y, wid):
    """(m,) the distance of phase ``x[r]`` of drone ``i[r]`` and phase ``y[r]`` of drone
    ``j[r]`` (segment ends ``a``/``b`` (n, F, 3), windows ``lo``/``hi`` (n, F)), inf where
    their windows widened by ``wid[r]`` miss each other."""
    out = np.empty(i.size)
    for r in range(i.size):
        u, xu, w, yw = i[r], x[r], j[r], y[r]
        if lo[u, xu] < hi[w, yw] + wid[r] and lo[w, yw] < hi[u, xu] + wid[r]:
            out[r] = seg_dist(a[u, xu], b[u, xu], a[w, yw], b[w, yw])
        else:
            out[r] = np.inf
    return out


def braking_distance(p, v, tb, amax, i, j, step: float = BRAKE_STEP, sz: float = 1.0) -> np.ndarray:
    """(m,) a lower bound of the smallest distance of drones i and j, both braking from the
    command (positions ``p``, velocities ``v``) until at rest and then holding.

    The motions are sampled every ``step`` s over [0, the pair's longer braking time + step];
    around a sample at tau the distance changes by at most half a step times the largest
    relative speed there, which is at most the two speeds (a braking drone's speed over [tau -
    step/2, tau + step/2] is at most ``max(|v| - a_max (tau - step/2), 0)``) and at most the
    relative speed at tau plus ``a_max step`` (each velocity changes by at most ``a_max`` times
    half a step): at rest (after both braking times) nothing is subtracted, so two drones that
    stop ``d`` apart are judged ``d`` apart there, and two drones braking side by side alike
    are judged at their distance less ``a_max step^2 / 2``. With z times ``sz`` (the downwash
    ellipsoid; a squashed speed is no larger, so the same bound holds)."""
    return braking_pairs(np.ascontiguousarray(p, dtype=np.float64),
                         np.ascontiguousarray(v, dtype=np.float64),
                         np.asarray(tb, dtype=np.float64), float(amax),
                         np.asarray(i, dtype=np.int64), np.asarray(j, dtype=np.int64),
                         float(step), float(sz))  # fmt: skip


def _clearance(a, b, obs, infl, need):
    """The smallest clearance of any phase segment to the solids (points at most 1 m apart,
    less half their spacing and the drone's inflation; a segment that falls short of ``need``
    so is sampled again at each spacing of :data:`FINE_STEPS`) and the drone; segments whose
    box is farther than ``need`` + 1 m from every solid's bounding cylinder count as inf."""
    n, F, _ = a.shape
    # a descent's column stands at the fixed target: over a slice its bands lie in the column
    # from the ground to the stop altitude + the inflation, judged without a horizontal one
    a = a.copy()
    a[:, BAND0, 2] += infl
    pad = np.zeros((n, F))
    pad[:, :BAND0] = infl[:, None]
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


def moving_second(show: TimedShow, v_s, T: int, entry, obs: ObstacleArrays, limits: Limits,
                  slices: int = SLICES):  # fmt: skip
    """The clearance of every drone's return flights from the moving solids of ``obs`` for the
    commands of second ``T`` (docs/method.md, "Return to home", "Moving solids"): the phases at
    the ``slices`` triggers under the entry ``(goto, target, duration, preDelay, postDelay)``
    ((n,) each, target (n, 2)), each judged against each moving solid over its window on the
    show's clock (:func:`_moving_clearance`). Returns (n,) the lower bound per drone (inf where
    no moving solid comes within ``min_clearance`` + 1 m) and the worst: (bound, drone, phase,
    command time, solid, the solid's time)."""
    goto, tgt, dur, pre, post = entry
    n = show.n_drones
    amax, need = float(limits.max_acceleration), float(limits.min_clearance)
    dt = 1.0 / slices
    vb, ab = second_bounds(show, v_s, float(T), float(T + 1))
    infl = vb * (1 + ab / amax) * dt / 2
    slack = ab / amax * dt / 2 + 1e-6
    vq, aq = slice_bounds(show, v_s, float(T), float(T + 1), slices)
    infl_q = vq * (1 + aq / amax) * dt / 2
    tm = T + (np.arange(slices) + 0.5) * dt
    p, v = flown_many(show, tm, v_s)
    a, b, lo, hi, _, _ = phases_at(p, v, goto, np.nan_to_num(tgt), dur, pre, post, amax, BANDS,
                                   V_DOWN[0], V_DOWN[1])  # fmt: skip
    box_lo, box_hi = group_boxes(a, b)
    wid = dt / 2 + slack + infl / V_DOWN[0]  # (n,) docs/method.md
    per = np.full(n, np.inf)
    worst: tuple[float, int, int, float, int, float] = (math.inf, 0, 0, 0.0, -1, 0.0)
    for j in np.nonzero(obs.moving)[0].tolist():
        c, idx, (m, r, ph), when = _moving_clearance(a, b, lo, hi, tm, wid, infl_q, box_lo,
                                                     box_hi, obs, j, need, float(T))  # fmt: skip
        if idx.size == 0:
            continue
        np.minimum.at(per, idx, c.min(axis=(0, 2)))
        q = float(c[m, r, ph])
        if q < worst[0]:
            worst = (q, int(idx[r]), int(ph), float(tm[m]), j, when)
    return per, worst


def _moving_clearance(a, b, lo, hi, tm, wid, infl_q, box_lo, box_hi, obs, j, need, T):
    """The smallest clearance of any phase of any trigger of the second from moving solid
    ``j`` at every instant of the phase's window (:func:`skyform.safety.moving.window_clearance`):
    the window after the trigger ``tm[m]``, widened by ``wid`` (n,) (half a slice, the braking
    time's slack and the descent's shift by the inflation), within the solid's own window; the
    segments inflated as for the standing solids. Only drones whose boxes over the second come
    within ``need`` + 1 m of the solid's bounding circle anywhere on its path from ``T`` - 1 on.
    Returns the bounds (M, k, F) of the drones ``idx`` (k,) judged, the worst's (trigger,
    drone of ``idx``, phase) and the solid's time there."""
    mo = obs.motions[j]
    assert mo is not None
    M, _, F, _ = a.shape
    off = offsets_during(mo, T - 1.0, math.inf)  # the path's polyline from then on
    legs = np.linspace(0.0, 1.0, 9)
    pts = (off[:-1, None] + legs[None, :, None] * (off[1:] - off[:-1])[:, None]).reshape(-1, 2) \
        if off.shape[0] > 1 else off  # fmt: skip
    steps = np.linalg.norm(np.diff(off, axis=0), axis=1)
    half = float(steps.max(initial=0.0)) / 16  # the samples are 1/8 of a leg apart
    ulo, uhi = box_lo.min(axis=1), box_hi.max(axis=1)  # (n, 3)
    cx, cy = obs.x[j] + pts[:, 0], obs.y[j] + pts[:, 1]
    dx = np.maximum(np.maximum(ulo[:, :1] - cx, cx - uhi[:, :1]), 0.0)
    dy = np.maximum(np.maximum(ulo[:, 1:2] - cy, cy - uhi[:, 1:2]), 0.0)
    low = np.maximum(np.hypot(dx, dy).min(axis=1) - half - obs.r[j], ulo[:, 2] - obs.h[j])
    idx = np.nonzero(low - infl_q.max(axis=0) <= need + 1.0)[0]
    if idx.size == 0:
        return np.zeros((M, 0, F)), idx, (0, 0, 0), 0.0
    k = idx.size
    aa = a[:, idx].copy()  # (M, k, F, 3)
    # a descent's column stands at the fixed target (as for the standing solids)
    aa[:, :, BAND0, 2] += infl_q[:, idx]
    pad = np.zeros((M, k, F))
    pad[:, :, :BAND0] = infl_q[:, idx, None]
    t0 = tm[:, None, None] + lo[:, idx] - wid[idx][None, :, None]
    t1 = tm[:, None, None] + hi[:, idx] + wid[idx][None, :, None]
    t0, t1 = np.maximum(t0, mo.window[0]), np.minimum(t1, mo.window[1])
    oi, of, poly = obs.table
    c, when = window_clearance(aa.reshape(-1, 3), np.ascontiguousarray(b[:, idx]).reshape(-1, 3),
                               pad.reshape(-1), t0.reshape(-1), t1.reshape(-1), mo.times,
                               mo.xy, oi, of, poly, j, need + REFINE_ABOVE, TIGHT)  # fmt: skip
    q = int(np.argmin(c))
    m, r, ph = np.unravel_index(q, (M, k, F))
    return c.reshape(M, k, F), idx, (int(m), int(r), int(ph)), float(when[q])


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
