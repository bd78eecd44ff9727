"""Takeoff and landing by synchronised straight lines (CAPT; docs/method.md, "Takeoff and
landing").

Every drone flies the straight line from its start ``s`` to its goal ``g``, all with one common
progress ``lam(t)`` in [0, 1]. For a pair with ``u = s_i - s_j`` and ``w = g_i - g_j`` the
relative position is ``(1 - lam) u + lam w``; if ``u . w >= 0`` (the pair's assignment is
swap-stable: swapping their goals would not lower the sum of squared leg lengths) its squared
length is at least ``(1 - lam)^2 |u|^2 + lam^2 |w|^2 >= min(|u|, |w|)^2 / 2``. With all starts
and all goals at least ``sqrt(2) thr`` apart, every pair then keeps ``thr`` in continuous time.

The assignment starts from a sweep (goals sorted into the grid's columns by x, within a column
by y) and is then repaired: every pair whose straight motions come closer than ``thr`` (exact
closest approach; candidates from k-d trees over slices of lam, never n x n) has ``u . w < 0``,
and swapping its goals lowers the sum of squares by ``-2 u . w > 0``, so the repair ends.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import KDTree

from skyform.core.downwash import squash

SQRT2 = math.sqrt(2.0)


def pair_conflicts(a: np.ndarray, b: np.ndarray, thr: float) -> np.ndarray:
    """(p, 2) pairs i < j whose straight motions a -> b with one common progress come closer
    than ``thr`` (exact; :func:`skyform.geometry.legs.common_leg_conflicts`)."""
    from skyform.geometry.legs import common_leg_conflicts

    return common_leg_conflicts(a, b, thr)


def grid_nodes(n: int, spacing: float, centre, aspect: float = 1.0) -> tuple[np.ndarray, int]:
    """(n, 2) the first ``n`` nodes, column by column (x outer, y inner), of a square-meshed
    grid of ``spacing`` with about ``aspect`` times as many rows (along y) as columns, centred
    on ``centre``; and the number of rows."""
    cols = max(1, math.ceil(math.sqrt(n / max(aspect, 1e-9))))
    rows = max(1, math.ceil(n / cols))
    cols = math.ceil(n / rows)
    k = np.arange(n)
    xy = np.stack([k // rows, k % rows], axis=1).astype(np.float64)
    xy -= np.array([(cols - 1) / 2.0, (rows - 1) / 2.0])
    return xy * spacing + np.asarray(centre, dtype=np.float64)[None, :2], rows


def sweep_assignment(points: np.ndarray, rows: int) -> np.ndarray:
    """(n,) grid node (of :func:`grid_nodes`, ``rows`` per column) of every point: the points
    sorted by x fill the columns in order, each column sorted by y."""
    n = points.shape[0]
    by_x = np.lexsort((points[:, 1], points[:, 0]))
    col = np.empty(n, dtype=np.intp)
    col[by_x] = np.arange(n) // rows
    order = np.lexsort((points[:, 1], col))  # by column, then by y
    node = np.empty(n, dtype=np.intp)
    node[order] = np.arange(n)
    return node


def conflicts_involving(a: np.ndarray, b: np.ndarray, thr: float, sub: np.ndarray) -> np.ndarray:
    """(p, 2) pairs i < j, one of them in ``sub``, whose straight motions a -> b with one common
    progress come closer than ``thr`` (exact). Candidates as in :func:`pair_conflicts`: at K + 1
    evenly spaced progress values, the points of ``sub`` against a k-d tree of all, radius
    ``thr + D / K``."""
    from skyform.geometry.legs import progress_slices

    n = a.shape[0]
    sub = np.unique(np.asarray(sub, dtype=np.intp))
    if n < 2 or sub.size == 0:
        return np.empty((0, 2), dtype=np.intp)
    d, longest, sigmas = progress_slices(a, b, thr)
    k = sigmas.size - 1
    found = []
    for sg in sigmas:
        p = a + sg * d
        rec = KDTree(p[sub]).sparse_distance_matrix(
            KDTree(p), thr + longest / k, output_type="ndarray"
        )
        i, j = sub[rec["i"]], rec["j"].astype(np.intp)
        keep = i != j
        i, j = np.minimum(i[keep], j[keep]), np.maximum(i[keep], j[keep])
        if i.size:
            hit = closest_approach_pairs(a, b, i, j) < thr
            if hit.any():
                found.append(i[hit].astype(np.int64) * n + j[hit])
    if not found:
        return np.empty((0, 2), dtype=np.intp)
    key = np.unique(np.concatenate(found))
    return np.stack([key // n, key % n], axis=1).astype(np.intp)


def closest_approach_pairs(a, b, i, j) -> np.ndarray:
    """(p,) exact closest approach of the pairs (i, j) moving a -> b with one common progress."""
    from skyform.core.curve import closest_approach

    return closest_approach(a[i] - a[j], b[i] - b[j])


def repair(
    starts: np.ndarray, goals: np.ndarray, node: np.ndarray, thr: float, max_rounds: int = 500
) -> tuple[np.ndarray, dict]:
    """Swap the nodes of every pair whose straight motions ``starts[node[i]] -> goals[i]`` (one
    common progress) come closer than ``thr``, until none does. ``starts`` (m, 3) nodes, ``goals``
    (n, 3), ``node`` (n,) distinct indices into ``starts``.

    The first round searches every pair; a later one only the pairs with a drone swapped in the
    round before (a pair of drones unchanged since it was last searched keeps its legs: if it
    conflicted then it was swapped, or found swap-stable, which stops the repair). A last search
    of every pair confirms the end.

    Returns the repaired ``node`` and ``{"swaps", "rounds", "ok", "why"}``; ``ok`` is False if a
    conflicting pair is swap-stable (starts or goals closer than ``sqrt(2) thr``) or the rounds
    ran out (never, in theory: every swap lowers the sum of squares)."""
    node = np.asarray(node, dtype=np.intp).copy()
    n = node.shape[0]
    swaps = 0
    pairs = pair_conflicts(starts[node], goals, thr)
    for rounds in range(max_rounds):
        if pairs.shape[0] == 0:
            rest = pair_conflicts(starts[node], goals, thr)
            if rest.shape[0] == 0:
                return node, {"swaps": swaps, "rounds": rounds, "ok": True, "why": ""}
            return node, {"swaps": swaps, "rounds": rounds, "ok": False,
                          "why": f"{rest.shape[0]} pairs left by the repair"}  # fmt: skip
        changed = np.zeros(n, dtype=bool)
        for i, j in pairs.tolist():
            u = starts[node[i]] - starts[node[j]]
            w = goals[i] - goals[j]
            if float(u @ w) < 0.0:
                node[i], node[j] = node[j], node[i]
                changed[i] = changed[j] = True
                swaps += 1
            elif not (changed[i] or changed[j]):
                return node, {
                    "swaps": swaps,
                    "rounds": rounds + 1,
                    "ok": False,
                    "why": f"a conflicting pair is swap-stable ({i}, {j})",
                }
        pairs = conflicts_involving(starts[node], goals, thr, np.nonzero(changed)[0])
    return node, {"swaps": swaps, "rounds": max_rounds, "ok": False, "why": "rounds ran out"}


def segment_clearance(a: np.ndarray, b: np.ndarray, obstacles) -> np.ndarray:
    """(n,) a lower bound of every straight segment a -> b's (n, 3) distance to every solid
    [m] (inf without solids). Every solid lies in its bounding vertical cylinder (x, y, r) from
    the ground to ``h``; the distance to that cylinder is at least the larger of (the segment's
    exact horizontal distance to the axis) - r and (the segment's lowest z) - h."""
    from skyform.geometry.obstacles import ObstacleArrays

    obs = ObstacleArrays.of(obstacles if obstacles is not None else [])
    n = a.shape[0]
    if obs.m == 0 or n == 0:
        return np.full(n, np.inf)
    c = np.stack([obs.x, obs.y], axis=1)  # (m, 2)
    out = np.empty(n)
    per = max(1, 1_000_000 // obs.m)  # drones per chunk: bounded temporaries
    for k0 in range(0, n, per):
        ak, bk = a[k0 : k0 + per], b[k0 : k0 + per]
        p = ak[:, None, :2]  # (k, 1, 2)
        d = (bk - ak)[:, None, :2]
        dd = np.einsum("nij,nij->ni", d, d)
        t = np.einsum("nij,nmj->nm", d, c[None] - p)
        t = np.clip(np.divide(t, dd, out=np.zeros_like(t), where=dd > 0), 0.0, 1.0)
        q = p + t[..., None] * d
        dxy = np.hypot(q[..., 0] - c[None, :, 0], q[..., 1] - c[None, :, 1]) - obs.r[None]
        dz = np.minimum(ak[:, 2], bk[:, 2])[:, None] - obs.h[None]
        out[k0 : k0 + per] = np.maximum(dxy, dz).min(axis=1)
    return out


def min_spacing(points: np.ndarray) -> float:
    """The smallest distance between two of the (n, k) points (inf below two)."""
    if points.shape[0] < 2:
        return math.inf
    return float(KDTree(points).query(points, k=2)[0][:, 1].min())


def plan_end(
    points: np.ndarray,
    obstacles,
    thr: float,
    need: float,
    spacing: float,
    ground_z: float,
    lift: float,
    max_altitude: float,
    tries: int = 40,
    candidates: tuple | None = None,
    vertical_scale: float = 1.0,
):
    """Ground spots for one end of the show (the takeoff from them, or the landing on them),
    with every straight leg between ``points`` (n, 3) and its lifted spot clear.

    Without ``candidates`` a grid of ``spacing`` (at least ``sqrt(2) thr``) is placed centred
    under the points' footprint and shifted away from the solids (and grown) until every leg
    (the vertical ``lift`` and the straight line to its point) keeps ``need`` from every solid;
    with ``candidates`` (a grid's (n, 2) nodes column by column and its rows, ``info["grid"]``
    of an earlier call) those nodes are used as they are (a landing back on the homes).
    With ``vertical_scale`` < 1 the pair tests and the repair are the downwash ellipsoid's (on
    the squashed points, :mod:`skyform.core.downwash`: the bound and the swap argument hold in
    any Euclidean space, the squashed one too).
    Returns ``(spots (n, 3) on the ground, info)`` or ``(None, why)``."""
    n = points.shape[0]
    sq_points = squash(points, vertical_scale)
    if min_spacing(sq_points) < SQRT2 * thr:
        return None, (
            f"positions {min_spacing(sq_points):.3f} m apart, under sqrt(2) x {thr:g} m "
            "(the straight-line bound needs that)"
        )
    if ground_z + lift > float(points[:, 2].min()):
        return None, f"a position is below the lifted height {ground_z + lift:g} m"
    from skyform.geometry.obstacles import ObstacleArrays

    obs = ObstacleArrays.of(obstacles if obstacles is not None else [])
    foot = points[:, :2].mean(axis=0)
    ext = points[:, :2].max(axis=0) - points[:, :2].min(axis=0)
    aspect = math.sqrt(max(ext[1], spacing) / max(ext[0], spacing))
    away = np.zeros(2)
    if obs.m:
        away = foot - np.array([obs.x.mean(), obs.y.mean()])
        nrm = float(np.hypot(*away))
        away = away / nrm if nrm > 0 else np.array([1.0, 0.0])
    grid_w = spacing * math.sqrt(n)
    step = max(0.1 * grid_w, spacing)
    last_why = ""
    for k in range(tries if candidates is None else 1):
        if candidates is None:
            sp = spacing * (1.0 + 0.05 * (k // 10))  # grow a little every ten shifts
            xy, rows = grid_nodes(n, sp, foot + k * step * away, aspect)
            node = sweep_assignment(points, rows)
        else:
            xy, rows = candidates
            if min_spacing(xy) < SQRT2 * thr:
                return None, f"spots {min_spacing(xy):.3f} m apart, under sqrt(2) x {thr:g} m"
            node = sweep_assignment(points, rows)
        lifted = np.concatenate([xy, np.full((n, 1), ground_z + lift)], axis=1)
        # a placement whose sweep legs already pass a solid is skipped before the repair (only
        # the choice of placements to try: the one returned is judged after its repair)
        pre = segment_clearance(lifted[node], points, obstacles)
        if float(pre.min()) < need:
            last_why = f"a leg passes {float(pre.min()):.2f} m from a solid"
            continue
        node, rep = repair(squash(lifted, vertical_scale), sq_points, node, thr)
        if not rep["ok"]:
            last_why = rep["why"]
            continue
        lo = lifted[node]
        gr = lo.copy()
        gr[:, 2] = ground_z
        clear = np.minimum(
            segment_clearance(lo, points, obstacles), segment_clearance(gr, lo, obstacles)
        )
        if float(clear.min()) >= need and float(points[:, 2].max()) <= max_altitude:
            info = {
                "by": "synchronised straight lines (CAPT)",
                "shift_m": round(k * step, 3) if candidates is None else 0.0,
                "spacing_m": round(float(min_spacing(xy)), 3),
                "swaps": rep["swaps"],
                "repair_rounds": rep["rounds"],
                "min_leg_clearance_m": round(float(clear.min()), 3),
            }
            info["grid"] = (xy, rows)
            return gr, info
        last_why = f"a leg passes {float(clear.min()):.2f} m from a solid"
    return None, f"no clear grid placement ({last_why})"
