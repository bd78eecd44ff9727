"""The planning loop (the paper's five steps) and its result.

Each iteration, for a formation:

1. the leader's goal is its target point (fixed);
2. the leader's net force is computed (attraction, obstacles, the followers' repulsion) and the
   leader moves one step ``d`` along it;
3. the followers' goals are recomputed from the leader's *new* position (E8);
4. each follower's net force is computed against the positions after the leader's move, and all
   followers move one step at once;
5. repeat until every drone is within ``goal_tolerance`` of its final goal, or ``max_iterations``.

Independent drones (``drones:`` in a scenario) are all leaders: steps 3-4 are empty and every
drone moves at once. Inter-drone neighbours come from one k-d tree per iteration.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import KDTree

from .field import RHO_FLOOR, ObstacleField, method_of
from .minima import Event, MinimaTracker
from .params import Method, Params
from .scenario import Scenario, Setup

Progress = Callable[[int, int, int], None]
"""progress(iteration, max_iterations, drones_arrived)"""


@dataclass
class PlanResult:
    """What :func:`plan` returns.

    Attributes
    ----------
    trajectory : (iterations + 1, n, 3) float64 [m]; row 0 is the start.
    reached : (n,) bool; True only where the final distance to the final goal is within
        ``stop.goal_tolerance``.
    goals : (n, 3) final goals [m].
    min_separation : (iterations + 1,) smallest distance between two drones at each iteration [m];
        ``inf`` where no pair was within ``params.rho_rep`` (the value is then above rho_rep).
    events : local-minimum events (see :mod:`skyform.minima`).
    metrics : dict with the same keys as ``skyform run --json``.
    """

    scenario: Scenario
    method: Method
    params: Params
    setup: Setup
    trajectory: np.ndarray
    reached: np.ndarray
    min_separation: np.ndarray
    path_length: np.ndarray  # (n,) [m]
    events: list[Event]
    planning_time_s: float
    metrics: dict = field(default_factory=dict)
    guard_stops: int = 0  # drone-steps the guard undid (ours; see Params.guard)
    safety_interventions: int = 0  # drone-steps the safety layer changed (skyform.separation)
    safety_deflections: int = 0  # drone-steps the layer turned right (anticipation, held back)
    safety_held: int = 0  # drone-steps the layer held back to under half their length

    @property
    def iterations(self) -> int:
        return self.trajectory.shape[0] - 1

    @property
    def goals(self) -> np.ndarray:
        return self.setup.goals

    @property
    def names(self) -> tuple[str, ...]:
        return self.setup.names

    def goal_trajectory(self) -> np.ndarray:
        """Each drone's goal at every iteration, (iterations + 1, n, 3) [m]."""
        s = self.setup
        g = np.broadcast_to(s.goals, self.trajectory.shape).copy()
        f = np.nonzero(s.leader_of >= 0)[0]
        if f.size:
            g[:, f] = self.trajectory[:, s.leader_of[f]] + s.offsets[f]
        return g

    def distance_to_goal(self) -> np.ndarray:
        """(iterations + 1, n) distance of each drone to its current goal [m]."""
        return np.linalg.norm(self.trajectory - self.goal_trajectory(), axis=-1)


def _as_rows(idx: np.ndarray) -> slice | np.ndarray:
    """A contiguous ascending index array as a slice (views instead of copies), else itself."""
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


class Pairs:
    """Drone pairs within rho_rep: ``i < k`` (q,) int, ``diff = p_i - p_k`` (q, 3) [m] and
    ``dist`` (q,) [m]; their (E6) values are computed once, on demand (:meth:`values`).

    ``lead`` holds, for a formation's follower pass, the pairs between the leader and the
    followers recomputed after the leader moved (``i`` the leader, ``k`` the follower).
    """

    __slots__ = ("diff", "dist", "fp", "i", "k", "lead", "u")

    def __init__(self, i, k, diff, dist, u=None, fp=None, lead: Pairs | None = None):
        self.i, self.k, self.diff, self.dist = i, k, diff, dist
        self.u, self.fp, self.lead = u, fp, lead

    def __iter__(self):
        """``pairs (q, 2), diff, dist``: unpacks like the foundation's ``_pairs`` result."""
        return iter((np.stack([self.i, self.k], axis=1), self.diff, self.dist))

    def values(self, prm: Params) -> tuple[np.ndarray, np.ndarray]:
        """U_rep^{i,k} (q,) and the force on drone i (q, 3) (on drone k it is the negative)."""
        if self.u is None:
            dc = np.maximum(self.dist, RHO_FLOOR)
            inv = 1.0 / dc - 1.0 / prm.rho_rep
            self.u = (0.5 * prm.k_rep) * inv * inv
            self.fp = ((prm.k_rep * inv) / (dc * dc * dc))[:, None] * self.diff
        return self.u, self.fp

    def subset(self, mask: np.ndarray) -> Pairs:
        u = None if self.u is None else self.u[mask]
        fp = None if self.fp is None else self.fp[mask]
        return Pairs(self.i[mask], self.k[mask], self.diff[mask], self.dist[mask], u, fp)


def _no_pairs() -> Pairs:
    return Pairs(np.empty(0, np.intp), np.empty(0, np.intp), np.empty((0, 3)), np.empty(0))


class NeighbourList:
    """Exact drone pairs within ``radius``, from a k-d tree that is rebuilt only when needed.

    The tree is queried with ``radius + skin`` (a Verlet list). While no drone is more than
    ``skin / 2`` from where it was at that query, every pair now within ``radius`` is among those
    candidates (|p_i - p_k| <= radius implies their distance then was <= radius + skin), so each
    iteration only measures the candidates and keeps those within ``radius``: exactly the pairs
    ``KDTree(p).query_pairs(radius)`` gives, in another order.

    How far the drones have got is measured from the positions, or, when the caller passes
    ``moved`` (an upper bound on how far any drone moved since the previous call: the planner's
    step d), added up from those bounds.
    """

    def __init__(self, radius: float, skin: float):
        self.radius, self.skin = float(radius), float(skin)
        self._ref: np.ndarray | None = None
        self._limit = 0.5 * self.skin * (1.0 - 1e-9) - 1e-9
        self._drift = 0.0
        self.rebuilds = 0

    def pairs(self, p: np.ndarray, moved: float | None = None) -> Pairs:
        """The pairs (i < k) within ``radius`` at positions ``p`` (n, 3)."""
        if p.shape[0] < 2:
            return _no_pairs()
        if self._ref is not None:
            if moved is None:
                dev = p - self._ref
                self._drift = math.sqrt(float(_max(_sum1(dev * dev), axis=None)))
            else:
                self._drift += moved
        if self._ref is None or self._drift > self._limit:
            cand = KDTree(p).query_pairs(self.radius + self.skin, output_type="ndarray")
            cand = cand.reshape(-1, 2)
            self._ci, self._ck = cand[:, 0].copy(), cand[:, 1].copy()
            self._ref = p.copy()
            self._drift = 0.0
            self.rebuilds += 1
        ci, ck = self._ci, self._ck
        if ci.size == 0:
            return _no_pairs()
        diff = p[ci] - p[ck]
        dist = _norm(diff)
        near = (dist <= self.radius).nonzero()[0]
        if near.size == ci.size:
            return Pairs(ci, ck, diff, dist)
        return Pairs(ci[near], ck[near], diff[near], dist[near])


_SIGNS = np.array([1.0, -1.0, -1.0, -1.0])
# ufunc reductions called directly: the ndarray methods add a Python-level wrapper, which is
# what costs at small sizes
_min, _max, _sum0 = np.minimum.reduce, np.maximum.reduce, np.add.reduce


def _sum1(a):
    return np.add.reduce(a, 1)


def _norm(v: np.ndarray) -> np.ndarray:
    """Row norms of (k, 3) vectors (two hypot calls: fewer than square, sum, sqrt)."""
    return np.hypot(np.hypot(v[:, 0], v[:, 1]), v[:, 2])


_ADD_AT_MAX = 64  # pairs up to which np.add.at beats eight np.bincount calls


def _scatter(k: int, i, kk, u, fp):
    """Sum pair terms onto k rows: +fp on row i, -fp on row kk, u on both."""
    if i.size <= _ADD_AT_MAX:
        w = np.empty((i.size, 4))
        w[:, 0] = u
        w[:, 1:] = fp
        out = np.zeros((k, 4))
        np.add.at(out, i, w)
        np.add.at(out, kk, w * _SIGNS)
        return out[:, 0], out[:, 1:]
    ur = np.bincount(i, u, k) + np.bincount(kk, u, k)
    fr = np.empty((k, 3))
    for c in range(3):
        fr[:, c] = np.bincount(i, fp[:, c], k) - np.bincount(kk, fp[:, c], k)
    return ur, fr


class Planner:
    """Step-by-step planner; :func:`plan` runs it to the end.

    ``Planner(scenario, method).step()`` performs one iteration (used by the benchmarks).

    One iteration costs O(n + pairs + active drone-obstacle entries) plus one O(n x m) distance
    pass: neighbours from a k-d tree (:class:`NeighbourList`), obstacle terms from
    :class:`~skyform.field.ObstacleField` (dense arrays for small n x m, active entries only for
    large), pair sums by ``np.bincount``; no Python loop over drones. A formation's leader (one
    drone) is computed with plain floats, where numpy's per-call cost would dominate.
    """

    def __init__(self, scenario: Scenario, method: str | Method | None = None):
        self.scenario = scenario
        self.method = method_of(method if method is not None else scenario.method)
        self.params = scenario.params
        self.setup = scenario.setup()
        s = self.setup
        self.n = n = s.starts.shape[0]
        self.obs = s.obstacles
        self.tol = scenario.stop.goal_tolerance
        self.max_iterations = scenario.stop.max_iterations
        self.leaders = np.nonzero(s.leader_of < 0)[0]
        self.followers = np.nonzero(s.leader_of >= 0)[0]
        self.follower_leader = s.leader_of[self.followers]
        self._rows = {"l": _as_rows(self.leaders), "f": _as_rows(self.followers)}
        self._is_leader = s.leader_of < 0
        # "drones": all leaders; "formation": drone 0 leads drones 1..n-1; else the general path
        if self.followers.size == 0:
            self._mode = "drones"
        elif self.leaders.size == 1 and self.leaders[0] == 0 and self._rows["f"] == slice(1, n):
            self._mode = "formation"
        else:
            self._mode = "general"
        self._local = {}
        for name, idx in (("l", self.leaders), ("f", self.followers)):
            local = np.full(n, -1, dtype=np.intp)
            local[idx] = np.arange(idx.size)
            self._local[name] = local
        self._offsets_f = s.offsets[self.followers]
        self._final = {"l": s.goals[self.leaders], "f": s.goals[self.followers]}
        self.goal_scaled = self.method is Method.improved and self.params.goal_scaled
        self.p = s.starts.copy()
        self.goals = s.goals.copy()
        self._update_follower_goals()
        self.iteration = 0
        self.path_length = np.zeros(n)
        self.obstacle_field = ObstacleField(self.obs, self.params, n)
        self.neighbours = NeighbourList(self.params.rho_rep, self._skin())
        self._moved = 0.0  # bound on any drone's displacement since the last neighbour query
        self._m0 = np.zeros(0, dtype=bool)
        self.minima = MinimaTracker(self)
        self.guard_stops = 0  # drone-steps undone by the guard
        self._guard_near: np.ndarray | None = None
        self._guard_until = 0
        self.layer = None  # the safety layer's counters (ours; see skyform.separation)
        if self.params.safety and not getattr(self.params, "paper_only", False):
            from .separation import LayerState

            self.layer = LayerState()

    def _skin(self) -> float:
        """Verlet skin [m]: at least 7 steps of motion between k-d tree rebuilds."""
        return min(15.0 * self.params.step, 0.5 * self.params.rho_rep)

    # --- the pieces of one iteration ---------------------------------------------------------
    def _update_follower_goals(self) -> None:
        if self.followers.size:
            if self._mode == "formation":
                lp = self.p[0]
            else:
                lp = self.p[self.follower_leader]
            self.goals[self._rows["f"]] = lp + self._offsets_f

    def _pair_terms(self, which: str, k: int, pr: Pairs):
        """Sum of (E6) over the pairs ``pr`` for the k drones of ``which``: U_rep, F_rep, or
        (None, None) when no pair touches them."""
        prm = self.params
        if self._mode == "formation" and which == "f":
            if pr.i.size:
                u, fp = pr.values(prm)
                ur, fr = _scatter(k, pr.i - 1, pr.k - 1, u, fp)
            else:
                ur = fr = None
            if pr.lead is not None:  # leader-follower pairs: only the follower's side
                u, fp = pr.lead.values(prm)
                kk = pr.lead.k - 1  # each follower at most once
                if ur is None:
                    ur, fr = np.zeros(k), np.zeros((k, 3))
                ur[kk] += u
                fr[kk] -= fp
            return ur, fr
        if pr.i.size == 0:
            return None, None
        u, fp = pr.values(prm)
        if self._mode == "drones":
            return _scatter(k, pr.i, pr.k, u, fp)
        if self._mode == "formation":  # the leader, drone 0, is always the smaller index
            m0 = self._m0 = pr.i == 0
            if not np.count_nonzero(m0):
                return None, None
            return _sum0(u[m0], keepdims=True), _sum0(fp[m0], keepdims=True)
        local = self._local[which]
        rows = np.concatenate([local[pr.i], local[pr.k]])
        ok = rows >= 0
        if not np.count_nonzero(ok):
            return None, None
        fp2 = np.concatenate([fp, -fp])[ok]
        u2 = np.concatenate([u, u])[ok]
        rows = rows[ok]
        ur = np.bincount(rows, u2, k)
        fr = np.empty((k, 3))
        for c in range(3):
            fr[:, c] = np.bincount(rows, fp2[:, c], k)
        return ur, fr

    def _foundation_call(self, idx, pairs, diff, dist) -> tuple[str, Pairs]:
        """``_forces(idx, pairs, diff, dist)``, the foundation's form (tests use it), at the
        current positions: which group ``idx`` is, and its pairs."""
        which = "l" if np.array_equal(idx, self.leaders) else "f"
        if diff is not None:
            pairs = np.asarray(pairs).reshape(-1, 2)
            pairs = Pairs(pairs[:, 0], pairs[:, 1], np.asarray(diff), np.asarray(dist))
        self.obstacle_field.update(self.p)
        if which == "f":
            self._m0 = pairs.i == 0
            pairs = self._leader_pairs(pairs)
        return which, pairs

    def _forces(self, which: str, pairs: Pairs, diff=None, dist=None):
        """Net force and potential on the leaders ('l') or the followers ('f') given neighbour
        pairs (global indices); the obstacle geometry comes from this iteration's update.

        Returns U (k,), F (k, 3) and the parts (rho, grad, f_obs, rho_g) for the local-minimum
        code (see :class:`~skyform.field.ObstacleField` for their shapes and lifetime).
        """
        if not isinstance(which, str):
            which, pairs = self._foundation_call(which, pairs, diff, dist)
        if which == "l" and self._mode == "formation":
            return self._leader_forces(pairs)
        prm = self.params
        rows = self._rows[which]
        diff = self.p[rows] - self.goals[rows]  # X - X_g
        rho_g = _norm(diff)
        r2 = rho_g * rho_g
        self._pass = (diff, rho_g)  # reused by _move: the drones have not moved in between
        # (E4) attraction
        if prm.m == 2.0:
            u = (0.5 * prm.k_att) * r2
            f = (-prm.k_att) * diff
        else:
            u = (0.5 * prm.k_att) * rho_g**prm.m
            w = np.divide(
                (0.5 * prm.m * prm.k_att) * rho_g ** (prm.m - 1.0),
                rho_g,
                out=np.zeros_like(rho_g),
                where=rho_g > 0,
            )
            f = (-w)[:, None] * diff
        # (E5) / (E7) obstacles
        of = self.obstacle_field
        if of.any_active:
            if self.goal_scaled:
                s = rho_g**prm.re
                # Re rho_g^(Re-1) d rho_g/dX = Re rho_g^Re / rho_g^2 (X - X_g); 0 at the goal
                if float(_min(r2, axis=None)) > 0:
                    w = (prm.re * s) / r2
                else:
                    w = np.divide(prm.re * s, r2, out=np.zeros_like(r2), where=r2 > 0)
                pull = w[:, None] * diff
            else:
                s = pull = None
            u_obs, f_obs_sum, rho, grad, f_obs = of.terms(rows, s, pull)
            u += u_obs
            f += f_obs_sum
        else:
            rho, grad, f_obs = of.rho[rows], of.zeros_nm3[rows], of.zeros_nm3[rows]
        # (E6) inter-drone
        u_rep, f_rep = self._pair_terms(which, diff.shape[0], pairs)
        if u_rep is not None:
            u += u_rep
            f += f_rep
        return u, f, (rho, grad, f_obs, rho_g)

    def _leader_forces(self, pairs: Pairs):
        """:meth:`_forces` for a formation's single leader (drone 0), in plain floats."""
        prm = self.params
        px, py, pz = self.p[0].tolist()
        gx, gy, gz = self.goals[0].tolist()
        dx, dy, dz = px - gx, py - gy, pz - gz
        r2 = dx * dx + dy * dy + dz * dz
        rho_g = math.sqrt(r2)
        self._lead_pass = (dx, dy, dz, rho_g)
        if prm.m == 2.0:
            u = 0.5 * prm.k_att * r2
            w = prm.k_att
        else:
            u = 0.5 * prm.k_att * rho_g**prm.m
            w = 0.5 * prm.m * prm.k_att * rho_g ** (prm.m - 1.0) / rho_g if rho_g > 0 else 0.0
        fx, fy, fz = -w * dx, -w * dy, -w * dz
        of = self.obstacle_field
        if of.row_active(0):
            u5, (f5x, f5y, f5z) = float(of.u5[0]), of.f5_row(0)
            if self.goal_scaled:
                s = rho_g**prm.re
                w = prm.re * s / r2 if r2 > 0 else 0.0
                qx, qy, qz = w * dx, w * dy, w * dz  # the pull Re rho_g^(Re-1) d rho_g/dX
                u += s * u5
                fx += s * f5x - u5 * qx
                fy += s * f5y - u5 * qy
                fz += s * f5z - u5 * qz
                f_obs = of.row_forces(0, s, (qx, qy, qz))
            else:
                u += u5
                fx, fy, fz = fx + f5x, fy + f5y, fz + f5z
                f_obs = of.row_forces(0, None, None)
            rho, grad = of.rho[0:1], of.grad_row(0)
        else:
            rho, grad, f_obs = of.rho[0:1], of.zeros_row, of.zeros_row
        f = np.array([[fx, fy, fz]])
        u_rep, f_rep = self._pair_terms("l", 1, pairs)
        if u_rep is not None:
            u += float(u_rep[0])
            f += f_rep
        return np.array([u]), f, (rho, grad, f_obs, np.array([rho_g]))

    def _move(self, which: str, f: np.ndarray) -> None:
        """Move the leaders or followers one step along ``f``; land exactly on a static goal
        within a step."""
        if which == "l" and self._mode == "formation":
            return self._move_leader(f)
        step = self.params.step
        rows = self._rows[which]
        diff, rho_g = self._pass
        norm = _norm(f)
        if _min(norm, axis=None) > 0 and math.isfinite(_sum0(norm, axis=None)):
            moving = None  # all
            delta = f * (step / norm)[:, None]
            length = step
        else:
            moving = (norm > 0) & (norm < np.inf)  # False for nan too
            scale = np.divide(step, norm, out=np.zeros_like(norm), where=moving)
            delta = f * scale[:, None]
            delta[~moving] = 0.0  # f may hold inf or nan there
            length = step * moving
        if float(_min(rho_g, axis=None)) <= step:
            near = rho_g <= step
            to_goal = -diff
            static = np.all(self.goals[rows] == self._final[which], axis=1)
            toward = _sum1(f * to_goal) > 0
            land = static & near & (toward if moving is None else toward | ~moving)
            if np.count_nonzero(land):
                delta[land] = to_goal[land]
                length = np.where(land, rho_g, length)
        self.path_length[rows] += length
        self.p[rows] += delta

    def _move_leader(self, f: np.ndarray) -> None:
        """:meth:`_move` for a formation's leader (its goal is static), in plain floats."""
        step = self.params.step
        dx, dy, dz, rho_g = self._lead_pass
        fx, fy, fz = f[0].tolist()
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        moving = 0.0 < norm < math.inf
        if rho_g <= step and (not moving or -(fx * dx + fy * dy + fz * dz) > 0):
            delta, length = (-dx, -dy, -dz), rho_g  # land on the goal
        elif moving:
            sc = step / norm
            delta, length = (fx * sc, fy * sc, fz * sc), step
        else:
            return
        p = self.p[0]
        p += delta
        self.path_length[0] += length

    def _pairs(self, p: np.ndarray) -> Pairs:
        moved, self._moved = self._moved, 0.0
        return self.neighbours.pairs(p, moved)

    def _leader_pairs(self, pairs: Pairs) -> Pairs:
        """Replace every pair that involves a leader by one recomputed at the current positions
        (the leaders have just moved); O(n x leaders), used for formations (one leader)."""
        rho_rep = self.params.rho_rep
        if self._mode == "formation":
            ff = pairs
            if pairs.i.size:
                m0 = self._m0  # pairs of the leader (drone 0), from its pass
                if np.count_nonzero(m0):
                    ff = pairs.subset(~m0)
            d = self.p[0] - self.p[1:]
            r = _norm(d)
            if float(_min(r, axis=None)) <= rho_rep:
                near = (r <= rho_rep).nonzero()[0]
                ff = Pairs(ff.i, ff.k, ff.diff, ff.dist, ff.u, ff.fp)  # not the step's object
                ff.lead = Pairs(np.zeros(near.size, np.intp), near + 1, d[near], r[near])
            return ff
        is_l = self._is_leader
        parts = []
        if pairs.i.size:
            parts.append(pairs.subset(~(is_l[pairs.i] | is_l[pairs.k])))
        others = self.followers
        for li in self.leaders:
            d = self.p[li] - self.p[others]
            r = _norm(d)
            near = r <= rho_rep
            if np.count_nonzero(near):
                k = others[near]
                parts.append(Pairs(np.full(k.size, li), k, d[near], r[near]))
        if not parts:
            return _no_pairs()
        if len(parts) == 1:
            return parts[0]
        cat = [np.concatenate([getattr(q, a) for q in parts]) for a in ("i", "k", "diff", "dist")]
        return Pairs(*cat)

    def step(self) -> float:
        """One iteration of the five-step loop. Returns the smallest pair distance at the
        positions the iteration started from (``inf`` if none was within rho_rep)."""
        pairs = self._pairs(self.p)
        min_sep = float(_min(pairs.dist, axis=None)) if pairs.dist.size else np.inf
        p_now = self.p.copy() if self.layer is not None else None
        # obstacle geometry at the positions the iteration starts from: the leaders' force uses
        # it, and the followers have not moved when theirs is computed
        self.obstacle_field.update(self.p)
        # steps 1-2: the leaders
        u_l, f_l, parts_l = self._forces("l", pairs)
        f_l = self.minima.adjust(self.leaders, u_l, f_l, parts_l)
        before = self.p[self._rows["l"]].copy() if self.params.guard else None
        self._move("l", f_l)
        if before is not None:
            self._guard(self._rows["l"], before)
        if self.followers.size:
            # step 3: followers' goals from the leader's new position
            self._update_follower_goals()
            # step 4: followers against the positions after the leader moved
            pairs = self._leader_pairs(pairs)
            u_f, f_f, parts_f = self._forces("f", pairs)
            f_f = self.minima.adjust(self.followers, u_f, f_f, parts_f)
            before = self.p[self._rows["f"]].copy() if self.params.guard else None
            self._move("f", f_f)
            if before is not None:
                self._guard(self._rows["f"], before)
        if p_now is not None:  # the safety layer: one call on all next positions (ours)
            self._safety_layer(p_now)
        self.iteration += 1
        self._moved = self.params.step  # no drone moved further this iteration
        return min_sep

    def _safety_layer(self, p_now: np.ndarray) -> None:
        from .separation import PLAN_MARGIN, constrain

        lim = self.scenario.limits
        q, _ = constrain(
            p_now,
            self.p,
            self.obs,
            lim.min_distance + PLAN_MARGIN,
            lim.min_clearance + PLAN_MARGIN,
            self.layer,
        )
        self.path_length += _norm(q - p_now) - _norm(self.p - p_now)
        self.p[:] = q

    GUARD_REFRESH = 5  # [iterations] between refreshes of the guard's candidate list

    def _near_obstacles(self) -> np.ndarray:
        """(n,) bool: drones that may be inside some solid after their next step. Refreshed every
        GUARD_REFRESH iterations with a margin of 2 GUARD_REFRESH steps: no drone moves more than
        one step an iteration, so a drone left out cannot reach a solid before the refresh."""
        if self._guard_near is None or self.iteration >= self._guard_until:
            o = self.obs
            margin = 2 * self.GUARD_REFRESH * self.params.step
            d = np.hypot(self.p[:, 0:1] - o.x, self.p[:, 1:2] - o.y)
            self._guard_near = ((d - o.r <= margin) & (self.p[:, 2:3] - o.h <= margin)).any(axis=1)
            self._guard_until = self.iteration + self.GUARD_REFRESH
        return self._guard_near

    def _inside(self, p: np.ndarray) -> np.ndarray:
        """(k,) bool: the point is inside, or on the surface of, some solid obstacle."""
        o = self.obs
        d = np.hypot(p[:, 0:1] - o.x, p[:, 1:2] - o.y)
        z = p[:, 2:3]
        r_at = np.where(o.cone, o.r * (o.h - z) / o.h, o.r)
        return ((z <= o.h) & (d <= r_at)).any(axis=1)

    def _guard(self, rows, before: np.ndarray) -> None:
        """Ours (``Params.guard``): undo a step that ended inside a solid obstacle, or on its
        surface, by the true 3D geometry (the paper's distance is blind above a top, and a step
        of d can jump into a crack narrower than d); lift a step that went below the ground to
        z = 0. An undone step slides instead where it can: its horizontal part alone (across a
        lid), else its vertical part alone (along a wall), else the drone stays. Vectorised over
        the group; the cost is one n x m pass."""
        p = self.p[rows]
        after = p.copy()
        low = p[:, 2] < 0.0
        if np.count_nonzero(low):
            p[low, 2] = 0.0
        if self.obs.m:
            near = self._near_obstacles()[rows]
            inside = np.zeros(p.shape[0], dtype=bool)
            if np.count_nonzero(near):
                kn = np.nonzero(near)[0]
                inside[kn] = self._inside(p[kn])
            if np.count_nonzero(inside):
                # slide: keep the horizontal part of the step, else the vertical part, else stay
                k = np.nonzero(inside)[0]
                step = p[k] - before[k]
                for keep in ((1.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)):
                    trial = before[k] + step * np.array(keep)
                    trial[:, 2] = np.maximum(trial[:, 2], 0.0)
                    bad = self._inside(trial)
                    ok = ~bad
                    p[k[ok]] = trial[ok]
                    k, step = k[bad], step[bad]
                    if k.size == 0:
                        break
                p[k] = before[k]  # (the starting point is outside, so this always holds)
                self.guard_stops += int(np.count_nonzero(inside))
        changed = np.any(p != after, axis=1)
        if np.count_nonzero(changed):
            self.p[rows] = p
            pl = self.path_length[rows]
            pl[changed] += np.linalg.norm(p[changed] - before[changed], axis=1) - np.linalg.norm(
                after[changed] - before[changed], axis=1
            )
            self.path_length[rows] = pl

    def arrived(self) -> np.ndarray:
        """(n,) bool: within goal_tolerance of the *final* goal."""
        d = np.linalg.norm(self.p - self.setup.goals, axis=1)
        return d <= self.tol

    def run(self, progress: Progress | None = None) -> PlanResult:
        n, t_max = self.n, self.max_iterations
        traj = np.empty((t_max + 1, n, 3))
        min_sep = np.full(t_max + 1, np.inf)
        traj[0] = self.p
        t0 = time.perf_counter()
        last_report = t0
        while self.iteration < t_max:
            arrived = self.arrived()
            if arrived.all():
                break
            it = self.iteration
            min_sep[it] = self.step()
            traj[self.iteration] = self.p
            if progress is not None:
                now = time.perf_counter()
                if now - last_report > 0.1:
                    progress(self.iteration, t_max, int(arrived.sum()))
                    last_report = now
        elapsed = time.perf_counter() - t0
        t = self.iteration
        dist = self._pairs(self.p).dist
        min_sep[t] = float(dist.min()) if dist.size else np.inf
        # a view, not a copy: the frames never filled were never touched, so they cost no memory
        traj = traj[: t + 1]
        min_sep = min_sep[: t + 1]
        if progress is not None:
            progress(t, t_max, int(self.arrived().sum()))
        result = PlanResult(
            scenario=self.scenario,
            method=self.method,
            params=self.params,
            setup=self.setup,
            trajectory=traj,
            reached=self.arrived(),
            min_separation=min_sep,
            path_length=self.path_length.copy(),
            events=list(self.minima.events),
            planning_time_s=elapsed,
            guard_stops=self.guard_stops,
            safety_interventions=self.layer.interventions if self.layer is not None else 0,
            safety_deflections=self.layer.deflections if self.layer is not None else 0,
            safety_held=self.layer.held_steps if self.layer is not None else 0,
        )
        from .metrics import compute_metrics

        result.metrics = compute_metrics(result)
        return result


def plan(
    scenario: Scenario, method: str | Method | None = None, progress: Progress | None = None
) -> PlanResult:
    """Plan every drone's path with the paper's leader-follower APF.

    Parameters
    ----------
    scenario : Scenario
        From :func:`skyform.load_scenario`.
    method : {"traditional", "improved"}, optional
        Defaults to the scenario's ``method`` (itself ``improved`` by default).
    progress : callable, optional
        Called as ``progress(iteration, max_iterations, drones_arrived)`` a few times a second.
    """
    return Planner(scenario, method).run(progress)
