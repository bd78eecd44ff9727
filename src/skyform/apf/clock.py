"""The planner's clock: the time at which each iteration's positions will be flown.

Obstacles move in seconds of the exported show's clock; the planner moves in iterations of one
step d. To plan against a moving solid, iteration k is given a nominal time tau_k and the solids
stand where they will be then (docs/method.md, "Moving obstacles"). The nominal clock is the
one the timing would give a drone flying its path from rest at the limits: ``t0`` (the ground
wait and the takeoff to the start), then k steps of d along a speed profile that accelerates at
``max_acceleration`` up to the slower of ``max_speed_xy`` and ``max_speed_z`` (both times
SHARE), so that a step in any direction is within the limits at that pace. ``t0`` is an upper
estimate of the takeoff; the timing (:mod:`skyform.flight.clocked`) flies iteration k at tau_k
and hovers at the starts until tau_0. The timed show is then checked against the solids at the
real time, which is the final word.
"""

from __future__ import annotations

import math

import numpy as np

from skyform.core.firmware import GROUND_WAIT
from skyform.scenario.model import Scenario

SHARE = 0.97  # of the speed limits (the timing's own fill)
ACCEL_SHARE = 0.5  # of max_acceleration, for the ramp up (the flown spline rounds it)
# [s] added to the takeoff's estimate so that tau_0 is not before the show part can start (the
# timing then hovers at the starts until tau_0; skyform.pipeline)
TAKEOFF_SLACK = 3.0


def start_time(limits, climb: float, slack: float = TAKEOFF_SLACK) -> float:
    """tau_0 [s]: the ground wait and the takeoff to ``climb`` [m] (flown at half the vertical
    limit, accelerating at the limit), plus ``slack``."""
    vz = 0.5 * limits.max_speed_z
    return 2.0 * GROUND_WAIT + climb / vz + vz / limits.max_acceleration + slack


def pace(limits) -> float:
    """The nominal clock's cruising speed [m/s]: SHARE of the slower speed limit."""
    return SHARE * min(limits.max_speed_xy, limits.max_speed_z)


def nominal_clock(scenario: Scenario, iterations: int) -> np.ndarray:
    """tau_k [s] for k = 0 .. ``iterations``: when iteration k's positions are flown."""
    lim = scenario.limits
    st = scenario.setup().starts
    t0 = start_time(lim, float(np.max(st[:, 2])) if st.size else 0.0)
    v = pace(lim)
    a = ACCEL_SHARE * lim.max_acceleration
    s = scenario.params.step * np.arange(iterations + 1, dtype=np.float64)
    ramp = v * v / (2.0 * a)  # [m] covered while accelerating to v
    t = np.where(s < ramp, np.sqrt(2.0 * s / a), v / a + (s - ramp) / v)
    return t0 + t


def extend(clock: np.ndarray, iterations: int) -> np.ndarray:
    """``clock`` continued to k = ``iterations`` at its last step's pace (at least 1 ms)."""
    c = np.asarray(clock, dtype=np.float64).reshape(-1)
    if c.size > iterations:
        return c[: iterations + 1]
    if c.size == 0:
        return np.zeros(iterations + 1)
    dt = max(float(c[-1] - c[-2]) if c.size > 1 else 0.0, 1e-3)
    more = c[-1] + dt * np.arange(1, iterations + 2 - c.size)
    return np.concatenate([c, more]) if math.isfinite(dt) else c
