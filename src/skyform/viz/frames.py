"""The frames a moving picture is drawn from: the timed show (what would fly)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Frames:
    """A timed show seen as frames to draw.

    ``times`` (k,) [s] and ``positions`` (k, n, 3) [m] are the show's samples; :meth:`sample`
    gives positions at any times on the flown curve.
    """

    show: object  # skyform.timing.TimedShow

    @property
    def times(self) -> np.ndarray:
        return np.asarray(self.show.times, dtype=np.float64)

    @property
    def positions(self) -> np.ndarray:
        return np.asarray(self.show.positions, dtype=np.float64)

    @property
    def duration(self) -> float:
        return float(self.show.duration)

    @property
    def n(self) -> int:
        return int(np.shape(self.show.positions)[1])

    def sample(self, t: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """(len(t), len(idx), 3) positions of drones ``idx`` at times ``t`` [s] on the flown
        curve (:meth:`skyform.timing.TimedShow.at`; linear between samples without it)."""
        at = getattr(self.show, "at", None)
        if at is not None:
            return np.asarray(at(t), dtype=np.float64)[:, idx]
        from ._common import resample

        return resample(self.times, self.positions[:, idx], t)


def show_frames(result, show=None, progress=None) -> Frames:
    """Frames of ``result``'s timed trajectory: ``show``, or what flies
    (:func:`skyform.pipeline.time_plan`: the scenario's limits, takeoff and landing; a show's
    scenes timed as a show)."""
    if show is None:
        from ..pipeline import time_plan

        show = time_plan(result, progress=progress)
    return Frames(show)
