"""Smoothing within the safe corridor: a plan's frames moved only where the limits leave room.

The plan gives every drone a position at every iteration; flown as straight segments with all
drones moving together, the safety layer keeps every pair ``>= min_distance`` apart and every
drone ``>= min_clearance`` from every solid over each whole segment. APF paths zig-zag at the
scale of one step and make detours; flying them as they are forces the show to crawl (the
acceleration that a zig-zag needs). This module gives each drone and frame a **corridor
radius** ``r[k, i]`` and smooths the frames without ever leaving the balls of those radii
around the planned positions (docs/method.md, "Timing"):

For the segment ``k -> k + 1`` of a pair ``(i, j)`` let ``m_ij(k)`` be the closest approach of
the two straight motions (exact, continuous). If every drone's frames move by at most ``r``,
its point at any fraction ``u`` of the segment moves by at most ``max(r[k], r[k + 1])`` (a convex
combination of the two moves), so the pair stays at least ``m_ij(k) - max(r_i) - max(r_j)``
apart. Hence with

    r[k, i], r[k + 1, i] <= (m_ij(k) - min_distance - margin) / 2   for every j and k

every modified segment keeps ``min_distance + margin``; a segment already closer than that has
slack <= 0, so both its drones keep their planned frames (never worse than the plan). The
clearance from solids is 1-Lipschitz, so on a segment of length ``L`` between clearances ``c_a,
c_b`` it is at least ``(c_a + c_b - L) / 2``; the radius is capped at that minus
``min_clearance + margin``; the ground and the ceiling likewise. The first and last frames do
not move. Pairs are found by k-d trees over blocks of frames, never an n x n matrix.

The smoothing itself is Gaussian filtering along the frames with a smooth share of the
displacement that never leaves the balls (:func:`corridor_smooth`), at growing scales
(:func:`corridor_smooth_multiscale`), so a drone jittering in place inside a wide corridor flies
straight, and one squeezed between neighbours keeps its planned path.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import KDTree

from skyform.core import curve
from skyform.core.downwash import squash
from skyform.geometry.obstacles import ObstacleArrays, clearance

BLOCK = 8  # frames per k-d tree
_CHUNK_POINTS = 1_000_000


def corridor_radii(
    raw: np.ndarray,
    obstacles: ObstacleArrays,
    min_distance: float,
    min_clearance: float,
    min_altitude: float = 0.0,
    max_altitude: float = math.inf,
    r_max: float = 2.0,
    margin: float = 0.1,
    vertical_scale: float = 1.0,
) -> np.ndarray:
    """(F, n) corridor radius of every drone at every frame [m] (module docstring). With
    ``vertical_scale`` < 1 the pair margins are the downwash ellipsoid's (z squashed,
    :mod:`skyform.core.downwash`): a ball of radius r squashed lies in a ball of radius r, so
    the same radii argument holds in the squashed space."""
    frames, n, _ = raw.shape
    r = np.full((frames, n), float(r_max))
    r[0] = r[-1] = 0.0
    if frames < 3:
        return np.zeros((frames, n))
    segs = frames - 1

    def cap_segments(k: np.ndarray, drone: np.ndarray, slack: np.ndarray) -> None:
        # both frames of segment k of ``drone`` get at most ``slack``
        s = np.maximum(slack, 0.0)
        np.minimum.at(r, (k, drone), s)
        np.minimum.at(r, (k + 1, drone), s)

    # ground and ceiling: z along a segment lies between its end values
    zlo = np.minimum(raw[:-1, :, 2], raw[1:, :, 2])
    zhi = np.maximum(raw[:-1, :, 2], raw[1:, :, 2])
    slack = np.minimum(zlo - min_altitude, max_altitude - zhi) - margin
    s = np.maximum(slack, 0.0)
    r[:-1] = np.minimum(r[:-1], s)
    r[1:] = np.minimum(r[1:], s)
    # obstacles (only drones near one are measured exactly)
    if obstacles.m:
        per = max(1, _CHUNK_POINTS // max(1, n * obstacles.m))
        for f0 in range(0, frames, per):
            f1 = min(frames, f0 + per + 1)
            pts = raw[f0:f1].reshape(-1, 3)
            cheap = np.hypot(pts[:, 0:1] - obstacles.x, pts[:, 1:2] - obstacles.y) - obstacles.r
            near = np.nonzero((cheap < r_max + min_clearance + margin + 1.0).any(axis=1))[0]
            c: np.ndarray = np.full(pts.shape[0], np.inf)
            if near.size:
                c[near] = clearance(pts[near], obstacles).min(axis=1)
            c = c.reshape(f1 - f0, n)
            length = curve.norm(raw[f0 + 1 : f1] - raw[f0 : f1 - 1])
            sl = 0.5 * (c[:-1] + c[1:] - length) - min_clearance - margin
            sl = np.where(np.isfinite(sl), sl, r_max)
            sl = np.maximum(sl, 0.0)
            r[f0 : f1 - 1] = np.minimum(r[f0 : f1 - 1], sl)
            r[f0 + 1 : f1] = np.minimum(r[f0 + 1 : f1], sl)
    # pairs
    if n >= 2:
        raw = squash(raw, vertical_scale)  # (the pairs only: solids and heights are done)
        reach = min_distance + margin + 2.0 * r_max
        for f0 in range(0, segs, BLOCK):
            f1 = min(segs, f0 + BLOCK)  # segments f0 .. f1 - 1, frames f0 .. f1
            move = float(curve.norm(raw[f0 : f1 + 1] - raw[f0]).max())
            pairs = KDTree(raw[f0]).query_pairs(reach + 2.0 * move, output_type="ndarray")
            pairs = pairs.reshape(-1, 2)
            if pairs.shape[0] == 0:
                continue
            i, j = pairs[:, 0], pairs[:, 1]
            for k in range(f0, f1):
                m = curve.closest_approach(raw[k, i] - raw[k, j], raw[k + 1, i] - raw[k + 1, j])
                sl = 0.5 * (m - min_distance - margin)
                close = sl < r_max
                if close.any():
                    kk = np.full(int(close.sum()), k)
                    cap_segments(kk, i[close], sl[close])
                    cap_segments(kk, j[close], sl[close])
    return np.maximum(r, 0.0)


def within_corridor(q: np.ndarray, target: np.ndarray, radii: np.ndarray, sigma: float):
    """``q + w~ (target - q)`` with the smooth share ``w~ <= min(1, r / |target - q|)`` (a
    running minimum over ``W = round(3 sigma)`` frames each side, then a Gaussian truncated at
    ``W``; see :func:`corridor_smooth`): no frame leaves its corridor ball around ``q``."""
    from scipy.ndimage import gaussian_filter1d, minimum_filter1d

    d = target - q
    nd = curve.norm(d)
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(nd > radii, radii / np.where(nd > 0, nd, 1.0), 1.0)
    half = max(1, int(3.0 * sigma + 0.5))
    w = minimum_filter1d(w, size=2 * half + 1, axis=0, mode="nearest")
    w = gaussian_filter1d(w, sigma, axis=0, mode="nearest", truncate=half / sigma)
    return q + d * np.minimum(w, 1.0)[..., None]


def corridor_smooth(raw: np.ndarray, radii: np.ndarray, sigma: float) -> tuple[np.ndarray, dict]:
    """Gaussian smoothing (``sigma`` frames) of each drone's frames, blended back toward the
    plan so that no frame leaves its corridor ball.

    With ``d`` the full smoothing's displacement, the largest admissible share of it at a frame is
    ``w = min(1, r / |d|)``. A running minimum of ``w`` over ``W = round(3 sigma)`` frames each
    side, then a Gaussian truncated at ``W``, gives a smooth share ``w~ <= w`` everywhere (an
    average of values that are all <= w there); the frames are ``raw + w~ d``. A smooth share
    keeps the path smooth where the corridor narrows (a hard projection would put a kink there).
    """
    from skyform.core.curve import gaussian_frames

    frames = raw.shape[0]
    stats = {"sigma_iterations": float(sigma), "corridor": True}
    if sigma <= 0 or frames < 3 or not (radii > 0).any():
        stats["max_shift_m"] = 0.0
        return raw, stats
    q = within_corridor(raw, gaussian_frames(raw, sigma), radii, sigma)
    shift = curve.norm(q - raw)
    stats["max_shift_m"] = float(shift.max())
    stats["within_corridor"] = bool((shift <= radii + 1e-9).all())
    stats["pinned_fraction"] = float((radii == 0).mean())
    return q, stats


SCALES = (0.2, 0.4, 0.8, 1.6)  # multiples of sigma, finest first


def corridor_smooth_multiscale(
    raw: np.ndarray, radii: np.ndarray, sigma: float, scales=SCALES
) -> tuple[np.ndarray, dict]:
    """:func:`corridor_smooth` at growing scales (``sigma`` x ``scales``), each within what the
    previous left of the corridor (``radii - |q - raw|``), so the total move stays within the
    corridor. The fine scales remove a step-scale zig-zag fully (it needs little room) before a
    coarse one, scaled down by a narrow corridor, could keep part of it."""
    q = raw
    stats: dict = {"sigma_iterations": float(sigma), "corridor": True, "scales": list(scales)}
    for sc in scales:
        left = np.maximum(radii - curve.norm(q - raw), 0.0)
        q, _ = corridor_smooth(q, left, sigma * sc)
    shift = curve.norm(q - raw)
    stats["max_shift_m"] = float(shift.max()) if shift.size else 0.0
    stats["within_corridor"] = bool((shift <= radii + 1e-9).all())
    stats["pinned_fraction"] = float((radii == 0).mean())
    return q, stats
