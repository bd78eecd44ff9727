"""How well a plan flies: duration against the kinematic minimum, and how formations hold.

Metrics (docs/method.md, "Timing"):

- ``duration_s``: the length of the show segment (takeoff and landing excluded) [s];
- ``ideal_duration_s``: the largest, over drones, of the rest-to-rest minimum time of the
  straight line from its start to its final goal: the horizontal and the vertical part each
  under its own speed limit and the shared acceleration limit, the larger of the two;
- ``duration_ratio`` = duration / ideal;
- ``path_time_ratio`` = duration / the largest, over drones, of the time to fly that drone's own
  planned path alone at the limits (the same smoothing and speed profile as the timing, but one
  drone at a time): what synchronising the drones costs;
- ``formation_error_rms_m`` / ``_max_m``: follower distance to its slot (its leader's position
  plus its offset) over the show samples; None without followers;
- ``formation_error_rms_after_obstacles_m`` / ``formation_error_max_after_obstacles_m``: the
  same from the first sample after which no drone comes within rho_obs (the paper's distance,
  E1/E2: where the obstacles stop acting) of any obstacle to the end of the show segment; None
  without followers or when an obstacle still acts at the end.
"""

from __future__ import annotations

import math

import numpy as np

from skyform.core import curve
from skyform.core.curve import gaussian_frames
from skyform.core.timed import TimedShow
from skyform.flight import profile
from skyform.flight.profile import tangents
from skyform.scenario.model import Limits

FLIGHT_KEYS = (
    "duration_s",
    "ideal_duration_s",
    "duration_ratio",
    "path_time_ratio",
    "formation_error_rms_m",
    "formation_error_max_m",
    "formation_error_rms_after_obstacles_m",
    "formation_error_max_after_obstacles_m",
)


def rest_to_rest_time(distance, v_max: float, a_max: float) -> np.ndarray:
    """Minimum time to cover ``distance`` from rest to rest at <= v_max, |a| <= a_max [s]:
    ``D / v + v / a`` when the cruise speed is reached (D >= v^2 / a), else ``2 sqrt(D / a)``."""
    d = np.asarray(distance, dtype=np.float64)
    return np.where(d >= v_max * v_max / a_max, d / v_max + v_max / a_max, 2 * np.sqrt(d / a_max))


def ideal_duration(starts: np.ndarray, goals: np.ndarray, limits: Limits) -> float:
    """The largest straight-line rest-to-rest minimum time over drones [s]."""
    d = np.asarray(goals, dtype=np.float64) - np.asarray(starts, dtype=np.float64)
    if d.size == 0:
        return 0.0
    a = limits.max_acceleration
    txy = rest_to_rest_time(np.hypot(d[:, 0], d[:, 1]), limits.max_speed_xy, a)
    tz = rest_to_rest_time(np.abs(d[:, 2]), limits.max_speed_z, a)
    return float(np.maximum(txy, tz).max())


def own_path_times(
    frames: np.ndarray, limits: Limits, sigma: float = 0.0, fill: float = 1.0
) -> np.ndarray:
    """(n,) time for each drone to fly its own path alone, rest to rest at the limits [s].

    The path of each drone is its frames (Gaussian-smoothed along them by ``sigma`` frames),
    parameterised by the frame index with Catmull-Rom tangents as in the timing; the speed
    profile is the forward/backward pass of :func:`skyform.flight.profile.speed_profile`, run for
    all
    drones at once (a loop over the path's nodes, vectorised over drones).
    """
    q = np.asarray(frames, dtype=np.float64)
    if q.shape[0] < 2:
        return np.zeros(q.shape[1])
    if sigma > 0 and q.shape[0] >= 3:
        q = gaussian_frames(q, sigma)
    m = tangents(q)
    pa, pb, va, vb = q[:-1], q[1:], m[:-1], m[1:]
    c = curve.velocity_controls(pa, pb, va, vb, 1.0)
    bxy = np.max([np.hypot(x[..., 0], x[..., 1]) for x in c], axis=0)  # (segs, n)
    bz = np.max([np.abs(x[..., 2]) for x in c], axis=0)
    b3 = np.max([curve.norm(x) for x in c], axis=0)
    a0, a1 = curve.end_accelerations(pa, pb, va, vb, 1.0)
    acc = np.maximum(curve.norm(a0), curve.norm(a1))
    vxy, vz, amax = (
        limits.max_speed_xy * fill,
        limits.max_speed_z * fill,
        limits.max_acceleration * fill,
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        cap = np.minimum(
            np.minimum(
                np.where(bxy > 0, (vxy / bxy) ** 2, np.inf),
                np.where(bz > 0, (vz / bz) ** 2, np.inf),
            ),
            np.where(acc > 0, profile.CURVE_SHARE * amax / acc, np.inf),
        )
    segs, n = bxy.shape
    # nodes at the frames and the segment midpoints (two grid intervals per segment, ds = 1/2)
    ds = 0.5
    seg_of = np.repeat(np.arange(segs), 2)
    node_cap = np.empty((2 * segs + 1, n))
    node_cap[:-1] = cap[seg_of]
    node_cap[-1] = cap[-1]
    node_cap[2:-1:2] = np.minimum(cap[:-1], cap[1:])
    bi = b3[seg_of] / (2 * ds)
    den = acc[seg_of] + bi
    x = np.zeros((2 * segs + 1, n))
    for j in range(2 * segs):
        with np.errstate(divide="ignore", invalid="ignore"):
            nxt = np.where(den[j] > 0, (amax + bi[j] * x[j]) / den[j], np.inf)
        x[j + 1] = np.minimum(node_cap[j + 1], nxt)
    x[-1] = 0.0
    for j in range(2 * segs - 1, -1, -1):
        with np.errstate(divide="ignore", invalid="ignore"):
            nxt = np.where(den[j] > 0, (amax + bi[j] * x[j + 1]) / den[j], np.inf)
        x[j] = np.minimum(x[j], nxt)
    x[0] = 0.0
    r = np.sqrt(x)
    with np.errstate(divide="ignore", invalid="ignore"):
        dt = np.where(r[:-1] + r[1:] > 0, 2 * ds / (r[:-1] + r[1:]), 0.0)
    # an interval at rest at both ends with a non-zero step cannot be flown at x = 0: such
    # intervals only occur where the drone stands still (zero step), which takes no time
    return dt.sum(axis=0)


METRIC_RATE_HZ = 5.0  # [1/s] the grid the formation metrics are measured on


def metric_times(show: TimedShow, t0: float = 0.0, t1: float | None = None) -> np.ndarray:
    """The times the formation metrics are measured at: ``t0 + k / METRIC_RATE_HZ`` up to ``t1``
    (and ``t1`` itself). *Choice:* one uniform grid on the flown curve, not the show's own
    samples, so that the timed show (samples at 5 Hz) and the exported one (the fit's knots,
    one every few seconds where the curve is smooth) are measured alike."""
    t1 = show.duration if t1 is None else t1
    if t1 <= t0:
        return np.array([t0], dtype=np.float64)
    k = math.floor((t1 - t0) * METRIC_RATE_HZ + 1e-6)
    t = t0 + np.arange(k + 1, dtype=np.float64) / METRIC_RATE_HZ
    if t1 - t[-1] > 1e-6:
        t = np.append(t, t1)
    return t


def _grid_positions(show: TimedShow, t: np.ndarray) -> np.ndarray:
    """Positions at ``t``: the show's own samples where they coincide, else the flown curve."""
    s = show.times
    if t.size <= s.size:
        i = np.clip(np.searchsorted(s, t - 1e-9), 0, s.size - 1)
        if np.all(np.abs(s[i] - t) <= 1e-9):
            return show.positions[i]
    return show.at(t)


def formation_error(result, show: TimedShow, t0: float = 0.0, t1: float | None = None):
    """(rms, max) follower distance to its slot over the metric grid in [t0, t1]
    (:func:`metric_times`) [m]; (None, None) without followers."""
    s = result.setup
    f = np.nonzero(s.leader_of >= 0)[0]
    if f.size == 0:
        return None, None
    p = _grid_positions(show, metric_times(show, t0, t1))
    err = curve.norm(p[:, f] - (p[:, s.leader_of[f]] + s.offsets[f]))
    return float(np.sqrt(np.mean(err * err))), float(err.max())


def obstacles_behind(result, show: TimedShow, t0: float = 0.0, t1: float | None = None):
    """The first time of the metric grid in [t0, t1] (:func:`metric_times`) from which on no
    drone is within rho_obs (the paper's distance E1/E2, where the repulsion acts) of any
    obstacle [s]; None when one is at t1, t0 when none ever is. The grid is taken from t1
    backwards in blocks (memory: a block, not the show)."""
    obs = result.setup.obstacles
    times = metric_times(show, t0, t1)
    if obs.m == 0:
        return float(times[0])
    from skyform.geometry.obstacles import paper_distance

    reach = result.params.rho_obs
    n = show.positions.shape[1]
    block = max(1, 200_000 // max(n * obs.m, 1))
    end = times.size
    while end > 0:
        start = max(0, end - block)
        p = _grid_positions(show, times[start:end])
        rho, _ = paper_distance(p, obs)
        acting = (rho.reshape(end - start, -1) <= reach).any(axis=1)
        if acting.any():
            last = start + int(np.nonzero(acting)[0][-1])
            return None if last == times.size - 1 else float(times[last + 1])
        end = start
    return float(times[0])


def formation_error_series(result, show: TimedShow) -> tuple[np.ndarray, np.ndarray] | None:
    """(times (k,), errors (k,)): the largest follower distance to its slot [m] over the whole
    flight, on the metric grid (:func:`metric_times`: the flown curve at 5 Hz, so a timed and an
    exported show are drawn alike); None without followers (the viewer draws it over time)."""
    s = result.setup
    f = np.nonzero(s.leader_of >= 0)[0]
    if f.size == 0:
        return None
    t = metric_times(show, 0.0, show.duration)
    p = _grid_positions(show, t)
    return t, curve.norm(p[:, f] - (p[:, s.leader_of[f]] + s.offsets[f])).max(axis=1)


def _round(x, nd: int = 4):
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


def flight_metrics(result, show: TimedShow, limits: Limits | None = None) -> dict:
    """The flight metrics of ``show``, the timed ``result`` (module docstring)."""
    lim = limits if limits is not None else result.scenario.limits
    seg = show.segment("show") or (0.0, show.duration)
    duration = seg[1] - seg[0]
    ideal = ideal_duration(result.setup.starts, result.setup.goals, lim)
    own_max = show.info.get("own_path_time_s") if show.info else None
    if own_max is None:
        from skyform.flight.smooth import smoothed_frames

        q, _ = smoothed_frames(result, lim)
        own = own_path_times(q, lim, fill=0.97)
        own_max = float(own.max()) if own.size else 0.0
    rms, mx = formation_error(result, show, *seg)
    after = (None, None)
    if rms is not None:
        free = obstacles_behind(result, show, *seg)
        if free is not None:
            after = formation_error(result, show, free, seg[1])
    return {
        "duration_s": _round(duration, 3),
        "ideal_duration_s": _round(ideal, 3),
        "duration_ratio": _round(duration / ideal) if ideal > 0 else None,
        "path_time_ratio": _round(duration / own_max) if own_max > 0 else None,
        "formation_error_rms_m": _round(rms),
        "formation_error_max_m": _round(mx),
        "formation_error_rms_after_obstacles_m": _round(after[0]),
        "formation_error_max_after_obstacles_m": _round(after[1]),
    }
