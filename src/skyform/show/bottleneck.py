"""A bottleneck pass on top of the sum-of-squares assignment: shorten the longest move.

The CAPT assignment (:func:`skyform.show.assign.assign`) minimises the sum of squared
distances; its longest move, in time, sets the transition's duration when the moves are flown
straight. :func:`bottleneck_assign` finds (by bisection over the move times) the smallest time
``theta`` for which every point can still be given its own drone using only moves of at most
``theta`` (a maximum bipartite matching on the sparse graph of those moves covers every point),
then minimises the sum of squared distances among those moves only (a sparse min-weight full
matching). Candidate moves come from a k-d tree at the distance reachable in ``theta``; the
graph is never n x k when ``theta`` is small, and the pass is skipped when it would be too
large.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching, min_weight_full_bipartite_matching
from scipy.spatial import KDTree

from skyform.show.assign import assign
from skyform.show.straight import lower_bound as straight_lower_bound
from skyform.show.straight import rest_to_rest_time

MAX_EDGES = 8_000_000
REL_TOL = 0.01  # bisection stops within 1 % of the longest move
GAIN = 0.97  # the pass is worth it only if it can shorten the longest move below this share
MAX_MATCH_EDGES = 1_500_000  # the min-weight matching is skipped above this many moves


def reach(theta: float, v: float, acc: float) -> float:
    """Largest straight distance [m] rest to rest in ``theta`` [s] at speed ``v``, acceleration
    ``acc``."""
    if theta >= 2 * v / acc:
        return v * (theta - v / acc)
    return acc * theta * theta / 4.0


def _edges(starts, goals, theta, limits):
    vxy, vz, acc = limits.max_speed_xy, limits.max_speed_z, limits.max_acceleration
    r = reach(theta, float(np.hypot(vxy, vz)), acc) + 1e-9
    tree = KDTree(starts)
    hits = tree.query_ball_point(goals, r, return_sorted=False)
    cnt = np.fromiter((len(h) for h in hits), np.int64, len(hits))
    if cnt.sum() > MAX_EDGES:
        return None
    col = (
        np.concatenate([np.asarray(h, np.intp) for h in hits])
        if cnt.sum()
        else np.empty(0, np.intp)
    )
    row = np.repeat(np.arange(goals.shape[0]), cnt)
    t = rest_to_rest_time(goals[row] - starts[col], vxy, vz, acc)
    keep = t <= theta
    return row[keep], col[keep], t[keep]


def _covers(row, col, t, theta, k, n) -> bool:
    m = t <= theta
    g = csr_matrix((np.ones(int(m.sum()), np.int8), (row[m], col[m])), shape=(k, n))
    match = maximum_bipartite_matching(g, perm_type="column")
    return bool((match >= 0).all())


def bottleneck_assign(starts, goals, limits, x0, info: dict | None = None) -> np.ndarray | None:
    """For each drone its point (or -1): the least sum of squared distances among assignments
    whose longest move (rest-to-rest time) is the smallest possible, to within 1 %.

    Parameters
    ----------
    starts : (n, 3) [m]; goals : (k, 3) [m], k <= n.
    limits : Limits (speeds, acceleration).
    x0 : (n,) the sum-of-squares assignment (its longest move bounds the search).
    info : filled with ``longest_s`` before and after, ``seconds``, ``skipped``.

    Returns
    -------
    (n,) int, or None when it does not shorten the longest move or the graph is too large.
    """
    t0 = time.perf_counter()
    info = info if info is not None else {}
    vxy, vz, acc = limits.max_speed_xy, limits.max_speed_z, limits.max_acceleration
    n, k = starts.shape[0], goals.shape[0]
    act = np.nonzero(x0 >= 0)[0]
    hi = float(rest_to_rest_time(goals[x0[act]] - starts[act], vxy, vz, acc).max(initial=0.0))
    info["longest_s_sum_sq"] = round(hi, 4)
    e = _edges(starts, goals, hi, limits)
    if e is None:
        info.update(skipped="too many candidate moves", seconds=round(time.perf_counter() - t0, 3))
        return None
    row, col, t = e
    # every point's fastest drone: no assignment is faster than the slowest of those
    best = np.full(k, np.inf)
    np.minimum.at(best, row, t)
    lo = float(best.max())
    if hi - lo <= REL_TOL * hi or lo >= GAIN * hi:  # nothing (worth it) to gain
        info.update(longest_s=round(hi, 4), seconds=round(time.perf_counter() - t0, 3))
        return None
    if _covers(row, col, t, lo, k, n):
        hi = lo
    while hi - lo > REL_TOL * hi:
        mid = 0.5 * (lo + hi)
        if _covers(row, col, t, mid, k, n):
            hi = mid
        else:
            lo = mid
    m = t <= hi
    big = int(m.sum()) > MAX_MATCH_EDGES
    if hi >= GAIN * info["longest_s_sum_sq"] or big:
        why = "too many moves" if big else "no gain"
        info.update(longest_s=round(hi, 4), seconds=round(time.perf_counter() - t0, 3), skipped=why)
        return None
    r, c = row[m], col[m]
    d2 = ((goals[r] - starts[c]) ** 2).sum(axis=1) + 1e-6  # explicit zeros would be no edge
    g = csr_matrix((d2, (r, c)), shape=(k, n))
    try:
        rr, cc = min_weight_full_bipartite_matching(g)
    except ValueError:  # pragma: no cover - the matching exists at hi
        return None
    x = np.full(n, -1, np.intp)
    x[cc] = rr
    info.update(longest_s=round(hi, 4), seconds=round(time.perf_counter() - t0, 3))
    return x


def assignment_floor(starts, goals, limits, rel_tol: float = 1e-3) -> float | None:
    """The smallest ``theta`` [s] for which some one-to-one assignment of the drones ``starts``
    (n, 3) to the points ``goals`` (k, 3), k <= n, has every move's rest-to-rest time at most
    ``theta``: no transition to the points is shorter (each point needs its own drone, each
    drone at least its straight rest-to-rest time), and it is at least
    :func:`skyform.show.straight.lower_bound`. Returned is the bisection's feasible end, at
    most ``rel_tol`` above the least theta (exactly the bound when that is feasible). None when
    the candidate moves are too many."""
    bound = float(straight_lower_bound(starts, goals, limits))
    vxy, vz, acc = limits.max_speed_xy, limits.max_speed_z, limits.max_acceleration
    x0 = assign(starts, goals)
    act = np.nonzero(x0 >= 0)[0]
    hi = float(rest_to_rest_time(goals[x0[act]] - starts[act], vxy, vz, acc).max(initial=0.0))
    e = _edges(starts, goals, hi, limits)
    if e is None:
        return None
    row, col, t = e
    k, n = goals.shape[0], starts.shape[0]
    lo = bound
    if _covers(row, col, t, lo, k, n):
        return lo
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        if _covers(row, col, t, mid, k, n):
            hi = mid
        else:
            lo = mid
    return hi
