"""A plain transcription of the guard (docs/method.md, "The guard") and of one iteration of the
planner with it, for the tests: written from the documented rule, not from the planner's code.

The guard's rule for one drone's step ``before -> after``:

1. below the ground (z < 0): lifted to z = 0;
2. ending inside a solid or on its surface (the true 3D geometry): the step slides instead, to
   the first of ``before + (dx, dy, 0)`` (its horizontal part), ``before + (0, 0, dz)`` (its
   vertical part), ``before`` (stay) that is outside every solid, each lifted to z >= 0.

Such a step counts as one ``guard_stops``; a step that was only lifted does not.
"""

from __future__ import annotations

import numpy as np

from skyform import field_terms
from skyform.geometry.obstacles import ObstacleArrays

SLIDES = (np.array([1.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.zeros(3))


def inside(p: np.ndarray, obs: ObstacleArrays) -> np.ndarray:
    """(k,) bool: inside some solid or on its surface (cylinder: d <= r, cone: d <= r (h-z)/h,
    both for 0 <= z <= h; below the ground there is nothing)."""
    p = np.atleast_2d(p)
    if obs.m == 0:
        return np.zeros(p.shape[0], dtype=bool)
    d = np.hypot(p[:, 0:1] - obs.x, p[:, 1:2] - obs.y)
    z = p[:, 2:3]
    r_at = np.where(obs.cone, obs.r * (obs.h - z) / obs.h, obs.r)
    return ((z <= obs.h) & (d <= r_at)).any(axis=1)


def near_surface(p: np.ndarray, obs: ObstacleArrays, tol: float) -> np.ndarray:
    """(k,) bool: within ``tol`` of a solid's surface or of the ground, where the inside test
    may go either way by rounding."""
    p = np.atleast_2d(p)
    out = np.abs(p[:, 2]) <= tol
    if obs.m:
        d = np.hypot(p[:, 0:1] - obs.x, p[:, 1:2] - obs.y)
        z = p[:, 2:3]
        r_at = np.where(obs.cone, obs.r * (obs.h - z) / obs.h, obs.r)
        edge = np.maximum(z - obs.h, d - r_at)  # <= 0 exactly where the inside test holds
        out |= (np.abs(edge) <= tol).any(axis=1)
    return out


def guarded(before: np.ndarray, after: np.ndarray, obs: ObstacleArrays):
    """The guard applied to steps ``before -> after`` (k, 3): (positions (k, 3), stopped (k,))
    where ``stopped`` marks the steps that ended inside a solid (what ``guard_stops`` counts)."""
    before = np.atleast_2d(np.asarray(before, dtype=float))
    q = np.atleast_2d(np.asarray(after, dtype=float)).copy()
    q[:, 2] = np.maximum(q[:, 2], 0.0)
    stopped = inside(q, obs)
    for k in np.nonzero(stopped)[0]:
        step = q[k] - before[k]
        for keep in SLIDES:
            trial = before[k] + step * keep
            trial[2] = max(trial[2], 0.0)
            if not inside(trial, obs)[0]:
                q[k] = trial
                break
        else:  # pragma: no cover - "stay" is outside (the drone was outside before its step)
            q[k] = before[k]
    return q, stopped


def plain_step(pl, guard: bool | None = None):
    """One iteration of the five-step loop on the plain dense field (skyform.field_terms) with the
    documented motion rule and the guard: (positions after it, guard stops, unsure). The
    planner's state is not touched. The escapes must be off (they change the force;
    tests/test_minima.py).

    ``unsure`` (n,) bool marks the drones whose step sat on a decision boundary within rounding
    (a drone exactly d from its goal, e.g. one pushed off its goal by a step; an end point on a
    surface), so a transcription computed in another order may decide the other way: compare
    only the others."""
    s, prm = pl.setup, pl.params
    guard = prm.guard if guard is None else guard
    p, goals = pl.p.copy(), pl.goals.copy()
    stops = 0
    unsure = np.zeros(p.shape[0], dtype=bool)

    def move(rows, f):
        nonlocal stops
        step = prm.step
        before = p[rows].copy()
        to_goal = goals[rows] - before
        rg = np.linalg.norm(to_goal, axis=1)
        nf = np.linalg.norm(f, axis=1)
        ok = (nf > 0) & np.isfinite(nf)
        delta = np.where(ok[:, None], f * (step / np.where(ok, nf, 1))[:, None], 0.0)
        static = np.all(goals[rows] == s.goals[rows], axis=1)
        # f points toward the goal (unit vectors: no underflow for a drone a hair from its goal)
        u_f = f / np.where(ok, nf, 1.0)[:, None]
        u_g = to_goal / np.where(rg > 0, rg, 1.0)[:, None]
        toward = np.einsum("ij,ij->i", u_f, u_g) > 0
        land = static & (rg <= step) & (toward | ~ok)
        delta[land] = to_goal[land]
        after = before + delta
        tol = 1e-9 * (1.0 + np.abs(after).max(initial=0.0))
        edge = static & (np.abs(rg - step) <= tol)
        if guard:
            trials = [before + delta * k for k in SLIDES[:2]]
            for q in (after, *trials):
                edge |= near_surface(q, s.obstacles, tol)
            after, stopped = guarded(before, after, s.obstacles)
            stops += int(stopped.sum())
        unsure[np.arange(p.shape[0])[rows][edge]] = True
        p[rows] = after

    lead = s.leader_of < 0
    t = field_terms(p, goals, s.obstacles, prm, pl.method)
    move(lead, t.f[lead])
    if (~lead).any():
        fol = ~lead
        goals[fol] = p[s.leader_of[fol]] + s.offsets[fol]
        # a follower aims at its leader's new slot: where the formation leader's step sat on a
        # boundary,
        # so does the follower's goal
        unsure[fol] |= unsure[s.leader_of[fol]]
        t = field_terms(p, goals, s.obstacles, prm, pl.method)
        move(fol, t.f[fol])
    return p, stops, unsure
