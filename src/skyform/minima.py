"""Local minima: detection, classification, and the escapes (docs/method.md, E9-E11).

Detection (the paper): a drone that is not at its goal is *stuck* when
``|U_all(t+1) - U_all(t)| < U_min``. Ours beside it: a drone is also stuck when it *oscillates*,
i.e. after ``OSC_WINDOW`` steps of length d it is less than one step d from where it was.

Classification from the obstacles within rho_obs whose repulsion is not negligible:

* one such obstacle: **Type 1** -> the paper's escape force: magnitude |F_obs^{i,j}|, horizontal,
  at theta = arcsin(r_j / (rho + r_j)) from the line of sight to the obstacle's axis (a tangent to
  the obstacle's circle at the drone's height), turning to the side of the goal;
* two or more: **Type 2** -> the weighted repulsion: sum_j w_j F_obs^{i,j} with normalised
  inverse-distance weights w_j = (1/rho_j) / sum_k (1/rho_k), so the nearest obstacle dominates
  and several repulsions can no longer add up to cancel the attraction;
* none, but other drones within rho_rep: **Type 3** (ours; a stall between drones) -> a sidestep
  to the drone's right of its goal direction, magnitude |F_rep| (two drones head on both keep
  right and pass).

An escape lasts until the drone arrives, or every obstacle involved is behind it (the horizontal
direction to the obstacle's axis points away from the goal), or it has flown
pi (r_j + rho_obs) of path (half a turn around the obstacle's influence circle); Type 3 lasts
``OSC_WINDOW`` steps. One occurrence is counted each time a drone *enters* the stuck state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .obstacles import radius_at_height
from .params import Method
from .subgoal import SubgoalEscape

OSC_WINDOW = 8  # [iterations] window of the oscillation test
NEGLIGIBLE = 0.05  # an obstacle's repulsion below this fraction of the largest one is ignored
TYPE_DRONES = 3
TYPE_OTHER = 0  # stuck, but no obstacle within rho_obs and no drone within rho_rep


@dataclass(frozen=True)
class Event:
    """One local-minimum occurrence: a drone entering the stuck state.

    ``type`` is 1 or 2 (the paper's), or 3 for a stall between drones; ``obstacles`` lists the
    indices of the obstacles involved; ``escape`` names the response applied (``none`` for the
    traditional method or with that escape switched off), e.g. ``tangent-left``.
    """

    iteration: int
    drone: int
    position: tuple[float, float, float]
    type: int
    obstacles: tuple[int, ...]
    escape: str


class MinimaTracker:
    """Per-drone stuck state, updated by the planner once per group and iteration."""

    def __init__(self, planner) -> None:
        self.planner = planner
        n = planner.n
        prm = planner.params
        self.params = prm
        improved = planner.method is Method.improved
        self.use_tangent = improved and prm.escape
        self.use_weighted = improved and prm.weighted
        self.events: list[Event] = []
        self.prev_u = np.full(n, np.nan)
        self.history = np.full((OSC_WINDOW, n, 3), np.nan)  # ring buffer of positions
        self.calls = np.zeros(n, dtype=np.int64)
        self.stuck = np.zeros(n, dtype=bool)
        self.kind = np.zeros(n, dtype=np.int8)  # 0 none, 1, 2, 3
        self.obstacle = np.full(n, -1, dtype=np.intp)  # prioritised obstacle (Type 1/2)
        self.side = np.zeros(n)  # +1 turn left (counter-clockwise), -1 right
        self.budget = np.zeros(n)  # path left before the escape ends [m]
        self.involved: dict[int, tuple[int, ...]] = {}
        self.tangent = np.zeros(n, dtype=bool)  # the tangent escape is on for this drone
        self.last_stuck = np.full((n, 3), np.nan)  # where the drone last got stuck [m]
        # ours: the complete escape (sub-goals from a global path, skyform.subgoal)
        on = self.use_tangent and prm.subgoal and not getattr(prm, "paper_only", False)
        s = planner.setup
        self.subgoal = (
            SubgoalEscape(prm, s.goals, s.leader_of < 0, planner.obs, self._end_escape)
            if on
            else None
        )

    # -----------------------------------------------------------------------------------------
    def adjust(self, idx: np.ndarray, u: np.ndarray, f: np.ndarray, parts) -> np.ndarray:
        """Detect, count and (improved method) escape. Returns the force to move along."""
        rho, grad, f_obs, rho_g = parts
        pl = self.planner
        p = pl.p[idx]
        prm = self.params
        tol = pl.tol
        slot = self.calls[idx] % OSC_WINDOW
        past = self.history[slot, idx]  # position OSC_WINDOW calls ago (NaN early on)
        self.history[slot, idx] = p
        self.calls[idx] += 1

        du = np.abs(u - self.prev_u[idx])
        self.prev_u[idx] = u
        moved = np.linalg.norm(p - past, axis=1)
        # the two tests; NaN (no history yet) compares False
        # the paper's test needs a static goal: a follower keeping pace with its moving slot has
        # a constant U_all without being stuck, so followers chasing a slot get the second only
        static = np.all(pl.goals[idx] == pl.setup.goals[idx], axis=1)
        stalled = (static & (du < prm.u_min)) | (moved < prm.step)
        away = rho_g > tol

        # End escapes that are over (arrival, obstacles behind, path budget spent), and release
        # drones that were stuck with no escape once they move on by themselves.
        active = self.stuck[idx]
        if active.any():
            self._end_escapes(idx, active, p, rho_g, tol, stalled)
            active = self.stuck[idx]

        # Detection, only for drones not already stuck and not at their goal.
        new = away & ~active & stalled
        if new.any():
            self._enter(idx, np.nonzero(new)[0], rho, f_obs)
        if self.subgoal is not None:  # ours: stuck twice in the same place -> a sub-goal
            self.subgoal.update(pl.p, pl.goals, idx, idx[new & self.stuck[idx]])
        return self._escape_forces(idx, f, p, rho, f_obs, grad)

    # -----------------------------------------------------------------------------------------
    def _enter(self, idx, rows, rho, f_obs) -> None:
        pl = self.planner
        prm = self.params
        mag = np.linalg.norm(f_obs[rows], axis=-1)  # (k, m)
        near = rho[rows] <= prm.rho_obs
        big = mag >= NEGLIGIBLE * np.max(mag, axis=1, initial=0.0)[:, None]
        inv = near & big & (mag > 0)
        count = inv.sum(axis=1)
        for k, (r, c) in enumerate(zip(rows.tolist(), count.tolist(), strict=True)):
            i = int(idx[r])
            obs = tuple(int(j) for j in np.nonzero(inv[k])[0])
            if c == 0:
                # no obstacle: a stall between drones, or nothing to escape from
                if self._has_neighbour(i):
                    kind, escape = TYPE_DRONES, "keep-right" if self.use_tangent else "none"
                    self.budget[i] = OSC_WINDOW * prm.step
                elif np.any(pl.goals[i] != pl.setup.goals[i]) or (
                    np.linalg.norm(pl.p[i] - pl.goals[i]) <= 2 * prm.step
                ):
                    # a follower echoing its leader's stall (the leader is the one counted), or
                    # a drone with nothing in range hopping within two steps of a goal that its
                    # leader's settling moves: not a local minimum
                    continue
                else:
                    # stuck with nothing in range (e.g. held on a lid by the guard): counted,
                    # nothing to escape from
                    kind, escape = TYPE_OTHER, "none"
            else:
                kind = 1 if c == 1 else 2
                j = min(obs, key=lambda jj: (rho[r, jj], jj))  # nearest, ties -> lowest index
                self.obstacle[i] = j
                others = [jj for jj in obs if jj != j]
                self.side[i] = self._side(i, j, others)
                # Type 2 stuck again within rho_obs of where it last got stuck: the weighting
                # alone did not get it out, so the tangent escape is added (ours)
                again = np.linalg.norm(pl.p[i] - self.last_stuck[i]) <= prm.rho_obs
                self.tangent[i] = self.use_tangent and (kind == 1 or bool(again))
                turn = "tangent-left" if self.side[i] > 0 else "tangent-right"
                parts = []
                if kind == 2 and self.use_weighted:
                    parts.append("weighted")
                if self.tangent[i]:
                    parts.append(turn)
                escape = "+".join(parts) or "none"
                r_j = float(pl.obs.r[j])
                self.budget[i] = np.pi * (r_j + prm.rho_obs)
            self.events.append(
                Event(
                    iteration=pl.iteration,
                    drone=i,
                    position=tuple(float(v) for v in pl.p[i]),
                    type=kind,
                    obstacles=obs,
                    escape=escape,
                )
            )
            self.stuck[i] = True
            self.last_stuck[i] = pl.p[i]
            self.kind[i] = kind
            self.involved[i] = obs
            if escape == "none":
                # Nothing will get it out: it stays counted as stuck until it moves on by itself.
                self.budget[i] = np.inf

    def _end_escape(self, i: int) -> None:
        """End drone i's escape now (its sub-goals start: it flies the plain field to them)."""
        self.stuck[i] = False
        self.kind[i] = 0
        self.tangent[i] = False
        self.obstacle[i] = -1
        self.involved.pop(i, None)
        self.history[:, i] = np.nan

    def _has_neighbour(self, i: int) -> bool:
        pl = self.planner
        d = np.linalg.norm(pl.p - pl.p[i], axis=1)
        d[i] = np.inf
        return bool((d <= self.params.rho_rep).any())

    def _side(self, i: int, j: int, others: list[int]) -> float:
        """+1: turn left (counter-clockwise seen from above) around obstacle j; -1: right.

        With other obstacles involved (Type 2), away from their centroid; otherwise to the side
        the goal lies on relative to the line of sight to j's axis. A tie (goal straight behind
        the obstacle) -> left, so the choice is deterministic and kept for the whole escape."""
        pl = self.planner
        c = np.array([pl.obs.x[j] - pl.p[i, 0], pl.obs.y[j] - pl.p[i, 1]])
        if others:
            o = np.array([pl.obs.x[others].mean(), pl.obs.y[others].mean()]) - pl.p[i, :2]
            cross = c[0] * o[1] - c[1] * o[0]  # > 0: the others lie to the left
            return -1.0 if cross > 0 else 1.0
        g = pl.goals[i, :2] - pl.p[i, :2]
        cross = c[0] * g[1] - c[1] * g[0]
        scale = np.linalg.norm(c) * np.linalg.norm(g)
        return 1.0 if cross >= -1e-9 * max(scale, 1e-300) else -1.0

    def _end_escapes(self, idx, active, p, rho_g, tol, stalled) -> None:
        pl = self.planner
        rows = np.nonzero(active)[0]
        drones = idx[rows]
        self.budget[drones] -= self.params.step
        done = (rho_g[rows] <= tol) | (self.budget[drones] <= 0)
        done |= np.isinf(self.budget[drones]) & ~stalled[rows]
        # obstacles involved now behind the drone (relative to its goal direction)
        g = pl.goals[drones, :2] - p[rows, :2]
        for k, i in enumerate(drones.tolist()):
            if done[k] or self.kind[i] == TYPE_DRONES:
                continue
            obs = self.involved.get(i, ())
            if obs:
                c = np.stack([pl.obs.x[list(obs)], pl.obs.y[list(obs)]], axis=1) - p[rows[k], :2]
                if np.all(c @ g[k] < 0):
                    done[k] = True
        if done.any():
            ended = drones[done]
            self.stuck[ended] = False
            self.kind[ended] = 0
            self.obstacle[ended] = -1
            self.tangent[ended] = False
            for i in ended.tolist():
                self.involved.pop(i, None)
            # restart the oscillation window so the escape's own path is not judged
            self.history[:, ended] = np.nan

    def _escape_forces(self, idx, f, p, rho, f_obs, grad=None) -> np.ndarray:
        rows = np.nonzero(self.stuck[idx])[0]
        if rows.size == 0:
            return f
        pl = self.planner
        f = f.copy()
        drones = idx[rows]
        kind = self.kind[drones]
        # Type 1: the tangent escape
        t1 = rows[(kind <= 2) & self.tangent[drones]]
        if t1.size:
            i = idx[t1]
            j = self.obstacle[i]
            cx, cy = pl.obs.x[j] - p[t1, 0], pl.obs.y[j] - p[t1, 1]
            dist_axis = np.hypot(cx, cy)
            r_j = radius_at_height(p[t1, 2], pl.obs)[np.arange(t1.size), j]
            live = (dist_axis > 0) & (r_j > 0) & np.isfinite(rho[t1, j])
            with np.errstate(invalid="ignore", divide="ignore"):
                theta = np.arcsin(np.clip(r_j / dist_axis, 0.0, 1.0))
                ux, uy = cx / dist_axis, cy / dist_axis
            ang = self.side[i] * theta
            ex = np.cos(ang) * ux - np.sin(ang) * uy
            ey = np.sin(ang) * ux + np.cos(ang) * uy
            mag = np.linalg.norm(f_obs[t1, j], axis=-1)
            add = np.zeros((t1.size, 3))
            add[:, 0] = np.where(live, mag * ex, 0.0)
            add[:, 1] = np.where(live, mag * ey, 0.0)
            if grad is not None:
                self._keep_clear(add, p[t1], rho[t1], grad[t1], own=j)
            f[t1] += add
        # Type 2: the weighted repulsion replaces the plain sum
        t2 = rows[(kind == 2) & self.use_weighted]
        if t2.size:
            r = rho[t2]
            near = r <= self.params.rho_obs
            with np.errstate(divide="ignore"):
                inv = np.where(near, 1.0 / np.maximum(r, 1e-6), 0.0)
            tot = inv.sum(axis=1, keepdims=True)
            w = np.where(tot > 0, inv / np.where(tot > 0, tot, 1.0), 0.0)
            f[t2] += np.einsum("km,kmc->kc", w - 1.0, f_obs[t2])
        # Type 3: keep right of the goal direction, as strong as the drones' repulsion
        t3 = rows[(kind == TYPE_DRONES) & self.use_tangent]
        if t3.size:
            i = idx[t3]
            g = pl.goals[i] - p[t3]
            gx, gy = g[:, 0], g[:, 1]
            h = np.hypot(gx, gy)
            with np.errstate(invalid="ignore", divide="ignore"):
                rx, ry = np.where(h > 0, gy / h, 1.0), np.where(h > 0, -gx / h, 0.0)
            f_rep = self._repulsion(t3, idx, f, f_obs)
            mag = np.linalg.norm(f_rep, axis=1)
            add = np.zeros((t3.size, 3))
            add[:, 0], add[:, 1] = mag * rx, mag * ry
            if grad is not None:
                self._keep_clear(add, p[t3], rho[t3], grad[t3], own=np.full(t3.size, -1))
            f[t3] += add
        return f

    def _keep_clear(self, add, p, rho, grad, own) -> None:
        """Remove, in place, every component of the escape forces ``add`` (k, 3) that points
        toward another obstacle within rho_obs (not the one escaped around, ``own``) or toward a
        drone within rho_rep: an escape may turn a drone, never push it at something else.
        A loop over the escaping drones only (a few at a time)."""
        from scipy.spatial import KDTree

        prm = self.params
        allp = self.planner.p
        near_drones = KDTree(allp).query_ball_point(p, prm.rho_rep) if allp.shape[0] > 1 else None
        for k in range(add.shape[0]):
            a = add[k]
            for j in np.nonzero(rho[k] <= prm.rho_obs)[0]:
                if j == own[k]:
                    continue
                nrm = grad[k, j]
                nn = float(nrm @ nrm)
                if nn > 0 and float(a @ nrm) < 0:
                    a -= (float(a @ nrm) / nn) * nrm
            if near_drones is None:
                continue
            d = allp[near_drones[k]] - p[k]
            r = np.sqrt(np.einsum("ij,ij->i", d, d))
            near = r > 0  # (the drone itself is at distance 0)
            for u in d[near] / r[near, None]:
                if float(a @ u) > 0:
                    a -= float(a @ u) * u

    def _repulsion(self, rows, idx, f, f_obs) -> np.ndarray:
        """The inter-drone part of the plain force for ``rows`` (f - F_att - sum F_obs)."""
        from .field import attraction

        pl = self.planner
        i = idx[rows]
        _, _, _, f_att = attraction(pl.p[i], pl.goals[i], self.params)
        return f[rows] - f_att - f_obs[rows].sum(axis=1)
