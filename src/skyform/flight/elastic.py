"""Elastic relaxation of the frames: paths pulled straight and even in time, kept apart (ours;
docs/method.md, "Timing", layer 0b).

The shortcuts (:mod:`skyform.flight.shortcut`) replace one drone's frames at a time by a chord, and
a
chord is valid only if no other drone is in its way: where the layer holds two drones at
``min_distance + 0.1 m`` neither can move, and the followers of a dense formation keep dozens of
step-scale turns. This module moves all drones together. It minimises, for every drone, the sum
of its squared steps ``sum_k |q[k+1] - q[k]|^2`` over the frames between the fixed first and last
ones (the discrete path energy, whose minimiser is the straight line flown at constant speed in
the frame index: short paths, and every drone moving evenly on the shared clock) under the
constraints, at every frame, of a distance to every other drone and a clearance from every solid
and the ground and ceiling. One iteration is a Jacobi step of the energy (each interior point
moves ``LAMBDA`` of the way to the middle of its two neighbours in time) followed by ``PASSES``
Gauss-Seidel projections onto the constraints (position-based dynamics: a pair closer than its
target is pushed apart along the line between them by half the deficit each; a point closer to a
solid than its target is pushed out along the outward normal; heights are clamped). The targets
are raised by the motion over the two adjacent segments, so that a frame target kept implies the
continuous one (below). The energy's slow modes are reached coarse to fine (``LEVELS``): the
relaxation runs on every 64th frame, its displacement is interpolated to all frames, then every
32nd, and so on down to every frame.

Nothing is trusted from the relaxation: its result is **verified exactly** as the shortcuts'
chords are (:func:`violations`), in continuous time over every segment, against the frames it
started from (``ref``):

- every pair segment (the exact closest approach of two straight motions) keeps
  ``min(min_distance + margin, the smallest distance that pair had in ref)``;
- every piece keeps ``min(min_clearance + margin, the smallest bound that drone had in ref)``
  from every solid by the 1-Lipschitz bound ``(c_a + c_b - L) / 2``; from a moving solid, where
  it is while the piece is flown on the frames' clock (``clock``; the projection itself pushes
  only from the standing solids);
- every frame lies between ``min_altitude`` and ``max_altitude`` (a segment lies between its end
  heights), and no step is longer than ref's longest.

Drones that break one of these are put back on their ``ref`` frames and held there while the
others relax around them at the finest level; after ``REPAIR_ROUNDS`` rounds any drone still in
a violation is put back, and the verification repeats until none is (putting every drone back
gives ref, which is valid), so what is returned always passes the verification.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.spatial import KDTree

from skyform.core import curve
from skyform.core.downwash import squash
from skyform.core.jit import njit
from skyform.geometry.obstacles import ObstacleArrays, clearance_normal_one
from skyform.safety.moving import segment_bounds

LEVELS = (64, 32, 16, 8, 4, 2, 1)  # frame strides, coarse to fine
ITERATIONS = (400, 400, 300, 300, 200, 200, 200)  # relaxation iterations per level
LAMBDA = 0.5  # share of the way to the neighbours' middle per Jacobi step
PASSES = 1  # constraint projections per iteration
MARGIN = 0.1  # [m] over min_distance and min_clearance (the shortcuts' and the corridor's)
PAIR_EXTRA = 0.2  # [m] the frames' pair target above min_distance + margin
CLEAR_EXTRA = 0.3  # [m] the frames' clearance target above min_clearance + margin
REFRESH = 10  # iterations between two looks at how far the points moved since the search
SLACK = 0.5  # [m] extra reach of the candidate pairs; searched again after a move of SLACK / 2
BLOCK = 16  # frames per k-d tree of candidate pairs
STEP_SHARE = 0.999  # the relaxation keeps steps within this share of the input's longest
FORMATION_PULL = 0.25  # share of the way to the slot per iteration, where a formation is held
REPAIR_ROUNDS = 3
REPAIR_ITERATIONS = 100


@njit
def _relax(
    q, fixed, iters, lam, passes, D, Dc, C, zlo, zhi, smax, oi, of, poly, pairs, ptr, blk,
    lead, off, hold_from, pull, sz,
):  # fmt: skip
    """``iters`` iterations in place on q (F, n, 3); drones with ``fixed`` do not move; from
    frame ``hold_from`` on a follower (``lead[i] >= 0``) is also pulled ``pull`` of the way to
    its slot (its leader's position plus ``off[i]``). Pair distances are the downwash
    ellipsoid's (z times ``sz``, 1: a sphere); a push by ``s`` times the relative position in the
    squashed space is ``s`` times the true relative position, so the push is written once."""
    F, n, _ = q.shape
    m = oi.shape[0]
    nb = ptr.shape[0] - 1
    tmp = q.copy()
    for _ in range(iters):
        for k in range(1, F - 1):
            for i in range(n):
                if fixed[i]:
                    continue
                held = k >= hold_from and lead[i] >= 0
                for a in range(3):
                    mid = 0.5 * (q[k - 1, i, a] + q[k + 1, i, a])
                    tmp[k, i, a] = q[k, i, a] + lam * (mid - q[k, i, a])
                    if held:
                        slot = q[k, lead[i], a] + off[i, a]
                        tmp[k, i, a] += pull * (slot - q[k, i, a])
        for k in range(1, F - 1):
            for i in range(n):
                if not fixed[i]:
                    for a in range(3):
                        q[k, i, a] = tmp[k, i, a]
        for _p in range(passes):
            for b in range(nb):
                k0 = max(1, b * blk)
                k1 = min(F - 1, (b + 1) * blk)
                for e in range(ptr[b], ptr[b + 1]):
                    i = pairs[e, 0]
                    j = pairs[e, 1]
                    if fixed[i] and fixed[j]:
                        continue
                    for k in range(k0, k1):
                        dx = q[k, i, 0] - q[k, j, 0]
                        dy = q[k, i, 1] - q[k, j, 1]
                        dz = q[k, i, 2] - q[k, j, 2]
                        dzs = dz * sz
                        d2 = dx * dx + dy * dy + dzs * dzs
                        if d2 >= Dc * Dc:
                            continue
                        # the relative motion over the two adjacent segments raises the target:
                        # |r| >= D at both ends of a segment of relative length L keeps
                        # sqrt(D^2 - L^2 / 4) on it, so sqrt(D^2 + L^2 / 4) at the frames keeps D
                        dl = 0.0
                        for kk in range(k - 1, k + 1):
                            ex = (q[kk + 1, i, 0] - q[kk, i, 0]) - (q[kk + 1, j, 0] - q[kk, j, 0])
                            ey = (q[kk + 1, i, 1] - q[kk, i, 1]) - (q[kk + 1, j, 1] - q[kk, j, 1])
                            ez = (q[kk + 1, i, 2] - q[kk, i, 2]) - (q[kk + 1, j, 2] - q[kk, j, 2])
                            ez = ez * sz
                            dl = max(dl, ex * ex + ey * ey + ez * ez)
                        dk = math.sqrt(D * D + 0.25 * dl)
                        if d2 >= dk * dk:
                            continue
                        d = math.sqrt(d2)
                        if d < 1e-9:
                            continue
                        s = (dk - d) / d
                        si = 0.0 if fixed[i] else (s if fixed[j] else 0.5 * s)
                        sj = 0.0 if fixed[j] else (s if fixed[i] else 0.5 * s)
                        q[k, i, 0] += si * dx
                        q[k, i, 1] += si * dy
                        q[k, i, 2] += si * dz
                        q[k, j, 0] -= sj * dx
                        q[k, j, 1] -= sj * dy
                        q[k, j, 2] -= sj * dz
            for k in range(1, F - 1):
                for i in range(n):
                    if fixed[i]:
                        continue
                    l0 = 0.0
                    l1 = 0.0
                    for a in range(3):
                        l0 += (q[k, i, a] - q[k - 1, i, a]) ** 2
                        l1 += (q[k + 1, i, a] - q[k, i, a]) ** 2
                    ck = C + 0.5 * math.sqrt(max(l0, l1))  # the 1-Lipschitz bound of a piece
                    for j in range(m):
                        ddx = q[k, i, 0] - of[j, 0]
                        ddy = q[k, i, 1] - of[j, 1]
                        if ddx * ddx + ddy * ddy > (of[j, 2] + ck) ** 2:
                            continue  # outside the solid's bounding cylinder by ck
                        c, nx, ny, nz = clearance_normal_one(
                            oi, of, poly, j, q[k, i, 0], q[k, i, 1], q[k, i, 2]
                        )
                        if c < ck:
                            q[k, i, 0] += (ck - c) * nx
                            q[k, i, 1] += (ck - c) * ny
                            q[k, i, 2] += (ck - c) * nz
                    if q[k, i, 2] < zlo:
                        q[k, i, 2] = zlo
                    if q[k, i, 2] > zhi:
                        q[k, i, 2] = zhi
            # no step longer than smax: a longer one is shortened from both ends (the fixed
            # first and last frames from the other end only; two frames are both fixed)
            for i in range(n if F >= 3 else 0):
                if fixed[i]:
                    continue
                for k in range(F - 1):
                    l2 = 0.0
                    for a in range(3):
                        l2 += (q[k + 1, i, a] - q[k, i, a]) ** 2
                    if l2 <= smax * smax:
                        continue
                    w0, w1 = 0.5, 0.5
                    if k == 0:
                        w0, w1 = 0.0, 1.0
                    elif k + 1 == F - 1:
                        w0, w1 = 1.0, 0.0
                    ln = math.sqrt(l2)
                    sh = (ln - smax) / ln
                    for a in range(3):
                        e = q[k + 1, i, a] - q[k, i, a]
                        q[k, i, a] += w0 * sh * e
                        q[k + 1, i, a] -= w1 * sh * e


def _boxes(q: np.ndarray, blk: int):
    """Per block of ``blk`` segments: (k0, centre (n, 3), half-diagonal (n,)) of each drone's
    bounding box over the block's frames."""
    f = q.shape[0]
    for k0 in range(0, f - 1, blk):
        span = q[k0 : min(f, k0 + blk + 1)]
        lo, hi = span.min(axis=0), span.max(axis=0)
        yield k0, 0.5 * (lo + hi), 0.5 * curve.norm(hi - lo)


def box_pairs(c: np.ndarray, r: np.ndarray, reach: float) -> np.ndarray:
    """(P, 2) the pairs (i < j) of boxes, centres ``c`` (n, 3) and half-diagonals ``r`` (n,),
    whose centres are within ``reach + r_i + r_j``: every pair of points, one in each box, within
    ``reach`` of each other is among them. One k-d tree query at ``reach + 2 max(r)``, never
    n x n (also the shortcuts' candidate pairs, :mod:`skyform.flight.shortcut`)."""
    pr = KDTree(c).query_pairs(reach + 2.0 * float(r.max()), output_type="ndarray")
    pr = pr.reshape(-1, 2)
    return pr[curve.norm(c[pr[:, 0]] - c[pr[:, 1]]) <= reach + r[pr[:, 0]] + r[pr[:, 1]]]


def candidate_pairs(q: np.ndarray, reach: float, blk: int = BLOCK):
    """(pairs (P, 2) int64, ptr (blocks + 1,)): per block of ``blk`` segments, the pairs whose
    bounding boxes over the block come within ``reach`` (:func:`box_pairs`)."""
    out, ptr = [], [0]
    for _, c, r in _boxes(q, blk):
        pr = box_pairs(c, r, reach)
        out.append(pr)
        ptr.append(ptr[-1] + pr.shape[0])
    pairs = np.concatenate(out) if out else np.empty((0, 2), np.int64)
    return np.ascontiguousarray(pairs, dtype=np.int64), np.asarray(ptr, dtype=np.int64)


@njit
def _pair_minima(q, pairs, ptr, blk):
    """For each candidate pair of each block: the smallest exact closest approach over the
    block's segments (the straight motions of the two drones between frames)."""
    F = q.shape[0]
    out = np.full(pairs.shape[0], np.inf)
    for b in range(ptr.shape[0] - 1):
        k0 = b * blk
        k1 = min(F - 1, (b + 1) * blk)
        for e in range(ptr[b], ptr[b + 1]):
            i = pairs[e, 0]
            j = pairs[e, 1]
            best = np.inf
            for k in range(k0, k1):
                ax = q[k, i, 0] - q[k, j, 0]
                ay = q[k, i, 1] - q[k, j, 1]
                az = q[k, i, 2] - q[k, j, 2]
                dx = q[k + 1, i, 0] - q[k + 1, j, 0] - ax
                dy = q[k + 1, i, 1] - q[k + 1, j, 1] - ay
                dz = q[k + 1, i, 2] - q[k + 1, j, 2] - az
                dd = dx * dx + dy * dy + dz * dz
                u = 0.0
                if dd > 0.0:
                    u = min(1.0, max(0.0, -(ax * dx + ay * dy + az * dz) / dd))
                x = ax + u * dx
                y = ay + u * dy
                z = az + u * dz
                best = min(best, math.sqrt(x * x + y * y + z * z))
            out[e] = best
    return out


def pair_minima(q: np.ndarray, reach: float, blk: int = 32):
    """(keys i * n + j sorted, minima): every pair whose segments come within ``reach`` and the
    smallest exact closest approach of its straight motions over all segments."""
    n = q.shape[1]
    pairs, ptr = candidate_pairs(q, reach, blk)
    m = _pair_minima(np.ascontiguousarray(q, dtype=np.float64), pairs, ptr, blk)
    key = pairs[:, 0] * n + pairs[:, 1]
    uk, inv = np.unique(key, return_inverse=True)
    best = np.full(uk.size, np.inf)
    np.minimum.at(best, inv, m)
    keep = best < reach
    return uk[keep], best[keep]


@njit
def _clearance_min(p, oi, of, poly, reach):
    """(P,) the smallest clearance of each point over the solids, ``reach`` where it is more."""
    out = np.full(p.shape[0], reach)
    for k in range(p.shape[0]):
        for j in range(oi.shape[0]):
            dx = p[k, 0] - of[j, 0]
            dy = p[k, 1] - of[j, 1]
            if math.sqrt(dx * dx + dy * dy) - of[j, 2] >= out[k]:
                continue  # the bounding cylinder is no nearer than the best so far
            c = clearance_normal_one(oi, of, poly, j, p[k, 0], p[k, 1], p[k, 2])[0]
            out[k] = min(out[k], c)
    return out


def piece_bounds(q: np.ndarray, obstacles, reach: float) -> np.ndarray:
    """(F - 1, n) the 1-Lipschitz lower bound ``(c_a + c_b - L) / 2`` of each piece's clearance
    from every solid (``reach`` stands for anything farther)."""
    obs = ObstacleArrays.of(obstacles)
    f, n, _ = q.shape
    if obs.m == 0:
        return np.full((max(f - 1, 0), n), np.inf)
    pts = np.ascontiguousarray(q, dtype=np.float64).reshape(-1, 3)
    c = _clearance_min(pts, *obs.table, reach).reshape(f, n)
    return 0.5 * (c[:-1] + c[1:] - curve.norm(np.diff(q, axis=0)))


class Requirements:
    """What :func:`violations` asks of a result, taken from the frames it started from.
    ``obstacles`` are the standing solids; ``moving`` = (every solid, the moving ones' indices,
    the frames' clock) or None: each piece is then also judged against every moving solid where
    it is when the piece is flown (:func:`skyform.safety.moving.segment_bounds`)."""

    def __init__(self, ref, obstacles, min_distance, min_clearance, zlo, zhi, margin=MARGIN,
                 vertical_scale=1.0, moving=None):  # fmt: skip
        self.thr = min_distance + margin
        self.sz = vertical_scale  # pairs: the downwash ellipsoid's distance (core.downwash)
        self.thr_c = min_clearance + margin
        self.obstacles = obstacles
        z = ref[..., 2]  # (F, n): a drone's own frames never fail its height bounds
        self.zlo = np.minimum(zlo, z.min(axis=0)) if z.size else np.zeros(0)
        self.zhi = np.maximum(zhi, z.max(axis=0)) if z.size else np.zeros(0)
        self.keys, self.mins = pair_minima(squash(ref, vertical_scale), self.thr)
        bounds = piece_bounds(ref, obstacles, self.thr_c + 1.0)
        self.clear = np.minimum(self.thr_c, bounds.min(axis=0)) if bounds.size else None
        self.moving = moving
        # (k, n): each drone's smallest bound from moving solid idx[k] in ref, up to thr_c
        self.clear_moving = moving_bounds(ref, moving, self.thr_c)
        self.step_max = float(curve.norm(np.diff(ref, axis=0)).max()) if ref.shape[0] > 1 else 0
        self.step_max += 1e-9


def moving_bounds(q: np.ndarray, moving, cap: float) -> np.ndarray:
    """(k, n) each drone's smallest clearance bound over its pieces of ``q`` from each of the
    k moving solids of ``moving`` (see :class:`Requirements`), at most ``cap``; (0, n) without."""
    n = q.shape[1]
    if moving is None:
        return np.zeros((0, n))
    every, idx, tau = moving
    rows = [segment_bounds(q, tau, every, j).min(axis=0) for j in idx.tolist()]
    return np.minimum(cap, np.array(rows).reshape(len(rows), n))


def violations(q: np.ndarray, req: Requirements) -> tuple[np.ndarray, dict]:
    """(n,) the drones of ``q`` in a violation of ``req`` (module docstring), and the figures."""
    n = q.shape[1]
    bad = np.zeros(n, dtype=bool)
    keys, mins = pair_minima(squash(q, req.sz), req.thr)
    had = np.full(keys.size, np.inf)  # each pair's smallest distance in ref, where under thr
    if req.keys.size:
        pos = np.minimum(np.searchsorted(req.keys, keys), req.keys.size - 1)
        hit = req.keys[pos] == keys
        had[hit] = req.mins[pos[hit]]
    need = np.minimum(req.thr, had) - 1e-9
    worse = mins < need
    bad[keys[worse] // n] = True
    bad[keys[worse] % n] = True
    figures = {"closest_under_m": round(float(mins.min()), 4) if mins.size else None}
    if req.clear is not None:
        bounds = piece_bounds(q, req.obstacles, req.thr_c + 1.0)
        bad |= (bounds < req.clear[None, :] - 1e-9).any(axis=0)
        low = bounds.min() if bounds.size else math.inf
        figures["clearance_bound_m"] = round(float(low), 4) if math.isfinite(low) else None
    if req.clear_moving.shape[0]:
        now = moving_bounds(q, req.moving, math.inf)
        bad |= (now < req.clear_moving - 1e-9).any(axis=0)
        low = float(now.min())
        figures["moving_clearance_bound_m"] = round(low, 4) if math.isfinite(low) else None
    z = q[..., 2]
    bad |= ((z < req.zlo[None] - 1e-9) | (z > req.zhi[None] + 1e-9)).any(axis=0)
    bad |= (curve.norm(np.diff(q, axis=0)) > req.step_max).any(axis=0)
    return bad, figures


def _restrict(q: np.ndarray, idx: np.ndarray, stride: int) -> np.ndarray:
    """The coarse frames ``idx``: each the mean of the frames within ``stride / 2`` of it (a
    box filter, so that a coarse level sees the mean of a step-scale zig-zag rather than every
    ``stride``-th point of it); the first and last frames as they are."""
    if stride == 1:
        return np.ascontiguousarray(q[idx])
    f = q.shape[0]
    cum = np.concatenate([np.zeros((1, *q.shape[1:])), np.cumsum(q, axis=0)])
    lo = np.clip(idx - stride // 2, 0, f - 1)
    hi = np.clip(idx + stride // 2, 0, f - 1) + 1
    out = (cum[hi] - cum[lo]) / (hi - lo)[:, None, None]
    out[0], out[-1] = q[0], q[-1]
    return np.ascontiguousarray(out)


def interpolate_frames(k: np.ndarray, idx: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(len(k), ...) ``values`` (len(idx), ...) given at the increasing frame indices ``idx``,
    linear in the frame index at ``k`` (within ``idx[0]..idx[-1]``): every drone and axis at
    once, as ``np.interp`` does one at a time."""
    hi = np.clip(np.searchsorted(idx, k, side="right"), 1, idx.size - 1)
    lo = hi - 1
    w = ((k - idx[lo]) / (idx[hi] - idx[lo])).reshape(-1, *([1] * (values.ndim - 1)))
    return (1.0 - w) * values[lo] + w * values[hi]


def _run(q, fixed, iters, obs, D, C, zlo, zhi, step, form, sz=1.0):
    """``iters`` relaxation iterations in place. Candidate pairs are searched again once some
    point has moved more than SLACK / 2 since the last search (checked every REFRESH
    iterations): until then every pair that comes within the projection's reach ``dc`` was
    within ``dc + SLACK`` at the search, which is the search's reach."""
    done = 0
    pairs = ptr = at = None
    while done < iters:
        if at is None or float(curve.norm(q - at).max()) > 0.5 * SLACK:
            steps = curve.norm(np.diff(q, axis=0))
            smax = float(steps.max()) if steps.size else 0.0
            # beyond dc no pair target can reach: sqrt(D^2 + L^2 / 4), L <= 2 smax + 2 SLACK
            dc = math.sqrt(D * D + (smax + SLACK) ** 2)
            # (squashed: the kernel's pair distances are; a point moves less squashed)
            pairs, ptr = candidate_pairs(squash(q, sz), dc + SLACK)
            at = q.copy()
        r = min(REFRESH, iters - done)
        args = (LAMBDA, PASSES, D, dc, C, zlo, zhi, step, *obs.table, pairs, ptr, BLOCK, *form,
                float(sz))  # fmt: skip
        _relax(q, fixed, r, *args)
        done += r


def relax(
    frames: np.ndarray,
    obstacles,
    min_distance: float,
    min_clearance: float,
    min_altitude: float = 0.0,
    max_altitude: float = math.inf,
    *,
    levels: tuple[int, ...] | None = None,
    iterations: tuple[int, ...] | None = None,
    leader_of: np.ndarray | None = None,
    offsets: np.ndarray | None = None,
    hold_from: int | None = None,
    vertical_scale: float = 1.0,
    clock: np.ndarray | None = None,
) -> tuple[np.ndarray, dict]:
    """(F, n, 3) ``frames`` relaxed (module docstring), verified against ``frames``, and a dict
    of what happened. The first and last frames never move; the input is not modified. With
    ``leader_of`` (n,) (-1: no leader), ``offsets`` (n, 3) and ``hold_from``, followers are
    also pulled toward their slots from frame ``hold_from`` on (``FORMATION_PULL``): the
    formation held after the last obstacle. ``vertical_scale`` (``Limits.vertical_scale``):
    pairs keep, and are verified against, the downwash ellipsoid's distance. Moving solids need
    ``clock`` (F,) [s], frame k's time (without it ValueError): the relaxation pushes only from
    the standing solids, and every piece is verified against each moving solid where it is when
    the piece is flown, a drone that comes nearer to it than in ``frames`` (or than
    ``min_clearance`` + margin) being put back."""
    ref = np.ascontiguousarray(frames, dtype=np.float64)
    q = ref.copy()
    f, n, _ = q.shape
    stats: dict[str, Any] = {"relaxed": 0, "put_back": 0, "repair_rounds": 0}
    if f < 3 or n == 0:
        return q, stats
    obs = ObstacleArrays.of(obstacles if obstacles is not None else [])
    moving = None
    if obs.motions:
        if clock is None or np.asarray(clock).shape[0] < f:
            raise ValueError("relax: a solid moves; give the frames' clock (clock=...)")
        moving = (obs, np.nonzero(obs.moving)[0], np.asarray(clock, dtype=np.float64)[:f])
        obs = obs.subset(np.nonzero(~obs.moving)[0])
    zhi = max_altitude if math.isfinite(max_altitude) else 1e9
    D = min_distance + MARGIN + PAIR_EXTRA
    C = min_clearance + MARGIN + CLEAR_EXTRA
    req = Requirements(ref, obs, min_distance, min_clearance, min_altitude, zhi,
                       vertical_scale=vertical_scale, moving=moving)  # fmt: skip
    step = STEP_SHARE * req.step_max  # the relaxation's own step bound, under the requirement
    levels = LEVELS if levels is None else levels
    iterations = ITERATIONS if iterations is None else iterations
    free = np.zeros(n, dtype=bool)
    lead = np.full(n, -1, np.int64) if leader_of is None else np.asarray(leader_of, np.int64)
    off = np.zeros((n, 3)) if offsets is None else np.asarray(offsets, dtype=np.float64)
    off = np.ascontiguousarray(off.reshape(n, 3))
    start = f if hold_from is None or leader_of is None else int(hold_from)
    k = np.arange(f)
    for stride, iters in zip(levels, iterations, strict=True):
        idx = np.unique(np.concatenate([np.arange(0, f, stride), [f - 1]]))
        if idx.size < 3:
            continue
        coarse = _restrict(q, idx, stride)
        before = coarse.copy()
        form = (lead, off, int(np.searchsorted(idx, start)), FORMATION_PULL)
        _run(coarse, free, iters, obs, D, C, min_altitude, zhi, stride * step, form,
             vertical_scale)  # fmt: skip
        if stride == 1:
            q = coarse
            continue
        move = coarse - before  # interpolated in the frame index onto every frame
        q += interpolate_frames(k, idx, move)
    bad, figures = violations(q, req)
    held = np.zeros(n, dtype=bool)
    rounds = 0
    while bad.any() and rounds < REPAIR_ROUNDS:
        rounds += 1
        held |= bad
        q[:, held] = ref[:, held]
        form = (lead, off, start, FORMATION_PULL)
        _run(q, held, REPAIR_ITERATIONS, obs, D, C, min_altitude, zhi, step, form,
             vertical_scale)  # fmt: skip
        bad, figures = violations(q, req)
    while bad.any():  # the last resort: put the offenders back until none is left
        held |= bad
        q[:, held] = ref[:, held]
        bad, figures = violations(q, req)
    stats.update(
        relaxed=int(n - held.sum()),
        put_back=int(held.sum()),
        repair_rounds=rounds,
        length_before_m=float(curve.norm(np.diff(ref, axis=0)).sum()),
        length_after_m=float(curve.norm(np.diff(q, axis=0)).sum()),
        **figures,
    )
    return q, stats
