"""Spare drones: where a drone goes that the next formation does not need (``spares:``).

Policies (the show's ``spares`` key):

- ``stay`` (default): a spare moves only as far as it must to keep ``min_distance + MARGIN``
  from the lit formation's points and from the straight corridors of the drones that move, and
  rejoins a later formation from there;
- ``standby``: to its standby point above its home (``standby_altitude``);
- ``home``: down to its home on the ground.

Spares are dark while spare (the show's lights, :mod:`skyform.show.plan`).

The ``stay`` push (:func:`stay_targets`): for a point p closer than R to a set of capsules
(segments with radius R; a formation point is a segment of length 0), the smallest move that
clears one capsule is radial, from the segment's closest point c to c + R (p - c) / |p - c|.
Capsules are cleared one after another (the deepest first) until none is violated or a round
limit is reached; a spare that clears a single capsule thus moves exactly R - d, the least
possible. Candidates come from a k-d tree over points sampled along the corridors (at most R / 2
apart, so a segment within R of p has a sample within 1.25 R), never an n x m matrix.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import KDTree

from skyform.core import curve
from skyform.core.downwash import squash
from skyform.show.straight import MARGIN

POLICIES = ("stay", "standby", "home")
ROUNDS = 40
SPREAD_ROUNDS = 8
FLOOR_Z = 1.0  # [m] a pushed spare stays at least this high


def corridor_points(seg_a: np.ndarray, seg_b: np.ndarray, spacing: float):
    """Points along every segment ``seg_a[c] -> seg_b[c]`` (c, 3), both ends included and at
    most ``spacing`` [m] apart, and (m,) the segment each belongs to."""
    length = curve.norm(seg_b - seg_a)
    k = np.maximum(1, np.ceil(length / spacing).astype(np.int64)) + 1
    owner = np.repeat(np.arange(seg_a.shape[0]), k)
    start = np.concatenate([[0], np.cumsum(k)[:-1]])
    u = (np.arange(owner.size) - np.repeat(start, k)) / np.repeat(k - 1, k)
    return seg_a[owner] + u[:, None] * (seg_b - seg_a)[owner], owner


def _closest_on_segments(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Closest points (q, 3) on segments a -> b (q, 3) to points p (q, 3)."""
    d = b - a
    dd = np.einsum("ij,ij->i", d, d)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(dd > 0, np.einsum("ij,ij->i", p - a, d) / np.where(dd > 0, dd, 1.0), 0.0)
    return a + np.clip(u, 0.0, 1.0)[:, None] * d


def _push_dir(
    p: np.ndarray, c: np.ndarray, a: np.ndarray, b: np.ndarray, step: np.ndarray, tree: KDTree
) -> np.ndarray:
    """Unit directions (q, 3) from c to p. Where p lies on the segment a -> b there is no such
    direction: a horizontal one perpendicular to the segment, of its two the one whose point
    ``step`` (q,) [m] away is farther from the corridor samples of ``tree``; where the segment
    is vertical or a point, of the 8 horizontal directions 45 degrees apart likewise (a spare
    on a wall's vertical way steps out of the wall, not into its neighbour's way)."""
    v = p - c
    nv = curve.norm(v)
    out = np.zeros_like(v)
    ok = nv > 1e-9
    out[ok] = v[ok] / nv[ok, None]
    if (~ok).any():
        d = (b - a)[~ok]
        perp = np.column_stack([-d[:, 1], d[:, 0], np.zeros(d.shape[0])])
        npp = curve.norm(perp)
        flat = npp < 1e-9
        perp[~flat] /= npp[~flat, None]
        ang = np.arange(8) * (np.pi / 4)
        ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(8)], axis=1)  # (8, 3)
        cand = np.where(flat[:, None, None], ring[None], 0.0)  # (k, 8, 3)
        cand[~flat, 0], cand[~flat, 1] = perp[~flat], -perp[~flat]
        valid = np.where(flat[:, None], True, np.arange(8)[None] < 2)  # (k, 8)
        at = p[~ok][:, None, :] + cand * step[~ok][:, None, None]
        far, _ = tree.query(at.reshape(-1, 3), k=1)
        far = np.where(valid, far.reshape(at.shape[:2]), -np.inf)
        out[~ok] = cand[np.arange(cand.shape[0]), np.argmax(far, axis=1)]
    return out


def stay_targets(
    spares: np.ndarray,
    seg_a: np.ndarray,
    seg_b: np.ndarray,
    radius: float,
    others: np.ndarray | None = None,
    other_radius: float | None = None,
) -> np.ndarray:
    """Where spares at ``spares`` (s, 3) [m] must go to keep ``radius`` from every segment
    ``seg_a -> seg_b`` (m, 3) (the moving drones' corridors; a point where a == b) and
    ``other_radius`` from the points ``others`` (o, 3) (spares that do not move).

    Returns (s, 3) [m]: a spare that is clear stays exactly where it is.
    """
    p = np.array(spares, dtype=np.float64, copy=True)
    s = p.shape[0]
    if s == 0 or seg_a.shape[0] == 0:
        return p
    r = float(radius)
    pts, owner = corridor_points(seg_a, seg_b, 0.5 * r)  # at most r / 2 apart
    tree = KDTree(pts)
    others = np.empty((0, 3)) if others is None else np.asarray(others, dtype=np.float64)
    orad = r if other_radius is None else float(other_radius)
    otree = KDTree(others) if others.shape[0] else None
    reach = math.hypot(r, 0.25 * r) + 1e-9  # a segment within r has a sample within this
    moved = np.zeros(s, dtype=bool)
    live = np.arange(s)
    for _ in range(ROUNDS):
        if live.size == 0:
            break
        hits = tree.query_ball_point(p[live], reach, return_sorted=False)
        cnt = np.fromiter((len(h) for h in hits), np.intp, live.size)
        deficit = np.zeros(live.size)
        best_dir = np.zeros((live.size, 3))
        if cnt.sum():
            who = np.repeat(np.arange(live.size), cnt)
            seg = owner[np.concatenate([np.asarray(h, np.intp) for h in hits if len(h)])]
            pair = np.unique(np.stack([who, seg], axis=1), axis=0)
            who, seg = pair[:, 0], pair[:, 1]
            q = p[live[who]]
            c = _closest_on_segments(q, seg_a[seg], seg_b[seg])
            gap = r - curve.norm(q - c)
            deep = gap > 1e-9
            if deep.any():
                who, seg, c, gap = who[deep], seg[deep], c[deep], gap[deep]
                order = np.lexsort((-gap, who))
                first = np.ones(order.size, bool)
                first[1:] = who[order][1:] != who[order][:-1]
                pick = order[first]
                w = who[pick]
                deficit[w] = gap[pick]
                best_dir[w] = _push_dir(p[live[w]], c[pick], seg_a[seg[pick]], seg_b[seg[pick]],
                                        gap[pick], tree)  # fmt: skip
        if otree is not None:
            d, j = otree.query(p[live], k=1)
            gap_o = orad - d
            use = (gap_o > 1e-9) & (gap_o > deficit)
            if use.any():
                c = others[j[use]]
                deficit[use] = gap_o[use]
                best_dir[use] = _push_dir(p[live[use]], c, c, c, gap_o[use], tree)
        push = deficit > 1e-9
        if not push.any():
            break
        idx = live[push]
        p[idx] = p[idx] + best_dir[push] * (deficit[push] + 1e-6)[:, None]
        p[idx, 2] = np.maximum(p[idx, 2], FLOOR_Z)
        moved[idx] = True
        live = idx
    return p


def too_close(p: np.ndarray, seg_a, seg_b, r: float, min_distance: float) -> np.ndarray:
    """(s,) spares at ``p`` closer than ``r`` to a segment or than ``min_distance`` to another
    spare (corridors sampled r / 4 apart, less the sampling's half step)."""
    bad = np.zeros(p.shape[0], bool)
    if p.shape[0] > 1:
        d, _ = KDTree(p).query(p, k=2)
        bad |= d[:, 1] < min_distance
    if seg_a.shape[0]:
        pts, owner = corridor_points(seg_a, seg_b, 0.25 * r)
        near = KDTree(pts).sparse_distance_matrix(KDTree(p), 1.2 * r, output_type="ndarray")
        if near.shape[0]:  # each (spare, segment) pair once, judged exactly
            key = np.unique(near["j"].astype(np.int64) * seg_a.shape[0] + owner[near["i"]])
            who, seg = key // seg_a.shape[0], key % seg_a.shape[0]
            c = _closest_on_segments(p[who], seg_a[seg], seg_b[seg])
            bad[who[curve.norm(p[who] - c) < r - 1e-6]] = True
    return bad


def spare_targets(
    policy: str,
    pos: np.ndarray,
    active: np.ndarray,
    goals: np.ndarray,
    standby: np.ndarray,
    homes: np.ndarray,
    min_distance: float,
    corridors: bool = True,
    vertical_scale: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The end point (n, 3) [m] of every drone for a formation scene, and which drones are
    spares that must move (n,) bool (placed first by the schedule).

    Parameters
    ----------
    policy : one of :data:`POLICIES`.
    pos : (n, 3) [m] positions now.
    active : (n,) bool, the drones of the formation.
    goals : (n, 3) [m] their points (rows of spares ignored).
    standby, homes : (n, 3) [m].
    min_distance : [m]; spares keep ``min_distance + MARGIN``.
    corridors : ``stay`` keeps the spares off the moving drones' straight corridors too (False:
        off the formation's points only, for a transition whose drones leave the spares'
        plane, :mod:`skyform.show.layers`).
    vertical_scale : ``limits.vertical_scale`` (``min_distance / min_vertical_distance``):
        ``stay`` keeps the downwash ellipsoid, by pushing the spares in the coordinates where
        it is a sphere (z times the scale, :mod:`skyform.core.downwash`) and mapping back.
    """
    if policy == "stay" and vertical_scale != 1.0:
        sc = float(vertical_scale)
        sq, first = spare_targets(policy, squash(pos, sc), active, squash(goals, sc),
                                  squash(standby, sc), squash(homes, sc), min_distance,
                                  corridors)  # fmt: skip
        target = np.where(active[:, None], goals, pos)
        target[first] = sq[first] / np.array([1.0, 1.0, sc])  # back from the squashed metric
        return target, first
    target = np.where(active[:, None], goals, pos)
    spare = ~active
    if policy == "standby":
        target[spare] = standby[spare]
        return target, np.zeros(pos.shape[0], bool)
    if policy == "home":
        target[spare] = homes[spare]
        return target, np.zeros(pos.shape[0], bool)
    if policy != "stay":
        raise ValueError(f"unknown spares policy {policy!r} (allowed: {', '.join(POLICIES)})")
    r = float(min_distance) + MARGIN
    act = np.nonzero(active)[0]
    sp = np.nonzero(spare)[0]
    if sp.size == 0:
        return target, np.zeros(pos.shape[0], bool)
    if not corridors:  # the corridors as points: the formation's own
        pos = np.array(pos, dtype=np.float64, copy=True)
        pos[act] = goals[act]
    new = stay_targets(pos[sp], pos[act], goals[act], r)
    moved = curve.norm(new - pos[sp]) > 1e-9
    if moved.any():  # moved spares keep clear of the spares that stay
        fixed = pos[sp[~moved]]
        new2 = stay_targets(pos[sp[moved]], pos[act], goals[act], r, fixed, r)
        new[moved] = new2
    for _ in range(SPREAD_ROUNDS):  # moved spares keep clear of every other spare's end point
        moved = curve.norm(new - pos[sp]) > 1e-9
        pairs = KDTree(new).query_pairs(r, output_type="ndarray")
        if pairs.shape[0]:
            pm = moved[pairs]
            pairs = pairs[pm.any(axis=1)]
        if pairs.shape[0] == 0:
            break
        # of each close pair the moved one (the later one if both moved) moves again
        i, j = pairs[:, 0], pairs[:, 1]
        bad = np.unique(np.where(moved[j], j, i))
        keep = np.ones(sp.size, bool)
        keep[bad] = False
        new[bad] = stay_targets(new[bad], pos[act], goals[act], r, new[keep], r)
    # a spare the pushes left too close (to a point, a corridor or a spare) goes to standby
    bad = too_close(new, pos[act], goals[act], r, float(min_distance))
    if bad.any():
        new[bad] = standby[sp[bad]]
    target[sp] = new
    first = np.zeros(pos.shape[0], bool)
    first[sp] = curve.norm(new - pos[sp]) > 1e-9
    return target, first


def normal_targets(
    pos: np.ndarray,
    active: np.ndarray,
    goals: np.ndarray,
    normal: np.ndarray,
    min_distance: float,
    vertical_scale: float = 1.0,
) -> np.ndarray:
    """``stay`` for a planar formation flown by layers along its normal ``normal`` (3,): a
    spare closer than ``h = min_distance + 2 MARGIN`` to a lit point (in the downwash
    ellipsoid's metric) moves straight out of the plane along the normal by
    ``h / vertical_scale`` (the next level, at least as far in the squashed metric of the
    downwash ellipsoid); every other spare stays exactly where it is. A spare so moved is at
    least h from every point of the plane, and two moved spares keep the distance they had.
    A spare left at rest is thus at least h from every lit point, a margin beyond the pair
    check's ``min_distance + MARGIN`` that covers the check's rounding of a drone arriving
    beside it (docs/method.md, "Spares with layers"). Returns the end points (n, 3) [m]."""
    target = np.where(active[:, None], goals, pos)
    sp = np.nonzero(~active)[0]
    act = np.nonzero(active)[0]
    if sp.size == 0 or act.size == 0:
        return target
    h = float(min_distance) + 2 * MARGIN
    sc = float(vertical_scale)  # measured as the downwash ellipsoid: z squashed
    d, _ = KDTree(squash(goals[act], sc)).query(squash(pos[sp], sc), k=1)
    out = sp[d < h]
    step = h / sc
    target[out] = pos[out] + step * np.asarray(normal, dtype=np.float64)
    return target
