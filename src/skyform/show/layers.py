"""Layers along a normal: a transition in three synchronised phases (docs/method.md,
"Transitions at scale", "Layers along the normal").

For a unit direction ``n`` (the normal of a planar formation, or z) every moving drone i takes
a level ``l_i = c0 + j_i h`` on a lattice ``h = min_distance + 2 MARGIN`` apart along n:

1. every moving drone flies along n from its start a_i to ``P(a_i) + l_i n`` (P: the part
   across n), all with one common progress;
2. every moving drone flies across n, at its level, to ``P(b_i) + l_i n``, one common progress;
3. every moving drone flies along n to its point b_i, one common progress.

Drones that do not move rest throughout. The levels (:func:`skyform.show.straight.
greedy_levels`, a greedy colouring) keep, for two drones of one level, their phase-2 lines
(synchronised, across n) ``min_distance + MARGIN`` apart, keep a level off a drone at rest whose
position a phase-2 line passes, and keep the order along n of two drones closer than that across
n at the start (phase 1) or at the end (phase 3). Every pair then keeps its distance in each
phase (the proof is in method.md); the exact pair check of the sampled motions
(:func:`skyform.show.straight.conflicts`) stays the final word, with the solids' clearance and
the altitude limits, since starts and points are planar only up to rounding in general.

The separation is the downwash ellipsoid's (``limits.min_vertical_distance``): the levels are
built for the squashed positions (:mod:`skyform.core.downwash`), where it is a sphere, and the
waypoints mapped back (a linear map: the phases stay straight, synchronised legs).

Parting around a solid (:func:`part_ways`, :func:`parted_lines`): where one solid blocks the
synchronised lines, each side of it flies as one body, shifted sideways past the solid and
back, leg by leg with one common progress, so the drones of one side keep their lines'
relative motions; along z the layers' level flight is parted the same way when every level of
some drone crosses the solid (docs/method.md, "Parting around a solid").
"""

from __future__ import annotations

import json
import math

import numpy as np
from scipy.spatial import KDTree

from skyform.core.downwash import squash
from skyform.geometry.obstacles import ObstacleArrays
from skyform.show import straight as st
from skyform.show.transitions import closest_approach

PLANAR_TOL = 0.25  # [m] (times min_distance) largest distance from the plane for the normal
MAX_LEVELS = 400  # levels on either side at most
AXES = ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
GAPS = (1, 2, 3)  # lattices h, h / 2, h / 3 apart (pairs that must differ: g steps apart)
SHIFTS = (0.0, 0.25, 0.5, 0.75, 1.0)  # shares of the room for a common shift in phase 2
# levels a drone may be moved off its own, tried in turn (the last: any)
REACH = (1, 2, 3, 4, 5, 6, 8, 10, 13, 16, 20, 25, 32, 2 * MAX_LEVELS + 1)
MERGE_MAX = 3000  # drones at most for which the merged (unproven) variants are tried
VARIANTS = (("three phases", [0, 1, 2, 3]), ("out and across as one leg", [0, 2, 3]),
            ("across and in as one leg", [0, 1, 3]))  # fmt: skip
TOWARD = "three phases, each drone toward its point"  # phase 2 ends on end_levels


def plane_normal(points: np.ndarray, tol: float) -> np.ndarray | None:
    """The unit normal (3,) of the plane through ``points`` (k, 3) [m] (the least singular
    direction), or None when some point is farther than ``tol``
    [m] from that plane (or the points are collinear or fewer than 3). Its sign: z > 0, else
    y > 0, else x > 0."""
    p = np.asarray(points, dtype=np.float64)
    if p.shape[0] < 3:
        return None
    c = p - p.mean(axis=0)
    _, sv, vt = np.linalg.svd(c, full_matrices=False)
    if sv.size < 3 or sv[1] <= 1e-9 * max(1.0, sv[0]):
        return None
    n = vt[2]
    if float(np.abs(c @ n).max()) > tol:
        return None
    lead = next((c for c in (n[2], n[1], n[0]) if abs(c) > 1e-9), 1.0)
    return -n if lead < 0 else n


def candidate_normals(A: np.ndarray, B: np.ndarray, min_distance: float, first=None):
    """Directions to try the layers along: ``first`` (given), the normal of the starts and
    points together, of the starts, of the points (where they are planar), then z, x and y;
    each once."""
    out: list[np.ndarray] = [np.asarray(v, dtype=np.float64) for v in (first or [])]
    tol = PLANAR_TOL * min_distance
    for pts in (np.vstack([A, B]), A, B):
        pn = plane_normal(pts, tol)
        if pn is not None:
            out.append(pn)
    out += [np.array(v, dtype=np.float64) for v in AXES]
    uniq: list[np.ndarray] = []
    for v in out:
        if all(abs(float(v @ u)) < 1 - 1e-6 for u in uniq):
            uniq.append(v / np.linalg.norm(v))
    return uniq


def _csr(n: int, rows: np.ndarray, cols: np.ndarray):
    order = np.argsort(rows, kind="stable")
    ptr = np.searchsorted(rows[order], np.arange(n + 1)).astype(np.int64)
    return ptr, cols[order].astype(np.int64)


def levels_along(A: np.ndarray, B: np.ndarray, normal: np.ndarray, h: float, hi: float,
                 zrange: tuple[float, float] | None = None, solid=None,
                 across: list | None = None, stacked: bool = False):  # fmt: skip
    """Levels along ``normal`` for the three-phase transition A -> B (squashed positions).

    The lattice is ``h / g`` apart for g in :data:`GAPS`; two drones whose phase-2 lines come
    within ``hi`` (or that keep their order, phases 1 and 3) are then at least g steps (h)
    apart. Returns (levels (n,) [m] along the normal, NaN for a drone at rest; or None when no
    lattice gives every drone a level) and the lattice's step [m]; of the lattices the one
    whose phases along n are shortest (the largest move off the own level, out and back in).
    ``solid``: (blocked, reach): ``blocked(idx (q,), levels (L,) [m])`` -> (q, L) bool, the
    levels at which a drone's three legs would pass too close to a solid (those levels are
    forbidden to it; only the lattice h apart is tried, within ``reach`` [m] of the starts
    and points along n).
    ``across``: phase 2 flown as the legs [(P0, P1), ...] (n, 3) each instead of PA -> PB
    (its projection parted around a solid, :func:`part_ways`): rule (A) then holds for the
    pairs whose lines come within ``hi`` on some leg.
    ``stacked``: a fourth order of the greedy pass, every drone after the drones whose level
    must be below its own (the depth of the phase-1/3 order, then as the first order): with a
    floor on many drones' levels (a start beside drones at rest, as in a wall whose rows are
    ``min_vertical_distance`` apart under the downwash ellipsoid) a drone placed at the floor
    before a drone that must be below it leaves that one no level.
    """
    n = A.shape[0]
    nrm = np.asarray(normal, dtype=np.float64)
    u, w = A @ nrm, B @ nrm
    PA, PB = A - u[:, None] * nrm, B - w[:, None] * nrm
    moving = np.sqrt(((B - A) ** 2).sum(axis=1)) > 1e-9
    mov = np.nonzero(moving)[0]
    rest = np.nonzero(~moving)[0]
    c0 = float(np.median(u[mov]))
    # phase 2: lines across n, synchronised; pairs that come within hi
    if across is None:
        pairs, _, _ = closest_approach(PA, PB, hi)
    else:
        leg_pairs = [closest_approach(p0 - (p0 @ nrm)[:, None] * nrm,
                                      p1 - (p1 @ nrm)[:, None] * nrm, hi)[0]
                     for p0, p1 in across]  # fmt: skip
        pairs = np.unique(np.concatenate(leg_pairs).reshape(-1, 2), axis=0)
    i, k = (pairs[:, 0], pairs[:, 1]) if pairs.size else (np.empty(0, np.intp),) * 2
    # a drone at rest forbids the lattice levels within hi of its own position along n to a
    # moving drone whose line passes it: two pseudo-drones n + r, n + R + r hold levels whose
    # stamps cover those
    N = n + 2 * rest.size
    rpos = np.full(n, -1, np.int64)
    rpos[rest] = np.arange(rest.size)
    mm = moving[i] & moving[k]
    mr = moving[i] & ~moving[k]
    rm = ~moving[i] & moving[k]
    src = [i[mm], k[mm]]
    dst = [k[mm], i[mm]]
    for mv, rs in ((i[mr], k[mr]), (k[rm], i[rm])):
        for slot in (0, rest.size):
            src.append(mv)
            dst.append(n + slot + rpos[rs])
    # phases 1 and 3: pairs closer than hi across n at the start (or the end) keep their order
    # along n (a drone at rest bounds the levels of a moving one instead)
    below_r, below_c = [], []
    rest_lo: list[tuple[np.ndarray, np.ndarray]] = []  # (moving drone, bound along n)
    rest_hi: list[tuple[np.ndarray, np.ndarray]] = []
    for P, x in ((PA, u), (PB, w)):
        sp = KDTree(P).query_pairs(hi, output_type="ndarray").reshape(-1, 2)
        if sp.shape[0] == 0:
            continue
        p, q = sp[:, 0], sp[:, 1]
        both = moving[p] & moving[q]
        same = both & (np.abs(x[p] - x[q]) <= 1e-9)
        src += [p[same], q[same]]  # level with each other: distinct levels
        dst += [q[same], p[same]]
        order = both & ~same
        below_r.append(np.where(x[p] < x[q], q, p)[order])  # its level is above ...
        below_c.append(np.where(x[p] < x[q], p, q)[order])  # ... this one's
        for mv, rs in ((p, q), (q, p)):
            sel = moving[mv] & ~moving[rs]
            mv_, rs_ = mv[sel], rs[sel]
            up = x[mv_] >= u[rs_]  # the moving drone stays on its side of the drone at rest
            rest_lo.append((mv_[up], u[rs_[up]] + hi))
            rest_hi.append((mv_[~up], u[rs_[~up]] - hi))
    src_a = np.concatenate(src).astype(np.int64) if src else np.empty(0, np.int64)
    dst_a = np.concatenate(dst).astype(np.int64) if dst else np.empty(0, np.int64)
    br = np.concatenate(below_r).astype(np.int64) if below_r else np.empty(0, np.int64)
    bc = np.concatenate(below_c).astype(np.int64) if below_c else np.empty(0, np.int64)
    degree = np.diff(_csr(N, src_a, dst_a)[0])
    depth = st.precedence_depth(n, np.column_stack([bc, br])) if stacked else np.zeros(n)
    best = None
    for gap in GAPS if solid is None else GAPS[:1]:
        hs = h / gap
        lev = (u - c0) / hs
        pref = np.rint(lev).astype(np.int64)
        if zrange is not None:  # n is z: the levels keep within the altitude range
            gmin = max(-MAX_LEVELS * gap, math.ceil((zrange[0] - c0) / hs))
            gmax = min(MAX_LEVELS * gap, math.floor((zrange[1] - c0) / hs))
        else:
            gmin, gmax = -MAX_LEVELS * gap, MAX_LEVELS * gap
        src_g, dst_g, fixed = [src_a], [dst_a], [np.empty(0, np.int64)]
        if solid is not None:  # levels whose legs pass too close to a solid: pseudo-drones
            span = (
                float(np.concatenate([u[mov], w[mov]]).min()),
                float(np.concatenate([u[mov], w[mov]]).max()),
            )
            gmin = max(gmin, math.floor((span[0] - solid[1] - c0) / hs))
            gmax = min(gmax, math.ceil((span[1] + solid[1] - c0) / hs))
            js = np.arange(gmin, gmax + 1, dtype=np.int64)
            bad = solid[0](mov, c0 + js * hs) if js.size else np.zeros((mov.size, 0), bool)
            di, dj = np.nonzero(bad)
            pseudo = N + np.arange(di.size, dtype=np.int64)
            src_g.append(mov[di].astype(np.int64))
            dst_g.append(pseudo)
            fixed.append(js[dj])
        if gmin > gmax:
            continue
        fx = np.concatenate(fixed)
        NG = N + fx.size
        nb_ptr, nb_idx = _csr(NG, np.concatenate(src_g), np.concatenate(dst_g))
        below_ptr, below_idx = _csr(NG, br, bc)
        above_ptr, above_idx = _csr(NG, bc, br)
        pad = np.zeros(NG - n, np.int64)
        jlo = np.full(n, gmin, np.int64)
        jhi = np.full(n, gmax, np.int64)
        for mv_, bound in rest_lo:
            np.maximum.at(jlo, mv_, np.ceil((bound - c0) / hs).astype(np.int64))
        for mv_, bound in rest_hi:
            np.minimum.at(jhi, mv_, np.floor((bound - c0) / hs).astype(np.int64))
        level = np.full(NG, st.NO_LEVEL, np.int64)
        xr, r = (u[rest] - c0) / hs, hi / hs
        f_lo = np.floor(xr - r).astype(np.int64) + 1  # the levels within hi: f_lo .. f_hi
        f_hi = np.ceil(xr + r).astype(np.int64) - 1
        q1 = np.minimum(f_lo + gap - 1, f_hi)
        q2 = np.maximum(f_hi - gap + 1, f_lo)
        level[n : n + rest.size] = q1
        level[n + rest.size : N] = np.where(q2 != q1, q2, st.NO_LEVEL)
        level[N:] = fx
        # three orders of the greedy pass (the lowest first, the highest first, the most
        # conflicted first); kept: the one whose phases along n are shortest
        orders = [mov[np.lexsort((-degree[mov], lev[mov]))],
                  mov[np.lexsort((-degree[mov], -lev[mov]))],
                  mov[np.lexsort((lev[mov], -degree[mov]))]]  # fmt: skip
        if stacked:
            orders.append(mov[np.lexsort((-degree[mov], lev[mov], depth[mov]))])
        pref_x = np.concatenate([pref, pad])
        found = None
        for reach in REACH:  # the fewest steps a drone is moved off its own level
            lo_r = np.concatenate([np.maximum(jlo, pref - reach * gap), pad])
            hi_r = np.concatenate([np.minimum(jhi, pref + reach * gap), pad])
            for order in orders:
                got = st.greedy_levels(order.astype(np.int64), pref_x, level.copy(), nb_ptr,
                                       nb_idx, below_ptr, below_idx, above_ptr, above_idx, lo_r,
                                       hi_r, int(gmin), int(gmax), int(gap))[:n]  # fmt: skip
                if (got[mov] == st.NO_LEVEL).any():
                    continue
                ell = c0 + got[mov] * hs
                cost = float(np.abs(ell - u[mov]).max() + np.abs(ell - w[mov]).max())
                if found is None or cost < found[0]:
                    found = (cost, got)
            if found is not None:
                break
        if found is not None and (best is None or found[0] < best[0] - 1e-9):
            best = (found[0], found[1], hs)
    if best is None:
        return None, h
    out = np.full(n, np.nan)
    out[mov] = c0 + best[1][mov] * best[2]
    return out, best[2]


def layer_ways(A: np.ndarray, B: np.ndarray, normal: np.ndarray, levels: np.ndarray,
               shift: float = 0.0, ends: np.ndarray | None = None):  # fmt: skip
    """Waypoints (n, 4, 3) of the three phases (squashed): a, P(a) + l n, P(b) + (l + shift)
    n, b; a drone at rest (level NaN) stays at a. ``shift``: every drone's phase 2 also moves
    ``shift`` [m] along n (the same for all: their relative motions are the level flight's).
    ``ends`` (n,) [m]: each drone's own level at the end of phase 2 instead (:func:`end_levels`)."""
    nrm = np.asarray(normal, dtype=np.float64)
    u, w = A @ nrm, B @ nrm
    rest = np.isnan(levels)
    lv = np.where(rest, 0.0, levels)
    m1 = A + (lv - u)[:, None] * nrm
    e = lv + shift if ends is None else np.where(rest, 0.0, ends)
    m2 = B + (e - w)[:, None] * nrm
    m1[rest], m2[rest] = A[rest], A[rest]
    return np.stack([A, m1, m2, B], axis=1)


def end_pairs(A: np.ndarray, B: np.ndarray, normal: np.ndarray, hi: float) -> np.ndarray:
    """(p, 2) the pairs that :func:`end_levels` keeps in order: their lines across ``normal``
    come within ``hi`` (rule (A)), or they are closer than ``hi`` across it at the end (rule
    (B))."""
    nrm = np.asarray(normal, dtype=np.float64)
    PA, PB = A - (A @ nrm)[:, None] * nrm, B - (B @ nrm)[:, None] * nrm
    pairs, _, _ = closest_approach(PA, PB, hi)
    end = KDTree(PB).query_pairs(hi, output_type="ndarray").reshape(-1, 2)
    return np.concatenate([np.asarray(pairs, np.intp).reshape(-1, 2), end.astype(np.intp)])


def end_levels(B: np.ndarray, normal: np.ndarray, levels: np.ndarray, pr: np.ndarray,
               h: float, reach: float = math.inf) -> np.ndarray | None:  # fmt: skip
    """Each moving drone's own level [m] along ``normal`` at the end of phase 2, as near its
    point as the layers' rules allow and at most ``reach`` [m] from its level (docs/method.md,
    "Each drone toward its point"): when every point lies on the same side of its drone's
    level (none at rest), with the points below, m_q = max(w_q, l_q - reach, max over the
    pairs p below q of m_p + h), the pairs ``pr`` being those bound by rule (A) or by rule (B)
    at the end (:func:`end_pairs`): each
    keeps the order of its levels and stays ``h`` apart, and no drone passes its point. The
    longest path over those pairs in the levels' order, relaxed over the pairs at once (as
    many rounds as the longest chain). None otherwise."""
    w = B @ np.asarray(normal, dtype=np.float64)
    if np.isnan(levels).any():
        return None
    d = w - levels
    sgn = 1.0 if (d < 0).all() else -1.0 if (d > 0).all() else 0.0
    if sgn == 0.0:
        return None
    lv, wy = sgn * levels, sgn * w  # the points below their levels
    if pr.shape[0] and (np.abs(lv[pr[:, 0]] - lv[pr[:, 1]]) < h - 1e-6).any():
        return None  # not the layers' levels (rules (A) and (B) keep such pairs h apart)
    low = np.where(lv[pr[:, 0]] < lv[pr[:, 1]], pr[:, 0], pr[:, 1])
    up = np.where(lv[pr[:, 0]] < lv[pr[:, 1]], pr[:, 1], pr[:, 0])
    base = np.maximum(wy, lv - reach)
    m = base.copy()
    for _ in range(levels.size + 1):  # a longest path: the levels' order has no cycle
        new = base.copy()
        np.maximum.at(new, up, m[low] + h)
        if (new == m).all():
            break
        m = new
    return sgn * np.minimum(m, lv)


def _scales(limits):
    """The layers' distances and speeds from ``limits``: the pair limit ``lo``, the schedule's
    ``hi`` and level spacing ``h``, the vertical scale ``s``, the solids' need, the flown speeds
    and acceleration (``FILL`` of the limits) and the lowest level's floor."""
    lo = float(limits.min_distance)
    return (lo, lo + st.MARGIN, lo + 2 * st.MARGIN, float(limits.vertical_scale),
            float(limits.min_clearance) + st.MARGIN, st.FILL * limits.max_speed_xy,
            st.FILL * limits.max_speed_z, st.FILL * limits.max_acceleration,
            float(getattr(limits, "min_altitude", 0.0)) + 1.0)  # fmt: skip


def normal_layers(a: np.ndarray, b: np.ndarray, limits, obstacles: ObstacleArrays,
                  normals=None) -> st.Transition:  # fmt: skip
    """The three-phase transition a -> b (n, 3) [m] with levels along the formation's normal
    (when every start and point lies in one plane) and along z; the shortest that passes the
    exact pair check, the solids' clearance and the altitude limits. Its ``ok`` is False
    (``info["failed"]`` says why) when none does."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    n = a.shape[0]
    lo, hi, h, s, need_cl, vxy, vz, acc, floor = _scales(limits)
    ceiling = float(limits.max_altitude) - 0.5
    A, B = squash(a, s), squash(b, s)
    info: dict = {"method": "normal layers", "tried": []}
    moving = np.sqrt(((b - a) ** 2).sum(axis=1)) > 1e-9
    if not moving.any():
        info["failed"] = "no drone moves"
        return st.Transition(None, 0.0, _empty(n), np.zeros(n, np.intp), info)
    if normals is not None and s != 1.0:  # a plane's normal in the squashed space
        normals = [np.array([v[0], v[1], v[2] / s]) / math.hypot(v[0], v[1], v[2] / s)
                   for v in normals]  # fmt: skip
    normals = candidate_normals(A, B, lo, normals)
    cands = []  # (duration, record, variant, motions): timed first, checked shortest first
    z_blocked = False  # along z every level of some drone passes a solid
    for nrm in normals:
        rec: dict = {"normal": [round(float(x), 6) for x in nrm]}
        info["tried"].append(rec)
        vertical = abs(abs(float(nrm[2])) - 1.0) < 1e-12
        lo_z = max(floor, float(min(a[:, 2].min(), b[:, 2].min())) - 4 * h / s)
        zr = (s * lo_z, s * ceiling) if vertical else None
        solid = None
        if obstacles.m:
            solid = (_blocked_levels(A, B, nrm, s, obstacles, need_cl),
                     2.0 * float(obstacles.r.max()) + 5.0)  # fmt: skip
        # rules (A)-(B) at hi plus the check's rounding: the pairs they keep apart pass it
        levels, _ = levels_along(A, B, nrm, h, hi + st.check_rounding(acc), zr, solid,
                                 stacked=s != 1.0)  # fmt: skip
        if levels is None:
            rec["failed"] = "some drone found no level"
            z_blocked |= vertical and solid is not None
            continue
        rec["levels"] = int(np.unique(levels[moving]).size)
        # the three phases (the guarantee), with phase 2 shifted along n toward the points
        # when no drone rests (the same shift for all); and each pair of consecutive phases
        # flown as one leg (shorter; kept only when the exact check passes; up to MERGE_MAX
        # drones, as they mostly fail it)
        merged = VARIANTS if n <= MERGE_MAX else VARIANTS[:1]
        for f in SHIFTS if moving.all() else (0.0,):
            way4 = layer_ways(A, B, nrm, levels, f * _shift_room(levels, B @ nrm))
            if s != 1.0:
                way4[..., 2] /= s
            for name, cols in merged if f == 0.0 else VARIANTS[:1]:
                key = name if f == 0.0 else f"{name}, shifted {f:g}"
                m = _legs(np.ascontiguousarray(way4[:, cols]), moving, vxy, vz, acc)
                cands.append((float(m.end().max(initial=0)) * m.tau, rec, key, m))
        # phase 2 ending on each drone's own level toward its point (the same proof), at most
        # some reach from its level: phase 2 then lasts about its level flight
        pr = end_pairs(A, B, nrm, hi) if moving.all() else np.empty((0, 2), np.intp)
        for reach in _reaches(A, B, nrm, levels, s, vxy, vz, acc) if moving.all() else ():
            own = end_levels(B, nrm, levels, pr, h, reach)
            if own is None:
                break
            way4 = layer_ways(A, B, nrm, levels, ends=own)
            if s != 1.0:
                way4[..., 2] /= s
            m = _legs(np.ascontiguousarray(way4), moving, vxy, vz, acc)
            key = TOWARD if math.isinf(reach) else f"{TOWARD}, reach {reach:.3g} m"
            cands.append((float(m.end().max(initial=0)) * m.tau, rec, key, m))
    if z_blocked:  # along z, phase 2 parted around the solid it crosses (no rule (C))
        cands += _parted_layers(a, A, B, moving, limits, obstacles, info)
    best: st.Transition | None = None
    ends = (squash(a, s), squash(b, s))
    for _, rec, name, m in sorted(cands, key=lambda c: c[0]):
        z = m.way[..., 2]
        if z.max() > ceiling + 0.5 or z.min() < float(getattr(limits, "min_altitude", 0.0)):
            rec[name] = "a level leaves the altitude limits"
            continue
        near = _near_solid(m.way, obstacles, need_cl) if obstacles.m else None
        if (
            near is not None
            and (st.polyline_clearance(m.way[near], obstacles, need_cl) < need_cl).any()
        ):
            rec[name] = "a level passes too close to a solid"
            continue
        tr = _sampled(m, moving)
        assert tr.samples is not None
        pairs, dist = st.conflicts(squash(tr.samples, s), None, lo, hi, tr.dt, ends, perp=s != 1.0)
        if pairs.shape[0]:
            rec[name] = f"{pairs.shape[0]} pairs too close (closest {dist.min():.3f} m)"
            continue
        rec[name] = round(tr.duration, 3)
        best = tr
        tr.info.update(info)
        tr.info.update(normal=rec["normal"], levels=rec["levels"], phases=name)
        break
    if best is None:
        info["failed"] = "no level assignment passes: " + json.dumps(info["tried"])
        return st.Transition(None, 0.0, _empty(n), np.zeros(n, np.intp), info)
    return best


def _parted_layers(a, A, B, moving, limits, obstacles: ObstacleArrays, info: dict) -> list:
    """Candidates of :func:`normal_layers` along z whose phase 2 (level, across) is parted
    around the solid it crosses (:func:`part_ways`): the levels without rule (C), then phase 2
    flown as three legs, each with one common progress (five legs in all). Returns (duration,
    record, variant, motions) tuples; the final check decides."""
    lo, hi, h, s, need_cl, vxy, vz, acc, floor = _scales(limits)
    nrm = np.array(AXES[0])
    lo_z = max(floor, min(float(a[:, 2].min()), float(B[:, 2].min()) / s) - 4 * h / s)
    zr = (s * lo_z, s * (float(limits.max_altitude) - 0.5))  # as normal_layers' along z
    rec: dict = {"normal": [0.0, 0.0, 1.0], "parted": True}
    info["tried"].append(rec)
    # first, cheaply: the level flights at each drone's own altitude (the same horizontal
    # tracks) must have one solid to part around
    own = np.column_stack([B[:, :2], a[:, 2]])
    flat = np.sqrt(((own - a) ** 2).sum(axis=1)) > 1e-9
    _, _, pre = part_ways(a, own, flat, obstacles, need_cl, lo)
    if "failed" in pre:
        rec["failed"] = pre["failed"]
        return []
    levels, _ = levels_along(A, B, nrm, h, hi, zr, None, stacked=s != 1.0)
    if levels is None:
        rec["failed"] = "some drone found no level"
        return []
    m1, m2 = layer_ways(A, B, nrm, levels)[:, 1:3].transpose(1, 0, 2)
    if s != 1.0:
        m1, m2 = m1 / [1, 1, s], m2 / [1, 1, s]
    across = np.sqrt(((m2 - m1) ** 2).sum(axis=1)) > 1e-9
    for grow in PART_TRIES:  # grown while a parted leg passes too close to a solid
        pw, off, prec = part_ways(m1, m2, across, obstacles, need_cl, lo, grow)
        rec["parting"] = prec
        if pw is None or off is None:
            return []
        if not (st.polyline_clearance(pw[across], obstacles, need_cl) < need_cl).any():
            break
    # the parting's horizontal legs are the same at every level: the levels again, rule (A)
    # for the parted legs (five legs: proven) and for the shifted level flight (three legs)
    sq = np.array([1.0, 1.0, s])
    w1, w2 = pw[:, 1] * sq, pw[:, 2] * sq
    P1, P2 = m1 * sq, m2 * sq
    out = []
    for key, legs, five in (
        ("three phases, the second parted", [(P1, w1), (w1, w2), (w2, P2)], True),
        ("three phases, the sides apart in the second", [(P1 + off, P2 + off)], False),
    ):
        # rule (A) for the parted legs at (hi + h) / 2: a pair left on one level keeps the
        # samples' bound (Claim 2: less |acc_i - acc_k| dt^2 / 8, about 1 cm) above hi
        lv, _ = levels_along(A, B, nrm, h, 0.5 * (hi + h), zr, None, legs, stacked=s != 1.0)
        if lv is None:
            rec[key] = "some drone found no level"
            continue
        rec[f"levels ({key})"] = rec["levels"] = int(np.unique(lv[moving]).size)
        for f in SHIFTS if moving.all() else (0.0,):
            way4 = layer_ways(A, B, nrm, lv, f * _shift_room(lv, B @ nrm))
            if s != 1.0:
                way4[..., 2] /= s
            a1, a2 = way4[:, 1], way4[:, 2]
            if five:  # the same parting of this level flight (same span, same offsets)
                q1 = a1 + prec["s1"] * (a2 - a1) + off
                q2 = a1 + prec["s2"] * (a2 - a1) + off
                way = np.stack([way4[:, 0], a1, q1, q2, a2, way4[:, 3]], axis=1)
            else:
                way = np.stack([way4[:, 0], a1 + off, a2 + off, way4[:, 3]], axis=1)
            m = _legs(np.ascontiguousarray(way), moving, vxy, vz, acc)
            name = key + (f", shifted {f:g}" if f else "")
            out.append((float(m.end().max(initial=0)) * m.tau, rec, name, m))
    return out


REACHES = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0, math.inf)  # shares of the level flight's reach


def _reaches(A, B, nrm, levels, s: float, vxy: float, vz: float, acc: float) -> list[float]:
    """Reaches [m] along ``nrm`` (squashed) for :func:`end_levels` to try: shares
    (:data:`REACHES`) of the distance along n that the speed along n covers while the longest
    level flight of phase 2 lasts (rest to rest at the limits), the last one unbounded."""
    nrm = np.asarray(nrm, dtype=np.float64)
    across = (B - (B @ nrm)[:, None] * nrm) - (A - (A @ nrm)[:, None] * nrm)
    if s != 1.0:
        across = across.copy()
        across[:, 2] /= s
    t = float(st.rest_to_rest_time(across, vxy, vz, acc).max(initial=0.0))
    unit = np.abs(nrm) / max(float(np.linalg.norm(nrm)), 1e-12)
    v = float(st.line_speed(unit[None], vxy, vz)[0])  # the speed cap along n
    if s != 1.0:
        v *= s if abs(nrm[2]) > 0.5 else 1.0
    reach = v * (t - v / acc) if t >= 2.0 * v / acc else 0.25 * acc * t * t
    return [f * reach for f in REACHES] if reach > 0 else [math.inf]


def _shift_room(levels: np.ndarray, w: np.ndarray) -> float:
    """The largest common shift [m] of phase 2 along n toward the points that takes no drone
    past its point: (w - l) of the smallest size when every drone's point lies on the same
    side of its level, else 0."""
    d = w - levels
    if (d > 0).all():
        return float(d.min())
    if (d < 0).all():
        return float(d.max())
    return 0.0


def _blocked_levels(A, B, nrm, s: float, obstacles: ObstacleArrays, need: float):
    """``blocked(idx, levels)`` for :func:`levels_along`: (q, L) bool, the levels [m] along
    ``nrm`` at which drone idx's three legs (squashed A, B; unsquashed by ``s`` for the
    solids) come closer than ``need`` [m] to a solid."""
    u, w = A @ nrm, B @ nrm

    def blocked(idx: np.ndarray, lv: np.ndarray) -> np.ndarray:
        out = np.zeros((idx.size, lv.size), bool)
        per = max(1, 200_000 // max(1, lv.size))
        for c in range(0, idx.size, per):  # chunks of drones
            ii = idx[c : c + per]
            m1 = A[ii, None] + (lv[None, :] - u[ii, None])[..., None] * nrm
            m2 = B[ii, None] + (lv[None, :] - w[ii, None])[..., None] * nrm
            a = np.broadcast_to(A[ii, None], m1.shape)
            b = np.broadcast_to(B[ii, None], m1.shape)
            way = np.stack([a, m1, m2, b], axis=2).reshape(-1, 4, 3)
            if s != 1.0:
                way = way.copy()
                way[..., 2] /= s
            near = _near_solid(way, obstacles, need)  # only these can be too close
            bad = np.zeros(way.shape[0], bool)
            if near.any():
                bad[near] = st.polyline_clearance(way[near], obstacles, need) < need
            out[c : c + ii.size] = bad.reshape(ii.size, lv.size)
        return out

    return blocked


def _near_solid(way: np.ndarray, obstacles: ObstacleArrays, need: float) -> np.ndarray:
    """(q,) polylines ``way`` (q, k, 3) whose bounding box comes within ``need`` [m] of some
    solid's bounding cylinder (every polyline when a solid moves): the others clear every solid
    by more than ``need``."""
    if obstacles.motions:
        return np.ones(way.shape[0], bool)
    lo, hi = way.min(axis=1), way.max(axis=1)
    ox, oy = obstacles.x[None, :], obstacles.y[None, :]
    dx = np.maximum(np.maximum(lo[:, :1] - ox, ox - hi[:, :1]), 0.0)
    dy = np.maximum(np.maximum(lo[:, 1:2] - oy, oy - hi[:, 1:2]), 0.0)
    gap = np.maximum(np.hypot(dx, dy) - obstacles.r[None, :], lo[:, 2:3] - obstacles.h[None, :])
    return (gap < need + 1e-9).any(axis=1)


def _empty(n: int) -> st.Motions:
    return st.Motions(np.zeros((n, 2, 3)), np.zeros((n, 1), np.int64),
                      np.zeros((n, 1), np.int64), np.zeros(n, np.int64), 1.0)  # fmt: skip


def _legs(way: np.ndarray, moving: np.ndarray, vxy: float, vz: float, acc: float) -> st.Motions:
    """The legs of every drone, each leg one trapezoid shape for all drones (one common
    progress per phase; a zero leg rests for the phase)."""
    d = np.diff(way, axis=1)
    length = np.sqrt((d * d).sum(axis=2))
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(length[..., None] > 0, d / np.where(length > 0, length, 1)[..., None], 0)
    vcap = st.line_speed(unit, vxy, vz)
    t_leg = st.rest_to_rest_time(d, vxy, vz, acc).max(axis=0)
    tau = float(np.clip(round(float(t_leg.sum()) / 40.0 / 0.002) * 0.002, 0.02, st.TAU_MAX))
    n, legs = length.shape
    na = np.zeros((n, legs), np.int64)
    nc = np.zeros((n, legs), np.int64)
    for leg in range(legs):  # the phases
        na[:, leg], nc[:, leg] = st.common_blocks(length[:, leg], vcap[:, leg], acc, tau)
    m = st.Motions(np.ascontiguousarray(way), na, nc, np.zeros(n, np.int64), tau)
    m.kind = np.where(moving, st.LAYERED, st.SYNC).astype(np.intp)
    return m


def _sampled(m: st.Motions, moving: np.ndarray) -> st.Transition:
    """The transition of motions ``m``, sampled."""
    n = m.n
    samples = m.positions(np.arange(n), 0, max(3, 2 * int(m.end().max(initial=0)) + 1))
    kind = m.kind if m.kind is not None else np.zeros(n, np.intp)
    phases = [round(float((2 * m.na[0, k] + m.nc[0, k]) * m.tau), 3) for k in range(m.na.shape[1])]
    tr = st.Transition(samples, 0.5 * m.tau, m, kind, {"tau_s": m.tau, "phases_s": phases})
    tr.info["drones_by_method"] = {
        st.KINDS[k]: int(((kind == k) & moving).sum()) for k in range(len(st.KINDS))
    }
    return tr


# --- parting around a solid ---------------------------------------------------------------------

PART_MARGIN = 0.5  # [m] beyond min_clearance + MARGIN kept by the shifted lines (probe rounding)
PART_TRIES = (1.0, 1.25, 1.6, 2.0)  # the shift and the shifted span grown, tried in turn
PART_PROBES = 64  # probes along each line finding where it passes the solid


def part_ways(A: np.ndarray, B: np.ndarray, moving: np.ndarray, obstacles: ObstacleArrays,
              need: float, spacing: float, grow: float = 1.0):  # fmt: skip
    """Synchronised lines A -> B (n, 3) [m] parted around the one solid that blocks them: every
    moving drone flies A, A + s1 (B - A) + c_i p, A + s2 (B - A) + c_i p, B (n, 4, 3), p the
    horizontal unit across the blocked lines' mean direction, c_i = +-D by the side of the
    solid's axis its line passes (D = (r + need + PART_MARGIN) x ``grow``, r the solid's
    bounding radius), [s1, s2] the span of progress where some line comes within
    ``need + spacing`` of the solid (widened by ``grow``). The drones of one side keep, leg by
    leg with one common progress, exactly the relative motions of the synchronised lines (the
    shift cancels); docs/method.md, "Parting around a solid". Returns (way, offsets (n, 3)
    c_i p [m], info); way and offsets are None (info["failed"] says why) when no single solid
    blocks the lines (or the solids move)."""
    from skyform.geometry.obstacles import clearance
    from skyform.show.transitions import segment_clearance

    n = A.shape[0]
    info: dict = {}
    way = np.stack([A, A, B, B], axis=1)
    mov = np.nonzero(moving)[0]
    if obstacles.m == 0 or mov.size == 0:
        info["failed"] = "no solid or no drone moves"
        return None, None, info
    cl, which = segment_clearance(A[mov], B[mov], obstacles, need=need)
    blk = cl < need
    solids = np.unique(which[blk])
    if solids.size == 0:
        info["failed"] = "no solid blocks the lines"
        return None, None, info
    if obstacles.motions:
        info["failed"] = "the solids move"
        return None, None, info
    d = (B - A)[mov, :2]
    t = d[blk].mean(axis=0)
    tn = float(np.hypot(t[0], t[1]))
    if tn < 1e-9:
        info["failed"] = "the blocked lines have no common horizontal direction"
        return None, None, info
    t = t / tn
    p = np.array([-t[1], t[0]])
    dd = (d * d).sum(axis=1)
    # each line's point nearest each blocking solid's axis, and its offset across p from it
    cs = np.column_stack([obstacles.x[solids], obstacles.y[solids]])  # (J, 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(dd[:, None] > 0, ((cs[None] - A[mov, None, :2]) * d[:, None]).sum(axis=2)
                     / np.where(dd > 0, dd, 1)[:, None], 0.0)  # fmt: skip
    near = A[mov, None, :2] + np.clip(u, 0.0, 1.0)[..., None] * d[:, None]  # (q, J, 2)
    # where the lines pass the solids: the span of progress every shifted line must cover
    ss = np.linspace(0.0, 1.0, PART_PROBES + 1)
    probe = A[mov, None] + ss[None, :, None] * (B - A)[mov, None]
    pc = clearance(probe.reshape(-1, 3), obstacles)[:, solids].min(axis=1)
    pc = pc.reshape(mov.size, ss.size)
    low = pc < need + spacing
    if not low.any():  # pragma: no cover - a blocked line has a probe below need + spacing
        info["failed"] = "no line passes the solid"
        return None, None, info
    rows = low.any(axis=1)
    first = np.argmax(low, axis=1)[rows]
    last = (ss.size - 1 - np.argmax(low[:, ::-1], axis=1))[rows]
    lo_s, hi_s = float(ss[first.min()]), float(ss[last.max()])
    mid, half = 0.5 * (lo_s + hi_s), 0.5 * (hi_s - lo_s) + 1.0 / PART_PROBES
    s1, s2 = max(0.0, mid - grow * half), min(1.0, mid + grow * half)
    shifts = (obstacles.r[solids] + need + PART_MARGIN) * grow  # (J,) D_j
    if solids.size == 1:
        j = int(solids[0])
        shift = float(shifts[0])
        side = np.where((near[:, 0] - cs[0]) @ p >= 0.0, 1.0, -1.0)
        across = side * shift
        info.update(solid=j, shift_m=round(shift, 3),
                    left=int((side < 0).sum()), right=int((side > 0).sum()))  # fmt: skip
    else:  # several solids side by side across p: a piecewise-linear parting between them
        across, rec = _parting_shifts(near, cs, shifts, p, spacing, solids)
        info.update(rec)
        if across is None:
            return None, None, info
    off = np.zeros((n, 3))
    off[mov, :2] = across[:, None] * p[None, :]
    way[:, 1] = A + s1 * (B - A) + off
    way[:, 2] = A + s2 * (B - A) + off
    way[~moving, 1:] = A[~moving, None]
    info.update(s1=s1, s2=s2)
    return way, off, info


def _parting_shifts(near, cs, shifts, p, spacing: float, ids):
    """Shifts (q,) [m] across p of the lines parted around several solids (docs/method.md,
    "Parting around a solid"): the solids' axes at q_1 < ... < q_J across p, each line's offset
    w_i across p at its point nearest its nearest solid's axis; f(w) = -D_1 left of q_1, +D_J
    right of q_J, and between q_j and q_(j+1) linear from +D_j to -D_(j+1), so the shifted
    offsets w + f(w) keep their order and lie at least D from every axis. None (and why) when
    two axes are too close across p for the drones between them (q_(j+1) - q_j <= D_j +
    D_(j+1) + spacing)."""
    qj = cs @ p
    order = np.argsort(qj)
    qs, ds = qj[order], shifts[order]
    rec: dict = {"solid": [int(ids[k]) for k in order],
                 "shift_m": [round(float(x), 3) for x in ds]}  # fmt: skip
    gap = np.diff(qs)
    if (gap <= ds[:-1] + ds[1:] + spacing).any():
        rec["failed"] = "two solids too close across the lines to part between them"
        return None, rec
    dist = np.sqrt(((near - cs[None]) ** 2).sum(axis=2))  # (q, J) line to each axis
    own = dist.argmin(axis=1)
    w = (near[np.arange(near.shape[0]), own] * p).sum(axis=1)  # offset across p
    z = np.searchsorted(qs, w, side="right")  # 0: left of q_1, J: right of q_J
    f = np.where(z == 0, -ds[0], ds[-1])
    mid = (z > 0) & (z < qs.size)
    k = z[mid] - 1
    frac = (w[mid] - qs[k]) / (qs[k + 1] - qs[k])
    f[mid] = ds[k] - (ds[k] + ds[k + 1]) * frac
    rec.update(left=int((z == 0).sum()), right=int((z == qs.size).sum()),
               between=int(mid.sum()))  # fmt: skip
    return f, rec


def parted_lines(a: np.ndarray, b: np.ndarray, limits, obstacles: ObstacleArrays) -> st.Transition:
    """The synchronised straight lines a -> b (n, 3) [m] parted around the solid that blocks
    them (:func:`part_ways`: three legs, each flown by every moving drone with one common
    progress), the shift grown until every leg clears the solids; kept only when the exact pair
    check of the sampled motions, the solids' clearance and the altitude limits pass (else
    ``ok`` is False and ``info["failed"]`` says why)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    n = a.shape[0]
    lo = float(limits.min_distance)
    hi = lo + st.MARGIN
    s = float(limits.vertical_scale)
    need_cl = float(limits.min_clearance) + st.MARGIN
    vxy, vz = st.FILL * limits.max_speed_xy, st.FILL * limits.max_speed_z
    acc = st.FILL * limits.max_acceleration
    moving = np.sqrt(((b - a) ** 2).sum(axis=1)) > 1e-9
    info: dict = {"method": "parted around a solid", "tried": []}
    ends = (squash(a, s), squash(b, s))
    for grow in PART_TRIES:
        way, _, rec = part_ways(a, b, moving, obstacles, need_cl, lo, grow)
        info["tried"].append(rec)
        if way is None:
            break
        z = way[..., 2]
        if z.max() > float(limits.max_altitude) or z.min() < float(limits.min_altitude):
            rec["failed"] = "a leg leaves the altitude limits"
            break
        cl = st.polyline_clearance(way[moving], obstacles, need_cl)
        if (cl < need_cl).any():
            rec["failed"] = f"{int((cl < need_cl).sum())} drones pass too close to a solid"
            continue
        m = _legs(way, moving, vxy, vz, acc)
        m.kind = np.where(moving, st.DETOURED, st.SYNC).astype(np.intp)
        tr = _sampled(m, moving)
        assert tr.samples is not None
        pairs, dist = st.conflicts(squash(tr.samples, s), None, lo, hi, tr.dt, ends, perp=s != 1.0)
        if pairs.shape[0]:
            rec["failed"] = f"{pairs.shape[0]} pairs too close (closest {dist.min():.3f} m)"
            break  # a wider parting moves the sides farther: the same pairs stay close
        rec["duration_s"] = round(tr.duration, 3)
        tr.info.update(info)
        tr.info.update(rec)
        return tr
    info["failed"] = "no parting passes: " + json.dumps(info["tried"])
    return st.Transition(None, 0.0, _empty(n), np.zeros(n, np.intp), info)
