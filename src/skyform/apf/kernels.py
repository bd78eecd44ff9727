"""The paper's equations, one compiled function each (the apf layer).

Every function here is scalar (one drone, one obstacle or one pair) and compiled with numba
(``@njit(cache=True)``); the public :func:`skyform.apf.field` and the planner's compiled step both
call these and nothing else. Numbers as in ``docs/method.md``:

* (E3/E4) :func:`attraction`     U_att = 1/2 K_att rho_g^m,
                                 F_att = -(m/2) K_att rho_g^(m-1) d rho_g/dX
* (E5)    :func:`repulsion_e5`   U_obs = 1/2 K_obs (1/rho - 1/rho_obs)^2  for rho <= rho_obs,
                                 F_obs = K_obs (1/rho - 1/rho_obs) / rho^2 d rho/dX
* (E7)    :func:`repulsion_e7`   U_obs = U5 rho_g^Re,
                                 F_obs = F5 rho_g^Re - Re U5 rho_g^(Re-1) d rho_g/dX
* (E6)    :func:`repulsion_e6`   U_rep = 1/2 K_rep (1/rho_ik - 1/rho_rep)^2  for rho_ik <= rho_rep,
                                 F_rep = K_rep (1/rho_ik - 1/rho_rep) / rho_ik^2 d rho_ik/dX_i

(E1/E2, the obstacle distance and its gradient, are per shape in :mod:`skyform.geometry.obstacles`.)

The planner's parameters travel as one float vector (indices ``P_*``) and one int vector of
switches (``S_*``), built by :func:`pack_params`.
"""

from __future__ import annotations

import math

import numpy as np

from skyform.core.jit import njit
from skyform.geometry.neighbours import near
from skyform.geometry.obstacles import rho_grad_one

RHO_FLOOR = 1e-6
"""[m] Distances at or below this are clamped to it (the paper's potentials are undefined at
rho <= 0). Only reached on or inside a surface, which a valid plan never does."""

# float parameter vector
P_K_ATT, P_K_OBS, P_K_REP, P_RHO_OBS, P_RHO_REP, P_STEP, P_RE, P_M, P_U_MIN, P_TOL = range(10)
P_EP_BALL, P_CATCHUP, P_CU_RATE = 10, 11, 12
# ours: the clearance the safety layer keeps (limits.min_clearance + its margin; the Planner
# sets it), for the approach (minima.goal_in_sight)
P_CLEAR = 13
N_P = 14
# switches
S_GOAL_SCALED, S_TANGENT, S_WEIGHTED, S_GUARD, S_KEEP_RIGHT, S_ESCALATE, S_KEEP_CLEAR = range(7)
S_CATCHUP = 7
S_SUBGOAL = 8  # ours: the complete escape (skyform.apf.subgoal), driven from Python
N_S = 9


def pack_params(params, improved: bool, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """The float vector and the switch vector of ``params`` (a :class:`~skyform.core.params.Params`)
    for the method (improved or not) and arrival tolerance ``tol``.

    ``paper_only`` switches off everything of ours: the guard, keep-right (Type 3), the Type 2 ->
    tangent escalation, keep-clear and the follower catch-up."""
    ours = not params.paper_only
    p = np.zeros(N_P)
    p[P_CLEAR] = 0.3  # the default limits.min_clearance + the layer's margin
    p[P_K_ATT], p[P_K_OBS], p[P_K_REP] = params.k_att, params.k_obs, params.k_rep
    p[P_RHO_OBS], p[P_RHO_REP], p[P_STEP] = params.rho_obs, params.rho_rep, params.step
    p[P_RE], p[P_M], p[P_U_MIN], p[P_TOL] = params.re, params.m, params.u_min, tol
    p[P_EP_BALL] = params.rho_obs
    p[P_CATCHUP] = params.catch_up if ours else 1.0
    p[P_CU_RATE] = params.catch_up_rate
    s = np.zeros(N_S, np.int64)
    s[S_GOAL_SCALED] = improved and params.goal_scaled
    tangent = improved and params.escape
    s[S_TANGENT] = tangent
    s[S_WEIGHTED] = improved and params.weighted
    s[S_GUARD] = params.guard and ours
    s[S_KEEP_RIGHT] = tangent and ours
    s[S_ESCALATE] = ours
    s[S_KEEP_CLEAR] = ours
    s[S_CATCHUP] = ours and params.catch_up > 1.0
    s[S_SUBGOAL] = tangent and ours and params.subgoal
    return p, s


@njit
def norm3(x, y, z):
    """|(x, y, z)| without overflow or underflow of the squares (scaled by the largest part)."""
    a = max(abs(x), abs(y), abs(z))
    if a == 0.0 or not math.isfinite(a):
        return a if not math.isnan(x + y + z) else math.nan
    x /= a
    y /= a
    z /= a
    return a * math.sqrt(x * x + y * y + z * z)


@njit
def attraction(dx, dy, dz, k_att, m):
    """(E3/E4) From X - X_g = (dx, dy, dz): rho_g = |X - X_g|, U_att and F_att (3 parts)."""
    rho_g = norm3(dx, dy, dz)
    if m == 2.0:
        u = 0.5 * k_att * rho_g * rho_g
        w = k_att
    else:
        u = 0.5 * k_att * rho_g**m
        w = 0.5 * m * k_att * rho_g ** (m - 1.0) / rho_g if rho_g > 0.0 else 0.0
    return rho_g, u, -w * dx, -w * dy, -w * dz


@njit
def repulsion_e5(rho, k_obs, rho_obs):
    """(E5) U5 and the coefficient c of F5 = c d rho/dX; (0, 0) beyond rho_obs."""
    if not rho <= rho_obs:
        return 0.0, 0.0
    rc = max(rho, RHO_FLOOR)
    inv = 1.0 / rc - 1.0 / rho_obs
    return 0.5 * k_obs * inv * inv, k_obs * inv / (rc * rc)


@njit
def repulsion_e7(u5, c5, gx, gy, gz, rho_g, dx, dy, dz, re):
    """(E7) From the (E5) terms U5, c5 at gradient (gx, gy, gz) and X - X_g = (dx, dy, dz) with
    rho_g = |X - X_g|: U_obs = U5 rho_g^Re and F_obs = F_obs1 + F_obs2 with
    F_obs1 = c5 rho_g^Re d rho/dX and F_obs2 = -Re U5 rho_g^(Re-1) d rho_g/dX (zero at the goal)."""
    s = rho_g**re
    w = re * s / (rho_g * rho_g) if rho_g > 0.0 else 0.0  # Re rho_g^(Re-1) / rho_g
    a = c5 * s
    b = u5 * w
    return u5 * s, a * gx - b * dx, a * gy - b * dy, a * gz - b * dz


@njit
def obstacle_term(oi, of, poly, j, X, Y, Z, dx, dy, dz, rho_g, prm, goal_scaled):
    """One obstacle's part for one drone: U_obs^{i,j}, F_obs^{i,j} (3), rho, d rho/dX (3), by
    (E5) or, with ``goal_scaled``, (E7)."""
    rho, gx, gy, gz = rho_grad_one(oi, of, poly, j, X, Y, Z)
    u5, c5 = repulsion_e5(rho, prm[P_K_OBS], prm[P_RHO_OBS])
    if c5 == 0.0 and u5 == 0.0:
        return 0.0, 0.0, 0.0, 0.0, rho, gx, gy, gz
    if goal_scaled:
        u, fx, fy, fz = repulsion_e7(u5, c5, gx, gy, gz, rho_g, dx, dy, dz, prm[P_RE])
        return u, fx, fy, fz, rho, gx, gy, gz
    return u5, c5 * gx, c5 * gy, c5 * gz, rho, gx, gy, gz


@njit
def repulsion_e6(dist, k_rep, rho_rep):
    """(E6) U_rep^{i,k} and the coefficient c with F_rep on drone i = c (X_i - X_k); (0, 0) beyond
    rho_rep (the gradient d rho_ik/dX_i = (X_i - X_k) / rho_ik is folded into c)."""
    if not dist <= rho_rep:
        return 0.0, 0.0
    dc = max(dist, RHO_FLOOR)
    inv = 1.0 / dc - 1.0 / rho_rep
    return 0.5 * k_rep * inv * inv, k_rep * inv / (dc * dc * dc)


@njit
def drone_force(i, P, G, oi, of, poly, prm, goal_scaled, cells, head, order, nb, nbc, kk, dd,
                rho_row, grad_row, fobs_row, parts):  # fmt: skip
    """U_all^i and F_all^i = F_att + sum_j F_obs^{i,j} + sum_k F_rep^{i,k} of drone i at the
    current positions ``P`` toward its goal ``G[i]``.

    Writes ``parts`` (4, 3): rows F_att, F_obs (summed), F_rep (summed), F_all; the per-obstacle
    rho, d rho/dX and F_obs^{i,j} into ``rho_row`` (m,), ``grad_row`` (m, 3), ``fobs_row`` (m, 3)
    (rho = inf where the obstacle is out of reach); its neighbours within rho_rep into ``kk, dd``.
    Returns (U_all, rho_g, neighbours, active obstacle entries).

    (Arrays are passed one by one, not in tuples, and no view is made: taking an array out of a
    tuple or a view costs an atomic reference count, which dominated the step's time.)"""
    m = oi.shape[0]
    X, Y, Z = P[i, 0], P[i, 1], P[i, 2]
    dx, dy, dz = X - G[i, 0], Y - G[i, 1], Z - G[i, 2]
    rho_g, u, fax, fay, faz = attraction(dx, dy, dz, prm[P_K_ATT], prm[P_M])
    parts[0, 0], parts[0, 1], parts[0, 2] = fax, fay, faz
    rho_obs = prm[P_RHO_OBS]
    ox = 0.0
    oy = 0.0
    oz = 0.0
    active = 0
    for j in range(m):
        # the cross-section at Z >= 0 lies inside the bounding circle (x, y, r): rho >= d - r
        # (a cone's paper radius grows below the ground: r (h - Z) / h)
        hx = X - of[j, 0]
        hy = Y - of[j, 1]
        reach = rho_obs + of[j, 2] * max(1.0, (of[j, 3] - Z) / of[j, 3])
        if Z > of[j, 3] or hx * hx + hy * hy > reach * reach:
            rho_row[j] = math.inf
            for c in range(3):
                grad_row[j, c] = 0.0
                fobs_row[j, c] = 0.0
            continue
        uo, fx, fy, fz, rho, gx, gy, gz = obstacle_term(
            oi, of, poly, j, X, Y, Z, dx, dy, dz, rho_g, prm, goal_scaled
        )
        rho_row[j] = rho
        grad_row[j, 0], grad_row[j, 1], grad_row[j, 2] = gx, gy, gz
        fobs_row[j, 0], fobs_row[j, 1], fobs_row[j, 2] = fx, fy, fz
        if rho <= rho_obs:
            active += 1
            u += uo
            ox += fx
            oy += fy
            oz += fz
    parts[1, 0], parts[1, 1], parts[1, 2] = ox, oy, oz
    cnt = near(i, P, prm[P_RHO_REP], cells, head, order, nb, nbc, kk, dd)
    rx = 0.0
    ry = 0.0
    rz = 0.0
    for t in range(cnt):
        k = kk[t]
        ur, c = repulsion_e6(dd[t], prm[P_K_REP], prm[P_RHO_REP])
        u += ur
        rx += c * (X - P[k, 0])
        ry += c * (Y - P[k, 1])
        rz += c * (Z - P[k, 2])
    parts[2, 0], parts[2, 1], parts[2, 2] = rx, ry, rz
    parts[3, 0] = fax + ox + rx
    parts[3, 1] = fay + oy + ry
    parts[3, 2] = faz + oz + rz
    return u, rho_g, cnt, active
