"""Transitions between formations: synchronised straight lines where they are safe, the paper's
planner where they are not, and leader-follower formation flight for ``fly_to`` scenes.

Straight lines (docs/method.md, "Shows: transitions"): every drone flies the segment from its
position a_i to its point b_i with one common progress s in [0, 1]. Drone i and k are then
d(s) = (a_i - a_k) + s ((b_i - a_i) - (b_k - a_k)) apart, a linear function of s, so their closest
approach over the segment has a closed form. The lines are used only if every pair's closest
approach is at least ``min_distance + margin`` and every point of every segment has at least
``min_clearance + margin`` clearance from every solid.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from skyform.core.downwash import squash
from skyform.core.formation import slots_of
from skyform.geometry.legs import common_leg_conflicts
from skyform.geometry.obstacles import ObstacleArrays, clearance

MARGIN = 0.05  # [m] kept beyond the limits by straight lines (the timed spline's rounding)
STRAIGHT_STEP = 0.5  # [m] largest distance a drone moves between two frames of a straight line
FINE = 16  # an undecided segment is probed again this many times denser (segment_clearance)


def straight_frames(a: np.ndarray, b: np.ndarray, step: float = STRAIGHT_STEP) -> np.ndarray:
    """(k, n, 3) frames of the synchronised straight lines from a to b, equally spaced in s."""
    longest = float(np.sqrt(((b - a) ** 2).sum(axis=1)).max()) if a.size else 0.0
    k = max(2, math.ceil(longest / step) + 1)
    s = np.linspace(0.0, 1.0, k)[:, None, None]
    return a[None] + s * (b - a)[None]


def closest_approach(a: np.ndarray, b: np.ndarray, radius: float):
    """Pairs (q, 2) whose synchronised straight lines come within ``radius`` of each other, and
    their closest distances (q,) and progress s (q,), exactly (the candidates of
    :func:`skyform.geometry.legs.common_leg_conflicts`, judged at a hair above ``radius`` so
    that none is lost to rounding, then again here)."""
    n = a.shape[0]
    if n < 2:
        return np.empty((0, 2), np.intp), np.empty(0), np.empty(0)
    d = b - a
    pairs = common_leg_conflicts(a, b, radius * (1.0 + 1e-9) + 1e-12)
    if pairs.shape[0] == 0:
        return np.empty((0, 2), np.intp), np.empty(0), np.empty(0)
    i, j = pairs[:, 0], pairs[:, 1]
    d0 = a[i] - a[j]
    dv = d[i] - d[j]
    vv = (dv * dv).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(vv > 0, -(d0 * dv).sum(axis=1) / np.where(vv > 0, vv, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    dist = np.sqrt(((d0 + s[:, None] * dv) ** 2).sum(axis=1))
    keep = dist < radius
    return pairs[keep], dist[keep], s[keep]


def segment_clearance(
    a: np.ndarray,
    b: np.ndarray,
    obstacles: ObstacleArrays,
    step: float = 0.5,
    need: float | None = None,
    floor: float | None = None,
):
    """A lower bound of the smallest clearance along every segment a_i -> b_i, (n,) [m], and
    the obstacle of it (-1 without obstacles). Clearance is 1-Lipschitz: probes ``step`` apart,
    minus step / 2.

    ``floor`` (for a test ``clearance < floor`` only): a segment whose distance to every solid's
    bounding cylinder is at least ``floor`` is not probed (that distance is its value and the
    nearest such cylinder its obstacle), and every other one is probed at its own spacing (at
    most ``step``, :func:`segment_clearance_near`).

    With ``need`` [m], a segment whose bound is below ``need`` while every probe of it clears
    ``need`` (undecided by the probes) is probed again ``FINE`` times denser where it is
    undecided (:func:`_probed_again`) and keeps the larger of its two bounds."""
    n = a.shape[0]
    if obstacles.m == 0 or n == 0:
        return np.full(n, np.inf), np.full(n, -1)
    if floor is not None:
        out, which, h = segment_clearance_near(a, b, obstacles, float(floor), step)
        length = np.sqrt(((b - a) ** 2).sum(axis=1))
        k = max(2, math.ceil(float(length.max()) / step) + 1)
        return _undecided_again(a, b, obstacles, out, h, k, need), which
    length = np.sqrt(((b - a) ** 2).sum(axis=1))
    k = max(2, math.ceil(float(length.max()) / step) + 1)
    h = length / (k - 1)  # the probe spacing of each drone
    best = np.full(n, np.inf)
    which = np.full(n, -1)
    per = max(1, 2_000_000 // max(1, n * obstacles.m))
    ss = np.linspace(0.0, 1.0, k)
    for c0 in range(0, k, per):
        s = ss[c0 : c0 + per]
        p = (a[None] + s[:, None, None] * (b - a)[None]).reshape(-1, 3)
        c = clearance(p, obstacles).reshape(s.size, n, obstacles.m)
        cm, arg = _min_over_obstacles(c)
        f = cm.argmin(axis=0)
        v = cm[f, np.arange(n)]
        better = v < best
        best[better] = v[better]
        which[better] = arg[f, np.arange(n)][better]
    return _undecided_again(a, b, obstacles, best - 0.5 * h, h, k, need), which


def _undecided_again(a, b, obstacles: ObstacleArrays, out: np.ndarray, h: np.ndarray, k: int,
                     need: float | None) -> np.ndarray:  # fmt: skip
    """``out`` (n,), the segments' bounds from probes ``h`` (n,) apart (0: not probed), with
    the ones below ``need`` whose every probe clears it probed again (:func:`_probed_again`,
    ``k`` probes each) where that gives more."""
    if need is None:
        return out
    redo = np.nonzero((out < need) & (out + 0.5 * h >= need) & (h > 0))[0]
    if redo.size:
        out[redo] = np.maximum(out[redo], _probed_again(a[redo], b[redo], obstacles, k, need))
    return out


def _probed_again(a: np.ndarray, b: np.ndarray, obstacles: ObstacleArrays, k: int, need: float):
    """(r,) lower bounds of the segments a_i -> b_i: their ``k`` probes again (c_j, spacing
    h_i), each interval's bound (c_j + c_j+1 - h_i) / 2 (1-Lipschitz from both ends), and the
    intervals whose bound is below ``need`` probed ``FINE`` times denser (their own bound, from
    :func:`segment_clearance` on the interval); the least over the intervals."""
    r = a.shape[0]
    ss = np.linspace(0.0, 1.0, k)
    c = np.empty((k, r))
    per = max(1, 2_000_000 // max(1, r * obstacles.m))
    for c0 in range(0, k, per):
        s = ss[c0 : c0 + per]
        p = (a[None] + s[:, None, None] * (b - a)[None]).reshape(-1, 3)
        c[c0 : c0 + s.size] = clearance(p, obstacles).reshape(s.size, r, obstacles.m).min(axis=2)
    h = np.sqrt(((b - a) ** 2).sum(axis=1)) / (k - 1)
    lo = 0.5 * (c[:-1] + c[1:] - h[None])  # (k - 1, r)
    j, i = np.nonzero(lo < need)
    if j.size:
        u = b[i] - a[i]
        fine, _ = segment_clearance(a[i] + ss[j, None] * u, a[i] + ss[j + 1, None] * u,
                                    obstacles, float(h[i].max()) / FINE)  # fmt: skip
        lo[j, i] = np.maximum(lo[j, i], fine)
    return lo.min(axis=0)


def cylinder_gap(a: np.ndarray, b: np.ndarray, obstacles: ObstacleArrays) -> np.ndarray:
    """(n, m) lower bound [m] of the distance from each segment a_i -> b_i to each solid: the
    distance to its bounding vertical cylinder (x, y, r) from the ground to its height h (which
    holds the solid). Any point P of the segment and Q of the cylinder are at least the
    horizontal gap (the segment's ground track to the circle's centre, less r) and the vertical
    gap (the segment's lowest z above h) apart at once, so at least their hypotenuse apart
    (0 where the segment meets the cylinder: no bound there, the solid may be entered)."""
    c = np.stack([obstacles.x, obstacles.y], axis=1)  # (m, 2)
    p0, d = a[:, None, :2], (b - a)[:, None, :2]
    dd = (d * d).sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(dd > 0, ((c[None] - p0) * d).sum(axis=2) / np.where(dd > 0, dd, 1.0), 0.0)
    q = p0 + np.clip(u, 0.0, 1.0)[..., None] * d
    dxy = np.maximum(np.sqrt(((q - c[None]) ** 2).sum(axis=2)) - obstacles.r[None], 0.0)
    dz = np.maximum(np.minimum(a[:, 2], b[:, 2])[:, None] - obstacles.h[None], 0.0)
    return np.hypot(dxy, dz)


PROBES_PER_CALL = 2_000_000  # probe points of one clearance call at most


def segment_clearance_near(a: np.ndarray, b: np.ndarray, obstacles: ObstacleArrays,
                           floor: float, step: float = 0.5):  # fmt: skip
    """:func:`segment_clearance` with its ``floor``: (n,) lower bounds [m], obstacles and probe
    spacings [m] (0 where not probed). A segment with :func:`cylinder_gap` >= ``floor`` to every
    solid keeps that gap; the others are probed, each at k_i = ceil(L_i / step) + 1 evenly
    spaced points (spacing h_i <= step), their least clearance less h_i / 2 (1-Lipschitz)."""
    gap = cylinder_gap(a, b, obstacles)
    which = gap.argmin(axis=1)
    best = gap[np.arange(a.shape[0]), which]
    spacing = np.zeros(a.shape[0])
    near = np.nonzero((best < floor) | (best <= 0.0))[0]  # a gap of 0 bounds nothing
    if near.size == 0:
        return best, which, spacing
    length = np.sqrt(((b[near] - a[near]) ** 2).sum(axis=1))
    k = np.maximum(2, np.ceil(length / step).astype(np.int64) + 1)
    h = length / (k - 1)
    ends = np.cumsum(k)
    start = 0
    while start < near.size:  # groups of segments of at most PROBES_PER_CALL probes
        base = ends[start - 1] if start else 0
        stop = max(start + 1, int(np.searchsorted(ends, base + PROBES_PER_CALL, "right")))
        g = np.arange(start, stop)
        kk = k[g]
        seg = np.repeat(g, kk)
        first = np.cumsum(kk) - kk
        s = (np.arange(seg.size) - np.repeat(first, kk)) / np.repeat(kk - 1, kk)
        i = near[seg]
        p = a[i] + s[:, None] * (b[i] - a[i])
        c = clearance(p, obstacles)
        arg = c.argmin(axis=1)
        v = c[np.arange(c.shape[0]), arg]
        low = np.minimum.reduceat(v, first)
        # the obstacle of each segment's least probe
        o = np.lexsort((v, seg))
        pick = o[np.searchsorted(seg[o], g)]
        best[near[g]] = low - 0.5 * h[g]
        which[near[g]] = arg[pick]
        spacing[near[g]] = h[g]
        start = stop
    return best, which, spacing


def _min_over_obstacles(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``c.min(axis=2)`` and ``c.argmin(axis=2)`` (the first smallest) of (s, n, m) clearances,
    one comparison per obstacle (a few) rather than numpy's reductions over a short last axis."""
    cm = c[:, :, 0].copy()
    arg = np.zeros(cm.shape, dtype=np.intp)
    for j in range(1, c.shape[2]):
        cj = c[:, :, j]
        better = cj < cm
        cm[better] = cj[better]
        arg[better] = j
    return cm, arg


def straight_verdict(a, b, obstacles: ObstacleArrays, min_distance: float, min_clearance: float,
                     vertical_scale: float = 1.0, fine: bool = False):  # fmt: skip
    """Whether straight synchronised lines a -> b are safe, and why not (a dict). With
    ``vertical_scale`` < 1 the pairs are judged as the downwash ellipsoid (the lines squashed,
    :mod:`skyform.core.downwash`: still straight lines with one common progress, so exact).
    ``fine``: the segments the probes leave undecided are probed again (:func:`segment_clearance`
    with ``need``)."""
    sa, sb = squash(a, vertical_scale), squash(b, vertical_scale)
    pairs, dist, _ = closest_approach(sa, sb, min_distance + MARGIN)
    need = min_clearance + MARGIN if fine else None
    cl, which = segment_clearance(a, b, obstacles, need=need)
    out: dict[str, Any] = {
        "min_pair_distance_m": float(dist.min()) if dist.size else None,
        "pairs_too_close": int(pairs.shape[0]),
        "min_clearance_m": float(cl.min()) if np.isfinite(cl).any() else None,
        "drones_too_close_to_obstacles": int((cl < min_clearance + MARGIN).sum()),
    }
    out["safe"] = out["pairs_too_close"] == 0 and out["drones_too_close_to_obstacles"] == 0
    if pairs.shape[0]:
        k = int(np.argmin(dist))
        out["closest_pair"] = [int(pairs[k, 0]), int(pairs[k, 1])]
    bad = np.nonzero(cl < min_clearance + MARGIN)[0]
    if bad.size:
        out["obstacle"] = int(which[bad[np.argmin(cl[bad])]])
    return out


def transition_rho(points: np.ndarray, rho_rep: float) -> float:
    """The planner's rho_rep for a transition: at most 0.95 x the closest two goals (ours: the
    scenario check needs goals rho_rep apart, and show formations may be denser than 3 m)."""
    from skyform.scenario.model import closest_pair

    d, _, _ = closest_pair(points)
    return float(min(rho_rep, 0.95 * d)) if math.isfinite(d) else rho_rep


def _scenario(spec, data: dict, rho: float, extra: tuple = (), margin: float = 0.0):
    """The planner's scenario of a transition: the show's standing solids only (the moving ones
    are met on the show's clock when it is timed, :func:`skyform.show.timed.time_show`), and
    ``extra`` obstacle dicts; ``margin`` [m] is added to ``limits.min_clearance``."""
    from skyform.scenario.model import Scenario
    from skyform.show.model import is_moving

    prm = spec.params.model_copy(update={"rho_rep": rho})
    lim = spec.limits.model_dump()
    lim["min_clearance"] += margin
    return Scenario.model_validate(
        {
            **data,
            "name": spec.name,
            "method": spec.method.value,
            "params": prm.model_dump(),
            "obstacles": [o.model_dump() for o in spec.obstacles if not is_moving(o)] + list(extra),
            "stop": spec.stop.model_dump(),
            "limits": lim,
        }
    )


def planned(spec, a: np.ndarray, b: np.ndarray, progress=None, extra: tuple = (),
            margin: float = 0.0):  # fmt: skip
    """The paper's planner (the show's method) for independent drones a -> b: (frames, result);
    ``extra`` standing obstacles (dicts of the file's form) and a ``margin`` [m] on the
    clearance (:func:`_scenario`). Raises ScenarioError when a or b do not fit them."""
    from skyform.apf.planner import plan

    rho = transition_rho(b, spec.params.rho_rep)
    drones = [{"start": a[i].tolist(), "goal": b[i].tolist()} for i in range(a.shape[0])]
    scn = _scenario(spec, {"drones": drones}, rho, extra, margin)
    res = plan(scn, progress=progress)
    return res.trajectory, res


def formation_flight(spec, pos: np.ndarray, target: np.ndarray, progress=None,
                     extra: tuple = (), margin: float = 0.0):  # fmt: skip
    """A ``fly_to``: the drones ``pos`` (k, 3) fly as one leader-follower formation (the paper's
    case) so that their centroid ends at ``target``. The formation leader is the drone nearest the
    centroid; each follower's slot (l, alpha, beta) is its offset from the formation leader now
    (:func:`skyform.core.formation.slots_of`); ``extra`` and ``margin`` as in :func:`planned`.
    Returns (frames (F, k, 3) in the order of ``pos``, result, leader index)."""
    from skyform.apf.planner import plan

    centroid = pos.mean(axis=0)
    lead = int(np.argmin(((pos - centroid) ** 2).sum(axis=1)))
    others = np.array([i for i in range(pos.shape[0]) if i != lead], dtype=np.intp)
    shift = np.asarray(target, dtype=np.float64) - centroid
    slots = slots_of(pos[lead][None, :], pos[others])
    followers = [
        {
            "l": float(slots[k, 0]),
            "alpha_deg": float(slots[k, 1]),
            "beta_deg": float(slots[k, 2]),
            "start": pos[others[k]].tolist(),
        }
        for k in range(others.size)
    ]
    rho = transition_rho(pos, spec.params.rho_rep)
    data = {
        "leader": {"start": pos[lead].tolist(), "goal": (pos[lead] + shift).tolist()},
        "followers": followers,
    }
    res = plan(_scenario(spec, data, rho, extra, margin), progress=progress)
    order = np.concatenate([[lead], others])  # the planner's drone k is pos[order[k]]
    frames = np.empty_like(res.trajectory)
    frames[:, order] = res.trajectory
    return frames, res, lead, order
