"""From iterations to seconds: timed trajectories under speed and acceleration limits.

The planner gives positions per *iteration*. A drone flies *time*. :func:`time_result` turns a
:class:`~skyform.planner.PlanResult` into a :class:`TimedShow` in four steps (docs/method.md,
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
   (:mod:`skyform.curve`). Its speeds and accelerations are measured, and if they exceed a limit
   the profile is recomputed with that limit scaled down, so the output respects the limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import KDTree

from . import curve
from ._jit import njit
from .obstacles import ObstacleArrays, clearance, clearance_normal_one
from .scenario import LimitsSpec
from .types import Progress

CURVE_SHARE = 0.95  # share of the acceleration limit that curvature may take at full speed
# (measured: 0.5 -> 0.95 shortens seed-triangle 1.88 -> 1.68 x ideal, seed-10x5 10-20 %;
# the forward/backward pass still finds the rest from the bound a x + b |w| <= a_max)


def scaled_progress(progress: Progress | None, lo: float, hi: float) -> Progress | None:
    """A progress callback that maps its own (done, total) onto lo..hi of 100 on ``progress``."""
    if progress is None:
        return None

    def cb(done, total, *_):
        progress(round(lo + (hi - lo) * min(done, total) / max(total, 1)), 100)

    return cb


# Points per chunk when scanning frames (bounds temporary memory).
_CHUNK_POINTS = 1_000_000


@dataclass(frozen=True)
class Lights:
    """Light keyframes: at ``times[k]`` drone ``i`` shows ``colors[k, i]``; linear fade between
    keyframes, the last colour held to the end.

    times : (K,) [s], strictly increasing, K >= 1.
    colors : (K, n, 3) uint8 RGB.
    """

    times: np.ndarray
    colors: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=np.float64)
        c = np.asarray(self.colors)
        if t.ndim != 1 or t.size < 1 or np.any(np.diff(t) <= 0) or not np.isfinite(t).all():
            raise ValueError("light keyframe times must be 1-D, finite, strictly increasing")
        if c.ndim != 3 or c.shape[0] != t.size or c.shape[2] != 3 or c.dtype != np.uint8:
            raise ValueError(f"light colours must be uint8 of shape ({t.size}, n, 3)")
        object.__setattr__(self, "times", t)

    @classmethod
    def constant(cls, colors: tuple[str, ...] | list[str]) -> Lights:
        """One keyframe at t = 0 with the ``#rrggbb`` colour of each drone."""
        rgb = np.array([[int(c[k : k + 2], 16) for k in (1, 3, 5)] for c in colors], np.uint8)
        return cls(np.zeros(1), rgb[None])

    def shifted(self, dt: float) -> Lights:
        return Lights(self.times + dt, self.colors)


@dataclass(frozen=True)
class TimedShow:
    """Timed trajectories: what the drones fly.

    Attributes
    ----------
    times : (k,) sample times [s], strictly increasing, ``times[0] == 0``.
    positions : (k, n, 3) positions at the samples [m].
    names : drone names, (n,).
    colors : ``"#rrggbb"`` per drone, (n,).
    duration : the show's length [s] (``times[-1]``).
    velocities : (k, n, 3) [m/s] of the flown curve at the samples, or None: then the velocities
        of the clamped C2 cubic spline through the samples (:func:`skyform.curve.spline_velocities`)
        are used. Between samples each drone flies the cubic Hermite piece of its positions and
        these velocities.
    info : how the show was timed (limits, smoothing, iterations); JSON-able.
    lights : :class:`Lights` keyframes, or None: the constant colour of ``colors`` per drone.
    segments : ``(name, t0, t1)`` spans [s]: ``takeoff``, ``show``, ``landing`` and, for shows,
        one per scene; empty means the whole show is one ``show`` segment.
    """

    times: np.ndarray
    positions: np.ndarray
    names: tuple[str, ...]
    colors: tuple[str, ...]
    duration: float
    velocities: np.ndarray | None = None
    info: dict = field(default_factory=dict, compare=False)
    lights: Lights | None = None
    segments: tuple[tuple[str, float, float], ...] = ()

    def __post_init__(self) -> None:
        t = np.asarray(self.times)
        p = np.asarray(self.positions)
        if t.ndim != 1 or t.size < 1 or t[0] != 0 or np.any(np.diff(t) <= 0):
            raise ValueError("times must be 1-D, start at 0 and increase strictly")
        if p.ndim != 3 or p.shape[0] != t.size or p.shape[2] != 3:
            raise ValueError(f"positions must have shape ({t.size}, n, 3), got {p.shape}")
        if len(self.names) != p.shape[1] or len(self.colors) != p.shape[1]:
            raise ValueError("names and colors need one entry per drone")
        if self.velocities is not None and np.shape(self.velocities) != p.shape:
            raise ValueError("velocities must have the shape of positions")
        if not np.isfinite(p).all():
            raise ValueError("positions must be finite")
        if self.velocities is not None and not np.isfinite(self.velocities).all():
            raise ValueError("velocities must be finite")
        if self.lights is not None and self.lights.colors.shape[1] != p.shape[1]:
            raise ValueError("lights need one colour per drone")
        for name, t0, t1 in self.segments:
            if not (0 <= t0 <= t1 <= t[-1] + 1e-9):
                raise ValueError(f"segment {name!r} ({t0}, {t1}) is outside the show")

    def segment(self, name: str) -> tuple[float, float] | None:
        """(t0, t1) of the first segment called ``name``, or None."""
        for nm, t0, t1 in self.segments:
            if nm == name:
                return float(t0), float(t1)
        return None

    def with_(self, **changes) -> TimedShow:
        """A copy with some fields replaced (validated again)."""
        from dataclasses import replace

        return replace(self, **changes)

    @property
    def n_drones(self) -> int:
        return int(self.positions.shape[1])

    @property
    def n_samples(self) -> int:
        return int(self.times.shape[0])

    def curve_velocities(self) -> np.ndarray:
        """(k, n, 3) velocities of the flown curve at the samples [m/s]."""
        if self.velocities is not None:
            return np.asarray(self.velocities, dtype=np.float64)
        return curve.spline_velocities(self.times, self.positions)

    def at(self, t) -> np.ndarray:
        """Positions on the flown curve at times ``t`` (clipped to [0, duration]), (k, n, 3)."""
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=np.float64)), 0.0, self.times[-1])
        if self.n_samples == 1:
            return np.repeat(self.positions[:1], t.size, axis=0)
        v = self.curve_velocities()
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self.n_samples - 2)
        h = (self.times[i + 1] - self.times[i])[:, None, None]
        u = (t - self.times[i])[:, None, None] / h
        p = self.positions
        return curve.hermite(p[i], p[i + 1], v[i], v[i + 1], h, u)


# --- 1. smoothing with a re-check ------------------------------------------------------------


def _gaussian_frames(raw: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 with odd reflection at both ends, so that a straight
    line stays straight and the first and last frame stay where they are."""
    f = raw.shape[0]
    pad = min(math.ceil(4 * sigma), f - 1)
    head = 2 * raw[0] - raw[pad:0:-1]
    tail = 2 * raw[-1] - raw[-2 : -pad - 2 : -1]
    padded = np.concatenate([head, raw, tail], axis=0)
    del head, tail
    out = gaussian_filter1d(padded, sigma, axis=0, mode="nearest", truncate=4.0)
    del padded
    out = out[pad : pad + f]
    out[0], out[-1] = raw[0], raw[-1]
    return out


def _distance_to_true(mask: np.ndarray) -> np.ndarray:
    """(F, n): frames from each entry to the nearest True in its column (inf if none)."""
    f = mask.shape[0]
    idx = np.arange(f, dtype=np.float64)[:, None]
    last = np.maximum.accumulate(np.where(mask, idx, -np.inf), axis=0)
    nxt = np.minimum.accumulate(np.where(mask, idx, np.inf)[::-1], axis=0)[::-1]
    return np.minimum(idx - last, nxt - idx)


def _worse_than_raw(
    q: np.ndarray,
    raw: np.ndarray,
    obstacles: ObstacleArrays,
    tol: float,
    guard_sep: float,
    guard_obs: float,
    window: int = 0,
    progress: Progress | None = None,
    disp: np.ndarray | None = None,
) -> np.ndarray:
    """(F, n) bool: drone and frame where ``q`` is closer to another drone, or to an obstacle,
    than the raw plan ever is within ``window`` frames, by more than ``tol``.

    Only distances below the guards count: a pair (or a drone and an obstacle) is protected
    down to ``min(raw local minimum, guard) - tol``.
    """
    frames, n, _ = q.shape
    bad = np.zeros((frames, n), dtype=bool)
    if disp is None:
        disp = _shift(q, raw)
    # A clearance is 1-Lipschitz: it can only drop by more than tol where a drone moved by more.
    if obstacles.m:
        fi, di = np.nonzero(disp > tol)
        per = max(1, _CHUNK_POINTS // obstacles.m)
        for s in range(0, fi.size, per):
            f, d = fi[s : s + per], di[s : s + per]
            cq = clearance(q[f, d], obstacles)
            cr = clearance(raw[f, d], obstacles)
            cand = np.nonzero((cq < np.minimum(cr, guard_obs) - tol).any(axis=1))[0]
            if cand.size and window > 0:
                # the raw plan's smallest clearance near that frame
                off = np.arange(-window, window + 1)
                fw = np.clip(f[cand, None] + off, 0, frames - 1)
                crw = clearance(raw[fw, d[cand, None]].reshape(-1, 3), obstacles)
                crw = crw.reshape(cand.size, off.size, -1).min(axis=1)
                worse = (cq[cand] < np.minimum(crw, guard_obs) - tol).any(axis=1)
                cand = cand[worse]
            bad[f[cand], d[cand]] = True
    # A pair's distance can only drop by more than tol if one of the two moved by more than tol/2.
    if n >= 2:
        _pairs_worse(q, raw, disp > tol / 2, tol, guard_sep, window, bad, progress)
    return bad


PAIR_BLOCK = 8  # frames that share one k-d tree in the pair re-check


def _pairs_worse(q, raw, moved, tol, guard, window, bad, progress=None) -> None:
    """Mark in ``bad`` both drones of every pair that ``q`` brings closer than the raw plan.

    One k-d tree serves a block of PAIR_BLOCK frames: a pair within ``guard - tol`` at some
    frame of the block is within ``guard - tol + 2 x (largest per-frame move) x block`` at the
    block's first frame, so that radius finds every candidate; the distances are then exact at
    every frame of the block.
    """
    frames = q.shape[0]
    active = np.nonzero(moved.any(axis=1))[0]
    blocks = np.unique(active // PAIR_BLOCK)
    off = np.arange(-window, window + 1) if window > 0 else np.zeros(1, dtype=np.intp)
    for c, blk in enumerate(blocks.tolist()):
        f0, f1 = blk * PAIR_BLOCK, min(frames, (blk + 1) * PAIR_BLOCK)
        mv = moved[f0:f1].any(axis=0)
        span = f1 - f0
        if span > 1:
            step = curve.norm(np.diff(q[f0:f1], axis=0)).max()
        else:
            step = 0.0
        r = guard - tol + 2.0 * step * (span - 1)
        pairs = KDTree(q[f0]).query_pairs(r, output_type="ndarray").reshape(-1, 2)
        pairs = pairs[mv[pairs[:, 0]] | mv[pairs[:, 1]]]
        if pairs.shape[0] == 0:
            continue
        i, j = pairs[:, 0], pairs[:, 1]
        dq = curve.norm(q[f0:f1, i] - q[f0:f1, j])  # (span, pairs)
        dr = curve.norm(raw[f0:f1, i] - raw[f0:f1, j])
        ff, pp = np.nonzero(dq < np.minimum(dr, guard) - tol)
        if ff.size and window > 0:
            # against the raw plan's smallest distance of that pair nearby
            keep = np.zeros(ff.size, dtype=bool)
            for s0 in range(0, ff.size, 20_000):
                fw = np.clip(ff[s0 : s0 + 20_000, None] + f0 + off, 0, frames - 1)
                ii, jj = i[pp[s0 : s0 + 20_000]], j[pp[s0 : s0 + 20_000]]
                dmin = curve.norm(raw[fw, ii[:, None]] - raw[fw, jj[:, None]]).min(axis=1)
                keep[s0 : s0 + 20_000] = dq[ff[s0 : s0 + 20_000], pp[s0 : s0 + 20_000]] < (
                    np.minimum(dmin, guard) - tol
                )
            ff, pp = ff[keep], pp[keep]
        bad[ff + f0, i[pp]] = True
        bad[ff + f0, j[pp]] = True
        if progress is not None and c % 20 == 0:
            progress(c, blocks.size)


class _Recheck:
    """The re-check of :func:`smooth_frames`, round after round, recomputing only what changed.

    Round r's verdict is :func:`_worse_than_raw` of ``q = raw + w (s - raw)``: a function, per
    drone and frame, of that drone's ``q`` (obstacles), and per pair and frame of the two drones'
    ``q`` and ``w`` in the pair's block of PAIR_BLOCK frames (pairs). Between rounds ``w`` only
    changes at some drone-frames, so the obstacle verdict is recomputed only at drone-frames whose
    ``w`` changed, and the pair verdict only in blocks where some ``w`` changed and only for pairs
    with a drone whose ``w`` changed in that block; everything else is the previous round's,
    which is what a full recomputation would give (exact, tested against it).

    The obstacle part skips, by :func:`skyform.obstacles.clearance_bound`, every drone-frame
    and obstacle whose cheap lower bound is at least ``guard_obs - tol``: there the smoothed
    clearance is at least that, so it cannot be below ``min(raw, guard_obs) - tol`` (docs/method.md,
    "Timing"); exact clearances are computed only for the rest.
    """

    def __init__(self, raw, shift, obstacles, tol, guard_sep, guard_obs, window):
        self.raw, self.shift, self.obstacles = raw, shift, obstacles
        self.tol, self.guard_sep, self.guard_obs, self.window = tol, guard_sep, guard_obs, window
        frames, n, _ = raw.shape
        self.bad_obs = np.zeros((frames, n), dtype=bool)
        self.hits: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.w_prev: np.ndarray | None = None
        self.stats = {"obstacle_exact": 0, "obstacle_skipped": 0, "pair_blocks": 0}

    def __call__(self, q: np.ndarray, w: np.ndarray, progress: Progress | None = None):
        frames, n, _ = q.shape
        if self.w_prev is None:
            changed = np.ones((frames, n), dtype=bool)
        else:
            changed = w != self.w_prev
        self.w_prev = w.copy()
        disp = w * self.shift
        if self.obstacles.m:
            self._obstacles(q, disp, changed)
        bad = self.bad_obs.copy()
        if n >= 2:
            self._pairs(q, disp > self.tol / 2, changed, progress)
            for ff, i, j in self.hits.values():
                bad[ff, i] = True
                bad[ff, j] = True
        return bad

    def _obstacles(self, q, disp, changed) -> None:
        obs, tol = self.obstacles, self.tol
        fi, di = np.nonzero(changed)
        self.bad_obs[fi, di] = False
        keep = disp[fi, di] > tol  # a 1-Lipschitz clearance drops by more than tol only here
        fi = np.ascontiguousarray(fi[keep], dtype=np.int64)
        di = np.ascontiguousarray(di[keep], dtype=np.int64)
        if fi.size == 0:
            return
        out = np.zeros(fi.size, dtype=np.bool_)
        counts = np.zeros(2, dtype=np.int64)
        _obstacles_closer(
            q, self.raw, fi, di, *obs.table, float(tol), float(self.guard_obs), self.window,
            out, counts,
        )  # fmt: skip
        self.stats["obstacle_exact"] += int(counts[0])
        self.stats["obstacle_skipped"] += int(counts[1])
        self.bad_obs[fi[out], di[out]] = True

    def _pairs(self, q, moved, changed, progress) -> None:
        raw, tol, guard, window = self.raw, self.tol, self.guard_sep, self.window
        frames = q.shape[0]
        nb = -(-frames // PAIR_BLOCK)
        blk_changed = np.zeros(nb, dtype=bool)
        rows = np.nonzero(changed.any(axis=1))[0]
        blk_changed[np.unique(rows // PAIR_BLOCK)] = True
        todo = np.nonzero(blk_changed)[0]
        off = np.arange(-window, window + 1) if window > 0 else np.zeros(1, dtype=np.intp)
        for c, blk in enumerate(todo.tolist()):
            f0, f1 = blk * PAIR_BLOCK, min(frames, (blk + 1) * PAIR_BLOCK)
            cd = changed[f0:f1].any(axis=0)
            old = self.hits.pop(blk, None)
            if old is not None:
                ff, i, j = old
                stay = ~(cd[i] | cd[j])
                old = (ff[stay], i[stay], j[stay])
            mv = moved[f0:f1].any(axis=0)
            new = None
            if mv.any():
                self.stats["pair_blocks"] += 1
                new = _block_worse(q, raw, f0, f1, mv, cd, tol, guard, off)
            parts = [x for x in (old, new) if x is not None and x[0].size]
            if parts:
                self.hits[blk] = tuple(np.concatenate(a) for a in zip(*parts, strict=True))
            if progress is not None and c % 20 == 0:
                progress(c, todo.size)


@njit
def _obstacles_closer(q, raw, fi, di, oi, of, poly, tol, guard, window, out, counts):
    """out[k]: drone ``di[k]`` at frame ``fi[k]`` is, in ``q``, closer to some obstacle than
    ``min(raw clearance, guard) - tol`` (the raw one the smallest within ``window`` frames).
    An obstacle is skipped where the distance to its bounding cylinder (a lower bound of the
    clearance, :func:`skyform.obstacles.clearance_bound`) is at least ``guard - tol`` (with
    1e-9 for rounding). counts: exact clearances computed, obstacles skipped."""
    frames = q.shape[0]
    m = oi.shape[0]
    for k in range(fi.shape[0]):
        f = fi[k]
        d = di[k]
        x, y, z = q[f, d, 0], q[f, d, 1], q[f, d, 2]
        for o in range(m):
            dxy = max(np.hypot(x - of[o, 0], y - of[o, 1]) - of[o, 2], 0.0)
            dz = max(z - of[o, 3], -z, 0.0)
            lb = np.hypot(dxy, dz)
            if lb > 0.0 and lb - 1e-9 >= guard - tol:
                counts[1] += 1
                continue
            counts[0] += 1
            cq = clearance_normal_one(oi, of, poly, o, x, y, z)[0]
            cr = np.inf
            for g in range(max(0, f - window), min(frames - 1, f + window) + 1):
                c = clearance_normal_one(oi, of, poly, o, raw[g, d, 0], raw[g, d, 1], raw[g, d, 2])
                cr = min(cr, c[0])
            if cq < min(cr, guard) - tol:
                out[k] = True
                break


def _block_worse(q, raw, f0, f1, mv, cd, tol, guard, off):
    """(frames, i, j) of the pairs with a drone in ``cd`` that ``q`` brings closer than the raw
    plan in frames f0..f1 (one k-d tree, see :func:`_pairs_worse`; the same test, compiled)."""
    span = f1 - f0
    step = curve.norm(np.diff(q[f0:f1], axis=0)).max() if span > 1 else 0.0
    r = guard - tol + 2.0 * step * (span - 1)
    pairs = KDTree(q[f0]).query_pairs(r, output_type="ndarray").reshape(-1, 2)
    pairs = pairs[(mv[pairs[:, 0]] | mv[pairs[:, 1]]) & (cd[pairs[:, 0]] | cd[pairs[:, 1]])]
    if pairs.shape[0] == 0:
        return None
    i = np.ascontiguousarray(pairs[:, 0], dtype=np.int64)
    j = np.ascontiguousarray(pairs[:, 1], dtype=np.int64)
    window = int(off.size // 2) if off.size > 1 else 0
    out_f = np.empty(i.size * span, dtype=np.int64)
    out_p = np.empty(i.size * span, dtype=np.int64)
    k = _pairs_closer(q, raw, f0, f1, i, j, float(tol), float(guard), window, out_f, out_p)
    return out_f[:k], i[out_p[:k]], j[out_p[:k]]


@njit
def _pairs_closer(q, raw, f0, f1, i, j, tol, guard, window, out_f, out_p):
    """Frames f0..f1 and pairs (i, j) where ``|q_i - q_j| < min(raw distance, guard) - tol``,
    and with ``window`` > 0 also below the raw pair's smallest distance within ``window``
    frames; written to out_f, out_p (frame, pair index); returns their count."""
    frames = q.shape[0]
    k = 0
    for p in range(i.shape[0]):
        a = i[p]
        b = j[p]
        for f in range(f0, f1):
            dx = q[f, a, 0] - q[f, b, 0]
            dy = q[f, a, 1] - q[f, b, 1]
            dz = q[f, a, 2] - q[f, b, 2]
            dq = np.sqrt(dx * dx + dy * dy + dz * dz)
            ex = raw[f, a, 0] - raw[f, b, 0]
            ey = raw[f, a, 1] - raw[f, b, 1]
            ez = raw[f, a, 2] - raw[f, b, 2]
            dr = np.sqrt(ex * ex + ey * ey + ez * ez)
            if not dq < min(dr, guard) - tol:
                continue
            if window > 0:
                dmin = np.inf
                for g in range(max(0, f - window), min(frames - 1, f + window) + 1):
                    ex = raw[g, a, 0] - raw[g, b, 0]
                    ey = raw[g, a, 1] - raw[g, b, 1]
                    ez = raw[g, a, 2] - raw[g, b, 2]
                    dmin = min(dmin, np.sqrt(ex * ex + ey * ey + ez * ez))
                if not dq < min(dmin, guard) - tol:
                    continue
            out_f[k] = f
            out_p[k] = p
            k += 1
    return k


def _shift(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(F, n) distances |a - b| frame by frame, in chunks (no full-size temporary)."""
    out = np.empty(a.shape[:2])
    per = max(1, _CHUNK_POINTS // max(1, a.shape[1]))
    for f0 in range(0, a.shape[0], per):
        out[f0 : f0 + per] = curve.norm(a[f0 : f0 + per] - b[f0 : f0 + per])
    return out


def _blend(raw: np.ndarray, s: np.ndarray, w: np.ndarray) -> np.ndarray:
    """raw + w (s - raw) per drone and frame (s itself where w is all ones)."""
    if np.all(w == 1.0):
        return s
    q = s - raw
    q *= w[..., None]
    q += raw
    return q


def smooth_frames(
    raw: np.ndarray,
    sigma: float,
    obstacles: ObstacleArrays,
    tolerance_m: float = 0.02,
    guard_sep: float = 5.0,
    guard_obs: float = 5.0,
    progress: Progress | None = None,
    incremental: bool = True,
) -> tuple[np.ndarray, dict]:
    """Smooth a (frames, n, 3) path along the frames, never closer than the raw one.

    Returns the smoothed frames and a dict of what happened. Guarantee, at every frame: every
    pair of drones is at least ``min(m, guard_sep) - tolerance_m`` apart, where ``m`` is the
    pair's smallest raw distance within 2 sigma frames, and every drone is as far from every
    obstacle in the same sense (``guard_obs``). The result may be ``raw`` itself (do not modify).
    ``incremental`` (default) re-checks each round only what changed (:class:`_Recheck`);
    False recomputes everything every round with :func:`_worse_than_raw` (the reference: the
    two give the same frames).
    """
    frames, n, _ = raw.shape
    stats = {"sigma_iterations": float(sigma), "rounds": 0, "raw_fraction": 0.0}
    if sigma <= 0 or frames < 3:
        stats["raw_fraction"] = 1.0
        return raw, stats
    s = _gaussian_frames(raw, sigma)
    shift = _shift(s, raw)  # how far the full smoothing moves each drone at each frame [m]
    w = np.ones((frames, n))
    ramp = max(1.0 * sigma, 1.0)
    core_r = math.ceil(0.5 * sigma)
    window = math.ceil(2 * sigma)
    q = s
    recheck = _Recheck(raw, shift, obstacles, tolerance_m, guard_sep, guard_obs, window)
    for rnd in range(1, 40):
        q = _blend(raw, s, w)
        part = scaled_progress(progress, 100 * (1 - 0.5 ** (rnd - 1)), 100 * (1 - 0.5**rnd))
        if incremental:
            bad = recheck(q, w, part)
        else:
            bad = _worse_than_raw(
                q, raw, obstacles, tolerance_m, guard_sep, guard_obs, window, part, w * shift
            )
        stats["rounds"] = rnd
        if not bad.any():
            break
        if rnd <= 3:
            # back to the raw path over a window around each offending frame, blended at its edges
            dist = _distance_to_true(bad)
            w = np.minimum(w, np.clip((dist - core_r) / ramp, 0.0, 1.0))
        elif rnd < 39:
            w[bad] = 0.0
        else:
            w[bad.any(axis=1)] = 0.0
    del q
    q = _blend(raw, s, w)
    stats["raw_fraction"] = float((w == 0).mean())
    stats["max_shift_m"] = float((w * shift).max())
    return q, stats


# --- 2./3. the common path parameter and the speed profile -----------------------------------


def _tangents(q: np.ndarray) -> np.ndarray:
    """Catmull-Rom tangents dP/ds at the frames (s = iteration) [m per iteration]."""
    m = np.empty_like(q)
    m[1:-1] = 0.5 * (q[2:] - q[:-2])
    m[0] = q[1] - q[0]
    m[-1] = q[-1] - q[-2]
    return m


PER_DRONE_MAX = 500  # up to this many drones the profile keeps every drone's own curvature
# and speed per segment (the transition bound of speed_profile); above, the largest over drones


def _knot_bounds(q: np.ndarray, m: np.ndarray, per_drone: bool | None = None):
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
    per = max(1, _CHUNK_POINTS // max(1, n))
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
    per = max(1, _CHUNK_POINTS // max(1, n * (pieces + 1)))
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
    fill of :func:`_time_path`). A forward pass (accelerating from rest) and a backward pass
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
    keep = np.concatenate([[True], _shift(q[1:], q[:-1]).max(axis=1) > 1e-9])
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
    bounds = _knot_bounds(q, _tangents(q))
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
    """(len(k), n, 3): :func:`skyform.curve.hermite` of piece ``k[r]`` (h = 1) at ``lam[r]``."""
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
    """(len(k), n, 3): :func:`skyform.curve.hermite_velocity` of piece ``k[r]`` (h = 1) at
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
    (bounds, see :func:`skyform.curve.segment_bounds`; the same arithmetic, compiled); with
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
    """:func:`curve_maxima` by :func:`skyform.curve.segment_bounds` in chunks (the reference)."""
    k, n, _ = positions.shape
    if k < 2:
        return (0.0, 0.0, 0.0, np.zeros(0)) if per_interval else (0.0, 0.0, 0.0)
    h_all = np.diff(times)
    per = max(1, _CHUNK_POINTS // max(1, n))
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


def _time_path(q: np.ndarray, lim, rate_hz: float, fill: float, exact: bool = False):
    """Rest-to-rest timing of (F, n, 3) frames along one common path parameter: sample times,
    positions and velocities within the limits, and a dict of how (the fill rounds).

    Velocities are the clamped C2 spline's through the samples, or with ``exact`` those of the
    profile itself (C1 pieces; used where a motion must end exactly at rest, as a landing)."""
    q = moving_frames(q)
    m = _tangents(q) if q.shape[0] > 1 else np.zeros_like(q)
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
    """The rounds of :func:`_time_path`: profile, sample, measure the flown curve, lower the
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
    limits: LimitsSpec | None = None,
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
    limits : LimitsSpec, optional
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
    lim = limits if limits is not None else LimitsSpec()
    n = q.shape[1]
    times, pos, vel, prof = _time_path(q, lim, rate_hz, fill)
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


def concat(shows: list[TimedShow], holds: list[float] | tuple[float, ...] = ()) -> TimedShow:
    """Phases one after the other, hovering ``holds[k]`` seconds between phase k and k + 1.

    Each phase must end where the next begins (to 1 mm) and at rest (as :func:`time_frames`
    makes them). Names, colours and the info of the first phase are kept; lights keyframes and
    segments are shifted to the new times (a phase without lights shows its constant colours).
    """
    if not shows:
        raise ValueError("concat needs at least one show")
    holds = list(holds) if holds else [0.0] * (len(shows) - 1)
    if len(holds) != len(shows) - 1 or any(not (h >= 0 and math.isfinite(h)) for h in holds):
        raise ValueError("concat needs one finite hold >= 0 s between each two shows")
    n = shows[0].n_drones
    ts, ps, vs, lt, lc, segs = [], [], [], [], [], []
    t0 = 0.0
    last = np.asarray(shows[0].positions[0])
    any_lights = any(s.lights is not None for s in shows)
    for k, sh in enumerate(shows):
        if sh.n_drones != n:
            raise ValueError("every show in concat needs the same drones")
        v = sh.curve_velocities()
        if k:
            gap = float(np.abs(sh.positions[0] - last).max())
            if gap > 1e-3:
                raise ValueError(f"show {k} starts {gap:.3f} m from where show {k - 1} ends")
            h = holds[k - 1]
            if h > 0:
                ts.append(np.array([t0 + h]))
                ps.append(last[None].copy())
                vs.append(np.zeros((1, n, 3)))
                t0 += h
            ts.append(sh.times[1:] + t0)
            ps.append(sh.positions[1:])
            vs.append(v[1:])
        else:
            ts.append(sh.times.copy())
            ps.append(sh.positions)
            vs.append(v)
        if any_lights:
            li = sh.lights if sh.lights is not None else Lights.constant(sh.colors)
            lt.append(li.times + t0)
            lc.append(li.colors)
        for nm, a, b in sh.segments:
            segs.append((nm, round(a + t0, 9), round(b + t0, 9)))
        t0 += sh.duration
        last = np.asarray(sh.positions[-1])
    times = np.concatenate(ts)
    lights = None
    if any_lights:
        lti, lco = np.concatenate(lt), np.concatenate(lc)
        keep = np.append(np.diff(lti) > 0, True)  # a later phase's keyframe wins a tie
        lights = Lights(lti[keep], lco[keep])
    return TimedShow(
        times=times,
        positions=np.concatenate(ps),
        names=shows[0].names,
        colors=shows[0].colors,
        duration=float(times[-1]),
        velocities=np.concatenate(vs),
        info=dict(shows[0].info),
        lights=lights,
        segments=tuple(segs),
    )


def smoothed_frames(
    result,
    limits: LimitsSpec,
    smooth_m: float = 1.0,
    tolerance_m: float = 0.02,
    guard_m: float | None = None,
    progress: Progress | None = None,
    corridor: bool = True,
    then_corridor_m: float = 0.0,
    frames: np.ndarray | None = None,
) -> tuple[np.ndarray, dict]:
    """The plan's frames smoothed for flying: within the safe corridor
    (:mod:`skyform.corridor`, default) or, with ``corridor=False``, by the re-checked Gaussian
    of :func:`smooth_frames` (never closer than the raw plan by more than ``tolerance_m``);
    with ``then_corridor_m`` > 0 the result is smoothed again within the corridor around it.
    ``frames`` (F, n, 3) replace the plan's iterations (e.g. shortcut ones,
    :mod:`skyform.shortcut`); every guarantee is then relative to them."""
    prm = result.params
    raw = np.asarray(result.trajectory if frames is None else frames, dtype=np.float64)
    sigma = smooth_m / prm.step if smooth_m > 0 else 0.0
    if corridor:
        from .corridor import corridor_radii, corridor_smooth_multiscale

        radii = corridor_radii(
            raw, result.setup.obstacles, limits.min_distance, limits.min_clearance,
            limits.min_altitude, limits.max_altitude,
        )  # fmt: skip
        q, stats = corridor_smooth_multiscale(raw, radii, sigma)
    else:
        q, stats = smooth_frames(
            raw,
            sigma,
            result.setup.obstacles,
            tolerance_m,
            prm.rho_rep if guard_m is None else guard_m,
            prm.rho_obs if guard_m is None else guard_m,
            progress,
        )
    if then_corridor_m > 0:
        from .corridor import corridor_radii, corridor_smooth_multiscale

        radii = corridor_radii(
            q, result.setup.obstacles, limits.min_distance, limits.min_clearance,
            limits.min_altitude, limits.max_altitude,
        )  # fmt: skip
        q, st2 = corridor_smooth_multiscale(q, radii, then_corridor_m / prm.step)
        stats = {**stats, "then_corridor": st2}
    return q, {**stats, "smooth_m": smooth_m, "tolerance_m": tolerance_m}


def time_result(
    result,
    limits: LimitsSpec | None = None,
    rate_hz: float = 5.0,
    progress: Progress | None = None,
    *,
    smooth_m: float = 1.0,
    tolerance_m: float = 0.02,
    guard_m: float | None = None,
    fill: float = 0.97,
    corridor: bool = True,
    then_corridor_m: float = 0.0,
    frames: np.ndarray | None = None,
    own_path=None,
) -> TimedShow:
    """Time a plan synchronously: one path parameter for all drones, within the flight limits.

    Parameters
    ----------
    result : PlanResult
        From :func:`skyform.plan` or :func:`skyform.load_result`.
    limits : LimitsSpec, optional
        ``max_speed_xy`` [m/s], ``max_speed_z`` [m/s], ``max_acceleration`` [m/s^2];
        default: the scenario's ``limits``.
    rate_hz : float
        Samples per second of the output [Hz] (default 5, as show designers export).
    progress : callable, optional
        Called as ``progress(done, total)`` during the long steps.
    smooth_m : float
        Standard deviation of the Gaussian smoothing along each path [m] (converted to
        iterations with the planner's step); 0 disables smoothing.
    then_corridor_m : float
        If > 0, smooth the result again within the corridor around it (sigma in m).
    frames : (F, n, 3), optional
        Frames to time instead of the plan's iterations (the shortcut ones of
        :mod:`skyform.shortcut`).
    corridor : bool
        Smooth within the safe corridor of :mod:`skyform.corridor` (default); False: the older
        re-checked Gaussian, with
    tolerance_m : float
        how much closer than the raw plan the smoothing may bring two drones, or a drone and an
        obstacle, at any iteration [m], and
    guard_m : float, optional
        distances above which nothing is protected by the re-check [m]; default: the planner's
        ``rho_rep`` between drones and ``rho_obs`` to obstacles.
    fill : float
        Fraction of each limit the profile aims at (the spline between samples may exceed the
        profile slightly; a measured excess lowers the fraction further).
    own_path : callable, optional
        ``own_path(frames, limits, fill)`` -> the longest own-path time [s] of the smoothed
        frames (e.g. :func:`skyform.retime.own_path_max`), recorded as
        ``info["own_path_time_s"]`` (the flight metrics then need not smooth the plan again).

    Returns
    -------
    TimedShow
    """
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
    if not (0 < fill <= 1):
        raise ValueError(f"fill must be in (0, 1], got {fill!r}")
    lim = limits if limits is not None else result.scenario.limits
    q, smooth_stats = smoothed_frames(
        result, lim, smooth_m, tolerance_m, guard_m, scaled_progress(progress, 0, 60), corridor,
        then_corridor_m, frames,
    )  # fmt: skip
    raw = result.trajectory
    if progress is not None:
        progress(60, 100)
    info = {
        "limits": lim.model_dump(),
        "rate_hz": float(rate_hz),
        "iterations": int(raw.shape[0] - 1),
        "smoothing": smooth_stats,
        "method": "synchronous",
    }
    if progress is not None:
        progress(70, 100)
    times, pos, vel, info["profile"] = _time_path(q, lim, rate_hz, fill)
    if own_path is not None:
        info["own_path_time_s"] = float(own_path(q, lim, fill))
    if progress is not None:
        progress(100, 100)
    return TimedShow(
        times=times,
        positions=pos,
        names=tuple(result.setup.names),
        colors=tuple(result.setup.colors),
        duration=float(times[-1]),
        velocities=vel,
        info=info,
    )
