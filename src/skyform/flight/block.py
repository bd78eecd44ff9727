"""A formation block flown as one body; only the drones near a solid step aside (ours).

A formation whose every drone flies the same horizontal translation ``T`` (its goals are its
starts plus ``T``) is a block. Far from the solids it needs no plan at all: all drones on the
straight line ``start + u T`` with one common progress ``u(t)`` keep their spacing exactly. Near
a solid only the drones that must make room move, and only sideways. docs/method.md, "The block
flight", has the construction, the choices and the proof; in short:

* **Coordinates.** ``a`` along ``T``, ``y`` across it (horizontal), ``z`` up. Every drone keeps
  its own height and its along position ``a_i(u) = a0_i + u |T|`` (one progress for all), so
  two drones whose (a0, z) differ by at least ``D`` (``min_distance`` + ``PAIR_MARGIN``, in the
  downwash metric) stay ``D`` apart whatever they do sideways. Drones with (nearly) the same
  (a0, z) form a **line** across the flight; within a line the drones keep their order in y and
  gaps of at least ``D``.
* **Where a solid stands.** At height z a solid needs a drone to keep its horizontal distance
  ``R_e(z)`` from the solid's axis (its cross-section plus ``min_clearance`` + ``CLEAR_MARGIN``,
  see :func:`exclusion_radius`). A drone passing a solid (|a - a_c| <= R_e + ``PLATEAU``) is
  held at least ``R_e`` to the side it was assigned; before and after it the requirement
  ramps smoothly from 0 (a C2 quintic over up to ``RAMP`` m).
* **Sideways positions.** In each line and at every frame the drones take the sideways
  positions nearest their own (least squares) that keep the order, the gaps and the solids'
  requirements: with ``z_i = y_i - rank_i D`` this is isotonic regression with bounds, whose
  solution, the start being in order, is the start clipped to the running bounds (exact, no
  iteration, :func:`sideways`).
* **Smoothed in time** by one Gaussian per frame, the same weights for every drone, so a gap of
  ``D`` at every frame stays ``D`` and the plateau covers the kernel's reach.
* **Verified, not trusted** (:func:`verify`): the frames' exact segment minima for pairs and
  Lipschitz bounds for the solids, with room for the flown curve between frames; then the
  timed show is checked by the caller (:func:`skyform.flight.retime.time_grouped`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import KDTree

from skyform.core import curve
from skyform.core.timed import TimedShow
from skyform.flight.elastic import pair_minima, piece_bounds
from skyform.flight.profile import time_path
from skyform.geometry.obstacles import CONE, ObstacleArrays
from skyform.scenario.model import Limits

PAIR_MARGIN = 0.2  # [m] gaps within a line are at least min_distance + this
CLEAR_MARGIN = 0.2  # [m] drones pass a solid at least min_clearance + this from it
STEP = 0.25  # [m] along-track distance between frames
SIGMA = 1.0  # [m] the Gaussian in time (along-track metres) that smooths the sideways moves
PRE_PASSES = 16  # alternations of the wide smoothing and the clip
PRE_SIGMA = 10.0  # [m] the wide smoothing of the clipped positions, before they are clipped again
PLATEAU = 3.0 * SIGMA  # [m] the full requirement holds this much before and after a solid
RAMP = 12.0  # [m] the longest ramp of a requirement before and after its plateau
FREE = 3.0  # [m] how far beyond a drone's start a requirement begins (module docstring)
RAMP_MIN = 0.5  # [m] a ramp shorter than this (a solid right at the block): not a block
LINE_TOL = 1e-3  # [m] drones whose (a0, z) agree within this form one line
SAMPLE_SLACK = 0.04  # [m] per drone: the spline through the 5 Hz samples against the cubic
# (docs/method.md, "The guarantee of the flown curve", item 4)


@dataclass(frozen=True)
class Block:
    """A formation as a block: the along and across directions, each drone's line and rank."""

    direction: np.ndarray  # (3,) unit, horizontal, along T
    across: np.ndarray  # (3,) unit, horizontal, T's left
    length: float  # |T| [m]
    a0: np.ndarray  # (n,) along-track start [m]
    y0: np.ndarray  # (n,) across-track start [m]
    z: np.ndarray  # (n,) height [m]
    lines: np.ndarray  # (L, M) drone indices, each line sorted by y0, -1 padding
    rank: np.ndarray  # (n,) position within its line


def as_block(
    starts: np.ndarray, goals: np.ndarray, min_distance: float, vertical_scale: float = 1.0
):
    """The :class:`Block` of a formation, or a sentence saying why it is not one (the drones do
    not all fly the same horizontal translation; two lines closer than ``D``; a line whose
    drones are closer than ``D`` across)."""
    s = np.asarray(starts, dtype=np.float64)
    g = np.asarray(goals, dtype=np.float64)
    n = s.shape[0]
    if n < 2:
        return "fewer than two drones"
    t = g - s
    tm = t.mean(axis=0)
    length = float(np.hypot(tm[0], tm[1]))
    if length < 1.0:
        return "the block does not move (less than 1 m)"
    if float(np.abs(t - tm).max()) > 1e-6 or abs(float(tm[2])) > 1e-9 * length:
        return "the drones do not all fly one horizontal translation"
    d = np.array([tm[0] / length, tm[1] / length, 0.0])
    across = np.array([-d[1], d[0], 0.0])
    a0, y0, z = s @ d, s @ across, s[:, 2].copy()
    dd = min_distance + PAIR_MARGIN
    key2 = np.stack([a0, z * vertical_scale], axis=1)
    pairs = KDTree(key2).query_pairs(dd, output_type="ndarray").reshape(-1, 2)
    far = curve.norm(key2[pairs[:, 0]] - key2[pairs[:, 1]]) > LINE_TOL
    if far.any():
        return "two lines of the block are closer than min_distance + the margin"
    # lines: the connected groups of pairs within LINE_TOL (every pair within D is one)
    graph = coo_matrix((np.ones(pairs.shape[0]), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    line_of = connected_components(graph, directed=False)[1]
    order = np.lexsort((y0, line_of))
    counts = np.bincount(line_of)
    m = int(counts.max())
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.empty(n, dtype=np.intp)
    rank[order] = np.arange(n) - np.repeat(first, counts)
    lines = np.full((counts.size, m), -1, dtype=np.intp)
    lines[line_of[order], rank[order]] = order
    gaps = np.diff(y0[lines], axis=1)
    valid = (lines[:, 1:] >= 0) & (lines[:, :-1] >= 0)
    if (gaps[valid] < dd - 1e-9).any():
        return "two drones of a line are closer across than min_distance + the margin"
    return Block(d, across, length, a0, y0, z, lines, rank)


def exclusion_radius(obstacles: ObstacleArrays, z: np.ndarray, clear: float) -> np.ndarray:
    """(m, n) the horizontal distance from each solid's axis (its bounding circle's centre) that
    keeps a point at height ``z`` at least ``clear`` from the solid; 0 where the point is at
    least ``clear`` above it. A cylinder: r + clear; a cone of half-angle theta:
    r (1 - z / h) + clear / cos(theta) (its surface line is at that distance times cos(theta));
    a prism: its bounding circle's r + clear."""
    r = obstacles.r[:, None]
    h = obstacles.h[:, None]
    kind = np.asarray(obstacles.kind)[:, None]
    zz = np.asarray(z, dtype=np.float64)[None, :]
    cyl = np.broadcast_to(r + clear, (r.shape[0], zz.shape[1]))
    cos = h / np.hypot(h, r)
    cone = r * np.clip(1.0 - zz / h, 0.0, 1.0) + clear / cos
    out = np.where(kind == CONE, cone, cyl)
    return np.where(zz < h + clear, out, 0.0)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


ROUNDS = 20  # at most this many rounds of moving sides or shortening ramps where a line
# cannot pass, on all frames, after at most COARSE_ROUNDS on every COARSE-th frame
COARSE, COARSE_ROUNDS = 4, 40


def _bounds(blk: Block, a: np.ndarray, re, ac, yc, touch, right_of, fac):
    """(F, n) lower and upper bounds of every drone's across position, and (F, n) the solid
    that sets each (-1: none). A drone with ``right_of[j]`` (m, n) passes solid j on the right
    (a lower bound), the others on the left; ``fac`` (m, n) scales the ramps of each solid for
    each drone's line."""
    F, n = a.shape
    lo = np.full((F, n), -np.inf)
    hi = np.full((F, n), np.inf)
    lo_src = np.full((F, n), -1, dtype=np.intp)
    hi_src = np.full((F, n), -1, dtype=np.intp)
    for j in np.nonzero(touch)[0]:
        rj = re[j]  # (n,)
        # room between the start (goal) and the disc's front (back); the smoothing reaches at
        # most half the way to either end, so half the room is plateau enough there
        room_f = ac[j] - rj - blk.a0
        room_b = blk.a0 + blk.length - (ac[j] + rj)
        pf, pb = np.minimum(PLATEAU, room_f / 2), np.minimum(PLATEAU, room_b / 2)
        front = np.clip(np.minimum(room_f - pf, RAMP * fac[j]), RAMP_MIN, RAMP)
        back = np.clip(np.minimum(room_b - pb, RAMP * fac[j]), RAMP_MIN, RAMP)
        delta = a - ac[j]
        e = np.where(delta < 0, -delta - (rj + pf)[None, :], delta - (rj + pb)[None, :])
        ramp = np.where(delta < 0, front, back)
        rho = _smoothstep(1.0 - e / ramp)  # (F, n): 0 far from the solid, 1 alongside it
        right = right_of[j][None, :]
        # from no bound at all (rho = 0: FREE below the lower of the drone's start and the
        # centre, where nothing else can push it) to the full one (rho = 1)
        b_lo = np.minimum(blk.y0, yc[j])[None, :] - FREE
        b_lo = (1.0 - rho) * b_lo + rho * (yc[j] + rj)[None, :]
        b_hi = np.maximum(blk.y0, yc[j])[None, :] + FREE
        b_hi = (1.0 - rho) * b_hi + rho * (yc[j] - rj)[None, :]
        up = right & (b_lo > lo)
        dn = ~right & (b_hi < hi)
        lo = np.where(up, b_lo, lo)
        hi = np.where(dn, b_hi, hi)
        lo_src[up] = j
        hi_src[dn] = j
    return lo, hi, lo_src, hi_src


def sideways(blk: Block, obstacles: ObstacleArrays, u: np.ndarray, dd: float, clear: float):
    """(F, n) every drone's across-track position at the progress values ``u`` (F,) [m], or a
    sentence saying why the block cannot pass (module docstring: the requirements, then the
    bounded isotonic regression per line, exactly). A drone passes a solid on the side of the
    solid's centre it starts on, except where more drones of a line would pass between two
    solids alongside it at once than fit: then the one that moves less goes round the other
    side. Where a line still cannot pass between two solids with its gaps, one drone fewer goes
    between them, or, none being between them, their ramps for that line are halved, and the
    bounds are recomputed (``ROUNDS``)."""
    n = blk.a0.size
    F = u.size
    if obstacles.m == 0:
        return np.array(np.broadcast_to(blk.y0, (F, n)))
    re = exclusion_radius(obstacles, blk.z, clear)  # (m, n)
    c = np.stack([obstacles.x, obstacles.y, np.zeros(obstacles.m)], axis=1)
    ac, yc = c @ blk.direction, c @ blk.across
    rmax = re.max(axis=1)
    a_lo, a_hi = float(blk.a0.min()), float(blk.a0.max()) + blk.length
    touch = (ac + rmax + PLATEAU + RAMP >= a_lo) & (ac - rmax - PLATEAU - RAMP <= a_hi)
    touch &= rmax > 0
    a = blk.a0[None, :] + u[:, None] * blk.length  # (F, n)
    lines = blk.lines
    pad = lines < 0
    idx = np.where(pad, 0, lines)
    shift = np.arange(lines.shape[1]) * dd
    t = blk.y0[idx] - shift  # (L, M), non-decreasing (the starts keep D)
    nl, m = lines.shape[0], obstacles.m
    line_of = np.empty(n, dtype=np.intp)
    line_of[lines[~pad]] = np.nonzero(~pad)[0]
    # sides: the drones of line l of rank >= sr[l, j] pass solid j on the right; at first those
    # right of its centre
    y_line = np.where(pad, np.inf, blk.y0[idx])  # (L, M), sorted
    count = (~pad).sum(axis=1)
    sr = np.stack([np.searchsorted(y_line[ln], yc) for ln in range(nl)])  # (L, m)
    re_line = re[:, idx[:, 0]].T  # (L, m): each solid's requirement at each line's height

    moved = np.zeros((nl, m), dtype=np.int8)  # the way each split has moved (never back)

    def move(ln: int, j: int, k: int) -> bool:
        """One drone fewer between solids j (left) and k (right) in line ln: the first of them
        passes j on the left, or the last passes k on the right, whichever moves less (a
        split never moves back, so that two pairs cannot undo each other's moves)."""
        lo_r, hi_r = int(sr[ln, j]), int(sr[ln, k])
        if hi_r <= lo_r:
            return False
        cost_a = y_line[ln, lo_r] - (yc[j] - re_line[ln, j])
        cost_b = (yc[k] + re_line[ln, k]) - y_line[ln, hi_r - 1]
        back_a, back_b = moved[ln, j] < 0, moved[ln, k] > 0
        if back_a != back_b:  # the one that does not undo an earlier move
            cost_a, cost_b = (np.inf, cost_b) if back_a else (cost_a, np.inf)
        if cost_a <= cost_b:
            sr[ln, j], moved[ln, j] = lo_r + 1, 1
        else:
            sr[ln, k], moved[ln, k] = hi_r - 1, -1
        return True

    # two solids alongside a line at once: at most as many drones between them as fit
    near = np.abs(ac[:, None] - ac[None, :]) <= rmax[:, None] + rmax[None, :] + 2 * PLATEAU
    left = yc[:, None] <= yc[None, :]
    pj, pk = np.nonzero(near & left & ~np.eye(m, dtype=bool))
    for _ in range(3):
        for j, k in zip(pj, pk, strict=True):
            gap = (yc[k] - re_line[:, k]) - (yc[j] + re_line[:, j])  # (L,)
            cap = np.where(gap >= 0, np.floor(gap / dd) + 1, 0).astype(np.intp)
            for ln in np.nonzero(sr[:, k] - sr[:, j] > cap)[0]:
                while sr[ln, k] - sr[ln, j] > cap[ln] and move(int(ln), int(j), int(k)):
                    pass
    np.clip(sr, 0, count[:, None], out=sr)
    fac = np.ones((nl, m))  # per line and solid: the share of RAMP its ramps may take
    # the sides are searched on every COARSE-th frame first (cheaper rounds), then settled on
    # all frames; only the last, on all frames, is returned
    for aa, rounds in ((a[::COARSE], COARSE_ROUNDS), (a[::2], COARSE_ROUNDS), (a, ROUNDS)):
        for _ in range(rounds):
            right_of = blk.rank[None, :] >= sr[line_of].T  # (m, n)
            lo, hi, lo_src, hi_src = _bounds(blk, aa, re, ac, yc, touch, right_of, fac[line_of].T)
            # per line: z_i = y_i - rank_i D must be non-decreasing, within the bounds
            lo_l = np.where(pad, -np.inf, lo[:, idx] - shift)  # (F, L, M)
            hi_l = np.where(pad, np.inf, hi[:, idx] - shift)
            lo_run = np.maximum.accumulate(lo_l, axis=2)
            hi_run = np.minimum.accumulate(hi_l[:, :, ::-1], axis=2)[:, :, ::-1]
            bad = (lo_run > hi_run + 1e-9) & ~pad
            if not bad.any():
                if aa is a:
                    zz = np.clip(t[None], lo_run, hi_run)
                    # the kinks where a bound starts to act: smoothed wide, put back within the
                    # bounds (still in order, a smoothed gap being a mean of gaps), then the
                    # narrow smoothing of block_frames keeps the plateau argument
                    wide = PRE_SIGMA * (F - 1) / max(blk.length, 1e-9)
                    for _pass in range(PRE_PASSES):
                        zz = smooth_in_time(zz.reshape(F, -1), wide).reshape(zz.shape)
                        zz = np.clip(zz, lo_run, hi_run)
                    zz = zz + shift
                    out = np.empty((F, n))
                    out[:, lines[~pad]] = zz[:, ~pad]
                    return out
                break
            # two solids a line cannot pass between: one drone fewer between them; where none
            # is between (they meet in a ramp) their ramps for that line are halved
            f, lb, i = np.nonzero(bad)
            ks = np.arange(lines.shape[1])[None, :]
            k_lo = np.argmax(np.where(ks <= i[:, None], lo_l[f, lb], -np.inf), axis=1)
            k_hi = np.argmin(np.where(ks >= i[:, None], hi_l[f, lb], np.inf), axis=1)
            s_lo = lo_src[f, lines[lb, k_lo]]
            s_hi = hi_src[f, lines[lb, k_hi]]
            for l_, j, k in np.unique(np.stack([lb, s_lo, s_hi], axis=1), axis=0):
                if not move(int(l_), int(j), int(k)):
                    fac[l_, j] *= 0.5
                    fac[l_, k] *= 0.5
    return "a line of the block cannot pass between two solids, sideways, with its gaps"


def smooth_in_time(dy: np.ndarray, sigma_frames: float) -> np.ndarray:
    """(F, n) ``dy`` smoothed along its first axis by a Gaussian truncated at 3 sigma, the same
    weights for every column; near both ends sigma shrinks so that a frame reaches at most half
    the way to the nearer end (the end frames are kept)."""
    F = dy.shape[0]
    out = np.empty_like(dy)
    for k in range(F):
        s = min(sigma_frames, k / 6.0, (F - 1 - k) / 6.0)
        half = math.floor(3.0 * s)
        if half < 1:
            out[k] = dy[k]
            continue
        off = np.arange(-half, half + 1)
        wt = np.exp(-0.5 * (off / s) ** 2)
        wt /= wt.sum()
        out[k] = wt @ dy[k - half : k + half + 1]
    return out


def block_frames(starts, goals, obstacles, limits: Limits, step: float = STEP):
    """(F, n, 3) the block's frames (module docstring), or a sentence saying why the formation
    is not flown as a block. The first frame is ``starts``, the last ``goals``."""
    obs = ObstacleArrays.of(obstacles)
    if obs.motions:
        return "a solid moves"
    dd = limits.min_distance + PAIR_MARGIN
    blk = as_block(starts, goals, limits.min_distance, limits.vertical_scale)
    if isinstance(blk, str):
        return blk
    k = max(2, math.ceil(blk.length / step))
    u = np.linspace(0.0, 1.0, k + 1)
    y = sideways(blk, obs, u, dd, limits.min_clearance + CLEAR_MARGIN)
    if isinstance(y, str):
        return y
    dy = y - blk.y0[None, :]
    if np.abs(dy[0]).max() > 1e-9 or np.abs(dy[-1]).max() > 1e-9:
        return "a solid stands too close to the block's start or goal"
    dy = smooth_in_time(dy, SIGMA * k / blk.length)
    s = np.asarray(starts, dtype=np.float64)
    t = np.asarray(goals, dtype=np.float64) - s
    q = s[None] + u[:, None, None] * t[None] + dy[..., None] * blk.across[None, None, :]
    q[0], q[-1] = s, np.asarray(goals, dtype=np.float64)
    return q


def curve_slack(q: np.ndarray) -> np.ndarray:
    """(n,) how far each drone's flown curve may stray from its frames' segments [m]: the
    Catmull-Rom cubic's max(|D2|) / 8 plus the samples' spline (``SAMPLE_SLACK``)."""
    if q.shape[0] < 3:
        return np.full(q.shape[1], SAMPLE_SLACK)
    d2 = curve.norm(q[2:] - 2.0 * q[1:-1] + q[:-2])
    return d2.max(axis=0) / 8.0 + SAMPLE_SLACK


def verify(q: np.ndarray, obstacles, limits: Limits) -> dict:
    """Exact checks of the frames: every pair's segments (their exact closest approach, in the
    downwash metric) at least ``min_distance``, every piece's Lipschitz bound from the solids at
    least ``min_clearance`` (``ok``). Also how much room that leaves for the flown curve:
    ``pair_room_m`` (the smallest closest approach less ``min_distance`` and both drones'
    :func:`curve_slack`) and ``clearance_room_m`` (likewise); where it is negative the curve is
    not argued and the show check decides (docs/method.md, "The block flight")."""
    from skyform.core.downwash import squash

    slack = curve_slack(q)
    qs = squash(q, limits.vertical_scale)
    reach = limits.min_distance + 2.0 * float(slack.max()) + 0.5
    keys, best = pair_minima(qs, reach)
    n = q.shape[1]
    i, j = keys // n, keys % n
    pair_room = best - limits.min_distance - slack[i] - slack[j]
    pair_ok = bool((best >= limits.min_distance).all())
    closest = float(best.min()) if best.size else math.inf
    obs = ObstacleArrays.of(obstacles)
    clear_ok, clear, clear_room = True, math.inf, math.inf
    if obs.m:
        pb = piece_bounds(q, obs, limits.min_clearance + 5.0)
        clear = float(pb.min())
        room = pb - limits.min_clearance - slack[None, :]
        clear_room = float(room.min())
        clear_ok = bool(clear >= limits.min_clearance)
    return {
        "ok": pair_ok and clear_ok,
        "closest_m": closest,
        "clearance_m": clear,
        "pair_room_m": float(pair_room.min()) if pair_room.size else math.inf,
        "clearance_room_m": clear_room,
        "largest_slack_m": float(slack.max()),
    }


def time_block(result, limits: Limits, rate_hz: float = 5.0, fill: float = 0.97):
    """The plan's formation flown as a block (module docstring): a :class:`TimedShow` with
    ``info["method"] == "block"``, or a sentence saying why not. The show is not checked here
    (:func:`skyform.flight.retime.time_grouped` does)."""
    st = result.setup
    q = block_frames(st.starts, st.goals, st.obstacles, limits)
    if isinstance(q, str):
        return q
    ver = verify(q, st.obstacles, limits)
    if not ver["ok"]:
        return (
            f"the block's frames come closer than the limits (closest pair {ver['closest_m']:.3f}"
            f" m, clearance {ver['clearance_m']:.3f} m)"
        )
    times, pos, vel, prof = time_path(q, limits, rate_hz, fill)
    moved = np.abs(q - q[0] - (q[-1] - q[0])[None] * np.linspace(0, 1, q.shape[0])[:, None, None])
    info = {
        "limits": limits.model_dump(),
        "rate_hz": float(rate_hz),
        "iterations": int(result.trajectory.shape[0] - 1),
        "method": "block",
        "profile": prof,
        "block": {
            "frames": int(q.shape[0]),
            "deviating": int((moved.max(axis=(0, 2)) > 1e-6).sum()),
            "closest_m": round(ver["closest_m"], 4),
            "clearance_m": round(ver["clearance_m"], 4),
            "pair_room_m": round(ver["pair_room_m"], 4),
            "clearance_room_m": round(ver["clearance_room_m"], 4),
        },
    }
    return TimedShow(
        times=times,
        positions=pos,
        names=tuple(st.names),
        colors=tuple(st.colors),
        duration=float(times[-1]),
        velocities=vel,
        info=info,
    ), q
