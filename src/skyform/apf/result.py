"""What a plan produces: :class:`PlanResult` and its local-minimum :class:`Event` records.

A low module (it imports no planner code) so that results, metrics, export and viz can depend on
it without depending on the planner; ``skyform.apf.planner.PlanResult`` and
``skyform.apf.minima.Event``
re-export these.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np

from skyform.core.params import Method, Params

if TYPE_CHECKING:
    from skyform.scenario.model import Scenario, Setup


class EventType(IntEnum):
    """Local-minimum types (compare equal to the plain ints 0-3 in files and metrics)."""

    other = 0  # stuck, no obstacle within rho_obs and no drone within rho_rep
    type1 = 1  # one obstacle (the paper's Type 1)
    type2 = 2  # two or more obstacles (the paper's Type 2)
    drones = 3  # a stall between drones (ours)


@dataclass(frozen=True)
class Event:
    """One local-minimum *episode* of one drone (docs/method.md, "Counting local minima").

    ``iteration`` and ``position`` are where it began (the drone was first detected stuck);
    ``type`` the classification then (:class:`EventType`); ``obstacles`` the obstacles involved;
    ``escape`` every response applied during the episode, joined by ``+`` in the order weighted,
    tangent-left / tangent-right, keep-right (``none``: none was, e.g. the traditional method);
    ``duration`` the iterations from its beginning to its end (real progress, or arrival), or to
    the end of the plan when it never ended; ``detections`` how many times the drone was detected
    stuck within the episode (the escapes restart on each).
    """

    iteration: int
    drone: int
    position: tuple[float, float, float]
    type: int
    obstacles: tuple[int, ...]
    escape: str
    duration: int = 0
    detections: int = 1


@dataclass
class PlanResult:
    """What :func:`skyform.plan` returns.

    Attributes
    ----------
    trajectory : (iterations + 1, n, 3) float64 [m]; row 0 is the start.
    reached : (n,) bool; True only where the final distance to the final goal is within
        ``stop.goal_tolerance``.
    goals : (n, 3) final goals [m].
    min_separation : (iterations + 1,) smallest distance between two drones at each iteration [m];
        ``inf`` where no pair was within ``params.rho_rep`` (the value is then above rho_rep).
    events : local-minimum episodes (:class:`Event`).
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
    guard_stops: int = 0  # drone-steps the guard undid or slid (ours; see Params.guard)
    safety_interventions: int = 0  # drone-steps the safety layer changed (skyform.safety.layer)
    safety_deflections: int = 0  # drone-steps the layer turned right (anticipation, held back)
    safety_held: int = 0  # drone-steps the layer held back to under half their length
    # a show (skyform.show): one record per phase (takeoff, each scene, landing), saved as
    # scenes.json in a result folder; None for a single plan
    scenes: list | None = None
    # moving solids: the clock the plan was made on, tau_k [s] per iteration (skyform.apf.clock);
    # not saved with a result (a loaded plan is timed on the nominal clock it was made on)
    clock: np.ndarray | None = None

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
