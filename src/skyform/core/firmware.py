"""What Skybrush's firmware library (libskybrush) assumes of a show's start: its automatic
takeoff's profile and the rule for its duration (docs/method.md, "The firmware's takeoff")."""

from __future__ import annotations

import math

TAKEOFF_HEIGHT = 2.5  # [m] libskybrush's default minimum ascent of a takeoff
TAKEOFF_SPEED = 2.0  # [m/s] libskybrush's default takeoff speed
TAKEOFF_ACCELERATION = 4.0  # [m/s^2] libskybrush's default acceleration
GROUND_WAIT = 1.0  # [s] every drone waits this long on the ground before its climb


def travel_time(distance: float, max_speed: float, acceleration: float) -> float:
    """Rest-to-rest time [s] of a straight move of ``distance`` [m]: accelerate, cruise at
    ``max_speed``, decelerate (a triangle when there is no room to cruise); libskybrush's rule
    for its automatic takeoff."""
    if distance < 0 or max_speed <= 0 or acceleration <= 0:
        return math.inf
    if distance == 0:
        return 0.0
    t1 = max_speed / acceleration
    s1 = 0.5 * acceleration * t1 * t1
    if distance >= 2 * s1:
        return 2 * t1 + (distance - 2 * s1) / max_speed
    return 2 * math.sqrt(distance / acceleration)
