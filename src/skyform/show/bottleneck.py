"""A bottleneck pass on top of the sum-of-squares assignment: shorten the longest move.

The CAPT assignment (:func:`skyform.show.assign.assign`) minimises the sum of squared
distances; its longest move, in time, sets the transition's duration when the moves are flown
straight. :func:`bottleneck_assign` finds the smallest time ``theta`` (to 1 %) for which every
point can still be given its own drone using only moves of at most ``theta`` (a maximum
bipartite matching on the sparse graph of those moves covers every point), then minimises the
sum of squared distances among those moves only (a sparse min-weight full matching).

Speed (docs/method.md, "Assignment: the bottleneck pass"): ``theta`` is searched upwards from
the lower bound (every point's fastest drone), growing geometrically, then by bisection between
the last theta that fails and the first that covers, so the candidate moves are only those of
the covering theta, never those of the squares' longest move; candidates come from a compiled
cell grid at the distance reachable in ``theta`` (counted before they are stored: the pass is
skipped above ``MAX_EDGES``); every matching is a compiled Hopcroft-Karp started from the
squares' assignment restricted to the moves of at most ``theta`` (usually all but a few points
are matched before the first search).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import min_weight_full_bipartite_matching

from skyform.core.jit import njit
from skyform.geometry.neighbours import cross_pairs
from skyform.show.assign import assign
from skyform.show.straight import lower_bound, rest_to_rest_time

MAX_EDGES = 8_000_000
REL_TOL = 0.01  # the search stops within 1 % of the longest move
GAIN = 0.97  # the pass is worth it only if it can shorten the longest move below this share
MAX_MATCH_EDGES = 1_500_000  # the min-weight matching is skipped above this many moves
GROW = 0.04  # the upward search's first step (share of the bound), doubled every step


def reach(theta: float, v: float, acc: float) -> float:
    """Largest straight distance [m] rest to rest in ``theta`` [s] at speed ``v``, acceleration
    ``acc``."""
    if theta >= 2 * v / acc:
        return v * (theta - v / acc)
    return acc * theta * theta / 4.0


def candidate_moves(starts, goals, theta: float, limits, cap: int = MAX_EDGES):
    """The moves (goal row, drone col, time t) with rest-to-rest time t <= ``theta`` [s], rows
    sorted by goal and within a goal by time; None when more than ``cap`` drones lie within the
    distance reachable in ``theta`` of the goals (counted before anything is stored)."""
    vxy, vz, acc = limits.max_speed_xy, limits.max_speed_z, limits.max_acceleration
    r = reach(theta, float(np.hypot(vxy, vz)), acc) + 1e-9
    found = cross_pairs(starts, goals, r, cap)
    if found is None:
        return None
    row, col = found
    t = rest_to_rest_time(goals[row] - starts[col], vxy, vz, acc)
    keep = t <= theta
    row, col, t = row[keep], col[keep], t[keep]
    o = np.lexsort((t, row))
    return row[o], col[o], t[o]


@njit
def _hopcroft_karp(ptr, col, t, theta, mr, mc):
    """Maximum matching of rows (goals) to columns (drones) over the edges ``ptr``/``col`` whose
    time ``t`` (sorted within each row) is at most ``theta``, grown in place from the matching
    ``mr`` (row -> column or -1) / ``mc`` (column -> row or -1); returns the matched rows."""
    k = mr.shape[0]
    inf = 1 << 60
    dist = np.empty(k, np.int64)
    queue = np.empty(k, np.int64)
    nxt = np.empty(k, np.int64)
    stack = np.empty(k, np.int64)
    via = np.empty(k, np.int64)
    while True:
        qt = 0
        for r in range(k):
            if mr[r] < 0:
                dist[r] = 0
                queue[qt] = r
                qt += 1
            else:
                dist[r] = inf
        if qt == 0:
            break
        found = False
        qh = 0
        while qh < qt:
            r = queue[qh]
            qh += 1
            for e in range(ptr[r], ptr[r + 1]):
                if t[e] > theta:
                    break
                r2 = mc[col[e]]
                if r2 < 0:
                    found = True
                elif dist[r2] == inf:
                    dist[r2] = dist[r] + 1
                    queue[qt] = r2
                    qt += 1
        if not found:
            break
        for r in range(k):
            nxt[r] = ptr[r]
        for r0 in range(k):
            if mr[r0] >= 0:
                continue
            d = 0
            stack[0] = r0
            while d >= 0:
                r = stack[d]
                e = nxt[r]
                if e >= ptr[r + 1] or t[e] > theta:
                    dist[r] = inf  # exhausted: no augmenting path through r in this phase
                    d -= 1
                    continue
                nxt[r] = e + 1
                c = col[e]
                r2 = mc[c]
                if r2 < 0:  # a free drone: augment along the stack
                    mr[r] = c
                    mc[c] = r
                    for lv in range(d - 1, -1, -1):
                        cc = via[lv]
                        mr[stack[lv]] = cc
                        mc[cc] = stack[lv]
                    break
                if dist[r2] == dist[r] + 1:
                    via[d] = c
                    d += 1
                    stack[d] = r2
    cnt = 0
    for r in range(k):
        if mr[r] >= 0:
            cnt += 1
    return cnt


def max_matching(row, col, t, theta: float, k: int, n: int, start=None) -> np.ndarray:
    """Maximum matching (k,) goal -> drone (or -1) over the moves of time at most ``theta``
    (``row``/``col``/``t`` as :func:`candidate_moves` gives them), grown from ``start`` (k,), a
    matching over those moves, if given."""
    ptr = np.zeros(k + 1, np.int64)
    np.cumsum(np.bincount(row, minlength=k), out=ptr[1:])
    mr = np.full(k, -1, np.int64) if start is None else np.asarray(start, np.int64).copy()
    mc = np.full(n, -1, np.int64)
    ok = mr >= 0
    mc[mr[ok]] = np.nonzero(ok)[0]
    _hopcroft_karp(ptr, np.asarray(col, np.int64), np.asarray(t, np.float64), float(theta),
                   mr, mc)  # fmt: skip
    return mr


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
    t_sq = np.full(k, np.inf)  # each point's move in the squares' assignment
    t_sq[x0[act]] = rest_to_rest_time(goals[x0[act]] - starts[act], vxy, vz, acc)
    by_point = np.full(k, -1, np.int64)
    by_point[x0[act]] = act
    hi = float(t_sq.max(initial=0.0))
    info["longest_s_sum_sq"] = round(hi, 4)
    # every point's fastest drone: no assignment is faster than the slowest of those
    lo = lower_bound(starts, goals, limits)
    if k == 0 or hi - lo <= REL_TOL * hi or lo >= GAIN * hi:  # nothing (worth it) to gain
        info.update(longest_s=round(hi, 4), seconds=round(time.perf_counter() - t0, 3))
        return None
    moves = None
    last = -1.0  # the theta the moves were found for

    def covers(theta: float) -> bool:
        nonlocal moves, last
        if theta > last:  # the moves of a larger theta (a superset) are found once
            moves = candidate_moves(starts, goals, theta, limits)
            last = theta
            if moves is None:
                raise _TooMany
        assert moves is not None
        start = np.where(t_sq <= theta, by_point, -1)
        row, col, t = moves
        if bool((max_matching(row, col, t, theta, k, n, start) >= 0).all()):
            return True
        if int((moves[2] <= theta).sum()) > MAX_MATCH_EDGES:  # the answer has more moves still
            raise _TooManyMoves
        return False

    try:
        # upwards from the bound: steps of 4 %, 8 %, 16 %, ... of it, then bisection
        fail, step = lo, GROW * lo
        ok_at = lo if covers(lo) else None
        while ok_at is None and fail < GAIN * hi:  # above it: too little left to gain
            theta = min(fail + step, GAIN * hi)
            if covers(theta):
                ok_at = theta
            else:
                fail, step = theta, 2 * step
        if ok_at is not None:
            ok_at = least_covering(covers, fail, ok_at, REL_TOL)
    except _TooMany:
        info.update(skipped="too many candidate moves", seconds=round(time.perf_counter() - t0, 3))
        return None
    except _TooManyMoves:  # known as soon as a theta that fails has too many
        info.update(seconds=round(time.perf_counter() - t0, 3), skipped="too many moves")
        return None
    if ok_at is None:
        info.update(longest_s=round(hi, 4), seconds=round(time.perf_counter() - t0, 3),
                    skipped="no gain")  # fmt: skip
        return None
    hi = ok_at
    assert moves is not None
    row, col, t = moves
    m = t <= hi
    if int(m.sum()) > MAX_MATCH_EDGES:
        info.update(longest_s=round(hi, 4), seconds=round(time.perf_counter() - t0, 3),
                    skipped="too many moves")  # fmt: skip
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
    bound = float(lower_bound(starts, goals, limits))
    vxy, vz, acc = limits.max_speed_xy, limits.max_speed_z, limits.max_acceleration
    x0 = assign(starts, goals)
    act = np.nonzero(x0 >= 0)[0]
    hi = float(rest_to_rest_time(goals[x0[act]] - starts[act], vxy, vz, acc).max(initial=0.0))
    moves = candidate_moves(starts, goals, hi, limits)
    if moves is None:
        return None
    row, col, t = moves
    k, n = goals.shape[0], starts.shape[0]

    def covers(theta: float) -> bool:
        return bool((max_matching(row, col, t, theta, k, n) >= 0).all())

    if covers(bound):
        return bound
    return least_covering(covers, bound, hi, rel_tol)


def least_covering(covers, fail: float, ok: float, rel_tol: float) -> float:
    """Bisection between ``fail`` (``covers`` is false there) and ``ok`` (true) until they are
    within ``rel_tol`` of ``ok``: the covering end [s]."""
    while ok - fail > rel_tol * ok:
        mid = 0.5 * (fail + ok)
        if covers(mid):
            ok = mid
        else:
            fail = mid
    return ok


class _TooMany(Exception):
    """More candidate moves than :data:`MAX_EDGES`."""


class _TooManyMoves(Exception):
    """More moves of at most the optimal theta than :data:`MAX_MATCH_EDGES`."""
