"""Hand-made plans and shows for the timing, safety and export tests."""

from __future__ import annotations

import numpy as np

from skyform.apf.metrics import compute_metrics
from skyform.apf.planner import PlanResult
from skyform.core.params import Method
from skyform.core.timed import TimedShow
from skyform.scenario.model import Scenario


def hand_result(trajectory, obstacles=(), names=None, colors=None, **scenario) -> PlanResult:
    """A PlanResult whose (T+1, n, 3) trajectory is given; the scenario's independent drones
    start and end where the trajectory does."""
    traj = np.asarray(trajectory, dtype=np.float64)
    n = traj.shape[1]
    drones = []
    for i in range(n):
        d = {"start": traj[0, i].tolist(), "goal": traj[-1, i].tolist()}
        if names is not None:
            d["name"] = names[i]
        if colors is not None:
            d["color"] = colors[i]
        drones.append(d)
    scn = Scenario.model_validate(
        {"name": "hand", "drones": drones, "obstacles": list(obstacles), **scenario}
    )
    setup = scn.setup()
    steps = np.linalg.norm(np.diff(traj, axis=0), axis=2)
    res = PlanResult(
        scenario=scn,
        method=Method.improved,
        params=scn.params,
        setup=setup,
        trajectory=traj,
        reached=np.ones(n, dtype=bool),
        min_separation=np.full(traj.shape[0], np.inf),
        path_length=steps.sum(axis=0),
        events=[],
        planning_time_s=0.0,
    )
    res.metrics = compute_metrics(res)
    return res


def line(a, b, frames: int) -> np.ndarray:
    """(frames, 3) points evenly from a to b."""
    u = np.linspace(0.0, 1.0, frames)[:, None]
    return (1 - u) * np.asarray(a, dtype=float) + u * np.asarray(b, dtype=float)


def crossing_result(gap: float = 0.5, length: float = 40.0, step: float = 0.1) -> PlanResult:
    """Two drones flying head-on along parallel lines ``gap`` apart, passing at the middle."""
    frames = round(length / step) + 1
    a = line([0, 0, 10], [length, 0, 10], frames)
    b = line([length, gap, 10], [0, gap, 10], frames)
    return hand_result(np.stack([a, b], axis=1), names=["alpha", "bravo"])


def constant_velocity_show(p0, v, times, names=None) -> TimedShow:
    """Drones at p0 (n, 3) moving at constant velocities v (n, 3), velocities given exactly."""
    p0 = np.asarray(p0, dtype=float)
    v = np.asarray(v, dtype=float)
    t = np.asarray(times, dtype=float)
    pos = p0[None] + t[:, None, None] * v[None]
    n = p0.shape[0]
    return TimedShow(
        times=t,
        positions=pos,
        names=tuple(names or [f"d{i}" for i in range(n)]),
        colors=("#ffffff",) * n,
        duration=float(t[-1]),
        velocities=np.broadcast_to(v, pos.shape).copy(),
    )


def segment_min(a0, a1, b0, b1):
    """(F-1,) closest approach of two drones moving linearly between frames (hand formula, kept
    apart from skyform.core.curve.closest_approach so the tests check it)."""
    r0, d = a0 - b0, (a1 - b1) - (a0 - b0)
    dd = (d * d).sum(axis=1)
    u = np.clip(-(r0 * d).sum(axis=1) / np.where(dd > 0, dd, 1.0), 0, 1)
    return np.linalg.norm(r0 + u[:, None] * d, axis=1)


def three_passing(frames: int) -> np.ndarray:
    """(frames, 3, 3): two drones flying side by side 2.3 m apart at 10 m over 30 m, a third
    head-on 2.3 m beside the second."""
    t = np.linspace(0, 1, frames)[:, None]
    return np.stack(
        [
            np.hstack([30 * t, 0 * t, 10 + 0 * t]),
            np.hstack([30 * t, 2.3 + 0 * t, 10 + 0 * t]),
            np.hstack([30 - 30 * t, 4.6 + 0 * t, 10 + 0 * t]),
        ],
        axis=1,
    )
