"""Smoothing a plan's frames with a re-check: no pair and no solid closer than the plan had them."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import KDTree

from skyform.core import curve
from skyform.core.curve import CHUNK_POINTS, frame_distances, gaussian_frames
from skyform.core.downwash import squash
from skyform.core.jit import njit
from skyform.core.timed import TimedShow, scaled_progress
from skyform.core.types import Progress
from skyform.flight.profile import time_path
from skyform.geometry.obstacles import ObstacleArrays, clearance, clearance_normal_one
from skyform.scenario.model import Limits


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
    vertical_scale: float = 1.0,
) -> np.ndarray:
    """(F, n) bool: drone and frame where ``q`` is closer to another drone, or to an obstacle,
    than the raw plan ever is within ``window`` frames, by more than ``tol``. Pair distances are
    the downwash ellipsoid's with ``vertical_scale`` < 1 (:mod:`skyform.core.downwash`).

    Only distances below the guards count: a pair (or a drone and an obstacle) is protected
    down to ``min(raw local minimum, guard) - tol``.
    """
    frames, n, _ = q.shape
    bad = np.zeros((frames, n), dtype=bool)
    if disp is None:
        disp = frame_distances(q, raw)
    # A clearance is 1-Lipschitz: it can only drop by more than tol where a drone moved by more.
    if obstacles.m:
        fi, di = np.nonzero(disp > tol)
        per = max(1, CHUNK_POINTS // obstacles.m)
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
        # (a squashed distance drops by more than tol only if a drone moved more than tol / 2)
        _pairs_worse(squash(q, vertical_scale), squash(raw, vertical_scale), disp > tol / 2, tol,
                     guard_sep, window, bad, progress)  # fmt: skip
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

    The obstacle part skips, by :func:`skyform.geometry.obstacles.clearance_bound`, every
    drone-frame
    and obstacle whose cheap lower bound is at least ``guard_obs - tol``: there the smoothed
    clearance is at least that, so it cannot be below ``min(raw, guard_obs) - tol`` (docs/method.md,
    "Timing"); exact clearances are computed only for the rest.
    """

    def __init__(self, raw, shift, obstacles, tol, guard_sep, guard_obs, window, sz=1.0):
        self.raw, self.shift, self.obstacles = raw, shift, obstacles
        self.sz, self.raw_sq = sz, squash(raw, sz)  # pairs: the downwash ellipsoid's distance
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
        raw, tol, guard, window = self.raw_sq, self.tol, self.guard_sep, self.window
        q = squash(q, self.sz)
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
                hf, hi, hj = (np.concatenate(a) for a in zip(*parts, strict=True))
                self.hits[blk] = (hf, hi, hj)
            if progress is not None and c % 20 == 0:
                progress(c, todo.size)


@njit
def _obstacles_closer(q, raw, fi, di, oi, of, poly, tol, guard, window, out, counts):
    """out[k]: drone ``di[k]`` at frame ``fi[k]`` is, in ``q``, closer to some obstacle than
    ``min(raw clearance, guard) - tol`` (the raw one the smallest within ``window`` frames).
    An obstacle is skipped where the distance to its bounding cylinder (a lower bound of the
    clearance, :func:`skyform.geometry.obstacles.clearance_bound`) is at least ``guard - tol`` (with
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
    vertical_scale: float = 1.0,
) -> tuple[np.ndarray, dict]:
    """Smooth a (frames, n, 3) path along the frames, never closer than the raw one.

    Returns the smoothed frames and a dict of what happened. Guarantee, at every frame: every
    pair of drones is at least ``min(m, guard_sep) - tolerance_m`` apart, where ``m`` is the
    pair's smallest raw distance within 2 sigma frames, and every drone is as far from every
    obstacle in the same sense (``guard_obs``). The result may be ``raw`` itself (do not modify).
    ``incremental`` (default) re-checks each round only what changed (:class:`_Recheck`);
    False recomputes everything every round with :func:`_worse_than_raw` (the reference: the
    two give the same frames). ``vertical_scale`` < 1: pair distances are the downwash
    ellipsoid's (:mod:`skyform.core.downwash`).
    """
    frames, n, _ = raw.shape
    stats = {"sigma_iterations": float(sigma), "rounds": 0, "raw_fraction": 0.0}
    if sigma <= 0 or frames < 3:
        stats["raw_fraction"] = 1.0
        return raw, stats
    s = gaussian_frames(raw, sigma)
    shift = frame_distances(s, raw)  # how far the full smoothing moves each drone at each frame [m]
    w = np.ones((frames, n))
    ramp = max(1.0 * sigma, 1.0)
    core_r = math.ceil(0.5 * sigma)
    window = math.ceil(2 * sigma)
    q = s
    recheck = _Recheck(raw, shift, obstacles, tolerance_m, guard_sep, guard_obs, window,
                       vertical_scale)  # fmt: skip
    for rnd in range(1, 40):
        q = _blend(raw, s, w)
        part = scaled_progress(progress, 100 * (1 - 0.5 ** (rnd - 1)), 100 * (1 - 0.5**rnd))
        if incremental:
            bad = recheck(q, w, part)
        else:
            args = (tolerance_m, guard_sep, guard_obs, window, part, w * shift, vertical_scale)
            bad = _worse_than_raw(q, raw, obstacles, *args)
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


def smoothed_frames(
    result,
    limits: Limits,
    smooth_m: float = 1.0,
    tolerance_m: float = 0.02,
    guard_m: float | None = None,
    progress: Progress | None = None,
    corridor: bool = True,
    then_corridor_m: float = 0.0,
    frames: np.ndarray | None = None,
) -> tuple[np.ndarray, dict]:
    """The plan's frames smoothed for flying: within the safe corridor
    (:mod:`skyform.flight.corridor`, default) or, with ``corridor=False``, by the re-checked
    Gaussian
    of :func:`smooth_frames` (never closer than the raw plan by more than ``tolerance_m``);
    with ``then_corridor_m`` > 0 the result is smoothed again within the corridor around it.
    ``frames`` (F, n, 3) replace the plan's iterations (e.g. shortcut ones,
    :mod:`skyform.flight.shortcut`); every guarantee is then relative to them."""
    prm = result.params
    raw = np.asarray(result.trajectory if frames is None else frames, dtype=np.float64)
    sigma = smooth_m / prm.step if smooth_m > 0 else 0.0
    if corridor:
        from skyform.flight.corridor import corridor_radii, corridor_smooth_multiscale

        radii = corridor_radii(
            raw, result.setup.obstacles, limits.min_distance, limits.min_clearance,
            limits.min_altitude, limits.max_altitude, vertical_scale=limits.vertical_scale,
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
            vertical_scale=limits.vertical_scale,
        )
    if then_corridor_m > 0:
        from skyform.flight.corridor import corridor_radii, corridor_smooth_multiscale

        radii = corridor_radii(
            q, result.setup.obstacles, limits.min_distance, limits.min_clearance,
            limits.min_altitude, limits.max_altitude, vertical_scale=limits.vertical_scale,
        )  # fmt: skip
        q, st2 = corridor_smooth_multiscale(q, radii, then_corridor_m / prm.step)
        stats = {**stats, "then_corridor": st2}
    return q, {**stats, "smooth_m": smooth_m, "tolerance_m": tolerance_m}


def refuse_moving(obstacles, what: str) -> None:
    """Raise ValueError (one line) when a solid moves: the grouped and the synchronous timing
    change how fast each drone flies its path, so they would meet a moving solid at other times
    than the plan did; such a plan is timed on its clock (``pipeline.time_plan``,
    :func:`skyform.flight.clocked.time_clocked`)."""
    if obstacles.motions:
        raise ValueError(
            f"{what}: a solid moves; time the plan on its clock (pipeline.time_plan, "
            "flight.clocked.time_clocked)"
        )


def time_synchronous(
    result,
    limits: Limits | None = None,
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
    limits : Limits, optional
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
        :mod:`skyform.flight.shortcut`).
    corridor : bool
        Smooth within the safe corridor of :mod:`skyform.flight.corridor` (default); False: the
        older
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
        frames (e.g. :func:`skyform.flight.retime.own_path_max`), recorded as
        ``info["own_path_time_s"]`` (the flight metrics then need not smooth the plan again).

    Returns
    -------
    TimedShow
    """
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
    if not (0 < fill <= 1):
        raise ValueError(f"fill must be in (0, 1], got {fill!r}")
    refuse_moving(result.setup.obstacles, "time_synchronous")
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
    times, pos, vel, info["profile"] = time_path(q, lim, rate_hz, fill)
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
