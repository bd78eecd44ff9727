"""The frames a moving picture is drawn from: the timed show where timing is available."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Frames:
    times: np.ndarray  # (k,) [s], or iteration numbers when not timed
    positions: np.ndarray  # (k, n, 3) [m]
    duration: float  # [s] (or iterations)
    timed: bool


def show_frames(result, show=None) -> Frames:
    """Frames of ``result``: its timed trajectory (``show``, default
    :func:`skyform.timing.time_result`), or its iterations where timing is not available."""
    if show is None:
        try:
            from ..timing import time_result
        except ImportError:
            traj = result.trajectory
            it = np.arange(traj.shape[0], dtype=np.float64)
            return Frames(it, traj, float(it[-1]), False)
        show = time_result(result)
    return Frames(
        np.asarray(show.times, dtype=np.float64),
        np.asarray(show.positions, dtype=np.float64),
        float(show.duration),
        True,
    )
