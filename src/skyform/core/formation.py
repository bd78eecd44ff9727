"""Leader-follower slots: (l, alpha, beta) behind a leader <-> goal positions.

The paper's follower goal (E8), with (X_0, Y_0, Z_0) the formation leader's current position::

    X_g = X_0 - l cos(alpha) cos(beta)
    Y_g = Y_0 - l sin(alpha) cos(beta)
    Z_g = Z_0 - l sin(beta)

so alpha = beta = 0 puts a follower l metres behind the formation leader along -X, alpha turns the
slot in
the horizontal plane (counter-clockwise seen from above) and a positive beta puts it below.
"""

from __future__ import annotations

import numpy as np


def slot_offsets(l, alpha_deg, beta_deg) -> np.ndarray:
    """Offsets (k, 3) [m] of follower goals from their leader, vectorised over k followers."""
    l = np.asarray(l, dtype=np.float64)
    a = np.radians(np.asarray(alpha_deg, dtype=np.float64))
    b = np.radians(np.asarray(beta_deg, dtype=np.float64))
    return -np.stack(
        [l * np.cos(a) * np.cos(b), l * np.sin(a) * np.cos(b), l * np.sin(b)], axis=-1
    ).reshape(-1, 3)


def slots_of(leader: np.ndarray, followers: np.ndarray) -> np.ndarray:
    """The inverse of (E8): the actual (l, alpha_deg, beta_deg) of each follower, shape (k, 3)."""
    v = np.asarray(leader, dtype=np.float64) - np.asarray(followers, dtype=np.float64)
    l = np.linalg.norm(v, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        beta = np.degrees(np.arcsin(np.clip(np.where(l > 0, v[..., 2] / l, 0.0), -1, 1)))
    alpha = np.degrees(np.arctan2(v[..., 1], v[..., 0]))
    return np.stack([l, alpha, beta], axis=-1)


def goals_from_leaders(
    positions: np.ndarray, leader_of: np.ndarray, offsets: np.ndarray, own_goals: np.ndarray
) -> np.ndarray:
    """Every drone's current goal, (n, 3): a follower's slot at its leader's current position,
    a leader's own goal. ``leader_of[i]`` is i's leader, or -1 for a leader."""
    goals = own_goals.copy()
    f = leader_of >= 0
    if f.any():
        goals[f] = positions[leader_of[f]] + offsets[f]
    return goals
