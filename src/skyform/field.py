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

DENSE_MAX_ENTRIES = 2048
"""drones x obstacles up to which :class:`ObstacleField` uses its dense layout."""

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


class ObstacleField:
    """The planner's obstacle terms for all ``n`` drones, fast at any ``n``.

    One iteration calls :meth:`update` once with the drones' positions (the paper's distance
    rho and the *goal-independent* parts of (E5)/(E7) for every drone x obstacle), then
    :meth:`terms` once per pass (the leaders', then the followers' after the leader moved and their
    goals changed), which applies the goal-dependent factors of (E7) to that pass's rows.

    The improved method's per-drone sums factor exactly::

        sum_j U_obs^{i,j} = rho_g^Re sum_j U5^{i,j}
        sum_j F_obs^{i,j} = rho_g^Re sum_j F5^{i,j} - Re rho_g^(Re-1) (sum_j U5^{i,j}) d rho_g/dX

    with U5, F5 the traditional (E5) terms, so the goal-independent sums are computed once.

    Two equivalent layouts (``tests/test_speed.py`` checks that they agree to 1e-12):

    * *dense* (``n x m <= DENSE_MAX_ENTRIES``): every term as an (n, m) or (n, m, 3) array, the
      fewest numpy calls, which is what costs at small sizes;
    * *sparse*: only the (drone, obstacle) entries with rho <= rho_obs are worked on (few: most
      drones are far from every obstacle most of the time) and the per-drone sums come from
      ``np.bincount``. The (n, m, 3) arrays handed to the local-minimum code (``grad``, ``f_obs``)
      are views of preallocated zero buffers in which only the active entries are written (and
      cleared on the next update).

    Either way ``grad`` and ``f_obs`` are zero where rho > rho_obs (no influence), read-only, and
    valid until the next :meth:`update`.
    """

    def __init__(self, obstacles, params: Params, n: int, dense: bool | None = None):
        self.obs = ObstacleArrays.of(obstacles)
        self.params = params
        self.n = n
        m = self.obs.m
        self.m = m
        self.dense = (n * m <= DENSE_MAX_ENTRIES) if dense is None else bool(dense)
        o = self.obs
        self._ox, self._oy, self._r, self._h = o.x, o.y, o.r, o.h
        self._slope = np.where(o.cone, o.r / o.h, 0.0)  # d rho / dZ of a cone, 0 for a cylinder
        self._any_cone = bool(o.cone.any())
        self._h_min = float(o.h.min()) if m else np.inf
        self._inv_rho0 = 1.0 / params.rho_obs
        self._zeros_nm3 = np.zeros((n, m, 3))
        self._zeros_nm3.flags.writeable = False
        self._zeros_n = np.zeros(n)
        self._zeros_n3 = np.zeros((n, 3))
        self._zeros_n.flags.writeable = False
        self._zeros_n3.flags.writeable = False
        self.zeros_row = self._zeros_nm3[0:1]
        self.zeros_nm3 = self._zeros_nm3
        if not self.dense:
            self._grad = np.zeros((n, m, 3))
            self._fobs = np.zeros((n, m, 3))
            self._grad_ro = self._grad.view()
            self._grad_ro.flags.writeable = False
            self._fobs_ro = self._fobs.view()
            self._fobs_ro.flags.writeable = False
            self._written = (np.empty(0, np.intp), np.empty(0, np.intp))

    # --- per iteration -----------------------------------------------------------------------
    def update(self, p: Positions) -> None:
        """Geometry and goal-independent obstacle terms at positions ``p`` (n, 3)."""
        prm = self.params
        n, m = p.shape[0], self.m
        self.any_active = False
        if m == 0:
            self.rho = np.empty((n, 0))
            return
        z = p[:, 2:3]
        dx = p[:, 0:1] - self._ox
        dy = p[:, 1:2] - self._oy
        if self.dense:  # few elements: the fewest calls
            d = np.hypot(dx, dy)
            rho = d - self._r
        else:  # many: the fewest passes over memory
            d = dx * dx
            d += dy * dy
            np.sqrt(d, out=d)  # horizontal distance to each axis
            rho = d - self._r
        if self._any_cone:
            rho += self._slope * z  # d - r (h - Z) / h for a cone
        if float(np.maximum.reduce(z, axis=None)) > self._h_min:
            rho[z > self._h] = np.inf
        self.rho = rho
        k_obs = prm.k_obs
        if self.dense:
            if float(np.minimum.reduce(rho, axis=None)) > prm.rho_obs:
                return
            self.any_active = True
            self.act = act = rho <= prm.rho_obs
            rc = np.maximum(rho, RHO_FLOOR)
            inv = 1.0 / rc
            inv -= self._inv_rho0
            inv *= act
            kinv = k_obs * inv
            self.u5_e = u5 = (0.5 * kinv) * inv
            rc *= rc
            coef = kinv / rc
            inv_d = act / np.maximum(d, 1e-300)  # 0 on an axis (d = 0: dx = dy = 0)
            grad = np.empty((n, m, 3))
            np.multiply(dx, inv_d, out=grad[..., 0])
            np.multiply(dy, inv_d, out=grad[..., 1])
            np.multiply(self._slope, act, out=grad[..., 2])
            self.grad = grad
            self.cg = grad * coef[..., None]
            self.u5 = np.add.reduce(u5, 1)
            self.f5 = None  # summed per pass, from the (goal-scaled) per-obstacle forces
            return
        # sparse: clear what the previous update wrote, then work on active entries only
        wi, wj = self._written
        if wi.size:
            self._grad[wi, wj] = 0.0
            self._fobs[wi, wj] = 0.0
        ai, aj = np.nonzero(rho <= prm.rho_obs)
        self._written = (ai, aj)
        self.ai, self.aj = ai, aj
        if ai.size == 0:
            return
        self.any_active = True
        r_a = rho[ai, aj]
        d_a = d[ai, aj]
        rc = np.maximum(r_a, RHO_FLOOR)
        inv = 1.0 / rc - self._inv_rho0
        self.u5_e = u5 = (0.5 * k_obs) * inv * inv
        coef = (k_obs * inv) / (rc * rc)
        inv_d = np.divide(1.0, d_a, out=np.zeros(ai.size), where=d_a > 0)
        g = np.empty((ai.size, 3))
        g[:, 0] = dx[ai, aj] * inv_d
        g[:, 1] = dy[ai, aj] * inv_d
        g[:, 2] = self._slope[aj]
        self._grad[ai, aj] = g
        self.cg = cg = g * coef[:, None]
        self.u5 = np.bincount(ai, u5, n)
        f5 = np.empty((n, 3))
        for c in range(3):
            f5[:, c] = np.bincount(ai, cg[:, c], n)
        self.f5 = f5

    def row_active(self, i: int) -> bool:
        """Whether drone ``i`` is within rho_obs of any obstacle (after :meth:`update`)."""
        if not self.any_active:
            return False
        if self.dense:
            return bool(np.count_nonzero(self.act[i]))
        lo, hi = np.searchsorted(self.ai, [i, i + 1])
        return bool(hi > lo)

    def f5_row(self, i: int) -> list[float]:
        """sum_j F5^{i,j} of drone ``i``, the traditional (E5) force, as [x, y, z]."""
        if self.dense:
            return np.add.reduce(self.cg[i], 0).tolist()
        return self.f5[i].tolist()

    def grad_row(self, i: int) -> np.ndarray:
        """``grad`` of drone ``i`` alone, (1, m, 3), read-only."""
        g = (self.grad if self.dense else self._grad_ro)[i : i + 1]
        g.flags.writeable = False
        return g

    def row_forces(self, i: int, s: float | None, pull) -> np.ndarray:
        """``f_obs`` (1, m, 3) of drone ``i`` alone, given its rho_g^Re and pull (see
        :meth:`terms`), or None, None for (E5)."""
        if self.dense:
            cg = self.cg[i : i + 1]
            if s is None:
                out = cg
            else:
                out = cg * s - self.u5_e[i : i + 1, :, None] * np.asarray(pull)
            out.flags.writeable = False
            return out
        lo, hi = np.searchsorted(self.ai, [i, i + 1])
        e = slice(int(lo), int(hi))
        if s is None:
            fe = self.cg[e]
        else:
            fe = self.cg[e] * s - self.u5_e[e, None] * np.asarray(pull)
        self._fobs[i, self.aj[e]] = fe
        return self._fobs_ro[i : i + 1]

    def terms(self, rows, s: np.ndarray | None, pull: np.ndarray | None):
        """Obstacle terms of drones ``rows`` (a slice or an index array) for one pass.

        Parameters
        ----------
        rows : slice or (k,) int array
        s : (k,) rho_g^Re of those drones, or None for the traditional (E5) terms
        pull : (k, 3) Re rho_g^(Re-1) d rho_g/dX of those drones (with ``s``)

        Returns
        -------
        u : (k,) sum_j U_obs^{i,j};  f : (k, 3) sum_j F_obs^{i,j};
        rho : (k, m);  grad : (k, m, 3) d rho/dX;  f_obs : (k, m, 3) each obstacle's force
        """
        rho = self.rho[rows]
        k = rho.shape[0]
        if not self.any_active:
            z3 = self._zeros_nm3[rows]
            return self._zeros_n[:k], self._zeros_n3[:k], rho, z3, z3
        u5 = self.u5[rows]
        if self.dense:
            cg = self.cg[rows]
            if s is not None:
                f_obs = cg * s[:, None, None]
                f_obs -= self.u5_e[rows][..., None] * pull[:, None, :]
                u = s * u5
            else:
                f_obs, u = cg, u5
            f = np.add.reduce(f_obs, 1)
            grad = self.grad[rows]
            for a in (grad, f_obs):
                a.flags.writeable = False
            return u, f, rho, grad, f_obs
        f5 = self.f5[rows]
        if s is not None:
            u = s * u5
            f = s[:, None] * f5 - u5[:, None] * pull
        else:
            u, f = u5, f5
        # sparse: write this pass's active entries into the f_obs buffer
        ai, aj = self.ai, self.aj
        if isinstance(rows, slice):
            r0 = rows.start or 0
            r1 = self.n if rows.stop is None else rows.stop
            lo, hi = np.searchsorted(ai, [r0, r1])
            e = slice(int(lo), int(hi))
            li = ai[e] - r0
        else:
            local = np.full(self.n, -1, dtype=np.intp)
            local[rows] = np.arange(len(rows))
            li = local[ai]
            e = np.nonzero(li >= 0)[0]
            li = li[e]
        if s is not None:
            fe = self.cg[e] * s[li, None] - self.u5_e[e, None] * pull[li]
        else:
            fe = self.cg[e]
        self._fobs[ai[e], aj[e]] = fe
        return u, f, rho, self._grad_ro[rows], self._fobs_ro[rows]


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
