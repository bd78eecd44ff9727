"""Artificial potentials and forces, traditional and improved, for all drones at once.

Equations (numbers as in ``docs/method.md``):

* (E4) attraction    U_att = 1/2 K_att rho_g^m,      F_att = -(m/2) K_att rho_g^(m-1) d rho_g / dX
* (E5) obstacle      U_obs = 1/2 K_obs (1/rho - 1/rho_obs)^2        for 0 < rho <= rho_obs
                     F_obs = K_obs (1/rho - 1/rho_obs) / rho^2 * d rho / dX
* (E6) inter-drone   U_rep = 1/2 K_rep (1/rho_ik - 1/rho_rep)^2     for 0 < rho_ik <= rho_rep
                     F_rep = K_rep (1/rho_ik - 1/rho_rep) / rho_ik^2 * d rho_ik / dX_i
* (E7) improved      U_obs = 1/2 K_obs (1/rho - 1/rho_obs)^2 rho_g^Re
                     F_obs1 = K_obs (1/rho - 1/rho_obs) rho_g^Re / rho^2 * d rho / dX
                     F_obs2 = -Re/2 K_obs (1/rho - 1/rho_obs)^2 rho_g^(Re-1) * d rho_g / dX

Inter-drone pairs come from a k-d tree (``query_pairs`` within rho_rep), never an n x n matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import KDTree

from .obstacles import ObstacleArrays, paper_distance
from .params import Method, Params
from .types import Forces, Positions, Potentials, as_positions

RHO_FLOOR = 1e-6
"""[m] Distances at or below this are clamped to it (the paper's potentials are undefined at
rho <= 0). Only reached on or inside a surface, which a valid plan never does."""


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


def attraction(p: Positions, goals: Positions, params: Params):
    """(E4): rho_g, its gradient, U_att and F_att."""
    diff = p - goals
    rho_g = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    with np.errstate(invalid="ignore", divide="ignore"):
        grad_g = np.where(rho_g[:, None] > 0, diff / rho_g[:, None], 0.0)
    u_att = 0.5 * params.k_att * rho_g**params.m
    if params.m == 2.0:
        f_att = -params.k_att * diff
    else:
        f_att = -(0.5 * params.m * params.k_att * rho_g ** (params.m - 1))[:, None] * grad_g
    return rho_g, grad_g, u_att, f_att


def obstacle_repulsion(
    rho: np.ndarray,
    grad: np.ndarray,
    rho_g: np.ndarray,
    grad_g: np.ndarray,
    params: Params,
    goal_scaled: bool,
):
    """(E5) or, with ``goal_scaled``, the improved (E7). Returns U_obs (n, m), F_obs (n, m, 3)."""
    active = rho <= params.rho_obs
    rc = np.maximum(rho, RHO_FLOOR)
    inv = np.where(active, 1.0 / np.where(active, rc, 1.0) - 1.0 / params.rho_obs, 0.0)
    u = 0.5 * params.k_obs * inv * inv
    coef = params.k_obs * inv / (rc * rc)
    if not goal_scaled:
        return u, coef[..., None] * grad
    s = rho_g**params.re  # (n,)
    with np.errstate(divide="ignore"):
        s1 = np.where(rho_g > 0, rho_g ** (params.re - 1.0), 0.0)
    f1 = (coef * s[:, None])[..., None] * grad
    # -(Re/2) K_obs (1/rho - 1/rho_obs)^2 = -Re * U_obs(traditional)
    f2 = -(params.re * u)[..., None] * (s1[:, None] * grad_g)[:, None, :]
    return u * s[:, None], f1 + f2


def drone_pairs(p: Positions, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs (i < k) of drones within ``radius``, by k-d tree: pairs (p, 2), diff (p, 3), dist."""
    if p.shape[0] < 2:
        return np.empty((0, 2), dtype=np.intp), np.empty((0, 3)), np.empty(0)
    pairs = KDTree(p).query_pairs(radius, output_type="ndarray")
    if pairs.size == 0:
        return pairs.reshape(0, 2), np.empty((0, 3)), np.empty(0)
    diff = p[pairs[:, 0]] - p[pairs[:, 1]]
    dist = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    return pairs, diff, dist


def drone_repulsion(p: Positions, params: Params):
    """(E6), summed over neighbours: U_rep (n,), F_rep (n, 3), pairs, pair distances."""
    n = p.shape[0]
    pairs, diff, dist = drone_pairs(p, params.rho_rep)
    u_rep = np.zeros(n)
    f_rep = np.zeros((n, 3))
    if pairs.shape[0] == 0:
        return u_rep, f_rep, pairs, dist
    dc = np.maximum(dist, RHO_FLOOR)
    inv = 1.0 / dc - 1.0 / params.rho_rep
    u_pair = 0.5 * params.k_rep * inv * inv
    coef = params.k_rep * inv / (dc * dc * dc)  # divides diff by its length too
    fp = coef[:, None] * diff
    i, k = pairs[:, 0], pairs[:, 1]
    u_rep += np.bincount(i, u_pair, n) + np.bincount(k, u_pair, n)
    for c in range(3):
        f_rep[:, c] = np.bincount(i, fp[:, c], n) - np.bincount(k, fp[:, c], n)
    return u_rep, f_rep, pairs, dist


def field_terms(
    positions,
    goals,
    obstacles,
    params: Params | None = None,
    method: str | Method = Method.improved,
) -> FieldTerms:
    """All terms of the field; see :func:`field` for the arguments."""
    params = params or Params()
    method = method_of(method)
    p = as_positions(positions)
    g = as_positions(goals, "goals")
    if g.shape != p.shape:
        raise ValueError(f"goals must have the shape of positions {p.shape}, got {g.shape}")
    obs = ObstacleArrays.of(obstacles)
    rho_g, grad_g, u_att, f_att = attraction(p, g, params)
    rho, grad = paper_distance(p, obs)
    goal_scaled = method is Method.improved and params.goal_scaled
    u_obs, f_obs = obstacle_repulsion(rho, grad, rho_g, grad_g, params, goal_scaled)
    u_rep, f_rep, pairs, dist = drone_repulsion(p, params)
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
    obstacles : list of :class:`~skyform.Cylinder` / :class:`~skyform.Cone` (or ObstacleArrays)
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
    t = field_terms(positions, goals, obstacles, params, method)
    return t.u, t.f
