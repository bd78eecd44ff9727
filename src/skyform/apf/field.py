"""The artificial potential field at one instant, for all drones: the public :func:`field`.

It evaluates the same compiled functions the planner's step runs (:mod:`skyform.apf.kernels` for
E3-E7, :mod:`skyform.geometry.obstacles` for E1/E2), in the same order, for every drone at once; the
inter-drone pairs come from the compiled cell grid of :mod:`skyform.geometry.neighbours` (never an
n x n
matrix). Escape forces are not part of the field.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skyform.apf.kernels import (
    P_K_ATT,
    P_K_REP,
    P_M,
    P_RHO_OBS,
    P_RHO_REP,
    attraction,
    drone_force,
    obstacle_term,
    pack_params,
    repulsion_e6,
)
from skyform.core.jit import njit
from skyform.core.params import Method, Params
from skyform.core.types import Forces, Potentials, as_positions
from skyform.geometry.neighbours import Grid, pairs_within
from skyform.geometry.obstacles import ObstacleArrays


@dataclass
class FieldTerms:
    """Every term of the field at one instant, kept apart so escapes and tests can use them."""

    rho_g: np.ndarray  # (n,) distance to goal [m]
    grad_g: np.ndarray  # (n, 3) d rho_g / dX
    u_att: np.ndarray  # (n,)
    f_att: np.ndarray  # (n, 3)
    rho_obs: np.ndarray  # (n, m) paper distance to each obstacle [m]
    grad_obs: np.ndarray  # (n, m, 3)
    u_obs: np.ndarray  # (n, m)
    f_obs: np.ndarray  # (n, m, 3) repulsion from each obstacle
    u_rep: np.ndarray  # (n,)
    f_rep: np.ndarray  # (n, 3)
    pairs: np.ndarray  # (p, 2) int, drone pairs i < k closer than rho_rep
    pair_dist: np.ndarray  # (p,) their distances [m]

    @property
    def u(self) -> Potentials:
        return self.u_att + self.u_obs.sum(axis=1) + self.u_rep

    @property
    def f(self) -> Forces:
        return self.f_att + self.f_obs.sum(axis=1) + self.f_rep


def method_of(method: str | Method) -> Method:
    try:
        return Method(method)
    except ValueError:
        allowed = ", ".join(m.value for m in Method)
        raise ValueError(f"unknown method {method!r} (allowed: {allowed})") from None


@njit
def _terms(P, G, oi, of, poly, prm, goal_scaled, pairs, pdist):
    n = P.shape[0]
    m = oi.shape[0]
    rho_g = np.empty(n)
    grad_g = np.zeros((n, 3))
    u_att = np.empty(n)
    f_att = np.empty((n, 3))
    rho = np.empty((n, m))
    grad = np.empty((n, m, 3))
    u_obs = np.zeros((n, m))
    f_obs = np.zeros((n, m, 3))
    u_rep = np.zeros(n)
    f_rep = np.zeros((n, 3))
    for i in range(n):
        X, Y, Z = P[i, 0], P[i, 1], P[i, 2]
        dx, dy, dz = X - G[i, 0], Y - G[i, 1], Z - G[i, 2]
        rg, u, fx, fy, fz = attraction(dx, dy, dz, prm[P_K_ATT], prm[P_M])
        rho_g[i] = rg
        if rg > 0.0:
            grad_g[i, 0], grad_g[i, 1], grad_g[i, 2] = dx / rg, dy / rg, dz / rg
        u_att[i] = u
        f_att[i, 0], f_att[i, 1], f_att[i, 2] = fx, fy, fz
        for j in range(m):
            uo, ox, oy, oz, r, gx, gy, gz = obstacle_term(
                oi, of, poly, j, X, Y, Z, dx, dy, dz, rg, prm, goal_scaled
            )
            rho[i, j] = r
            grad[i, j, 0], grad[i, j, 1], grad[i, j, 2] = gx, gy, gz
            if r <= prm[P_RHO_OBS]:
                u_obs[i, j] = uo
                f_obs[i, j, 0], f_obs[i, j, 1], f_obs[i, j, 2] = ox, oy, oz
    for q in range(pairs.shape[0]):
        i, k = pairs[q, 0], pairs[q, 1]
        ur, c = repulsion_e6(pdist[q], prm[P_K_REP], prm[P_RHO_REP])
        u_rep[i] += ur
        u_rep[k] += ur
        for a in range(3):
            d = P[i, a] - P[k, a]
            f_rep[i, a] += c * d
            f_rep[k, a] -= c * d
    return rho_g, grad_g, u_att, f_att, rho, grad, u_obs, f_obs, u_rep, f_rep


def _inputs(positions, goals, obstacles, params, method):
    """The field's validated inputs: params, positions, goals, obstacle arrays, packed vectors."""
    params = params or Params()
    improved = method_of(method) is Method.improved
    p = as_positions(positions)
    g = as_positions(goals, "goals")
    if g.shape != p.shape:
        raise ValueError(f"goals must have the shape of positions {p.shape}, got {g.shape}")
    obs = ObstacleArrays.of(obstacles)
    prm, sw = pack_params(params, improved, 0.0)
    return params, p, g, obs, prm, sw


def field_terms(
    positions,
    goals,
    obstacles,
    params: Params | None = None,
    method: str | Method = Method.improved,
) -> FieldTerms:
    """All terms of the field; see :func:`field` for the arguments."""
    params, p, g, obs, prm, sw = _inputs(positions, goals, obstacles, params, method)
    goal_scaled = bool(sw[0])
    pairs, dist = pairs_within(p, params.rho_rep)
    rho_g, grad_g, u_att, f_att, rho, grad, u_obs, f_obs, u_rep, f_rep = _terms(
        p, g, *obs.table, prm, goal_scaled, pairs, dist
    )
    return FieldTerms(
        rho_g, grad_g, u_att, f_att, rho, grad, u_obs, f_obs, u_rep, f_rep, pairs, dist
    )


def field(
    positions,
    goals,
    obstacles,
    params: Params | None = None,
    method: str | Method = Method.improved,
) -> tuple[Potentials, Forces]:
    """Each drone's total potential U_all and net force F_all = -grad U_all.

    Parameters
    ----------
    positions, goals : (n, 3) array_like [m]
    obstacles : list of :class:`~skyform.Cylinder` / :class:`~skyform.Cone` /
        :class:`~skyform.Prism` (or ObstacleArrays)
    params : Params, optional
        Defaults to the paper's table.
    method : {"traditional", "improved"}
        ``traditional`` uses the repulsion (E5); ``improved`` the goal-scaled repulsion (E7)
        (unless ``params.goal_scaled`` is off). Escape forces are not part of the field.

    Returns
    -------
    U : (n,) U_all^i = U_att^i + sum_j U_obs^{i,j} + sum_k U_rep^{i,k}
    F : (n, 3) F_all^i, the negative gradient of U_all^i with respect to drone i's position.
    """
    params, p, g, obs, prm, sw = _inputs(positions, goals, obstacles, params, method)
    grid = Grid(p.shape[0], params.rho_rep)
    grid.build(p)
    return _totals(p, g, obs.table, prm, bool(sw[0]), grid.arrays)


@njit
def _totals(P, G, geo, prm, goal_scaled, grid):
    """U_all and F_all of every drone by :func:`skyform.apf.kernels.drone_force`, the planner's."""
    oi, of, poly = geo
    cells, head, order, nb, nbc = grid
    n = P.shape[0]
    m = oi.shape[0]
    kk = np.empty(n, np.int64)
    dd = np.empty(n)
    rho_row = np.empty(m)
    grad_row = np.empty((m, 3))
    fobs_row = np.empty((m, 3))
    parts = np.empty((4, 3))
    u = np.empty(n)
    f = np.empty((n, 3))
    for i in range(n):
        u[i] = drone_force(
            i, P, G, oi, of, poly, prm, goal_scaled, cells, head, order, nb, nbc, kk, dd,
            rho_row, grad_row, fobs_row, parts,
        )[0]  # fmt: skip
        f[i, 0], f[i, 1], f[i, 2] = parts[3, 0], parts[3, 1], parts[3, 2]
    return u, f
