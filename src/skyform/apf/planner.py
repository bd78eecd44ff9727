"""The planning loop (the paper's five steps) and its result.

Each iteration, for a formation:

1. the formation leader's goal is its target point (fixed);
2. the formation leader's net force is computed (attraction, obstacles, the followers' repulsion)
and the
   leader moves one step ``d`` along it;
3. the followers' goals are recomputed from the formation leader's *new* position (E8);
4. each follower's net force is computed against the positions after the formation leader's move,
and all
   followers move one step at once;
5. repeat until every drone is within ``goal_tolerance`` of its final goal, or ``max_iterations``.

Independent drones (``drones:`` in a scenario) are all leaders: steps 3-4 are empty and every
drone moves at once. The iteration is compiled (:mod:`skyform.apf.stepper`); this module holds the
state arrays and drives it: :meth:`Planner.step` runs one iteration, :meth:`Planner.run` many per
compiled call.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from skyform.apf import stepper
from skyform.apf.clock import extend, nominal_clock
from skyform.apf.field import method_of
from skyform.apf.kernels import P_CLEAR, S_SUBGOAL, drone_force, pack_params
from skyform.apf.minima import MinimaState, escape_add
from skyform.apf.result import Event, PlanResult
from skyform.apf.subgoal import SubgoalEscape
from skyform.core.params import Method
from skyform.geometry.neighbours import Grid
from skyform.safety import layer as separation
from skyform.safety.layer import PLAN_MARGIN, LayerState
from skyform.scenario.model import Scenario

__all__ = ["Event", "ForceParts", "PlanResult", "Planner", "Progress", "plan"]

Progress = Callable[[int, int, int], None]
"""progress(iteration, max_iterations, drones_arrived)"""


class ForceParts(NamedTuple):
    """The parts of every drone's force at one instant, each (n, 3) (``u`` (n,))."""

    u: np.ndarray  # U_all
    attraction: np.ndarray  # F_att (E4)
    obstacles: np.ndarray  # sum_j F_obs^{i,j} (E5 / E7)
    drones: np.ndarray  # sum_k F_rep^{i,k} (E6)
    total: np.ndarray  # F_all, their sum (before any escape)
    escape: np.ndarray  # what the current escape states add (zero where none)


class Planner:
    """Step-by-step planner; :func:`plan` runs it to the end.

    ``Planner(scenario, method).step()`` performs one iteration. Attributes ``p`` (n, 3)
    positions, ``goals`` (n, 3) current goals, ``iteration``, ``path_length`` (n,),
    ``minima`` (:class:`~skyform.apf.minima.MinimaState`).
    """

    def __init__(
        self,
        scenario: Scenario,
        method: str | Method | None = None,
        clock: np.ndarray | None = None,
    ):
        self.scenario = scenario
        self.method = method_of(method if method is not None else scenario.method)
        self.params = prm = scenario.params
        self.setup = s = scenario.setup()
        self.n = n = s.starts.shape[0]
        self.obs = s.obstacles
        self.tol = scenario.stop.goal_tolerance
        self.max_iterations = scenario.stop.max_iterations
        self.leaders = np.ascontiguousarray(np.nonzero(s.leader_of < 0)[0], np.int64)
        self.followers = np.ascontiguousarray(np.nonzero(s.leader_of >= 0)[0], np.int64)
        self._leader_of = np.ascontiguousarray(s.leader_of, np.int64)
        self._is_leader = np.ascontiguousarray(s.leader_of < 0)
        self._offsets = np.ascontiguousarray(s.offsets, np.float64)
        self._slots = self._offsets.copy()  # the slots (_offsets moves for a follower's sub-goal)
        self._final = np.ascontiguousarray(s.goals, np.float64)
        self.p = np.ascontiguousarray(s.starts, np.float64).copy()
        self.goals = self._final.copy()
        if self.followers.size:
            f = self.followers
            self.goals[f] = self.p[self._leader_of[f]] + self._offsets[f]
        self.iteration = 0
        self.path_length = np.zeros(n)
        self._prm, self._sw = pack_params(prm, self.method is Method.improved, self.tol)
        # the clearance the layer keeps: the approach escape (minima.goal_in_sight) asks for it
        self._prm[P_CLEAR] = scenario.limits.min_clearance + PLAN_MARGIN
        self._geo = self.obs.table
        # moving solids (docs/method.md, "Moving obstacles"): iteration k plans against where they
        # stand at the clock's tau_{k+1}, when the step's end is flown; the packed table is this
        # planner's own copy, updated in place before every iteration
        self.clock: np.ndarray | None = None
        if self.obs.motions:
            ints, flt, poly = self._geo
            self._geo = (ints, flt.copy(), poly.copy())
            if clock is None:
                clock = nominal_clock(scenario, self.max_iterations)
            self.clock = extend(clock, self.max_iterations + 1)
        m = self.obs.m
        self.minima = MinimaState(n, m, capacity=max(64, 2 * n))
        # Verlet lists: candidates within rho_rep + skin, rebuilt every VERLET_K iterations; no
        # drone moves more than ``reach`` (catch_up * d; guard slides are shorter) an iteration,
        # so while the lists are at most K iterations old every pair within rho_rep is among them
        reach = prm.step * float(self._prm[11])
        skin = 2.0 * self.VERLET_K * reach * (1.0 + 1e-9) + 1e-9
        self._cell = prm.rho_rep + skin
        self._grid = Grid(n, self._cell, candidates=self.VERLET_CANDIDATES)
        # guard stops, iterations since the lists were built, K, rebuilds, drones just detected
        # stuck for the complete escape
        self._counters = np.array([0, self.VERLET_K, self.VERLET_K, 0, 0], np.int64)
        # ours: the complete escape (sub-goals from a coarse global path), for static goals
        self.subgoal: SubgoalEscape | None = None
        if self._sw[S_SUBGOAL]:
            self.subgoal = SubgoalEscape(
                prm, self._final, self._is_leader, self.obs.shapes, self.minima.end_escape,
                clear=scenario.limits.min_clearance,
            )  # fmt: skip
        self._P0 = np.empty((n, 3))
        self._scr = (
            np.empty(n, np.int64),  # neighbour indices
            np.empty(n),  # their distances
            np.empty(m),  # rho per obstacle
            np.empty((m, 3)),  # d rho/dX per obstacle
            np.empty((m, 3)),  # F_obs per obstacle
            np.empty((4, 3)),  # force parts
            np.empty((n, 3)),  # forces of a pass
            np.empty(3),  # stats of an iteration not recorded
            self._counters,
            np.zeros((n, 2)),  # followers' catch-up: last extra step, free to grow (stepper)
        )
        self.last_stats = np.full(3, np.nan)  # of the last step(): min sep, neighbours, active
        # the safety layer (ours; skyform.safety.layer): on unless params.safety is off or
        # paper_only; it runs at the motion filter hook, between propose and commit
        self.layer: LayerState | None = None
        lim = scenario.limits
        lprm = np.zeros(4)
        lprm[3] = lim.vertical_scale
        if prm.safety and not prm.paper_only:
            self.layer = LayerState(n)
            lprm[:3] = (1.0, lim.min_distance + PLAN_MARGIN, lim.min_clearance + PLAN_MARGIN)
        st = self.layer if self.layer is not None else LayerState(n)
        cap = 64 * n if self.layer is not None else 0
        self._lay = (lprm, st.held, st.counters, *separation.verlet_cache(n, cap))

    @property
    def guard_stops(self) -> int:
        """Drone-steps the guard slid or undid so far (ours; see Params.guard)."""
        return int(self._counters[0])

    # the safety layer through Python between the compiled propose and commit, one iteration per
    # call (the reference the compiled hook is tested against; False: the compiled hook)
    PYTHON_HOOK = False

    VERLET_K = 5  # [iterations] between rebuilds of the neighbour candidate lists
    VERLET_CANDIDATES = 48  # per drone; a drone with more searches the cells each iteration

    def _grid_arrays(self):
        return self._grid.arrays

    def place_obstacles(self) -> None:
        """Put the moving solids where they stand at the end of the next iteration's step,
        tau_{k+1} of the clock (nothing without moving solids)."""
        if self.clock is None:
            return
        t = float(self.clock[min(self.iteration + 1, self.clock.size - 1)])
        self.obs.shift_into(self.obs.offsets_at(t), self._geo[1], self._geo[2])

    def obstacles_now(self):
        """The solids as the next iteration plans against them (a snapshot)."""
        if self.clock is None:
            return self.obs
        t = float(self.clock[min(self.iteration + 1, self.clock.size - 1)])
        return self.obs.at(t)

    def reset_neighbours(self) -> None:
        """Rebuild the neighbour lists at the next iteration (call after moving drones by hand
        by more than a tiny amount)."""
        self._counters[1] = self._counters[2]

    def _room_for_layer(self) -> None:
        """Grow the anticipation's Verlet list when the layer asked for room (ameta[2])."""
        lay = self._lay
        need = int(lay[6][2])
        if need > lay[4].shape[0]:
            self._lay = (*lay[:4], np.zeros(2 * need, np.int64), np.zeros(2 * need, np.int64),
                         lay[6])  # fmt: skip

    def _filter(self) -> None:
        """The motion filter hook with the safety layer on: ``_P0`` holds P(t), ``p`` the desired
        P(t + 1) of every drone; the layer replaces ``p`` by safe next positions."""
        lim = self.scenario.limits
        q, _ = separation.constrain(
            self._P0, self.p, self.obstacles_now(), lim.min_distance + PLAN_MARGIN,
            lim.min_clearance + PLAN_MARGIN, self.layer, targets=self.goals,
            turns=self._is_leader, vertical_scale=lim.vertical_scale,
        )  # fmt: skip
        self.p[:] = q

    def _iterate_layered(self, st) -> None:
        """One iteration with the safety layer: compiled propose, the layer, compiled commit."""
        self.place_obstacles()
        stepper.propose(
            self.iteration, self.p, self._P0, self.goals, self._final, self._leader_of,
            self._offsets, self.leaders, self.followers, self._is_leader, self._geo, self._prm,
            self._sw, self._grid_arrays(), self._cell, self.minima.arrays(), self.minima.table(),
            self._scr, st,
        )  # fmt: skip
        self._filter()
        stepper.commit(self.p, self._P0, self.path_length)

    def _run_layered(self, k: int, traj, min_sep, stats) -> int:
        """:meth:`_run` with the safety layer: one compiled iteration per call, the layer between
        its proposal and its commit (same statuses, same records)."""
        for _ in range(k):
            self.minima.room(self.n)
            it = self.iteration
            status = stepper.ready(
                it, self.max_iterations, self.p, self._final, self._prm, self.minima.table()
            )
            if status >= 0:
                return status
            st = stats[it] if stats.shape[0] > it else self._scr[7]
            st[:] = (np.inf, 0.0, 0.0)
            self._iterate_layered(st)
            if min_sep.shape[0] > it:
                min_sep[it] = st[0]
            self.iteration = it + 1
            if traj.shape[0]:
                traj[it + 1] = self.p
            if self.subgoal is not None and (self._counters[4] or self.subgoal.path):
                self._subgoals()
        return 0

    def _run(self, k: int, traj, min_sep, stats) -> int:
        """Up to k compiled iterations; returns the status of :func:`skyform.apf.stepper.run`."""
        if self.PYTHON_HOOK and self.layer is not None:
            return self._run_layered(k, traj, min_sep, stats)
        while True:
            self.minima.room(self.n)
            if self.subgoal is not None and self.subgoal.path:
                k = min(k, 1)  # sub-goals move on after every iteration
            if self.clock is not None:
                k = min(k, 1)  # moving solids move on before every iteration
                self.place_obstacles()
            it, status = stepper.run(
                self.iteration, self.max_iterations, k, traj, min_sep, stats,
                self.p, self._P0, self.goals, self._final, self._leader_of, self._offsets,
                self.leaders, self.followers, self._is_leader, self.path_length, self._geo,
                self._prm, self._sw, self._grid_arrays(), self._cell, self.minima.arrays(),
                self.minima.table(), self._scr, self._lay,
            )  # fmt: skip
            k -= it - self.iteration
            self.iteration = it
            self._room_for_layer()
            if self.subgoal is not None and (status == 4 or self.subgoal.path):
                self._subgoals()
                if status == 4 or (status == 0 and k > 0):
                    continue
            if status not in (3, 4):
                return status

    def _subgoals(self) -> None:
        """Hand the drones just detected stuck to the complete escape, and move sub-goals on.

        A follower's goal is recomputed from its leader every iteration (E8), so a follower on a
        sub-goal path (its leader arrived) gets it through its slot: its offset becomes the
        sub-goal minus the formation leader's position, and is restored when the path ends."""
        det = self.minima.detected
        flagged = np.nonzero(det)[0]
        det[:] = False
        self._counters[4] = 0
        sg = self.subgoal
        assert sg is not None  # called only with the sub-goal escape on (see _run)
        before = [i for i in sg.path if not self._is_leader[i]]
        sg.update(self.p, self.goals, np.fromiter(sg.path, np.int64, len(sg.path)), flagged)
        moved = set(before) | {i for i in sg.path if not self._is_leader[i]}
        for i in moved:
            if i in sg.path:
                self._offsets[i] = self.goals[i] - self.p[self._leader_of[i]]
            else:
                self._offsets[i] = self._slots[i]

    def step(self) -> float:
        """One iteration of the five-step loop. Returns the smallest pair distance at the
        positions the iteration started from (``inf`` if none was within rho_rep)."""
        it0 = self.iteration
        self.minima.room(self.n)
        st = self._scr[7]
        st[:] = (np.inf, 0.0, 0.0)
        # one iteration regardless of arrival (as a step() always was)
        if self.PYTHON_HOOK and self.layer is not None:
            self._iterate_layered(st)
        else:
            self._room_for_layer()
            self.place_obstacles()
            stepper.iterate(
                it0, self.p, self._P0, self.goals, self._final, self._leader_of, self._offsets,
                self.leaders, self.followers, self._is_leader, self.path_length, self._geo,
                self._prm, self._sw, self._grid_arrays(), self._cell, self.minima.arrays(),
                self.minima.table(), self._scr, self._lay, st,
            )  # fmt: skip
        self.iteration = it0 + 1
        self.last_stats = st.copy()
        if self.subgoal is not None and (self._counters[4] or self.subgoal.path):
            self._subgoals()
        return float(st[0])

    def arrived(self) -> np.ndarray:
        """(n,) bool: within goal_tolerance of the *final* goal."""
        d = np.linalg.norm(self.p - self.setup.goals, axis=1)
        return d <= self.tol

    @property
    def events(self) -> list[Event]:
        """The local-minimum episodes so far."""
        return self.minima.events(self.iteration)

    def force_parts(self) -> ForceParts:
        """Every drone's force and its parts at the current state, by the step's own kernels
        (:func:`skyform.apf.kernels.drone_force`, :func:`skyform.apf.minima.escape_add`); the state
        does
        not change."""
        n, m = self.n, self.obs.m
        grid = Grid(n, self.params.rho_rep)
        grid.build(self.p)
        out = [np.zeros(n), *(np.zeros((n, 3)) for _ in range(5))]
        kk, dd = np.empty(n, np.int64), np.empty(n)
        rho_row, grad_row, fobs_row = np.empty(m), np.empty((m, 3)), np.empty((m, 3))
        parts = np.empty((4, 3))
        ms = self.minima
        gs = bool(self._sw[0])
        esc = out[5]
        for i in range(n):
            u, _, cnt, _ = drone_force(
                i, self.p, self.goals, *self._geo, self._prm, gs, *grid.arrays, kk, dd,
                rho_row, grad_row, fobs_row, parts,
            )  # fmt: skip
            out[0][i] = u
            for r in range(4):
                out[r + 1][i] = parts[r]
            escape_add(i, self.p, self.goals, *self._geo, self._prm, self._sw, ms.stuck, ms.kind,
                       ms.obstacle, ms.side, ms.tangent, rho_row, grad_row, fobs_row, parts, kk,
                       dd, cnt, esc)  # fmt: skip
        return ForceParts(*out)

    def run(self, progress: Progress | None = None) -> PlanResult:
        n, t_max = self.n, self.max_iterations
        traj = np.empty((t_max + 1, n, 3))
        min_sep = np.full(t_max + 1, np.inf)
        self.stats = np.zeros((t_max + 1, 3))
        traj[self.iteration] = self.p
        t0 = time.perf_counter()
        last_report = t0
        chunk = 1
        while True:
            c0 = time.perf_counter()
            status = self._run(chunk, traj, min_sep, self.stats)
            now = time.perf_counter()
            if status != 0:
                break
            # about 0.05 s of work per compiled call: progress and Ctrl-C stay responsive
            chunk = int(min(max(chunk * 2 if now - c0 < 0.05 else chunk // 2, 1), 4096))
            if progress is not None and now - last_report > 0.1:
                progress(self.iteration, t_max, int(self.arrived().sum()))
                last_report = now
        elapsed = time.perf_counter() - t0
        t = self.iteration
        # the smallest pair distance at the final positions
        from skyform.geometry.neighbours import pairs_within

        _, dist = pairs_within(self.p, self.params.rho_rep)
        min_sep[t] = float(dist.min()) if dist.size else np.inf
        # a view, not a copy: the frames never filled were never touched, so they cost no memory
        traj = traj[: t + 1]
        min_sep = min_sep[: t + 1]
        self.stats = self.stats[:t]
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
            events=self.minima.events(self.iteration, traj, self.params.rho_obs),
            planning_time_s=elapsed,
            guard_stops=self.guard_stops,
            safety_interventions=self.layer.interventions if self.layer is not None else 0,
            safety_deflections=self.layer.deflections if self.layer is not None else 0,
            safety_held=self.layer.held_steps if self.layer is not None else 0,
            clock=None if self.clock is None else self.clock[: t + 1].copy(),
        )
        from skyform.apf.metrics import compute_metrics

        result.metrics = compute_metrics(result)
        return result


def plan(
    scenario: Scenario,
    method: str | Method | None = None,
    progress: Progress | None = None,
    clock: np.ndarray | None = None,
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
    clock : (k,) array, optional
        With moving solids: the time [s] at which iteration k's positions are flown (default
        :func:`skyform.apf.clock.nominal_clock`; continued at its last pace).
    """
    return Planner(scenario, method, clock).run(progress)
