"""The start of a show as the fleet's firmware flies it (docs/method.md, "The firmware's takeoff").

Skybrush's firmware library (libskybrush) does not fly a trajectory's first metres itself: it
computes a *takeoff time* from the trajectory, the moment it must start its own automatic
takeoff (a rest-to-rest climb of :data:`TAKEOFF_HEIGHT` at :data:`TAKEOFF_SPEED` and
:data:`TAKEOFF_ACCELERATION`, 1.75 s) so as to be at that height when the trajectory is:

    takeoff_time = (first time z(t) >= z(0) + TAKEOFF_HEIGHT) - travel_time(TAKEOFF_HEIGHT)

A trajectory that climbs faster than that profile gets a negative takeoff time: the drone would
have to start before the show. :func:`firmware_start` makes every show start so that this
cannot happen: the whole takeoff segment is flown ``k`` times slower (one time law for every
drone, so every configuration the check judged is flown, only later), with ``k`` the smallest
factor that brings the speed and acceleration limits within the firmware's takeoff profile, and
the drones first wait :data:`GROUND_WAIT` seconds on the ground.
"""

from __future__ import annotations

import math

import numpy as np

from skyform.core.firmware import (
    GROUND_WAIT,
    TAKEOFF_ACCELERATION,
    TAKEOFF_HEIGHT,
    TAKEOFF_SPEED,
    travel_time,
)
from skyform.core.timed import Lights, TimedShow

__all__ = [
    "GROUND_WAIT",
    "TAKEOFF_ACCELERATION",
    "TAKEOFF_HEIGHT",
    "TAKEOFF_SPEED",
    "climb_times",
    "firmware_start",
    "flown_time",
    "proposed_takeoff_times",
    "slowdown",
    "travel_time",
]


def slowdown(limits) -> float:
    """The factor ``k`` >= 1 by which the takeoff is flown slower so that a curve within
    ``limits`` climbs no faster than the firmware's takeoff: its speed ``/ k`` within
    :data:`TAKEOFF_SPEED`, its acceleration ``/ k**2`` within :data:`TAKEOFF_ACCELERATION`."""
    return max(
        1.0,
        float(limits.max_speed_z) / TAKEOFF_SPEED,
        math.sqrt(float(limits.max_acceleration) / TAKEOFF_ACCELERATION),
    )


def flown_time(t: np.ndarray, t1: float, k: float, wait: float) -> np.ndarray:
    """Show time ``t`` -> flown time (:func:`firmware_start`'s time law): ``k`` times slower up
    to ``t1`` (the takeoff segment's end), then shifted; all after ``wait``."""
    return wait + np.where(t <= t1, k * t, t + (k - 1.0) * t1)


def firmware_start(show: TimedShow, limits, wait: float = GROUND_WAIT) -> TimedShow:
    """``show`` with its takeoff segment flown :func:`slowdown` times slower and a ``wait`` on
    the ground first.

    The takeoff segment must start at t = 0 and end with every drone at rest (as every takeoff
    of :mod:`skyform.flight.takeoff` and of a show's plan does), so the slower time law joins
    the rest of the show with zero velocity on both sides. A show without a takeoff segment is
    returned as it is."""
    seg = show.segment("takeoff")
    if seg is None or seg[0] != 0.0 or show.n_samples < 2:
        return show
    t1 = seg[1]
    k = slowdown(limits)
    t = np.asarray(show.times, dtype=np.float64)
    v = show.curve_velocities()
    j1 = int(np.argmin(np.abs(t - t1)))
    if abs(t[j1] - t1) > 1e-9 or not np.allclose(v[j1], 0.0, atol=1e-6):
        raise ValueError("the takeoff segment must end on a sample with every drone at rest")
    t1 = float(t[j1])
    inside = np.arange(t.size) <= j1
    if not wait >= 0:
        raise ValueError(f"the ground wait must be >= 0 s, got {wait}")
    pad = 1 if wait > 0 else 0  # a first sample at t = 0, on the ground and still
    times = np.concatenate([[0.0] * pad, flown_time(t, t1, k, wait)])
    vel = np.where(inside[:, None, None], v / k, v)
    vel = np.concatenate([np.zeros_like(v[:pad]), vel])
    pos = np.concatenate([show.positions[:pad], show.positions])
    segments = []
    for name, a, b in show.segments:
        lo = 0.0 if name == "takeoff" else float(flown_time(np.array(a), t1, k, wait))
        segments.append((name, round(lo, 9), round(float(flown_time(np.array(b), t1, k, wait)), 9)))
    lights = None
    if show.lights is not None:
        lt = flown_time(show.lights.times, t1, k, wait)
        lead = 1 if lt[0] > 0 else 0  # the first colour from t = 0
        lights = Lights(
            np.concatenate([[0.0] * lead, lt]),
            np.concatenate([show.lights.colors[:lead], show.lights.colors]),
        )
    info = dict(show.info)
    info["firmware_start"] = {"ground_wait_s": wait, "takeoff_slowdown": round(k, 6)}
    return show.with_(
        times=times,
        positions=pos,
        velocities=vel,
        duration=float(times[-1]),
        lights=lights,
        segments=tuple(segments),
        info=info,
    )


def climb_times(show: TimedShow, height: float = TAKEOFF_HEIGHT, step: float = 0.01) -> np.ndarray:
    """(n,) the first time [s] each drone's flown curve is ``height`` above its start (inf if
    never): the curve sampled every ``step`` seconds, the crossing refined by bisection."""
    z0 = np.asarray(show.positions[0, :, 2], dtype=np.float64)
    t = np.append(np.arange(0.0, show.duration, step), show.duration)
    first = np.full(show.n_drones, -1)
    for c0 in range(0, t.size, 512):  # chunks of samples: memory (512, n), not (k, n)
        z = show.at(t[c0 : c0 + 512])[:, :, 2]
        above = z >= z0 + height
        new = (first < 0) & above.any(axis=0)
        first[new] = c0 + np.argmax(above[:, new], axis=0)
        if (first >= 0).all():
            break
    hit = first >= 0
    hi = np.where(hit, t[np.maximum(first, 0)], np.inf)
    lo = np.where(hit, t[np.maximum(first - 1, 0)], np.inf)
    lo = np.where(first == 0, 0.0, lo)
    if hit.any():
        for _ in range(30):  # bisection, every drone at once
            mid = np.where(hit, 0.5 * (lo + hi), 0.0)
            up = show.at_each(mid)[:, 2] >= z0 + height
            hi = np.where(hit & up, mid, hi)
            lo = np.where(hit & ~up, mid, lo)
    return hi


def proposed_takeoff_times(show: TimedShow) -> np.ndarray:
    """(n,) the takeoff time [s] the firmware library computes for each drone (see the module
    docstring): :func:`climb_times` less the automatic takeoff's :func:`travel_time`."""
    fw = travel_time(TAKEOFF_HEIGHT, TAKEOFF_SPEED, TAKEOFF_ACCELERATION)
    return climb_times(show) - fw
