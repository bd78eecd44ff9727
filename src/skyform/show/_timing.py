"""A minimal private stand-in for flight's timing API (contracts.md item 5).

# merge: flight's timing -- replace with ``skyform.timing.time_frames`` / ``concat`` and the
# ``TimedShow.lights`` / ``.segments`` fields once flight lands them; the names and meanings are
# the agreed ones, so the swap is an import.

``time_frames`` times one moving phase rest to rest (the existing common-parameter profile of
:mod:`skyform.timing`, with the exact velocity of the profile at every sample); ``concat`` puts
phases one after the other with hovering holds between them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import curve
from ..timing import (
    TimedShow,
    _knot_bounds,
    _tangents,
    curve_maxima,
    moving_frames,
    smooth_frames,
    speed_profile,
)


@dataclass(frozen=True)
class Lights:
    """Light keyframes: ``times`` (K,) [s] strictly increasing, ``colors`` (K, n, 3) uint8; a
    linear fade between keyframes (flight's ``timing.Lights``)."""

    times: np.ndarray
    colors: np.ndarray


@dataclass(frozen=True)
class ShowTimed(TimedShow):
    """A TimedShow with ``lights`` (:class:`Lights`) and ``segments`` ((name, t0, t1), ...)."""

    lights: Lights | None = None
    segments: tuple = ()


def _sample(q, m, prof, times):
    s = prof.s_at(times)
    segs = q.shape[0] - 1
    k = np.clip(np.floor(s).astype(np.intp), 0, segs - 1)
    lam = (s - k)[:, None, None]
    pos = curve.hermite(q[k], q[k + 1], m[k], m[k + 1], 1.0, lam)
    # ds/dt at the samples (constant d2s/dt2 between profile nodes)
    j = np.clip(np.searchsorted(prof.t, times, side="right") - 1, 0, prof.t.size - 2)
    dt = np.clip(times - prof.t[j], 0.0, prof.t[j + 1] - prof.t[j])
    acc = (prof.x[j + 1] - prof.x[j]) / (2 * prof.ds)
    sdot = np.maximum(0.0, np.sqrt(prof.x[j]) + acc * dt)
    vel = curve.hermite_velocity(q[k], q[k + 1], m[k], m[k + 1], 1.0, lam) * sdot[:, None, None]
    vel[0] = 0.0
    vel[-1] = 0.0
    return pos, vel


def time_frames(
    frames: np.ndarray,
    limits,
    rate_hz: float = 5.0,
    *,
    obstacles=None,
    smooth_sigma: float = 0.0,
    tolerance_m: float = 0.02,
    guard_m: float = 3.0,
    fill: float = 0.97,
    names=None,
    colors=None,
) -> TimedShow:
    """Rest-to-rest timing of one moving phase, (k, n, 3) frames -> TimedShow.

    ``smooth_sigma`` [frames] smooths the path first (for planner output; straight lines need
    none), never bringing drones closer to each other or to ``obstacles`` than the raw frames
    (:func:`skyform.timing.smooth_frames`)."""
    raw = np.asarray(frames, dtype=np.float64)
    n = raw.shape[1]
    names = tuple(names) if names is not None else tuple(f"d{i + 1:04d}" for i in range(n))
    colors = tuple(colors) if colors is not None else ("#ffffff",) * n
    q = raw
    if smooth_sigma > 0 and obstacles is not None:
        q, _ = smooth_frames(raw, smooth_sigma, obstacles, tolerance_m, guard_m, guard_m)
    q = moving_frames(q)
    if q.shape[0] < 2:
        return TimedShow(np.zeros(1), q[:1].copy(), names, colors, 0.0, np.zeros_like(q[:1]))
    m = _tangents(q)
    bounds = _knot_bounds(q, m)
    f_xy = f_z = f_a = float(fill)
    for _ in range(8):
        prof = speed_profile(
            *bounds,
            limits.max_speed_xy * f_xy,
            limits.max_speed_z * f_z,
            limits.max_acceleration * f_a,
        )
        # samples evenly over [0, duration] (at most 1 / rate_hz apart): the last one at the
        # very end, so the final piece brakes to rest without overshooting (a piece longer than
        # the braking left would dip, e.g. below the ground at a landing)
        k = max(2, math.ceil(prof.duration * rate_hz - 1e-9) + 1)
        times = np.linspace(0.0, prof.duration, k)
        pos, vel = _sample(q, m, prof, times)
        sxy, sz, acc = curve_maxima(times, pos, vel)
        r_xy = sxy / limits.max_speed_xy
        r_z = sz / limits.max_speed_z
        r_a = acc / limits.max_acceleration
        if max(r_xy, r_z, r_a) <= 1.0:
            break
        f_xy = f_xy / r_xy * 0.995 if r_xy > 1 else f_xy
        f_z = f_z / r_z * 0.995 if r_z > 1 else f_z
        f_a = f_a / r_a * 0.99 if r_a > 1 else f_a
    return TimedShow(times, pos, names, colors, float(times[-1]), vel)


def concat(shows: list[TimedShow], holds=()) -> TimedShow:
    """Phases one after the other, hovering ``holds[k]`` seconds between phase k and k + 1
    (flight's signature). Consecutive phases must meet (one ends where the next starts)."""
    if not shows:
        raise ValueError("no phases")
    holds = [*list(holds), *[0.0] * (len(shows) - len(holds))]
    ts, ps, vs = [], [], []
    t0 = 0.0
    for k, sh in enumerate(shows):
        t = np.asarray(sh.times) + t0
        p = np.asarray(sh.positions)
        v = sh.curve_velocities()
        if ts:  # the first sample is the previous phase's last
            t, p, v = t[1:], p[1:], v[1:]
        ts.append(t)
        ps.append(p)
        vs.append(v)
        t0 = t0 + float(sh.times[-1])
        if holds[k] > 0:
            ts.append(np.array([t0 + holds[k]]))
            ps.append(np.asarray(sh.positions)[-1:])
            vs.append(np.zeros_like(ps[-1]))
            t0 += holds[k]
    times = np.concatenate(ts)
    return TimedShow(
        times,
        np.concatenate(ps),
        shows[0].names,
        shows[0].colors,
        float(times[-1]),
        np.concatenate(vs),
    )
