"""Drone neighbours by a compiled cell grid (hashed), never an n x n matrix.

:func:`build_grid` bins the drones into cubic cells of side ``cell`` (keyed by a hash of the
integer cell coordinates into a table of a power-of-two size, so a show spread over kilometres
costs no more memory than a tight one). Every drone within ``cell`` of drone i lies in one of the
27 cells around i's cell: :func:`ball` visits them, skipping the drones of other cells that share
a bucket (hash collisions), so each drone is seen at most once.

The planner builds one grid per iteration with ``cell = rho_rep + 2 * (largest step)``: every pair
within rho_rep after any drone has moved during the iteration is still found from the cells
binned at its start.
"""

from __future__ import annotations

import math

import numpy as np

from skyform.core.jit import njit

_H1, _H2, _H3 = 73856093, 19349663, 83492791


def table_size(n: int) -> int:
    """Bucket count for n drones: a power of two >= 2 n."""
    return 1 << max(4, math.ceil(math.log2(max(2 * n, 2))))


@njit(inline=True)
def _key(cx, cy, cz, mask):
    return ((cx * _H1) ^ (cy * _H2) ^ (cz * _H3)) & mask


@njit(inline=True)
def sq_dist(x, y, z, P, k):
    """|P_k - (x, y, z)|^2 [m^2], in the one order every search uses (bitwise the same)."""
    dx = x - P[k, 0]
    dy = y - P[k, 1]
    dz = z - P[k, 2]
    return dx * dx + dy * dy + dz * dz


@njit(inline=True)
def cell_members(cx, cy, cz, cells, head, order, out, cnt):
    """The one scan of a cell: append to ``out`` from ``cnt`` on the drones binned in cell
    (cx, cy, cz) of the grid (``cells``, ``head``, ``order`` of :func:`build_grid`), in bucket
    order, skipping the drones of other cells that share its bucket; returns the new count."""
    mask = head.shape[0] - 2
    b = _key(cx, cy, cz, mask)
    for s in range(head[b], head[b + 1]):
        k = order[s]
        if cells[k, 0] == cx and cells[k, 1] == cy and cells[k, 2] == cz:
            out[cnt] = k
            cnt += 1
    return cnt


@njit
def build_grid(P, cell, cells, head, order):
    """Bin positions P (n, 3) into cells of side ``cell``: ``cells`` (n, 3) int64 cell coordinates,
    ``head`` (T + 1,) bucket starts into ``order`` (n,), the drones sorted by bucket."""
    n = P.shape[0]
    T = head.shape[0] - 1
    mask = T - 1
    inv = 1.0 / cell
    for b in range(T + 1):
        head[b] = 0
    for i in range(n):
        cx = np.int64(math.floor(P[i, 0] * inv))
        cy = np.int64(math.floor(P[i, 1] * inv))
        cz = np.int64(math.floor(P[i, 2] * inv))
        cells[i, 0] = cx
        cells[i, 1] = cy
        cells[i, 2] = cz
        head[_key(cx, cy, cz, mask) + 1] += 1
    for b in range(T):
        head[b + 1] += head[b]
    fill = head[:T].copy()
    for i in range(n):
        b = _key(cells[i, 0], cells[i, 1], cells[i, 2], mask)
        order[fill[b]] = i
        fill[b] += 1


@njit
def ball(i, P, radius, cells, head, order, out_k, out_d):
    """Drones k != i with |P_k - P_i| <= radius (radius <= the grid's cell): their indices into
    ``out_k`` and distances into ``out_d`` (both of size n); returns how many."""
    px = P[i, 0]
    py = P[i, 1]
    pz = P[i, 2]
    r2 = radius * radius
    cnt = 0
    for ox in range(-1, 2):
        for oy in range(-1, 2):
            for oz in range(-1, 2):
                c0 = cnt
                end = cell_members(
                    cells[i, 0] + ox, cells[i, 1] + oy, cells[i, 2] + oz, cells, head, order,
                    out_k, c0,
                )  # fmt: skip
                for t in range(c0, end):  # compacted in place: cnt <= t
                    k = out_k[t]
                    if k == i:
                        continue
                    d2 = sq_dist(px, py, pz, P, k)
                    if d2 <= r2:
                        out_k[cnt] = k
                        out_d[cnt] = math.sqrt(d2)
                        cnt += 1
    return cnt


@njit
def ball_at(x, y, z, P, radius, cell, cells, head, order, out_k):
    """Drones k with |P_k - (x, y, z)| <= radius, any radius, from a grid of P of side ``cell``
    (:func:`build_grid`): the (2 m + 1)^3 cells around the point's, m = ceil(radius / cell).
    Indices into ``out_k`` (size >= len(P)); returns how many (a drone of another cell sharing
    a bucket is skipped, so each is seen at most once)."""
    inv = 1.0 / cell
    cx0 = np.int64(math.floor(x * inv))
    cy0 = np.int64(math.floor(y * inv))
    cz0 = np.int64(math.floor(z * inv))
    r2 = radius * radius
    m = np.int64(math.ceil(radius / cell))
    cnt = 0
    for ox in range(-m, m + 1):
        for oy in range(-m, m + 1):
            for oz in range(-m, m + 1):
                c0 = cnt
                end = cell_members(cx0 + ox, cy0 + oy, cz0 + oz, cells, head, order, out_k, c0)
                for t in range(c0, end):
                    k = out_k[t]
                    if sq_dist(x, y, z, P, k) <= r2:
                        out_k[cnt] = k
                        cnt += 1
    return cnt


@njit
def near(i, P, radius, cells, head, order, nb, nbc, out_k, out_d):
    """:func:`ball` through the Verlet candidate lists: drone i's candidates ``nb[i, :nbc[i]]``
    (every drone within radius + skin when they were built), or the cells themselves where
    ``nbc[i] < 0`` (too many candidates)."""
    c = nbc[i]
    if c < 0:
        return ball(i, P, radius, cells, head, order, out_k, out_d)
    px = P[i, 0]
    py = P[i, 1]
    pz = P[i, 2]
    r2 = radius * radius
    cnt = 0
    for t in range(c):
        k = nb[i, t]
        d2 = sq_dist(px, py, pz, P, k)
        if d2 <= r2:
            out_k[cnt] = k
            out_d[cnt] = math.sqrt(d2)
            cnt += 1
    return cnt


@njit
def verlet_build(P, reach, grid, out_k, out_d):
    """Bin P into the grid (cell ``reach``) and list each drone's candidates within ``reach``."""
    cells, head, order, nb, nbc = grid
    build_grid(P, reach, cells, head, order)
    cap = nb.shape[1]
    for i in range(P.shape[0]):
        c = ball(i, P, reach, cells, head, order, out_k, out_d)
        if c > cap:
            nbc[i] = -1
        else:
            nbc[i] = c
            for t in range(c):
                nb[i, t] = out_k[t]


class Grid:
    """Buffers of a cell grid for n drones (reused every iteration)."""

    def __init__(self, n: int, cell: float, candidates: int = 0):
        self.cell = float(cell)
        self.cells = np.zeros((n, 3), np.int64)
        self.head = np.zeros(table_size(n) + 1, np.int64)
        self.order = np.zeros(n, np.int64)
        self.nb = np.zeros((n, candidates), np.int64)  # Verlet candidates
        self.nbc = np.full(n, -1, np.int64)  # their counts (-1: search the cells)

    def build(self, P: np.ndarray) -> None:
        build_grid(P, self.cell, self.cells, self.head, self.order)
        self.nbc[:] = -1

    @property
    def arrays(self) -> tuple:
        return self.cells, self.head, self.order, self.nb, self.nbc


@njit
def _pairs(P, radius, cells, head, order):
    n = P.shape[0]
    kk = np.empty(n, np.int64)
    dd = np.empty(n)
    cap = 16
    out = np.empty((cap, 2), np.int64)
    dist = np.empty(cap)
    q = 0
    for i in range(n):
        c = ball(i, P, radius, cells, head, order, kk, dd)
        for t in range(c):
            if kk[t] > i:
                if q == cap:
                    cap *= 2
                    o2 = np.empty((cap, 2), np.int64)
                    o2[:q] = out[:q]
                    d2 = np.empty(cap)
                    d2[:q] = dist[:q]
                    out, dist = o2, d2
                out[q, 0] = i
                out[q, 1] = kk[t]
                dist[q] = dd[t]
                q += 1
    return out[:q].copy(), dist[:q].copy()


def pairs_within(P: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """All pairs (i < k) of drones within ``radius``: (q, 2) int64 (sorted by i, then as found)
    and their distances (q,)."""
    P = np.ascontiguousarray(P, dtype=np.float64)
    g = Grid(P.shape[0], max(radius, 1e-9))
    g.build(P)
    return _pairs(P, float(radius), g.cells, g.head, g.order)


@njit
def _cross_pairs(P, Q, radius, cells, head, order, cap):
    buf = np.empty(P.shape[0], np.int64)
    total = 0
    for g in range(Q.shape[0]):
        total += ball_at(Q[g, 0], Q[g, 1], Q[g, 2], P, radius, radius, cells, head, order, buf)
    if total > cap:
        return np.empty(0, np.int64), np.empty(0, np.int64), total
    qi = np.empty(total, np.int64)
    pi = np.empty(total, np.int64)
    k = 0
    for g in range(Q.shape[0]):
        c = ball_at(Q[g, 0], Q[g, 1], Q[g, 2], P, radius, radius, cells, head, order, buf)
        for t in range(c):
            qi[k] = g
            pi[k] = buf[t]
            k += 1
    return qi, pi, total


def cross_pairs(P: np.ndarray, Q: np.ndarray, radius: float, cap: int = 1 << 62):
    """Every pair (q, p) with |P_p - Q_q| <= ``radius``, from a cell grid of P of cell
    ``radius`` (the 27 cells around each point of Q): (q indices, p indices), int64, by q then
    in bucket order; None when there are more than ``cap`` (counted before they are stored)."""
    P = np.ascontiguousarray(P, dtype=np.float64)
    Q = np.ascontiguousarray(Q, dtype=np.float64)
    if P.shape[0] == 0 or Q.shape[0] == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    g = Grid(P.shape[0], max(float(radius), 1e-9))
    g.build(P)
    qi, pi, total = _cross_pairs(P, Q, float(radius), g.cells, g.head, g.order, cap)
    if total > cap:
        return None
    return qi, pi


@njit
def _closest_pair_series(traj, cell, cells, head, order, out, oi, ok):
    n = traj.shape[1]
    buf = np.empty(n, np.int64)
    for t in range(traj.shape[0]):
        P = traj[t]
        build_grid(P, cell, cells, head, order)
        best = math.inf
        bi = -1
        bk = -1
        for i in range(n):
            px, py, pz = P[i, 0], P[i, 1], P[i, 2]
            for ox in range(-1, 2):
                for oy in range(-1, 2):
                    for oz in range(-1, 2):
                        c = cell_members(cells[i, 0] + ox, cells[i, 1] + oy, cells[i, 2] + oz,
                                         cells, head, order, buf, 0)  # fmt: skip
                        for s in range(c):
                            k = buf[s]
                            if k > i:
                                d2 = sq_dist(px, py, pz, P, k)
                                if d2 < best:
                                    best = d2
                                    bi = i
                                    bk = k
        if best <= cell * cell:
            out[t] = math.sqrt(best)
            oi[t] = bi
            ok[t] = bk


def closest_pair_series(trajectory: np.ndarray, cell: float):
    """The smallest pair distance [m] of every frame (F, n, 3) where some pair is within
    ``cell`` (every such pair lies in neighbouring cells of a grid of that side, so the least of
    them is the frame's own least), inf where none is; and that pair (i < k; -1 where none)."""
    traj = np.ascontiguousarray(trajectory, dtype=np.float64)
    f = traj.shape[0]
    out = np.full(f, np.inf)
    oi, ok = np.full(f, -1, np.int64), np.full(f, -1, np.int64)
    if traj.shape[1] < 2:
        return out, oi, ok
    g = Grid(traj.shape[1], float(cell))
    _closest_pair_series(traj, float(cell), g.cells, g.head, g.order, out, oi, ok)
    return out, oi, ok
