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

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import KDTree

from .field import attraction, method_of, obstacle_repulsion
from .minima import Event, MinimaTracker
from .obstacles import paper_distance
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


class Planner:
    """Step-by-step planner; :func:`plan` runs it to the end.

    ``Planner(scenario, method).step()`` performs one iteration (used by the benchmarks).
    """

    def __init__(self, scenario: Scenario, method: str | Method | None = None):
        self.scenario = scenario
        self.method = method_of(method if method is not None else scenario.method)
        self.params = scenario.params
        self.setup = scenario.setup()
        s = self.setup
        self.n = s.starts.shape[0]
        self.obs = s.obstacles
        self.tol = scenario.stop.goal_tolerance
        self.max_iterations = scenario.stop.max_iterations
        self.leaders = np.nonzero(s.leader_of < 0)[0]
        self.followers = np.nonzero(s.leader_of >= 0)[0]
        self.follower_leader = s.leader_of[self.followers]
        self.goal_scaled = self.method is Method.improved and self.params.goal_scaled
        self.p = s.starts.copy()
        self.goals = s.goals.copy()
        self._update_follower_goals()
        self.iteration = 0
        self.path_length = np.zeros(self.n)
        self.minima = MinimaTracker(self)
        self._last_min_sep = np.inf

    # --- the pieces of one iteration ---------------------------------------------------------
    def _update_follower_goals(self) -> None:
        if self.followers.size:
            self.goals[self.followers] = (
                self.p[self.follower_leader] + self.setup.offsets[self.followers]
            )

    def _forces(self, idx: np.ndarray, pairs: np.ndarray, diff: np.ndarray, dist: np.ndarray):
        """Net force and potential on drones ``idx`` given neighbour pairs (global indices)."""
        prm = self.params
        p, g = self.p[idx], self.goals[idx]
        rho_g, grad_g, u_att, f_att = attraction(p, g, prm)
        rho, grad = paper_distance(p, self.obs)
        u_obs, f_obs = obstacle_repulsion(rho, grad, rho_g, grad_g, prm, self.goal_scaled)
        u = u_att + u_obs.sum(axis=1)
        f = f_att + f_obs.sum(axis=1)
        if pairs.shape[0]:
            # map global -> local rows; pairs not touching idx are dropped
            local = np.full(self.n, -1, dtype=np.intp)
            local[idx] = np.arange(idx.size)
            dc = np.maximum(dist, 1e-6)
            inv = 1.0 / dc - 1.0 / prm.rho_rep
            u_pair = 0.5 * prm.k_rep * inv * inv
            fp = (prm.k_rep * inv / (dc * dc * dc))[:, None] * diff
            m = idx.size
            for col, sign in ((0, 1.0), (1, -1.0)):
                rows = local[pairs[:, col]]
                ok = rows >= 0
                if ok.any():
                    u += np.bincount(rows[ok], u_pair[ok], m)
                    for c in range(3):
                        f[:, c] += sign * np.bincount(rows[ok], fp[ok, c], m)
        return u, f, (rho, grad, f_obs, rho_g)

    def _move(self, idx: np.ndarray, f: np.ndarray) -> None:
        """Move drones ``idx`` one step along ``f``; land exactly on a static goal within a step."""
        step = self.params.step
        p, g = self.p[idx], self.goals[idx]
        to_goal = g - p
        rho_g = np.linalg.norm(to_goal, axis=1)
        norm = np.linalg.norm(f, axis=1)
        moving = np.isfinite(norm) & (norm > 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            delta = np.where(moving[:, None], f * (step / norm)[:, None], 0.0)
        static = np.all(g == self.setup.goals[idx], axis=1)
        land = static & (rho_g <= step) & (np.einsum("ij,ij->i", f, to_goal) > 0)
        land |= static & (rho_g <= step) & ~moving
        delta[land] = to_goal[land]
        self.path_length[idx] += np.linalg.norm(delta, axis=1)
        self.p[idx] = p + delta

    def _pairs(self, p: np.ndarray):
        if self.n < 2:
            return np.empty((0, 2), dtype=np.intp), np.empty((0, 3)), np.empty(0)
        pairs = KDTree(p).query_pairs(self.params.rho_rep, output_type="ndarray")
        pairs = pairs.reshape(-1, 2)
        diff = p[pairs[:, 0]] - p[pairs[:, 1]]
        dist = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        return pairs, diff, dist

    def _leader_pairs(self, pairs, diff, dist):
        """Replace every pair that involves a leader by one recomputed at the current positions
        (the leaders have just moved); O(n x leaders), used for formations (one leader)."""
        is_l = np.zeros(self.n, dtype=bool)
        is_l[self.leaders] = True
        keep = ~(is_l[pairs[:, 0]] | is_l[pairs[:, 1]])
        new_pairs, new_diff, new_dist = [pairs[keep]], [diff[keep]], [dist[keep]]
        others = np.nonzero(~is_l)[0]
        for li in self.leaders:
            d = self.p[li] - self.p[others]
            r = np.sqrt(np.einsum("ij,ij->i", d, d))
            near = r <= self.params.rho_rep
            k = others[near]
            new_pairs.append(np.stack([np.full(k.size, li), k], axis=1))
            new_diff.append(d[near])
            new_dist.append(r[near])
        return np.concatenate(new_pairs), np.concatenate(new_diff), np.concatenate(new_dist)

    def step(self) -> float:
        """One iteration of the five-step loop. Returns the smallest pair distance at the
        positions the iteration started from (``inf`` if none was within rho_rep)."""
        pairs, diff, dist = self._pairs(self.p)
        min_sep = float(dist.min()) if dist.size else np.inf
        # steps 1-2: the leaders
        u_l, f_l, parts_l = self._forces(self.leaders, pairs, diff, dist)
        f_l = self.minima.adjust(self.leaders, u_l, f_l, parts_l)
        self._move(self.leaders, f_l)
        if self.followers.size:
            # step 3: followers' goals from the leader's new position
            self._update_follower_goals()
            # step 4: followers against the positions after the leader moved
            pairs, diff, dist = self._leader_pairs(pairs, diff, dist)
            u_f, f_f, parts_f = self._forces(self.followers, pairs, diff, dist)
            f_f = self.minima.adjust(self.followers, u_f, f_f, parts_f)
            self._move(self.followers, f_f)
        self.iteration += 1
        return min_sep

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
        _, _, dist = self._pairs(self.p)
        min_sep[t] = float(dist.min()) if dist.size else np.inf
        traj = traj[: t + 1].copy() if t < t_max else traj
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
