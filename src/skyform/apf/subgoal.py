"""Ours: the complete escape's global part — a sub-goal from a coarse global path.

The paper's escapes (and ours beside them) are local: they turn a drone around the obstacle in
front of it. A concave pocket — several obstacles forming a cup that opens toward the start,
with gaps narrower than a drone can pass — defeats every local rule: each escape ends inside the
pocket, the attraction pulls the drone back into the same minimum, and it never arrives. What
gets it out is global knowledge of the obstacles. This module supplies it as pure functions of
arrays (no planner state), plus a small per-drone memory the planner drives
(:class:`SubgoalEscape`).

The global path: **a shortest path on a coarse 2D grid** at the drone's height (Dijkstra over the
8-connected free cells, ``scipy.sparse.csgraph``), then shortened by string pulling to the
corners where it turns. Chosen over a visibility graph because

* it needs no special case per shape: a cell's clearance to a circle (cylinder, cone at that
  height) or to a convex polygon (prism) is one vectorised expression, and footprints that
  overlap or touch merge by themselves (a visibility graph of inflated footprints needs
  bitangents between circles and polygon-polygon clipping);
* narrow gaps are decided conservatively in one place: a cell is *blocked* when its centre is
  within ``clear`` (the drone's minimum obstacle clearance) plus half a cell diagonal of a
  footprint, so a passage the grid opens is at least ``clear`` wide on each side, and a gap
  narrower than ``2 clear`` is closed;
* a cell's cost can carry what a visibility graph cannot: a soft band ``margin`` around each
  footprint (cost rising toward the obstacle, so the path keeps away from walls where the
  repulsion is strong) and a penalty around the minima a drone has already visited (the memory:
  a drone does not return to them);
* its cost is bounded by the grid size (at most ``MAX_CELLS`` cells; the cell grows for long
  legs), about a millisecond for 20 obstacles, while a visibility graph is O(V^2) edge tests.

It is resolution-complete, not complete: a passage narrower than about a cell may be closed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from skyform.geometry.obstacles import ObstacleArrays, radius_at_height

MAX_CELLS = 2048  # grid size limit; the cell grows beyond it
CELL = 0.5  # [m] default cell side
SOFT_COST = 4.0  # extra cost per metre at a footprint's edge, falling to 0 at the margin
AVOID_COST = 30.0  # extra cost per metre within avoid_radius of a visited minimum
_NEIGHBOURS = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
# positions in a flattened 3 x 3 window: the neighbour, and the two cells beside a diagonal move
_NB = np.array([(1 + di) * 3 + 1 + dj for di, dj in _NEIGHBOURS])
_SIDE1 = np.array([(1 + di) * 3 + 1 for di, dj in _NEIGHBOURS])
_SIDE2 = np.array([4 + dj for di, dj in _NEIGHBOURS])
_LEN = np.array([math.hypot(di, dj) for di, dj in _NEIGHBOURS])


def _SHIFT(nx: int) -> np.ndarray:
    return np.array([di * nx + dj for di, dj in _NEIGHBOURS])


GROW = 4  # box sizes tried (the pad doubles each time) before there is no path
PULL_WINDOW = 48  # path points tried ahead of each corner by string pulling


@dataclass(frozen=True)
class Footprints:
    """The obstacles' horizontal cross-sections at one height: circles ``(cx, cy, r)`` (k,)
    each [m], and convex polygons ((v, 2) arrays, counter-clockwise) [m]."""

    cx: np.ndarray
    cy: np.ndarray
    r: np.ndarray
    polygons: tuple[np.ndarray, ...] = ()

    @property
    def k(self) -> int:
        return int(self.cx.size) + len(self.polygons)


def footprints(obstacles, z: float, polygons: Sequence = ()) -> Footprints:
    """Cross-sections at height ``z`` [m] of cylinders and cones (an ObstacleArrays or a list of
    Cylinder/Cone), plus ``polygons``: (vertices (v, 2), height) pairs for prisms (a prism's
    section is its footprint up to its height). List items with a ``vertices`` attribute (a
    prism) are taken as polygons. An obstacle whose top is below ``z`` has no section."""
    polys = list(polygons)
    if not isinstance(obstacles, ObstacleArrays):
        items = list(obstacles)
        polys += [(o.vertices, o.height) for o in items if hasattr(o, "vertices")]
        obstacles = ObstacleArrays.of([o for o in items if not hasattr(o, "vertices")])
    obs = obstacles
    if obs.m:
        r = radius_at_height(np.array([float(z)]), obs)[0]
        live = r > 0
        cx, cy, r = obs.x[live], obs.y[live], r[live]
    else:
        cx = cy = r = np.empty(0)
    sections = tuple(
        np.asarray(v, dtype=np.float64).reshape(-1, 2) for v, h in polys if float(z) <= float(h)
    )
    return Footprints(cx, cy, r, sections)


def clearance_2d(x: np.ndarray, y: np.ndarray, fp: Footprints) -> np.ndarray:
    """Horizontal distance from points (any shape) to the nearest footprint [m], <= 0 inside.

    Exact for circles; for a convex polygon the largest signed edge distance, exact inside and
    along an edge, a lower bound near a corner (so it errs toward "near")."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    out = np.full(np.broadcast(x, y).shape, np.inf)
    if fp.cx.size:
        d = np.hypot(x[..., None] - fp.cx, y[..., None] - fp.cy) - fp.r
        out = np.minimum(out, d.min(axis=-1))
    for v in fp.polygons:
        e = np.roll(v, -1, axis=0) - v
        n = np.stack([e[:, 1], -e[:, 0]], axis=1)  # outward for counter-clockwise vertices
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        c = (n * v).sum(axis=1)
        s = x[..., None] * n[:, 0] + y[..., None] * n[:, 1] - c
        out = np.minimum(out, s.max(axis=-1))
    return out


@dataclass(frozen=True)
class Grid:
    """The coarse cost grid of one plan: cell centres ``x0 + (i + 0.5) cell``; ``cost`` (ny, nx)
    per metre, ``inf`` where blocked."""

    x0: float
    y0: float
    cell: float
    cost: np.ndarray

    def index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, column) of the cells holding the points ``xy`` (..., 2), clipped to the grid."""
        ny, nx = self.cost.shape
        j = ((xy[..., 0] - self.x0) * (1.0 / self.cell)).astype(np.int64)
        i = ((xy[..., 1] - self.y0) * (1.0 / self.cell)).astype(np.int64)
        return np.minimum(np.maximum(i, 0), ny - 1), np.minimum(np.maximum(j, 0), nx - 1)

    def centre(self, i, j) -> np.ndarray:
        return np.stack([self.x0 + (j + 0.5) * self.cell, self.y0 + (i + 0.5) * self.cell], axis=-1)


def cost_grid(
    start: np.ndarray,
    goal: np.ndarray,
    fp: Footprints,
    *,
    margin: float,
    clear: float,
    cell: float = CELL,
    avoid: np.ndarray | None = None,
    avoid_radius: float = 1.0,
    pad: float | None = None,
    box: tuple[np.ndarray, np.ndarray] | None = None,
) -> Grid:
    """The grid over the box around ``start`` and ``goal`` (2,), padded by ``pad`` (default: a
    quarter of their distance, at least 3 margins and 2 m): blocked within ``clear`` + half a
    cell diagonal of a footprint, cost 1 + SOFT_COST (1 - c / margin) in the band c < margin,
    plus AVOID_COST within ``avoid_radius`` of each point of ``avoid`` (k, 2). ``box`` (lo, hi)
    replaces the padded box."""
    if box is None:
        span = float(np.hypot(*(goal - start)))
        pad = max(0.25 * span, 3.0 * margin, 2.0) if pad is None else pad
        lo = np.minimum(start, goal) - pad
        hi = np.maximum(start, goal) + pad
    else:
        lo, hi = (np.asarray(v, dtype=np.float64) for v in box)
    size = hi - lo
    cell = max(cell, math.sqrt(size[0] * size[1] / MAX_CELLS))
    nx, ny = (int(v) for v in np.maximum(np.ceil(size / cell), 1))
    xs = lo[0] + (np.arange(nx) + 0.5) * cell
    ys = lo[1] + (np.arange(ny) + 0.5) * cell
    cost = np.ones((ny, nx))
    if fp.k:
        c = np.full((ny, nx), np.inf)  # clearance to the footprints, computed within reach
        reach = margin + clear + cell
        for x, y, r in zip(fp.cx.tolist(), fp.cy.tolist(), fp.r.tolist(), strict=True):
            j0, j1 = np.searchsorted(xs, (x - r - reach, x + r + reach))
            i0, i1 = np.searchsorted(ys, (y - r - reach, y + r + reach))
            if j0 < j1 and i0 < i1:
                w = c[i0:i1, j0:j1]
                np.minimum(w, np.hypot(xs[None, j0:j1] - x, ys[i0:i1, None] - y) - r, out=w)
        if fp.polygons:
            poly = Footprints(np.empty(0), np.empty(0), np.empty(0), fp.polygons)
            np.minimum(c, clearance_2d(xs[None, :], ys[:, None], poly), out=c)
        band = np.clip(1.0 - c / margin, 0.0, 1.0) if margin > 0 else 0.0
        cost = cost + SOFT_COST * band
        cost[c <= clear + 0.5 * math.sqrt(2.0) * cell] = np.inf
    if avoid is not None and len(avoid):
        a = np.asarray(avoid, dtype=np.float64).reshape(-1, 2)
        d = np.hypot(xs[None, :, None] - a[:, 0], ys[:, None, None] - a[:, 1]).min(axis=-1)
        cost = cost + AVOID_COST * (d <= avoid_radius)
    return Grid(float(lo[0]), float(lo[1]), float(cell), cost)


def grid_path(grid: Grid, start: np.ndarray, goal: np.ndarray):
    """Cheapest 8-connected path of cells from ``start``'s cell to ``goal``'s cell: (cells (k, 2)
    row/column, cumulative cost (k,)), or None. A diagonal step needs both cells beside it free
    (no corner cutting). The start and goal cells count as free (the drone is there)."""
    cost = grid.cost.copy()
    ny, nx = cost.shape
    si, sj = (int(v) for v in grid.index(np.asarray(start)))
    gi, gj = (int(v) for v in grid.index(np.asarray(goal)))
    for i, j in ((si, sj), (gi, gj)):
        if not np.isfinite(cost[i, j]):
            cost[i, j] = 1.0 + SOFT_COST
    free = np.isfinite(cost)
    # the 8 neighbours of every cell as one (ny, nx, 8) table, in CSR order (both directions):
    # 3 x 3 windows of the padded grids, the centre dropped
    fpad = np.zeros((ny + 2, nx + 2), dtype=bool)
    fpad[1:-1, 1:-1] = free
    cost0 = np.where(free, cost, 0.0)
    cpad = np.zeros((ny + 2, nx + 2))
    cpad[1:-1, 1:-1] = cost0
    fw = sliding_window_view(fpad, (3, 3))  # (ny, nx, 3, 3) views, no copy
    cw = sliding_window_view(cpad, (3, 3))
    ok = fw[:, :, _NB // 3, _NB % 3]
    ok &= fw[:, :, _SIDE1 // 3, _SIDE1 % 3]  # no corner cutting
    ok &= fw[:, :, _SIDE2 // 3, _SIDE2 % 3]
    ok &= free[..., None]
    w = cw[:, :, _NB // 3, _NB % 3]
    w += cost0[..., None]
    w *= (0.5 * grid.cell) * _LEN
    nb = np.arange(ny * nx).reshape(ny, nx, 1) + _SHIFT(nx)
    indptr = np.concatenate([[0], np.cumsum(ok.sum(axis=2).ravel())])
    g = csr_matrix((w[ok], nb[ok], indptr), shape=(ny * nx, ny * nx))
    s, t = si * nx + sj, gi * nx + gj
    dist, pred = dijkstra(g, directed=True, indices=s, return_predecessors=True)
    if not np.isfinite(dist[t]):
        return None
    chain = [t]
    while chain[-1] != s:
        chain.append(int(pred[chain[-1]]))
    chain.reverse()
    node = np.array(chain)
    return np.stack([node // nx, node % nx], axis=1), dist[node]


def _segments_ok(grid: Grid, a: np.ndarray, b: np.ndarray, budget: np.ndarray) -> np.ndarray:
    """(k,) bool: the straight segments a -> b[k] cross no blocked cell (the cell holding ``a``
    excepted) and cost at most ``budget[k]`` (the grid path's cost between them) plus 1.5 cells
    (sampling, and ends anywhere in their cells)."""
    length = np.hypot(*(b - a).T)
    ns = max(2, int(np.ceil(length.max(initial=0.0) / (0.75 * grid.cell))) + 1)
    t = np.linspace(0.0, 1.0, ns)
    pts = a + (b - a)[:, None, :] * t[None, :, None]  # (k, ns, 2)
    i, j = grid.index(pts)
    c = grid.cost[i, j]
    ai, aj = grid.index(a)
    c = np.where((i == ai) & (j == aj), 1.0, c)
    seg_cost = c.mean(axis=1) * length
    # slack: sampling, and the ends (start, goal) that lie anywhere in their cells
    return np.isfinite(c).all(axis=1) & (seg_cost <= budget + 1.5 * grid.cell)


def string_pull(grid: Grid, pts: np.ndarray, cum: np.ndarray) -> np.ndarray:
    """The corners of the path ``pts`` (k, 2) (cumulative cost ``cum``) where it must turn: from
    each corner, the farthest later point such that every point up to it is reachable by a
    straight segment no dearer than the path. Returns the corners after the first point."""
    out = []
    a = 0
    k = len(pts)
    while a < k - 1:
        b = min(k, a + 1 + PULL_WINDOW)
        ok = _segments_ok(grid, pts[a], pts[a + 1 : b], cum[a + 1 : b] - cum[a])
        bad = np.nonzero(~ok)[0]
        step = (bad[0] if bad.size else ok.size) or 1  # at least the neighbouring cell
        a += int(step)
        out.append(pts[a])
    return np.array(out).reshape(-1, 2)


def _box(s, g, fp: Footprints, pad: float, reach: float):
    """The box around s and g padded by ``pad``, grown (twice) to hold, with ``pad`` around
    them, the footprints it touches: room to go round a cluster that blocks the way."""
    lo, hi = np.minimum(s, g) - pad, np.maximum(s, g) + pad
    flo = np.stack([fp.cx - fp.r, fp.cy - fp.r], axis=1) - reach
    fhi = np.stack([fp.cx + fp.r, fp.cy + fp.r], axis=1) + reach
    if fp.polygons:
        flo = np.vstack([flo, [v.min(axis=0) - reach for v in fp.polygons]])
        fhi = np.vstack([fhi, [v.max(axis=0) + reach for v in fp.polygons]])
    for _ in range(2):
        touch = (fhi >= lo).all(axis=1) & (flo <= hi).all(axis=1)
        if not touch.any():
            break
        lo = np.minimum(lo, flo[touch].min(axis=0) - pad)
        hi = np.maximum(hi, fhi[touch].max(axis=0) + pad)
    return lo, hi


def global_path(
    start,
    goal,
    obstacles,
    *,
    z: float,
    margin: float,
    clear: float = 0.2,
    cell: float = CELL,
    avoid=None,
    avoid_radius: float = 1.0,
    polygons: Sequence = (),
) -> np.ndarray | None:
    """A coarse collision-free path in the horizontal plane at height ``z`` [m] from ``start`` to
    ``goal`` (their x, y are used): the corners where it turns, (k, 2) [m], ending at the goal;
    None when the grid has no path. The grid covers the box around start and goal padded by
    ``pad`` = 3 margins (at least 2 m), grown to hold the footprints it touches with ``pad``
    around them; without a path there, the pad doubles, up to ``GROW`` boxes. ``avoid`` (k, 2
    or 3): points the path should keep ``avoid_radius`` from where it can (the minima already
    visited). See the module doc."""
    s = np.asarray(start, dtype=np.float64)[:2]
    g = np.asarray(goal, dtype=np.float64)[:2]
    fp = footprints(obstacles, z, polygons)
    av = None if avoid is None else np.asarray(avoid, dtype=np.float64).reshape(len(avoid), -1)
    pad = max(3.0 * margin, 2.0)
    for _ in range(GROW):  # a box too small for the detour: grow it
        grid = cost_grid(
            s,
            g,
            fp,
            margin=margin,
            clear=clear,
            cell=cell,
            avoid=None if av is None else av[:, :2],
            avoid_radius=avoid_radius,
            box=_box(s, g, fp, pad, margin + clear),
        )
        found = grid_path(grid, s, g)
        if found is not None:
            break
        pad *= 2.0
    else:
        return None
    cells, cum = found
    pts = grid.centre(cells[:, 0], cells[:, 1])
    pts[0], pts[-1] = s, g
    return string_pull(grid, pts, cum)


def segment_clear(a, b, fp: Footprints, margin: float) -> bool:
    """True when the straight segment a -> b (2,) keeps ``margin`` from every footprint
    (circles exactly; polygons by their edge distances, erring toward "not clear")."""
    a = np.asarray(a, dtype=np.float64)[:2]
    b = np.asarray(b, dtype=np.float64)[:2]
    ab = b - a
    ll = float(ab @ ab)
    if fp.cx.size:
        c = np.stack([fp.cx, fp.cy], axis=1)
        t = np.clip(((c - a) @ ab) / ll, 0.0, 1.0) if ll > 0 else np.zeros(fp.cx.size)
        q = a + t[:, None] * ab
        if (np.hypot(*(c - q).T) - fp.r < margin).any():
            return False
    if fp.polygons:
        n = max(2, int(np.ceil(math.sqrt(ll) / max(0.25 * margin, 0.05))) + 1)
        t = np.linspace(0.0, 1.0, n)
        pts = a + t[:, None] * ab
        poly = Footprints(np.empty(0), np.empty(0), np.empty(0), fp.polygons)
        if (clearance_2d(pts[:, 0], pts[:, 1], poly) < margin).any():
            return False
    return True


def subgoal(position, goal, obstacles, *, margin: float, **kw) -> np.ndarray | None:
    """The sub-goal for a drone at ``position`` (3,) heading for ``goal`` (3,): the first corner
    of :func:`global_path` at the drone's height, (3,) [m]; None when the goal is in plain view
    (the segment keeps ``margin`` from every footprint) or there is no path. Keyword arguments
    go to :func:`global_path`."""
    p = np.asarray(position, dtype=np.float64)
    g = np.asarray(goal, dtype=np.float64)
    fp = footprints(obstacles, p[2], kw.get("polygons", ()))
    if segment_clear(p, g, fp, margin):
        return None
    path = global_path(p, g, obstacles, z=float(p[2]), margin=margin, **kw)
    if path is None or len(path) == 0:
        return None
    return np.array([path[0, 0], path[0, 1], p[2]])


class SubgoalEscape:
    """Per-drone state of the complete escape: the planner drives it with its arrays.

    * every detection of a drone with a static goal as stuck is remembered (the memory of
      visited minima) — detections, not counted events, so the rule does not depend on how
      episodes are counted;
    * when a drone is detected stuck again within ``same`` (= rho_obs) of a minimum it visited
      before ("stuck twice in the same place"), a global path is planned from it to its goal that
      keeps away from all its visited minima; its corners become the drone's sub-goals: its row
      of the goals array ``G`` is the current one (so the attraction, and the goal-scaled
      repulsion, use it), and ``end_escape(i)`` ends the local escape under way;
    * a sub-goal is passed when the drone is within ``reach`` of it; the phase ends (the goal is
      the final goal again) when the final goal is in plain view, the last corner is passed, or
      the drone spent more than its budget (2 x the leg's length / d + 50 iterations) on one
      leg; a drone is planned for at most ``MAX_PLANS`` times, after which it keeps the local
      escapes only. So every phase ends, and a drone has finitely many.

    Parameters: ``params`` (step, rho_obs), ``final`` (n, 3) final goals, ``static`` (n,) bool
    (drones whose goal is fixed: independent drones and leaders; a follower chases its slot and
    is taken only once its goal is its final slot, i.e. its leader has arrived: the planner then
    keeps its sub-goal by moving its slot, see ``Planner._subgoals``), ``obstacles`` (cylinders
    and cones), ``polygons`` ((vertices, height) pairs: prisms), ``end_escape`` (called with a
    drone's index when its sub-goals start).
    """

    MAX_PLANS = 6

    def __init__(
        self,
        params,
        final: np.ndarray,
        static: np.ndarray,
        obstacles,
        end_escape=None,
        polygons: Sequence = (),
        clear: float = 0.2,  # merge: scenario.limits.min_clearance
    ) -> None:
        n = final.shape[0]
        self.final = final
        self.static = static
        # the shapes split once (footprints() would convert a list of shapes at every call)
        polys = list(polygons)
        if not isinstance(obstacles, ObstacleArrays):
            items = list(obstacles)
            polys += [(o.vertices, o.height) for o in items if hasattr(o, "vertices")]
            obstacles = ObstacleArrays.of([o for o in items if not hasattr(o, "vertices")])
        self.obstacles = obstacles
        self.polygons = tuple(polys)
        self.end_escape = end_escape
        self.step = float(params.step)
        self.margin = 0.5 * params.rho_obs
        self.same = float(params.rho_obs)
        self.reach = max(2.0 * params.step, 0.5)
        self.clear = clear
        self.memory: dict[int, list[np.ndarray]] = {}
        self.path: dict[int, list[np.ndarray]] = {}
        self.left = np.zeros(n)  # iterations left on the current leg
        self.plans = np.zeros(n, dtype=np.int64)

    def update(self, P: np.ndarray, G: np.ndarray, idx, entered) -> None:
        """Once per group and iteration, after detection, with the positions ``P`` (n, 3) and the
        goals ``G`` (n, 3, written). ``entered``: the drones just detected stuck. Remembers
        their positions, plans for a drone stuck again within ``same`` of a minimum it visited
        before, and moves the sub-goals of the drones of ``idx`` on."""
        for i in np.asarray(entered).tolist():
            # a follower counts once its goal is its final slot (its leader has arrived)
            if not (self.static[i] or np.array_equal(G[i], self.final[i])):
                continue
            p = P[i].copy()
            mem = self.memory.setdefault(i, [])
            again = bool(mem) and float(np.min(np.linalg.norm(np.array(mem) - p, axis=1))) <= (
                self.same
            )
            mem.append(p)
            if again and self.plans[i] < self.MAX_PLANS:
                self._plan(i, P, G)
        if self.path:
            for i in [i for i in np.asarray(idx).tolist() if i in self.path]:
                self._advance(i, P, G)

    def _plan(self, i: int, P, G) -> None:
        p = P[i]
        # the final goal in plain view: a path would end at once (``_advance``), and the drone
        # is not held by a solid (a crowd of drones, say): no plan, none of its plans used
        fp = footprints(self.obstacles, p[2], self.polygons)
        if segment_clear(p, self.final[i], fp, self.margin):
            return
        self.plans[i] += 1
        path = global_path(
            p,
            self.final[i],
            self.obstacles,
            z=float(p[2]),
            margin=self.margin,
            clear=self.clear,
            avoid=np.array(self.memory[i]),
            avoid_radius=self.same / 2,
            polygons=self.polygons,
        )
        if path is None or len(path) < 2:  # no path, or the goal is the first corner
            return
        self.path[i] = [np.array([x, y, p[2]]) for x, y in path[:-1]]
        self._leg(i, p, G)
        if self.end_escape is not None:
            self.end_escape(i)  # the drone flies the plain field to its sub-goal

    def _leg(self, i: int, p: np.ndarray, G) -> None:
        # twice the leg's length in steps, and 50 more; a Python float division (an extreme
        # scenario, a tiny step: inf, then capped), never a numpy overflow warning
        steps = float(np.linalg.norm(self.path[i][0] - p)) / self.step
        self.left[i] = min(2.0 * steps, 1e9) + 50
        G[i] = self.path[i][0]

    def _advance(self, i: int, P, G) -> None:
        p = P[i]
        self.left[i] -= 1
        corners = self.path[i]
        passed = np.linalg.norm(p[:2] - corners[0][:2]) <= self.reach
        if passed:
            corners.pop(0)
        done = not corners or self.left[i] <= 0
        if not done:
            fp = footprints(self.obstacles, p[2], self.polygons)
            done = segment_clear(p, self.final[i], fp, self.margin)
        if done:
            del self.path[i]
            G[i] = self.final[i]
        elif passed:
            self._leg(i, p, G)
