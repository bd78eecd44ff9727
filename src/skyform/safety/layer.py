"""The safety layer (ours): every iteration's motion keeps its distances in continuous time.

The planner computes every drone's desired next position ``Q`` from its positions ``P``; the
layer returns next positions ``Q'`` such that, with all drones moving together along the
straight segments ``P_i -> Q'_i`` over the same interval,

- every pair stays >= ``min_distance`` apart at every instant of the interval, and
- every drone stays >= ``min_clearance`` from every solid and at or above the ground (z >= 0)
  at every instant,

provided ``P`` itself satisfies both (true at the start by the scenario checks, and then by
induction). How (proof in docs/method.md, "Safety layer"):

1. **Anticipation** (the way out of gridlock): a drone with another drone within
   ``ANTICIPATION_RADIUS`` ahead of it on a collision course (closest approach within a horizon,
   cut at each drone's time to its goal: :func:`_horizons`) turns its desired step to the right
   (about the vertical), by more the closer that drone is. Everyone keeping right makes opposed
   flows pass each other and a crowd form a roundabout before it jams. Only pairs of moving
   drones that both take part (``turns``: the planner's leaders and independent drones; a
   follower chases its slot) count.
2. **Constraints** from ``P`` only, so every drone's are its own (they never involve another
   drone's next position): for each pair within ``min_distance + 2 s`` (``s`` the longest step,
   pairs from the planner's neighbour lists or a cell grid) the buffered Voronoi half-space
   ``n . (x - m) >= min_distance / 2``
   (``n`` the unit vector from the other drone, ``m`` the midpoint); for each solid within
   ``min_clearance + s`` the half-space beyond the supporting plane at the closest point,
   buffered by ``min_clearance``; the ground ``z >= min(GROUND_MARGIN, z now, the goal's z)``.
3. **Projection**: the desired point is projected onto the intersection of its half-spaces by a
   few sweeps of Dykstra's algorithm, then pulled back to at most the desired step's length.
4. **Exact line search** from ``P_i`` (feasible): the largest fraction of the step toward the
   projected point that satisfies every half-space exactly. The result is feasible whatever the
   projection achieved; the projection only makes it slide instead of stop.

It runs compiled, inside the planner's compiled iteration at its motion filter hook
(:func:`filter_step`, called by ``stepper.motion_filter``); :func:`constrain` is the same for
plain arrays. The plan's verdict is
:func:`plan_safety` (closest approach of linear motions, :func:`min_separation_continuous`, and
clearance along each segment, :func:`min_clearance_continuous`).
"""

from __future__ import annotations

import math

import numpy as np

from skyform.core.jit import njit
from skyform.geometry.neighbours import build_grid, cell_members, sq_dist
from skyform.geometry.obstacles import ObstacleArrays, clearance_normal_one

# [m] the planner keeps this much more than the limits, so that the timed curve (a spline through
# the iterations, a few centimetres off their chords) still passes `skyform check` at the limits
PLAN_MARGIN = 0.1
ANTICIPATION_RADIUS = 12.0  # [m] drones ahead within this make a drone keep right
MAX_DEFLECTION = math.radians(75.0)  # [rad] right turn of the desired step when one is close
CLOSING = 0.5  # closing speed, as a fraction of the step, from which a drone counts as oncoming
HELD_ANGLE = math.radians(90.0)  # [rad] extra right turn of a drone held back for a while
HELD_RISE, HELD_DECAY = 0.1, 0.05  # per iteration held back / free
MAX_TURN = math.radians(120.0)  # [rad] cap of the total right turn
VERLET_SKIN = 2.0  # [m] extra radius of the anticipation's Verlet list (swaps)
VERLET_SHARE = 0.5  # the anticipation's Verlet list when the search volume is this share of all
SHORT_HZ = 4.0  # [iterations] drones with a horizon this short are searched apart (_candidates)
FOLLOWERS_ANTICIPATE = False  # whether formation followers take part in the anticipation
REST_ANTICIPATION = False  # whether a drone at rest ahead turns a moving one (see method.md)
MISS = 3.0  # [m] predicted miss distance below which it is on a collision course
BUFFER = 1e-7  # [m] enforced on top of the limits, against rounding
GROUND_MARGIN = 0.1
"""[m] A drone at or above this height stays at or above it; one below it does not descend, and a
drone whose current goal is lower may go down to the goal (the half-space z >= min(GROUND_MARGIN,
z now, the goal's z) holds P). A plan that kept z >= 0 exactly let a
drone pressed onto the ground fly at z = 0, where the timed curve's rounding dipped below it."""
DYKSTRA_SWEEPS = 12


class LayerState:
    """What the layer keeps across iterations (the planner holds one): ``counters`` (3,) int64 =
    interventions, deflections, held steps; ``held`` (n,) in [0, 1], how long each drone has been
    held back (sized on first use)."""

    def __init__(self, n: int = 0):
        self.counters = np.zeros(3, np.int64)
        self.held = np.zeros(n)

    @property
    def interventions(self) -> int:
        """Drone-steps the constraints changed (shortened or slid)."""
        return int(self.counters[0])

    @property
    def deflections(self) -> int:
        """Drone-steps turned right (anticipation or held back)."""
        return int(self.counters[1])

    @property
    def held_steps(self) -> int:
        """Drone-steps the constraints held back to under a quarter of their length^2 (half
        their length)."""
        return int(self.counters[2])


# --- the layer's kernels -----------------------------------------------------------------------
@njit
def _deflect(P, Q, V, pi, pk, radius, max_angle, closing_min, hz, miss_max, extra, cap, out):
    """Anticipation: turn each drone's desired step right when another drone within ``radius``
    is ahead on a collision course (closing, closest approach within ``min(hz_i, hz_k)``
    iterations and closer than ``miss_max``). Writes the desired points to ``out``; returns
    the count."""
    n = P.shape[0]
    w = np.zeros(n)
    r2 = radius * radius
    for e in range(pi.shape[0]):
        i, k = pi[e], pk[e]
        dx = P[k, 0] - P[i, 0]
        dy = P[k, 1] - P[i, 1]
        dz = P[k, 2] - P[i, 2]
        d2 = dx * dx + dy * dy + dz * dz
        if d2 >= r2 or d2 <= 0.0:
            continue
        dist = math.sqrt(d2)
        # relative intended velocity (V: the goal directions, or the desired steps)
        wx = V[k, 0] - V[i, 0]
        wy = V[k, 1] - V[i, 1]
        wz = V[k, 2] - V[i, 2]
        w2 = wx * wx + wy * wy + wz * wz
        closing = -(dx * wx + dy * wy + dz * wz)
        if w2 <= 0.0 or closing <= 0.0:
            continue
        # only drones closing fast (head-on or crossing; not formation peers flying together)
        sa = math.sqrt(V[i, 0] ** 2 + V[i, 1] ** 2 + V[i, 2] ** 2)
        sb = math.sqrt(V[k, 0] ** 2 + V[k, 1] ** 2 + V[k, 2] ** 2)
        if not REST_ANTICIPATION and (sa <= 0.0 or sb <= 0.0):
            continue
        if closing / dist < closing_min * max(sa, sb):
            continue
        tc = closing / w2
        if tc > min(hz[i], hz[k]):
            continue
        mx, my, mz = dx + tc * wx, dy + tc * wy, dz + tc * wz
        miss = math.sqrt(mx * mx + my * my + mz * mz)
        if miss >= miss_max:
            continue
        f = 1.0 - dist / radius
        for a, sgn in ((i, 1.0), (k, -1.0)):
            # "ahead" of a: the other is in front of a's own motion
            vx = Q[a, 0] - P[a, 0]
            vy = Q[a, 1] - P[a, 1]
            vz = Q[a, 2] - P[a, 2]
            if sgn * (dx * vx + dy * vy + dz * vz) > 0.0 and f > w[a]:
                w[a] = f
    count = 0
    for i in range(n):
        vx = Q[i, 0] - P[i, 0]
        vy = Q[i, 1] - P[i, 1]
        vz = Q[i, 2] - P[i, 2]
        out[i, 0], out[i, 1], out[i, 2] = Q[i, 0], Q[i, 1], Q[i, 2]
        if w[i] <= 0.0 and extra[i] <= 0.0:
            continue
        s = math.sqrt(vx * vx + vy * vy + vz * vz)
        if s <= 0.0:
            continue
        ux, uy, uz = vx / s, vy / s, vz / s
        hz = math.sqrt(ux * ux + uy * uy)
        if hz > 1e-3:  # right of the motion, horizontal: u x z
            rx, ry, rz = uy / hz, -ux / hz, 0.0
        else:  # (almost) vertical motion: u x x
            rx, ry, rz = 0.0, uz, -uy
            rn = math.sqrt(ry * ry + rz * rz)
            rx, ry, rz = 0.0, ry / rn, rz / rn
        th = min(max_angle * w[i] + extra[i], cap)
        c, sn = math.cos(th), math.sin(th)
        out[i, 0] = P[i, 0] + s * (c * ux + sn * rx)
        out[i, 1] = P[i, 1] + s * (c * uy + sn * ry)
        out[i, 2] = P[i, 2] + s * (c * uz + sn * rz)
        count += 1
    return count


@njit
def _constrain_kernel(P, Q, G, pi, pk, D, C, oi, of, poly, sweeps, out, sz):
    """Constraints, projection and exact line search (see the module's docstring). Returns the
    number of drones whose step was changed. ``sz`` (0, 1]: the pair half-spaces are the
    buffered Voronoi half-spaces of the positions with z times ``sz`` (the downwash ellipsoid,
    :mod:`skyform.core.downwash`), written back as unit half-spaces of the true positions."""
    n = P.shape[0]
    m = oi.shape[0]
    # longest step, for the obstacle candidates
    s = 0.0
    for i in range(n):
        dd = 0.0
        for c in range(3):
            dd += (Q[i, c] - P[i, c]) ** 2
        s = max(s, math.sqrt(dd))
    # constraint counts per drone: pairs, obstacles, ground
    cnt = np.ones(n, np.int64)
    for e in range(pi.shape[0]):
        cnt[pi[e]] += 1
        cnt[pk[e]] += 1
    near = np.zeros((n, m), np.bool_)
    cl = np.empty((n, m))
    nr = np.empty((n, m, 3))
    for i in range(n):
        for j in range(m):
            # bounding test before the exact geometry
            hx = P[i, 0] - of[j, 0]
            hy = P[i, 1] - of[j, 1]
            if math.sqrt(hx * hx + hy * hy) - of[j, 2] > C + s + 1e-9:
                continue
            if P[i, 2] - of[j, 3] > C + s + 1e-9:
                continue
            v, a, b, g = clearance_normal_one(oi, of, poly, j, P[i, 0], P[i, 1], P[i, 2])
            if v <= C + s + 1e-9:
                near[i, j] = True
                cl[i, j] = v
                nr[i, j, 0], nr[i, j, 1], nr[i, j, 2] = a, b, g
                cnt[i] += 1
    start = np.zeros(n + 1, np.int64)
    for i in range(n):
        start[i + 1] = start[i] + cnt[i]
    A = np.empty((start[n], 3))
    B = np.empty(start[n])
    fill = start[:n].copy()
    for i in range(n):  # the ground: z >= min(GROUND_MARGIN, z now, goal's z), so z >= 0
        f = fill[i]
        A[f, 0], A[f, 1], A[f, 2] = 0.0, 0.0, 1.0
        B[f] = min(GROUND_MARGIN, max(P[i, 2], 0.0), max(G[i, 2], 0.0))
        fill[i] += 1
    half = 0.5 * D + BUFFER
    for e in range(pi.shape[0]):
        i, k = pi[e], pk[e]
        # in the squashed space (z' = sz z): n' . (x' - m') >= D / 2, the unit normal n'
        ex = P[i, 0] - P[k, 0]
        ey = P[i, 1] - P[k, 1]
        ez = (P[i, 2] - P[k, 2]) * sz
        L = math.sqrt(ex * ex + ey * ey + ez * ez)
        if L > 0.0:
            ex, ey, ez = ex / L, ey / L, ez / L
        else:
            ex, ey, ez = 1.0, 0.0, 0.0
        mx = 0.5 * (P[i, 0] + P[k, 0])
        my = 0.5 * (P[i, 1] + P[k, 1])
        mz = 0.5 * (P[i, 2] + P[k, 2]) * sz
        nm = ex * mx + ey * my + ez * mz
        # as a half-space of x: (ex, ey, sz ez) . x >= nm + D / 2, divided by that normal's
        # length (1 for a sphere) so that every row is a unit half-space (Dykstra's step)
        ez = ez * sz
        w = 1.0
        if sz != 1.0:
            w = 1.0 / math.sqrt(ex * ex + ey * ey + ez * ez)
        ex, ey, ez = ex * w, ey * w, ez * w
        f = fill[i]
        A[f, 0], A[f, 1], A[f, 2] = ex, ey, ez
        B[f] = (nm + half) * w
        fill[i] += 1
        f = fill[k]
        A[f, 0], A[f, 1], A[f, 2] = -ex, -ey, -ez
        B[f] = (-nm + half) * w
        fill[k] += 1
    for i in range(n):
        for j in range(m):
            if near[i, j]:
                f = fill[i]
                a, b, g = nr[i, j, 0], nr[i, j, 1], nr[i, j, 2]
                # closest point c = P - cl * normal; half-space normal . (x - c) >= C
                cx = P[i, 0] - cl[i, j] * a
                cy = P[i, 1] - cl[i, j] * b
                cz = P[i, 2] - cl[i, j] * g
                A[f, 0], A[f, 1], A[f, 2] = a, b, g
                B[f] = a * cx + b * cy + g * cz + C + BUFFER
                fill[i] += 1
    changed = 0
    ncmax = 0
    for i in range(n):
        ncmax = max(ncmax, cnt[i])
    inc = np.empty((ncmax, 3))  # Dykstra's increments (one buffer for all drones)
    for i in range(n):
        a0, a1 = start[i], start[i + 1]
        qx, qy, qz = Q[i, 0], Q[i, 1], Q[i, 2]
        px, py, pz = P[i, 0], P[i, 1], P[i, 2]
        step = math.sqrt((qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2)
        ok = True
        for f in range(a0, a1):
            if A[f, 0] * qx + A[f, 1] * qy + A[f, 2] * qz < B[f]:
                ok = False
                break
        if ok:
            out[i, 0], out[i, 1], out[i, 2] = qx, qy, qz
            continue
        changed += 1
        # Dykstra's projection onto the intersection of the half-spaces
        for g in range(a1 - a0):
            inc[g, 0], inc[g, 1], inc[g, 2] = 0.0, 0.0, 0.0
        x0, x1, x2 = qx, qy, qz
        for _ in range(sweeps):
            for f in range(a0, a1):
                g = f - a0
                y0, y1, y2 = x0 + inc[g, 0], x1 + inc[g, 1], x2 + inc[g, 2]
                v = A[f, 0] * y0 + A[f, 1] * y1 + A[f, 2] * y2 - B[f]
                if v < 0.0:
                    z0, z1, z2 = y0 - v * A[f, 0], y1 - v * A[f, 1], y2 - v * A[f, 2]
                else:
                    z0, z1, z2 = y0, y1, y2
                inc[g, 0], inc[g, 1], inc[g, 2] = y0 - z0, y1 - z1, y2 - z2
                x0, x1, x2 = z0, z1, z2
        # no longer than the desired step (keeps the neighbour radius argument)
        dx, dy, dz = x0 - px, x1 - py, x2 - pz
        ln = math.sqrt(dx * dx + dy * dy + dz * dz)
        if ln > step and ln > 0.0:
            sc = step / ln
            dx, dy, dz = dx * sc, dy * sc, dz * sc
        # exact line search from P (feasible) toward P + (dx, dy, dz)
        alpha = 1.0
        for f in range(a0, a1):
            slack = A[f, 0] * px + A[f, 1] * py + A[f, 2] * pz - B[f]  # >= 0 when P is feasible
            rate = A[f, 0] * dx + A[f, 1] * dy + A[f, 2] * dz
            if rate >= 0.0:
                continue
            if slack <= 0.0:
                alpha = 0.0  # (P on or, by rounding, past the buffer: do not go further in)
                break
            alpha = min(alpha, slack / -rate)
        out[i, 0] = px + alpha * dx
        out[i, 1] = py + alpha * dy
        out[i, 2] = pz + alpha * dz
    return changed


_EMPTY_I = np.empty(0, np.int64)


@njit
def _horizons(P0, G, vlen, step, use_targets):
    """Each drone's anticipation horizon [iterations]: the time two drones head on at the
    longest step ``step`` take to close ANTICIPATION_RADIUS, cut at the drone's own time to its
    current goal ``G`` at its step (``use_targets``; it stops there, so a collision predicted
    later is not one). Drones at rest: the full horizon."""
    n = P0.shape[0]
    h = ANTICIPATION_RADIUS / (2.0 * step) if step > 0.0 else 0.0
    hz = np.full(n, h)
    if use_targets:
        for i in range(n):
            if vlen[i] > 0.0:
                g = math.sqrt((G[i, 0] - P0[i, 0]) ** 2 + (G[i, 1] - P0[i, 1]) ** 2
                              + (G[i, 2] - P0[i, 2]) ** 2)  # fmt: skip
                hz[i] = min(h, g / vlen[i])
    return hz


@njit
def _grid(P, cell):
    """A cell grid of P (cell side ``cell``): (cells, head, order) for neighbours.ball."""
    n = P.shape[0]
    cells = np.empty((n, 3), np.int64)
    t = 16  # buckets: a power of two >= 2 n (neighbours.table_size)
    while t < 2 * n:
        t *= 2
    head = np.empty(t + 1, np.int64)
    order = np.empty(n, np.int64)
    build_grid(P, cell, cells, head, order)
    return cells, head, order


@njit
def _verlet_pairs(P, radius, aref, abi, abk, ameta):
    """All pairs within ``radius``, from a Verlet list: pairs within ``radius + VERLET_SKIN``
    kept in ``abi, abk`` (capacity) with ``ameta`` = [count, valid, needed, rebuilds] and the
    positions then in ``aref``, reused while no drone has moved more than half the skin since (a
    pair now within the radius was within radius + skin then). When the capacity is short the
    pairs are found directly and ``ameta[2]`` asks the caller for room."""
    n = P.shape[0]
    if ameta[1] == 1 and aref.shape[0] == n:
        far = False
        lim = (0.5 * VERLET_SKIN) ** 2
        for i in range(n):
            d2 = 0.0
            for c in range(3):
                d2 += (P[i, c] - aref[i, c]) ** 2
            if d2 > lim:
                far = True
                break
        if not far:
            c = ameta[0]
            return abi[:c], abk[:c]  # views: the callers only read them
    pi, pk = _pairs_within(P, radius + VERLET_SKIN)
    c = pi.shape[0]
    if c <= abi.shape[0] and aref.shape[0] == n:
        abi[:c] = pi
        abk[:c] = pk
        aref[:, :] = P
        ameta[0] = c
        ameta[1] = 1
        ameta[3] += 1
    else:
        ameta[1] = 0
        ameta[2] = max(ameta[2], c)
    return pi, pk


@njit
def _candidates(P, v, vlen, hz, closing, radius, miss, dmin, aref, abi, abk, ameta):
    """Pairs (i, k) that can pass the tests of :func:`_deflect`: within ``radius``, closing at
    ``closing`` x the faster step ``S`` or more (``-d.w >= closing S |d|``), closest approach
    ``t_c = -d.w / |w|^2`` within ``min(hz_i, hz_k)`` iterations (``hz``: the horizon, cut at
    each drone's time to its goal) and closer than ``miss``; ``d`` the relative position, ``w``
    the relative step. Then ``|d|^2 = miss^2 + t_c^2 |w|^2 < miss^2 + (t_c |w|)^2`` and
    ``|d| <= t_c |w| |w| / (closing S)``, and:

    - two moving drones: with ``c`` the median step and ``u = v - c`` (``w = u_k - u_i``),
      ``t_c |w| <= hz_i |u_i| + hz_k |u_k| <= 2 max(e_i, e_k)``, ``e = hz |u|``, and
      ``|w| <= 2 S``: each pair is searched from its drone of larger ``e`` (ties: the lower
      index) within ``min(sqrt(miss^2 + 4 e_i^2), 4 e_i / closing)``;
    - a moving drone k and one at rest: ``|w| = |v_k| = S``, searched from k within
      ``min(sqrt(miss^2 + f_k^2), f_k / closing)``, ``f = hz |v|``;
    - two at rest never close.

    Radii are capped at ``radius``; a radius under ``dmin`` (the pair limit: ``P`` is feasible)
    finds nothing and is not searched. In a formation flying together (small ``u``) or drones
    near their goals (small ``hz``), few drones search, over short radii. When every drone is
    moving and the search volume is at least ``VERLET_SHARE`` of every drone searching the whole
    radius (a swap), every pair within ``radius`` comes from the Verlet list instead. Pairs may
    come twice; :func:`_deflect` is idempotent for them."""
    n = P.shape[0]
    c0, c1, c2 = np.median(v[:, 0]), np.median(v[:, 1]), np.median(v[:, 2])
    key = np.zeros(n)  # e, moving drones
    ulen = np.zeros(n)
    rad = np.zeros(n)  # moving-moving search radius (0: none)
    rad2 = np.zeros(n)  # moving-at-rest search radius (0: none)
    ns = 0
    n_rest = 0
    for i in range(n):
        if vlen[i] <= 0.0:
            n_rest += 1
            continue
        u = math.sqrt((v[i, 0] - c0) ** 2 + (v[i, 1] - c1) ** 2 + (v[i, 2] - c2) ** 2)
        ulen[i] = u
        e = hz[i] * u
        key[i] = e
        if e > 0.0:
            ns += 1
            r = min(math.sqrt(miss * miss + 4.0 * e * e), 4.0 * e / closing, radius)
            if r >= dmin:
                rad[i] = r
        f = hz[i] * vlen[i]
        r = min(math.sqrt(miss * miss + f * f), f / closing, radius)
        if REST_ANTICIPATION and f > 0.0 and r >= dmin:
            rad2[i] = r
    pi = np.empty(0, np.int64)
    pk = np.empty(0, np.int64)
    sr = np.empty(2 * n)
    q = 0
    vol = 0.0
    for i in range(n):
        if rad[i] > 0.0:
            sr[q] = rad[i]
            vol += rad[i] ** 3
            q += 1
        if n_rest > 0 and rad2[i] > 0.0:
            sr[q] = rad2[i]
            vol += rad2[i] ** 3
            q += 1
    if q == 0:
        return pi, pk
    if ns == n and vol >= VERLET_SHARE * n * radius**3:
        # a swap (every drone moving, most radii near the cap): every pair within the radius,
        # from the Verlet list
        return _verlet_pairs(P, radius, aref, abi, abk, ameta)
    cell = max(np.median(sr[:q]), np.max(sr[:q]) / 3.0, 1e-6)
    # three grids: moving drones with a long horizon (0), with a short one (1, hz <= SHORT_HZ:
    # followers a few steps from their slot), drones at rest (2). A pair of a long-horizon drone
    # i and a short one k has t_c <= SHORT_HZ and |w| <= |u_i| + ub (ub: the largest |u| of the
    # short ones), so i searches the short ones within a smaller radius.
    grp = np.empty(n, np.int64)
    ub = 0.0
    for i in range(n):
        if vlen[i] <= 0.0:
            grp[i] = 2
        elif hz[i] <= SHORT_HZ:
            grp[i] = 1
            ub = max(ub, ulen[i])
        else:
            grp[i] = 0
    # each drone's search radius per group (0: none)
    rg = np.zeros((n, 3))
    for i in range(n):
        for g in range(3):
            if g == 2:
                r = rad2[i]
            else:
                r = rad[i]
                if g == 1 and grp[i] == 0:
                    wb = ulen[i] + ub
                    r = min(r, math.sqrt(miss * miss + (SHORT_HZ * wb) ** 2),
                            2.0 * SHORT_HZ * wb / closing)  # fmt: skip
            if r > 0.0 and r >= dmin:
                rg[i, g] = r
    cap = 1024
    pi = np.empty(cap, np.int64)
    pk = np.empty(cap, np.int64)
    q = 0
    for g in range(3):
        idx, Pg, cg, hg, og = _sub_grid(P, grp, g, cell)
        if idx.shape[0] == 0:
            continue
        pi, pk, q = _ball_pairs(P, rg, g, key, g < 2, idx, Pg, cell, cg, hg, og, pi, pk, q)
    return pi[:q], pk[:q]


@njit
def _ball_pairs(P, rg, g, key, keyed, idx, Pg, cell, cells, head, order, pi, pk, q):
    """Append to ``pi, pk`` (``q`` used; grown as needed) the pairs (i, idx[t]) with ``Pg[t]``
    within ``rg[i, g]`` of ``P[i]``, from the cell grid of ``Pg`` (side ``cell``): the
    (2 m + 1)^3 cells around i's, m = ceil(r / cell), cells wholly beyond r skipped. With
    ``keyed``, only from the drone of larger ``key`` (ties: the lower index). As
    :func:`~skyform.geometry.neighbours.ball_at`, written out in one loop over the drones (a call
    per
    drone passing the grid's arrays costs more than most searches). Returns (pi, pk, q)."""
    n = P.shape[0]
    inv = 1.0 / cell
    buf = np.empty(Pg.shape[0], np.int64)  # one cell's drones
    for i in range(n):
        r = rg[i, g]
        if r <= 0.0:
            continue
        x, y, z = P[i, 0], P[i, 1], P[i, 2]
        ei = key[i]
        r2 = r * r
        rp = r + 1e-6  # (cells are pruned with a micrometre to spare: binning rounds)
        rp2 = rp * rp
        cx0 = np.int64(math.floor(x * inv))
        cy0 = np.int64(math.floor(y * inv))
        cz0 = np.int64(math.floor(z * inv))
        m = np.int64(math.ceil(r / cell))
        for ox in range(-m, m + 1):
            cx = cx0 + ox
            # distance from the point to the slab of cells cx (0 inside)
            gx = max(cx * cell - x, x - (cx + 1) * cell, 0.0)
            if gx * gx > rp2:
                continue
            for oy in range(-m, m + 1):
                cy = cy0 + oy
                gy = max(cy * cell - y, y - (cy + 1) * cell, 0.0)
                if gx * gx + gy * gy > rp2:
                    continue
                for oz in range(-m, m + 1):
                    cz = cz0 + oz
                    gz = max(cz * cell - z, z - (cz + 1) * cell, 0.0)
                    if gx * gx + gy * gy + gz * gz > rp2:
                        continue
                    for u in range(cell_members(cx, cy, cz, cells, head, order, buf, 0)):
                        t = buf[u]
                        k = idx[t]
                        if k == i:
                            continue
                        if keyed and (key[k] > ei or (key[k] == ei and k < i)):
                            continue  # moving drones: from the one of larger key
                        if sq_dist(x, y, z, Pg, t) <= r2:
                            if q == pi.shape[0]:
                                cap = 2 * q + 1024
                                pi2 = np.empty(cap, np.int64)
                                pk2 = np.empty(cap, np.int64)
                                pi2[:q] = pi[:q]
                                pk2[:q] = pk[:q]
                                pi, pk = pi2, pk2
                            pi[q] = i
                            pk[q] = k
                            q += 1
    return pi, pk, q


@njit
def _sub_grid(P, grp, g, cell):
    """The drones of group ``g``: their indices, positions and a cell grid of them."""
    m = 0
    for i in range(P.shape[0]):
        if grp[i] == g:
            m += 1
    idx = np.empty(m, np.int64)
    m = 0
    for i in range(P.shape[0]):
        if grp[i] == g:
            idx[m] = i
            m += 1
    Pg = np.empty((m, 3))
    for t in range(m):
        Pg[t, 0], Pg[t, 1], Pg[t, 2] = P[idx[t], 0], P[idx[t], 1], P[idx[t], 2]
    cells, head, order = _grid(Pg, cell)
    return idx, Pg, cells, head, order


@njit
def _collect_pairs(P, radius, cells, head, order, nb, nbc, kk, dd, verlet):
    """Pairs (i < k) within ``radius``, sorted by i: through the Verlet candidate lists
    (``verlet``: as :func:`~skyform.geometry.neighbours.near`, the cells where ``nbc[i] < 0``) or
    the
    cells alone (as :func:`~skyform.geometry.neighbours.ball`; ``radius`` <= the grid's cell). One
    sweep
    into a growing buffer. The searches are written out here rather than called per drone: a
    call passing the grid's arrays costs about 80 ns of reference counting, more than the
    search of a drone with a few candidates (measured: 45 us against 1.5 us for 250 drones).
    ``kk``, ``dd`` are unused (kept for the callers)."""
    n = P.shape[0]
    r2 = radius * radius
    buf = np.empty(n, np.int64)  # one cell's drones
    cap = 4 * n + 16
    pi = np.empty(cap, np.int64)
    pk = np.empty(cap, np.int64)
    q = 0
    for i in range(n):
        if q + n > cap:  # room for every drone of this one's search
            cap = 2 * cap + n
            pi2 = np.empty(cap, np.int64)
            pk2 = np.empty(cap, np.int64)
            pi2[:q] = pi[:q]
            pk2[:q] = pk[:q]
            pi, pk = pi2, pk2
        px = P[i, 0]
        py = P[i, 1]
        pz = P[i, 2]
        c = nbc[i] if verlet else -1
        q0 = q
        if c >= 0:
            for t in range(c):
                k = nb[i, t]
                if k <= i:
                    continue
                if sq_dist(px, py, pz, P, k) <= r2:
                    pi[q] = i
                    pk[q] = k
                    q += 1
        else:
            cx0 = cells[i, 0]
            cy0 = cells[i, 1]
            cz0 = cells[i, 2]
            for ox in range(-1, 2):
                for oy in range(-1, 2):
                    for oz in range(-1, 2):
                        c = cell_members(cx0 + ox, cy0 + oy, cz0 + oz, cells, head, order, buf, 0)
                        for u in range(c):
                            k = buf[u]
                            if k <= i:
                                continue
                            if sq_dist(px, py, pz, P, k) <= r2:
                                pi[q] = i
                                pk[q] = k
                                q += 1
        # one order of each drone's constraints whichever search found them (the projection
        # depends on it): by the other drone's index
        for x in range(q0 + 1, q):
            v = pk[x]
            y = x - 1
            while y >= q0 and pk[y] > v:
                pk[y + 1] = pk[y]
                y -= 1
            pk[y + 1] = v
    return pi[:q], pk[:q]


@njit
def _pairs_within(P, radius):
    """Pairs (i < k) within ``radius`` from a cell grid of their own, sorted by i."""
    n = P.shape[0]
    cells, head, order = _grid(P, radius)
    no_nb = np.empty((0, 0), np.int64)
    no_nbc = np.empty(0, np.int64)
    return _collect_pairs(
        P, radius, cells, head, order, no_nb, no_nbc, np.empty(n, np.int64), np.empty(n), False
    )


@njit
def _pairs_near(P, radius, grid, kk, dd):
    """Pairs (i < k) within ``radius`` from the planner's Verlet neighbour lists."""
    cells, head, order, nb, nbc = grid
    return _collect_pairs(P, radius, cells, head, order, nb, nbc, kk, dd, True)


@njit
def filter_step(P0, P, G, use_goals, use_targets, D, C, oi, of, poly, anticipate, use_held, held,
                counters, grid, kk, dd, rmax, aref, abi, abk, ameta, turns, sz):  # fmt: skip
    """The safety layer at the planner's motion filter hook (compiled; :func:`constrain` is its
    array interface). ``P0`` (n, 3) the positions now, feasible; ``P`` the desired next
    positions, replaced in place by safe ones; ``G`` each drone's current goal (the intent of
    the anticipation when ``use_goals``, else the desired steps; with ``use_targets`` it cuts
    each drone's anticipation horizon at its time to the goal, :func:`_horizons`). ``held`` (n,) and
    ``counters`` (3,) = interventions, deflections, held steps are updated (``held`` only when
    ``use_held``). ``grid`` (cells, head, order, nb, nbc) are the planner's neighbour lists,
    valid for pairs within ``rmax`` at ``P0`` (``kk``, ``dd`` (n,) scratch); the constraint pairs
    come from them when their radius is within ``rmax``, else from a grid of their own.
    ``aref, abi, abk, ameta``: the Verlet list of the anticipation (:func:`_verlet_pairs`).
    ``sz`` (0, 1]: the vertical scale of the downwash ellipsoid (1: a sphere); the pairs are
    kept ``D`` apart in the space squashed by it, and searched out to ``1 / sz`` times the
    sphere's radius (a squashed distance is at least ``sz`` times the true one).
    Returns the number of drones whose step the constraints changed."""
    n = P.shape[0]
    if n == 0:
        return 0
    v = np.empty((n, 3))
    vlen = np.empty(n)
    step = 0.0
    for i in range(n):
        a0, a1, a2 = P[i, 0] - P0[i, 0], P[i, 1] - P0[i, 1], P[i, 2] - P0[i, 2]
        v[i, 0], v[i, 1], v[i, 2] = a0, a1, a2
        vlen[i] = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        step = max(step, vlen[i])
    Q = P.copy()
    deflected = 0
    if anticipate and n >= 2:
        if use_goals:  # intent: toward the goal, at the desired step's length
            vi = np.zeros((n, 3))
            vi_len = np.zeros(n)
            for i in range(n):
                g0, g1, g2 = G[i, 0] - P0[i, 0], G[i, 1] - P0[i, 1], G[i, 2] - P0[i, 2]
                gl = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
                if gl > 1e-9:
                    f = vlen[i] / gl
                    vi[i, 0], vi[i, 1], vi[i, 2] = g0 * f, g1 * f, g2 * f
                    vi_len[i] = vlen[i]
        else:
            vi, vi_len = v, vlen
        hz = _horizons(P0, G, vlen, step, use_targets)
        if not FOLLOWERS_ANTICIPATE:
            for i in range(n):
                if not turns[i]:
                    hz[i] = 0.0  # no horizon: never turned, never turns another
        ai, ak = _candidates(P0, vi, vi_len, hz, CLOSING, ANTICIPATION_RADIUS, MISS,
                             D - 2.0 * BUFFER, aref, abi, abk, ameta)  # fmt: skip
        any_held = False
        if use_held:
            for i in range(n):
                if held[i] > 0.0:
                    any_held = True
                    break
        if ai.shape[0] or any_held:
            extra = np.zeros(n)
            if use_held:
                for i in range(n):
                    extra[i] = HELD_ANGLE * held[i]
            deflected = _deflect(P0, P, vi, ai, ak, ANTICIPATION_RADIUS, MAX_DEFLECTION, CLOSING,
                                 hz, MISS, extra, MAX_TURN, Q)  # fmt: skip
    pi = np.empty(0, np.int64)
    pk = np.empty(0, np.int64)
    radius = (D + 2.0 * step + 2 * BUFFER) / sz
    if n >= 2 and radius <= rmax:
        pi, pk = _pairs_near(P0, radius, grid, kk, dd)
    elif n >= 2:
        pi, pk = _pairs_within(P0, radius)
    changed = _constrain_kernel(P0, Q, G, pi, pk, D, C, oi, of, poly, DYKSTRA_SWEEPS, P, sz)
    counters[0] += changed
    counters[1] += deflected
    if use_held and anticipate:
        if changed:
            for i in range(n):
                w2 = 0.0
                g2 = 0.0
                for c in range(3):
                    w2 += (Q[i, c] - P0[i, c]) ** 2
                    g2 += (P[i, c] - P0[i, c]) ** 2
                blocked = w2 > 0.0 and g2 < 0.25 * w2  # held back: under half its length
                if blocked:
                    counters[2] += 1
                    held[i] = min(held[i] + HELD_RISE, 1.0)
                else:
                    held[i] = max(held[i] - HELD_DECAY, 0.0)
        else:
            for i in range(n):
                held[i] = max(held[i] - HELD_DECAY, 0.0)
    return changed


def verlet_cache(n: int, capacity: int = 0) -> tuple:
    """Buffers of the anticipation's Verlet list for n drones (capacity 0: none kept)."""
    return (np.zeros((n, 3)), np.zeros(capacity, np.int64), np.zeros(capacity, np.int64),
            np.zeros(4, np.int64))  # fmt: skip


def constrain(
    P: np.ndarray,
    Q: np.ndarray,
    obstacles: ObstacleArrays,
    min_distance: float,
    min_clearance: float,
    state: LayerState | None = None,
    anticipate: bool = True,
    goals: np.ndarray | None = None,
    targets: np.ndarray | None = None,
    turns: np.ndarray | None = None,
    vertical_scale: float = 1.0,
) -> tuple[np.ndarray, int]:
    """Next positions ``Q'`` (n, 3) and the number of drones the constraints changed: the array
    interface of :func:`filter_step`, the function the planner's compiled step runs.

    Parameters
    ----------
    P : (n, 3) positions now [m], feasible (pairs >= min_distance, clearances >= min_clearance,
        z >= 0).
    Q : (n, 3) desired next positions [m].
    obstacles : the solids (any shape of :mod:`skyform.geometry.obstacles`; convex).
    min_distance, min_clearance : the limits [m].
    state : counters and held-back state, updated in place (optional; without it no drone is
        turned for being held back).
    anticipate : turn steps right ahead of oncoming drones (see the module docstring).
    goals : (n, 3) each drone's current goal [m], optional. When given, "oncoming" is judged
        from the directions to the goals (at the desired step's length) instead of the desired
        steps themselves: drones of a formation bending round a solid together do not count.
    targets : (n, 3) each drone's current goal [m], optional (the planner passes its goals):
        a predicted collision later than the drone's time to reach it does not turn it (it
        stops there). With ``goals`` and no ``targets``, ``goals`` serve for both.
    turns : (n,) bool, the drones that take part in the anticipation (default all; the planner
        passes its leaders and independent drones: a formation's followers chase their slots).
    vertical_scale : ``min_distance / min_vertical_distance`` (``Limits.vertical_scale``): the
        pairs keep the downwash ellipsoid (default 1: a sphere).
    """
    P = np.ascontiguousarray(P, dtype=np.float64)
    out = np.array(Q, dtype=np.float64, order="C", copy=True)
    n = P.shape[0]
    if state is None:
        held, counters, use_held = np.zeros(n), np.zeros(3, np.int64), False
    else:
        if state.held.shape[0] != n:
            state.held = np.zeros(n)
        held, counters, use_held = state.held, state.counters, True
    tg = goals if goals is not None else targets  # (goals, when given, serve for both)
    G = P if tg is None else np.ascontiguousarray(tg, dtype=np.float64)
    o = ObstacleArrays.of(obstacles)
    tr = np.ones(n, np.bool_) if turns is None else np.ascontiguousarray(turns, dtype=np.bool_)
    grid = (np.zeros((n, 3), np.int64), np.zeros(2, np.int64), np.zeros(n, np.int64),
            np.zeros((n, 0), np.int64), np.full(n, -1, np.int64))  # fmt: skip
    changed = filter_step(
        P, out, G, goals is not None, tg is not None, float(min_distance), float(min_clearance),
        *o.table,
        bool(anticipate), use_held, held, counters, grid, np.empty(n, np.int64), np.empty(n),
        -1.0, *verlet_cache(0), tr, float(vertical_scale),
    )  # fmt: skip
    return out, int(changed)
