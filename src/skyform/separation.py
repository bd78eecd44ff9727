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
   ``ANTICIPATION_RADIUS`` ahead of it on a collision course turns its desired step to the right
   (about the vertical), by more the closer that drone is. Everyone keeping right makes opposed
   flows pass each other and a crowd form a roundabout before it jams.
2. **Constraints** from ``P`` only, so every drone's are its own (they never involve another
   drone's next position): for each pair within ``min_distance + 2 s`` (``s`` the longest step,
   pairs from a k-d tree) the buffered Voronoi half-space ``n . (x - m) >= min_distance / 2``
   (``n`` the unit vector from the other drone, ``m`` the midpoint); for each solid within
   ``min_clearance + s`` the half-space beyond the supporting plane at the closest point,
   buffered by ``min_clearance``; the ground ``z >= 0``.
3. **Projection**: the desired point is projected onto the intersection of its half-spaces by a
   few sweeps of Dykstra's algorithm, then pulled back to at most the desired step's length.
4. **Exact line search** from ``P_i`` (feasible): the largest fraction of the step toward the
   projected point that satisfies every half-space exactly. The result is feasible whatever the
   projection achieved; the projection only makes it slide instead of stop.

Everything is a pure function of arrays: :func:`constrain`. The plan's verdict is
:func:`plan_safety` (closest approach of linear motions, :func:`min_separation_continuous`, and
clearance along each segment, :func:`min_clearance_continuous`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.spatial import KDTree

from .obstacles import ObstacleArrays, clearance, clearance_normal_one

# [m] the planner keeps this much more than the limits, so that the timed curve (a spline through
# the iterations, a few centimetres off their chords) still passes `skyform check` at the limits
PLAN_MARGIN = 0.1
ANTICIPATION_RADIUS = 12.0  # [m] drones ahead within this make a drone keep right
MAX_DEFLECTION = math.radians(75.0)  # [rad] right turn of the desired step when one is close
CLOSING = 0.5  # closing speed, as a fraction of the step, from which a drone counts as oncoming
HELD_ANGLE = math.radians(90.0)  # [rad] extra right turn of a drone held back for a while
HELD_RISE, HELD_DECAY = 0.1, 0.05  # per iteration held back / free
MAX_TURN = math.radians(120.0)  # [rad] cap of the total right turn
MISS = 3.0  # [m] predicted miss distance below which it is on a collision course
VERLET_SKIN = 2.0  # [m] extra radius of the cached anticipation pairs
BUFFER = 1e-7  # [m] enforced on top of the limits, against rounding
DYKSTRA_SWEEPS = 12


@dataclass
class LayerState:
    """Counters kept across iterations (the planner holds one)."""

    interventions: int = 0  # drone-steps the constraints changed (shortened or slid)
    deflections: int = 0  # drone-steps turned right (anticipation or held back)
    held_steps: int = 0  # drone-steps the constraints held back to under half their length
    held: np.ndarray | None = None  # (n,) in [0, 1]: how long each drone has been held back
    verlet_ref: np.ndarray | None = None  # positions at the last anticipation pair query
    verlet_pairs: tuple | None = None  # the pairs found then (within radius + VERLET_SKIN)


# --- the layer's kernels -----------------------------------------------------------------------
@nb.njit(cache=True)
def _deflect(P, Q, V, pi, pk, radius, max_angle, closing_min, miss_max, extra, cap, out):
    """Anticipation: turn each drone's desired step right when another drone within ``radius``
    is ahead on a collision course. Writes the desired points to ``out``; returns the count."""
    n = P.shape[0]
    w = np.zeros(n)
    for e in range(pi.shape[0]):
        i, k = pi[e], pk[e]
        dx = P[k, 0] - P[i, 0]
        dy = P[k, 1] - P[i, 1]
        dz = P[k, 2] - P[i, 2]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        if dist >= radius or dist <= 0.0:
            continue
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
        if closing / dist < closing_min * max(sa, sb):
            continue
        tc = closing / w2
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


@nb.njit(cache=True)
def _constrain_kernel(P, Q, pi, pk, D, C, oi, of, poly, sweeps, out):
    """Constraints, projection and exact line search (see the module's docstring). Returns the
    number of drones whose step was changed."""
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
    for i in range(n):  # the ground z >= 0
        f = fill[i]
        A[f, 0], A[f, 1], A[f, 2] = 0.0, 0.0, 1.0
        B[f] = 0.0
        fill[i] += 1
    half = 0.5 * D + BUFFER
    for e in range(pi.shape[0]):
        i, k = pi[e], pk[e]
        ex = P[i, 0] - P[k, 0]
        ey = P[i, 1] - P[k, 1]
        ez = P[i, 2] - P[k, 2]
        L = math.sqrt(ex * ex + ey * ey + ez * ez)
        if L > 0.0:
            ex, ey, ez = ex / L, ey / L, ez / L
        else:
            ex, ey, ez = 1.0, 0.0, 0.0
        mx = 0.5 * (P[i, 0] + P[k, 0])
        my = 0.5 * (P[i, 1] + P[k, 1])
        mz = 0.5 * (P[i, 2] + P[k, 2])
        nm = ex * mx + ey * my + ez * mz
        f = fill[i]
        A[f, 0], A[f, 1], A[f, 2] = ex, ey, ez
        B[f] = nm + half
        fill[i] += 1
        f = fill[k]
        A[f, 0], A[f, 1], A[f, 2] = -ex, -ey, -ez
        B[f] = -nm + half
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
        nc = a1 - a0
        inc = np.zeros((nc, 3))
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


@nb.njit(cache=True)
def _flow_flags(v, vlen, closing):
    """odd, at rest, plain (moving, not odd) flags and their counts; see _oncoming_candidates."""
    n = v.shape[0]
    c0, c1, c2 = np.median(v[:, 0]), np.median(v[:, 1]), np.median(v[:, 2])
    odd = np.zeros(n, np.bool_)
    rest = np.zeros(n, np.bool_)
    plain = np.zeros(n, np.bool_)
    no = nr = npl = 0
    for i in range(n):
        if vlen[i] <= 0.0:
            rest[i] = True
            nr += 1
            continue
        d = math.sqrt((v[i, 0] - c0) ** 2 + (v[i, 1] - c1) ** 2 + (v[i, 2] - c2) ** 2)
        if d >= 0.5 * closing * vlen[i]:
            odd[i] = True
            no += 1
        else:
            plain[i] = True
            npl += 1
    return odd, rest, plain, no, nr, npl


def _all_within(P, tree, state: LayerState | None) -> tuple[np.ndarray, np.ndarray]:
    """Pairs within ANTICIPATION_RADIUS (and some beyond): a Verlet list kept in ``state``,
    queried at the radius + VERLET_SKIN and reused while no drone has moved more than half the
    skin from where it was then (a pair now within the radius was within radius + skin then)."""
    if state is not None and state.verlet_ref is not None:
        ref = state.verlet_ref
        if ref.shape == P.shape:
            d = P - ref
            if float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d)))) <= 0.5 * VERLET_SKIN:
                return state.verlet_pairs
    r = ANTICIPATION_RADIUS + (VERLET_SKIN if state is not None else 0.0)
    pr = tree.query_pairs(r, output_type="ndarray").reshape(-1, 2)
    out = pr[:, 0].astype(np.int64), pr[:, 1].astype(np.int64)
    if state is not None:
        state.verlet_ref = P.copy()
        state.verlet_pairs = out
    return out


def _oncoming_candidates(P, v, vlen, tree, state=None) -> tuple[np.ndarray, np.ndarray]:
    """Pairs within ANTICIPATION_RADIUS that can pass the closing test of :func:`_deflect`.

    That test needs ``|v_i - v_k| >= CLOSING max(|v_i|, |v_k|) > 0``. With ``c`` the median
    desired step, a moving drone is *odd* when ``|v_i - c| >= CLOSING / 2 |v_i|``. Two moving
    drones that are not odd have ``|v_i - v_k| < CLOSING / 2 (|v_i| + |v_k|)`` and fail the test;
    two drones at rest have ``v_i - v_k = 0``. So only the pairs of an odd drone with any other,
    and of a moving drone with one at rest, are searched: in a formation flying together, few.
    Pairs may come twice; :func:`_deflect` is idempotent for them."""
    n = P.shape[0]
    odd, rest, plain, n_odd, n_rest, n_plain = _flow_flags(v, vlen, CLOSING)
    if n_odd == n or (n_odd + n_rest == n and n_plain == 0 and n_odd):
        return _all_within(P, tree, state)
    out_i, out_k = [], []
    if n_odd:
        idx = np.nonzero(odd)[0]
        m = KDTree(P[idx]).sparse_distance_matrix(tree, ANTICIPATION_RADIUS, output_type="ndarray")
        i, j = idx[m["i"]], m["j"]
        keep = i != j
        out_i.append(i[keep])
        out_k.append(j[keep])
    if n_rest and n_plain:
        a_idx, b_idx = np.nonzero(plain)[0], np.nonzero(rest)[0]
        m = KDTree(P[a_idx]).sparse_distance_matrix(
            KDTree(P[b_idx]), ANTICIPATION_RADIUS, output_type="ndarray"
        )
        out_i.append(a_idx[m["i"]])
        out_k.append(b_idx[m["j"]])
    if not out_i:
        return _EMPTY_I, _EMPTY_I
    return np.concatenate(out_i).astype(np.int64), np.concatenate(out_k).astype(np.int64)


def constrain(
    P: np.ndarray,
    Q: np.ndarray,
    obstacles: ObstacleArrays,
    min_distance: float,
    min_clearance: float,
    state: LayerState | None = None,
    anticipate: bool = True,
    goals: np.ndarray | None = None,
) -> tuple[np.ndarray, int]:
    """Next positions ``Q'`` (n, 3) and the number of drones the constraints changed.

    Parameters
    ----------
    P : (n, 3) positions now [m], feasible (pairs >= min_distance, clearances >= min_clearance,
        z >= 0).
    Q : (n, 3) desired next positions [m].
    obstacles : the solids (vertical cylinders and cones standing on z = 0).
    min_distance, min_clearance : the limits [m].
    state : counters updated in place (optional).
    anticipate : turn steps right ahead of oncoming drones (see the module docstring).
    goals : (n, 3) each drone's current goal [m], optional. When given, "oncoming" is judged
        from the directions to the goals (at the desired step's length) instead of the desired
        steps themselves: drones of a formation bending round a solid together do not count.
    """
    P = np.ascontiguousarray(P, dtype=np.float64)
    Q = np.ascontiguousarray(Q, dtype=np.float64)
    n = P.shape[0]
    out = np.empty_like(Q)
    if n == 0:
        return out, 0
    v = Q - P
    vlen = np.sqrt(np.einsum("ij,ij->i", v, v))
    step = float(vlen.max())
    pair_radius = min_distance + 2.0 * step + 2 * BUFFER
    tree = KDTree(P) if n >= 2 else None
    deflected = 0
    held = None
    if anticipate and state is not None:
        if state.held is None or state.held.shape[0] != n:
            state.held = np.zeros(n)
        held = state.held
    if anticipate and tree is not None:
        if goals is None:
            vi, vi_len = v, vlen
        else:  # intent: toward the goal, at the desired step's length
            gd = np.asarray(goals, dtype=np.float64) - P
            gl = np.sqrt(np.einsum("ij,ij->i", gd, gd))
            vi = gd * np.divide(vlen, gl, out=np.zeros_like(gl), where=gl > 1e-9)[:, None]
            vi_len = np.where(gl > 1e-9, vlen, 0.0)
            vi = np.ascontiguousarray(vi)
        ai, ak = _oncoming_candidates(P, vi, vi_len, tree, state)
        if ai.size or (held is not None and held.any()):
            want = np.empty_like(Q)
            extra = HELD_ANGLE * held if held is not None else np.zeros(n)
            deflected = _deflect(
                P,
                Q,
                vi,
                ai,
                ak,
                ANTICIPATION_RADIUS,
                MAX_DEFLECTION,
                CLOSING,
                MISS,
                extra,
                MAX_TURN,
                want,
            )
            Q = want
    if tree is not None:
        pr = tree.query_pairs(pair_radius, output_type="ndarray").reshape(-1, 2)
        pi, pk = pr[:, 0].astype(np.int64), pr[:, 1].astype(np.int64)
    else:
        pi = pk = _EMPTY_I
    o = ObstacleArrays.of(obstacles)
    changed = _constrain_kernel(
        P,
        Q,
        pi,
        pk,
        float(min_distance),
        float(min_clearance),
        *o.table,
        DYKSTRA_SWEEPS,
        out,
    )
    if state is not None:
        state.interventions += int(changed)
        state.deflections += int(deflected)
        if held is not None and changed:
            # held back: the step kept under half its desired length
            want2 = np.einsum("ij,ij->i", Q - P, Q - P)
            got2 = np.einsum("ij,ij->i", out - P, out - P)
            blocked = (want2 > 0) & (got2 < 0.25 * want2)
            state.held_steps += int(np.count_nonzero(blocked))
            held += np.where(blocked, HELD_RISE, -HELD_DECAY)
            np.clip(held, 0.0, 1.0, out=held)
        elif held is not None and held.any():
            held -= HELD_DECAY
            np.clip(held, 0.0, 1.0, out=held)
    return out, int(changed)


# --- continuous-time measurements --------------------------------------------------------------
@nb.njit(cache=True)
def _closest_linear(traj, t0, t1, ci, ck, best, bi, bk, bt):
    """Closest approach of drones ci[e], ck[e] moving linearly between consecutive frames
    t0..t1 (segments t0 -> t0+1, ..., t1-1 -> t1); updates best (1,) and its pair/frame."""
    for t in range(t0, t1):
        for e in range(ci.shape[0]):
            i, k = ci[e], ck[e]
            r0x = traj[t, i, 0] - traj[t, k, 0]
            r0y = traj[t, i, 1] - traj[t, k, 1]
            r0z = traj[t, i, 2] - traj[t, k, 2]
            vx = (traj[t + 1, i, 0] - traj[t + 1, k, 0]) - r0x
            vy = (traj[t + 1, i, 1] - traj[t + 1, k, 1]) - r0y
            vz = (traj[t + 1, i, 2] - traj[t + 1, k, 2]) - r0z
            v2 = vx * vx + vy * vy + vz * vz
            u = 0.0
            if v2 > 0.0:
                u = -(r0x * vx + r0y * vy + r0z * vz) / v2
                u = min(max(u, 0.0), 1.0)
            x, y, z = r0x + u * vx, r0y + u * vy, r0z + u * vz
            d = math.sqrt(x * x + y * y + z * z)
            if d < best[0]:
                best[0] = d
                bi[0], bk[0], bt[0] = i, k, t


def min_separation_continuous(traj: np.ndarray, window: int = 16) -> tuple[float, int, int, int]:
    """Exact smallest distance between two drones over a plan flown as straight segments between
    consecutive frames (all drones together), and where: ``(distance, i, k, frame)``, the frame
    the segment starts at. ``(inf, -1, -1, -1)`` for fewer than two drones.

    Pairs from a k-d tree per window of frames: a pair closer than the best so far ``U``
    anywhere in a window was within ``U + 2 D`` at its first frame (``D`` the largest
    displacement of any drone from that frame within the window). Never an n x n matrix.
    """
    traj = np.ascontiguousarray(traj, dtype=np.float64)
    f, n = traj.shape[0], traj.shape[1]
    if n < 2:
        return math.inf, -1, -1, -1
    dd, ii = KDTree(traj[0]).query(traj[0], k=2)
    best = np.array([float(dd[:, 1].min())])
    bi, bk, bt = np.array([-1]), np.array([-1]), np.array([-1])
    j = int(np.argmin(dd[:, 1]))
    bi[0], bk[0], bt[0] = min(j, int(ii[j, 1])), max(j, int(ii[j, 1])), 0
    if f == 1:
        return float(best[0]), int(bi[0]), int(bk[0]), 0
    for a in range(0, f - 1, window):
        b = min(a + window, f - 1)
        disp = traj[a : b + 1] - traj[a]
        dmax = float(np.sqrt(np.max(np.einsum("tij,tij->ti", disp, disp))))
        pr = KDTree(traj[a]).query_pairs(best[0] + 2 * dmax, output_type="ndarray")
        pr = pr.reshape(-1, 2)
        if pr.shape[0]:
            ci = pr[:, 0].astype(np.int64)
            ck = pr[:, 1].astype(np.int64)
            _closest_linear(traj, a, b, ci, ck, best, bi, bk, bt)
    return float(best[0]), int(bi[0]), int(bk[0]), int(bt[0])


@nb.njit(cache=True)
def _segment_clearance(traj, oi, of, poly, floor, best, bi, bj, bt, loose):
    """Lower bound of the clearance of every drone's straight segment from every solid; only
    segments whose Lipschitz bound falls below ``floor`` are minimised (golden section: the
    distance to a convex solid is convex along a line; the result is the bracket's value minus
    the bracket's length, so a rigorous lower bound)."""
    f, n, m = traj.shape[0], traj.shape[1], oi.shape[0]
    gr = (math.sqrt(5.0) - 1.0) / 2.0
    for t in range(f - 1):
        for i in range(n):
            ax, ay, az = traj[t, i, 0], traj[t, i, 1], traj[t, i, 2]
            ux = traj[t + 1, i, 0] - ax
            uy = traj[t + 1, i, 1] - ay
            uz = traj[t + 1, i, 2] - az
            L = math.sqrt(ux * ux + uy * uy + uz * uz)
            for j in range(m):
                ca = clearance_normal_one(oi, of, poly, j, ax, ay, az)[0]
                cb = clearance_normal_one(oi, of, poly, j, ax + ux, ay + uy, az + uz)[0]
                low = 0.5 * (ca + cb - L)
                if low >= min(floor, best[0]):
                    if low < loose[0]:  # not resolved: its chord bound stands for it
                        loose[0] = low
                        loose[1], loose[2], loose[3] = i, j, t
                    continue
                lo, hi = 0.0, 1.0
                x1 = hi - gr * (hi - lo)
                x2 = lo + gr * (hi - lo)
                f1 = clearance_normal_one(
                    oi, of, poly, j, ax + x1 * ux, ay + x1 * uy, az + x1 * uz
                )[0]
                f2 = clearance_normal_one(
                    oi, of, poly, j, ax + x2 * ux, ay + x2 * uy, az + x2 * uz
                )[0]
                for _ in range(60):
                    if f1 <= f2:
                        hi, x2, f2 = x2, x1, f1
                        x1 = hi - gr * (hi - lo)
                        f1 = clearance_normal_one(
                            oi, of, poly, j, ax + x1 * ux, ay + x1 * uy, az + x1 * uz
                        )[0]
                    else:
                        lo, x1, f1 = x1, x2, f2
                        x2 = lo + gr * (hi - lo)
                        f2 = clearance_normal_one(
                            oi, of, poly, j, ax + x2 * ux, ay + x2 * uy, az + x2 * uz
                        )[0]
                v = min(f1, f2, ca, cb) - L * (hi - lo)
                if v < best[0]:
                    best[0] = v
                    bi[0], bj[0], bt[0] = i, j, t


def min_clearance_continuous(
    traj: np.ndarray, obstacles, floor: float = math.inf
) -> tuple[float, int, int, int]:
    """A rigorous lower bound of the smallest clearance [m] of any drone's straight segment from
    any solid, and where: ``(clearance, drone, obstacle, frame)``. Only values below ``floor``
    are resolved exactly; above it the result may be a looser bound that is still >= floor.
    ``(inf, -1, -1, -1)`` without obstacles."""
    o = ObstacleArrays.of(obstacles)
    if o.m == 0 or traj.shape[1] == 0:
        return math.inf, -1, -1, -1
    traj = np.ascontiguousarray(traj, dtype=np.float64)
    best = np.array([math.inf])
    bi, bj, bt = np.array([-1]), np.array([-1]), np.array([-1])
    if traj.shape[0] == 1:
        c = clearance(traj[0], o)
        idx = np.unravel_index(int(np.argmin(c)), c.shape)
        return float(c[idx]), int(idx[0]), int(idx[1]), 0
    loose = np.array([math.inf, -1.0, -1.0, -1.0])
    _segment_clearance(traj, *o.table, float(floor), best, bi, bj, bt, loose)
    if loose[0] < best[0]:  # nothing resolved (all above floor): the smallest chord bound
        return float(loose[0]), int(loose[1]), int(loose[2]), int(loose[3])
    return float(best[0]), int(bi[0]), int(bj[0]), int(bt[0])


def plan_safety(result, min_distance: float, min_clearance: float) -> dict:
    """The plan's verdict, flown as straight segments between iterations: ``safe``, the closest
    pair and clearance in continuous time, and where the worst are."""
    traj = result.trajectory
    names = result.setup.names
    d, i, k, t = min_separation_continuous(traj)
    c, ci, cj, ct = min_clearance_continuous(traj, result.setup.obstacles, floor=min_clearance)
    ground = float(traj[..., 2].min()) if traj.size else 0.0
    safe = (d >= min_distance - 1e-9) and (c >= min_clearance - 1e-9) and ground >= -1e-12
    out = {
        "safe": bool(safe),
        "min_separation_continuous_m": None if not math.isfinite(d) else round(d, 6),
        "worst_pair": None if i < 0 else [names[i], names[k], t],
        "min_clearance_continuous_m": None if not math.isfinite(c) else round(c, 6),
        "worst_clearance": None if ci < 0 else [names[ci], cj, ct],
        "min_distance_limit_m": float(min_distance),
        "min_clearance_limit_m": float(min_clearance),
    }
    return out
