"""Time-indexed shortcutting: shorter paths that keep the plan's guarantees (docs/method.md,
"Timing", layer 0).

A plan gives every drone a position at every iteration (frame); flown as straight segments
between frames with all drones moving together, the safety layer keeps every pair
``>= min_distance`` apart and every drone ``>= min_clearance`` from every solid on the whole of
each segment. APF paths detour, zig-zag and reverse, and a drone's own path flown alone at the
limits already takes several times the straight-line minimum. :func:`shortcut` keeps the frame
index as the shared clock and, for a drone and frames ``a < b``, replaces its positions at the
frames in between by points evenly spaced on the straight chord from its frame-``a`` to its
frame-``b`` position. An edit is **accepted only if it keeps, in continuous time over those
frames**,

- every pair segment (the closest approach of two straight motions, exact) at least
  ``min(min_distance + margin, what that pair segment had before)``, against every other
  drone's *current* positions — including drones edited in the same window, checked new
  against new;
- every chord piece at least ``min_clearance + margin`` from every solid (the clearance is
  1-Lipschitz, so ``(c_a + c_b - L) / 2`` bounds it on a piece of length ``L``);
- above the ground and below the ceiling (a chord's height lies between its end heights, and
  the ends are the plan's own points).

So by induction over the accepted edits the result keeps ``min(min_distance + margin, the plan's
own minimum on that segment)`` for every pair segment and ``min_clearance + margin`` on every
edited piece: the plan's guarantee, with the margin added wherever there was room.

The search: windows of ``L`` frames, ``L`` from the whole plan halving down to ``min_span``,
each level's windows overlapping by half; in a window every drone proposes its chord at once
(vectorised over drones), each proposal is tested against obstacles and against the others'
current and proposed positions, and of two proposals that are each valid alone but conflict
with each other the higher-numbered drone is dropped (so the accepted set is valid as a whole).
Candidate pairs come from a k-d tree over each block's per-drone bounding boxes
(``scipy.spatial.KDTree.query_pairs``), never an n x n matrix.
"""

from __future__ import annotations

import math

import numpy as np

from skyform.core import curve
from skyform.core.downwash import squash
from skyform.flight.elastic import box_pairs
from skyform.geometry.obstacles import ObstacleArrays, clearance

MARGIN = 0.1  # [m] added to min_distance and min_clearance where a shortcut has room
MIN_SPAN = 4  # [frames] the shortest window tried
BLOCK = 32  # [frames] per k-d tree of candidate pairs
SPACING = "uniform"  # chord points evenly in frames ("arc": as the old path's arc length;
# measured: after the corridor smoothing the own-path time is lower with "uniform")
SWEEPS = 1  # how many times the levels are swept
BLENDS = (1.0,)  # shares of the way to the chord tried, in order, for drones whose chord failed
LEVEL_RATIO = 0.5  # each level's window length over the previous one's
MIN_GAIN = 1e-3  # [m] a chord must shorten the path by this much to be tried
FORMATION_BOUND = 0.5  # [m] over the held frames of a window, a follower's rms distance to its
# slot after an edit may reach this (or what it was before, where that is more)


def _pair_margins(old, new, ok, thr, block):
    """For every candidate pair (i, j) over the window's segments: the smallest, over segments,
    of (distance - requirement) for i new / j old, i old / j new, and both new, with the
    requirement ``min(thr, distance before)``. Returns (i, j, m_no, m_on, m_nn)."""
    segs, n = old.shape[0] - 1, old.shape[1]
    out_i, out_j, out_no, out_on, out_nn = [], [], [], [], []
    fly = np.where(ok[None, :, None], new, old)  # what each drone would fly
    for k0 in range(0, segs, block):
        k1 = min(segs, k0 + block)  # segments k0 .. k1 - 1, frames k0 .. k1
        span_o, span_f = old[k0 : k1 + 1], fly[k0 : k1 + 1]
        lo = np.minimum(span_o.min(axis=0), span_f.min(axis=0))
        hi = np.maximum(span_o.max(axis=0), span_f.max(axis=0))
        pairs = box_pairs(0.5 * (lo + hi), 0.5 * curve.norm(hi - lo), thr)
        i, j = pairs[:, 0], pairs[:, 1]
        keep = ok[i] | ok[j]
        i, j = i[keep], j[keep]
        if i.size == 0:
            continue
        oi, oj = span_o[:, i], span_o[:, j]
        ni, nj = span_f[:, i], span_f[:, j]
        req = np.minimum(thr, curve.closest_approach(oi[:-1] - oj[:-1], oi[1:] - oj[1:]))
        m_no = (curve.closest_approach(ni[:-1] - oj[:-1], ni[1:] - oj[1:]) - req).min(axis=0)
        m_on = (curve.closest_approach(oi[:-1] - nj[:-1], oi[1:] - nj[1:]) - req).min(axis=0)
        m_nn = (curve.closest_approach(ni[:-1] - nj[:-1], ni[1:] - nj[1:]) - req).min(axis=0)
        out_i.append(i)
        out_j.append(j)
        out_no.append(m_no)
        out_on.append(m_on)
        out_nn.append(m_nn)
    if not out_i:
        e = np.empty(0)
        return np.empty(0, np.intp), np.empty(0, np.intp), e, e, e
    i, j = np.concatenate(out_i), np.concatenate(out_j)
    key = i.astype(np.int64) * n + j
    uk, inv = np.unique(key, return_inverse=True)
    res = []
    for arr in (out_no, out_on, out_nn):
        m = np.full(uk.size, np.inf)
        np.minimum.at(m, inv, np.concatenate(arr))
        res.append(m)
    return (uk // n).astype(np.intp), (uk % n).astype(np.intp), *res


def _window(q, a, b, obs, thr, thr_c, z_lo, z_hi, block, stats, form, sz=1.0,
            moving=None) -> None:  # fmt: skip
    """Try every drone's chord over frames a..b at once; apply the accepted ones in place.
    ``moving``: (every solid, the moving ones' indices, the frames' clock) or None."""
    old = q[a : b + 1]
    span = b - a
    pa, pb = q[a], q[b]
    step = curve.norm(np.diff(old, axis=0))  # (span, n)
    length = step.sum(axis=0)
    chord = curve.norm(pb - pa)
    if SPACING == "max":
        # one spacing for every drone: as the largest step of any drone in each frame (the
        # shared clock's pace), so a chord moves when the show moves
        mx = step.max(axis=1)
        cum = np.concatenate([[0.0], np.cumsum(mx)])
        u = (cum / cum[-1] if cum[-1] > 0 else np.linspace(0, 1, span + 1))[:, None, None]
    elif SPACING == "arc":
        # the chord point at frame k is as far along the chord as the old path was along itself
        cum = np.concatenate([np.zeros((1, step.shape[1])), np.cumsum(step, axis=0)])
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(length > 0, cum / np.where(length > 0, length, 1.0), 0.0)
        u = u[..., None]
    else:
        u = (np.arange(span + 1, dtype=np.float64) / span)[:, None, None]
    target = pa[None] + u * (pb - pa)[None]
    ok = (np.minimum(pa[:, 2], pb[:, 2]) >= z_lo) & (np.maximum(pa[:, 2], pb[:, 2]) <= z_hi)
    todo = ok & (length - chord > MIN_GAIN)
    for lam in BLENDS:
        if not todo.any():
            return
        old = q[a : b + 1].copy()
        new = target if lam == 1.0 else old + lam * (target - old)
        gain = length - curve.norm(np.diff(new, axis=0)).sum(axis=0)
        cand = todo & (gain > MIN_GAIN)
        mv = None if moving is None else (moving[0], moving[1], moving[2][a : b + 1])
        acc = _accept(old, new, cand, obs, thr, thr_c, float(step.max()), block, stats, sz, mv)
        if form is not None:
            acc = _keep_formation(old, new, acc, form, stats, a)
        if acc.any():
            q[a + 1 : b, acc] = new[1:-1, acc]
            stats["accepted"] += int(acc.sum())
            stats["saved_m"] += float(gain[acc].sum())
        todo &= ~acc
        length = curve.norm(np.diff(q[a : b + 1], axis=0)).sum(axis=0)


def _keep_formation(old, new, acc, form, stats, a: int = 0) -> np.ndarray:
    """(n,) ``acc`` without the edits that move a follower off its slot. Over the window's
    *held* frames (those from ``hold_from`` on, the flight after the last obstacle), each
    follower's rms distance to its slot (its leader's position, as flown after the edits, plus
    its offset) must stay within ``max(bound, its rms before the edits)``. Where a follower
    breaks it, its own edit is dropped, else its leader's; repeated until none does (dropping an
    edit keeps the rest valid: each was tested against the others' old positions too)."""
    f, lead, off, bound, hold_from = form
    if f.size == 0 or not acc.any():
        return acc
    held = np.arange(a, a + old.shape[0]) >= hold_from
    if not held.any():
        return acc
    old, new = old[held], new[held]
    acc = acc.copy()
    e = curve.norm(old[:, f] - old[:, lead] - off)  # (frames, nf)
    allow = np.maximum(bound, np.sqrt((e * e).mean(axis=0))) + 1e-9
    while True:
        fly = np.where(acc[None, :, None], new, old)
        e = curve.norm(fly[:, f] - fly[:, lead] - off)
        bad = (np.sqrt((e * e).mean(axis=0)) > allow) & (acc[f] | acc[lead])
        if not bad.any():
            return acc
        drop = np.where(acc[f[bad]], f[bad], lead[bad])
        stats["formation_drops"] += int(np.unique(drop).size)
        acc[drop] = False


def _accept(old, new, ok, obs, thr, thr_c, step_max, block, stats, sz=1.0,
            moving=None) -> np.ndarray:  # fmt: skip
    """(n,) which proposals ``new`` (of the drones in ``ok``) are valid together (module
    docstring): clear of the solids, and every pair segment kept at ``min(thr, before)``, the
    pair distances the downwash ellipsoid's (z times ``sz``, :mod:`skyform.core.downwash`).
    ``obs`` are the standing solids; ``moving`` = (every solid, the moving ones' indices, the
    window's clock): each chord piece is also judged against every moving solid where it is
    when the piece is flown (:func:`skyform.safety.moving.segment_bounds`)."""
    ok = ok.copy()
    if not ok.any():
        return ok
    stats["tried"] += int(ok.sum())
    span = old.shape[0] - 1
    if moving is not None:
        from skyform.safety.moving import segment_bounds

        every, idx, tau = moving
        d = np.nonzero(ok)[0]
        for j in idx.tolist():
            lb = segment_bounds(new[:, d], tau, every, j)
            ok[d[lb.min(axis=0) < thr_c]] = False
        if not ok.any():
            return ok
    if obs.m:
        d = np.nonzero(ok)[0]
        pts = new[:, d]  # (span + 1, p, 3)
        flat = pts.reshape(-1, 3)
        cheap = np.hypot(flat[:, 0:1] - obs.x, flat[:, 1:2] - obs.y) - obs.r  # (P, m)
        near = np.nonzero((cheap < thr_c + step_max + 1.0).any(axis=1))[0]
        c = np.full(flat.shape[0], np.inf)
        if near.size:
            c[near] = clearance(flat[near], obs).min(axis=1)
        c = c.reshape(span + 1, d.size)
        piece = curve.norm(np.diff(pts, axis=0))
        bound = 0.5 * (c[:-1] + c[1:] - piece)
        ok[d[bound.min(axis=0) < thr_c]] = False
        if not ok.any():
            return ok
    n = old.shape[1]
    if n < 2:
        return ok
    i, j, m_no, m_on, m_nn = _pair_margins(squash(old, sz), squash(new, sz), ok, thr, block)
    bad = np.zeros(n, dtype=bool)
    bad[i[ok[i] & (m_no < 0)]] = True
    bad[j[ok[j] & (m_on < 0)]] = True
    acc = ok & ~bad
    both = acc[i] & acc[j] & (m_nn < 0)
    acc[np.maximum(i[both], j[both])] = False  # of two conflicting chords keep the lower
    stats["conflicts"] += int(both.sum())
    return acc


def shortcut(
    frames: np.ndarray,
    obstacles,
    min_distance: float,
    min_clearance: float,
    min_altitude: float = 0.0,
    max_altitude: float = math.inf,
    *,
    margin: float | None = None,
    min_span: int | None = None,
    block: int = BLOCK,
    leader_of: np.ndarray | None = None,
    offsets: np.ndarray | None = None,
    formation_bound: float | None = None,
    hold_from: int | None = None,
    vertical_scale: float = 1.0,
    clock: np.ndarray | None = None,
) -> tuple[np.ndarray, dict]:
    """(F, n, 3) frames with every drone's path shortened by chords that keep the guarantees
    (module docstring), and a dict of what happened. The first and last frames never move; the
    input is not modified. ``vertical_scale`` (``Limits.vertical_scale``): pair distances are
    the downwash ellipsoid's. Moving solids need ``clock`` (F,) [s], frame k's time: a chord
    piece is judged against each where it stands while the piece is flown (the plan's own
    guarantee on its clock, ``safety.moving.plan_clearance``); without it ValueError."""
    margin = MARGIN if margin is None else margin
    q = np.array(frames, dtype=np.float64, copy=True)
    f = q.shape[0]
    stats = {
        "tried": 0,
        "accepted": 0,
        "conflicts": 0,
        "formation_drops": 0,
        "saved_m": 0.0,
        "margin_m": margin,
    }
    if f < 3 or q.shape[1] == 0:
        return q, stats
    form = None
    if leader_of is not None and (np.asarray(leader_of) >= 0).any():
        lo = np.asarray(leader_of)
        fol = np.nonzero(lo >= 0)[0]
        bound = FORMATION_BOUND if formation_bound is None else formation_bound
        form = (
            fol, lo[fol], np.asarray(offsets, dtype=np.float64)[fol], bound,
            0 if hold_from is None else int(hold_from),
        )  # fmt: skip
    obs = ObstacleArrays.of(obstacles if obstacles is not None else [])
    moving = None
    if obs.motions:
        if clock is None or np.asarray(clock).shape[0] < f:
            raise ValueError("shortcut: a solid moves; give the frames' clock (clock=...)")
        idx = np.nonzero(obs.moving)[0]
        moving = (obs, idx, np.asarray(clock, dtype=np.float64)[:f])
        obs = obs.subset(np.nonzero(~obs.moving)[0])
    thr, thr_c = min_distance + margin, min_clearance + margin
    before = curve.norm(np.diff(q, axis=0)).sum(axis=0)
    span = f - 1
    spans = []
    while span >= max(2, MIN_SPAN if min_span is None else min_span):
        spans.append(span)
        span = min(span - 1, int(span * LEVEL_RATIO))
    for span in spans * SWEEPS:
        stride = max(1, span // 2)
        a = 0
        while a < f - 1:
            b = min(a + span, f - 1)
            if b - a >= 2:
                _window(q, a, b, obs, thr, thr_c, min_altitude, max_altitude, block, stats, form,
                        vertical_scale, moving)  # fmt: skip
            if b == f - 1:
                break
            a += stride
    after = curve.norm(np.diff(q, axis=0)).sum(axis=0)
    stats["length_before_m"] = float(before.sum())
    stats["length_after_m"] = float(after.sum())
    stats["saved_m"] = round(stats["saved_m"], 3)
    return q, stats
