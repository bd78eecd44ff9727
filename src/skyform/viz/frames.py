"""The frames a moving picture is drawn from: the timed show (what would fly)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skyform.core.timed import TimedShow


@dataclass(frozen=True)
class Frames:
    """A timed show seen as frames to draw.

    ``times`` (k,) [s] and ``positions`` (k, n, 3) [m] are the show's samples; :meth:`sample`
    gives positions at any times on the flown curve.
    """

    show: TimedShow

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
        curve (:meth:`skyform.core.timed.TimedShow.at`)."""
        return np.asarray(self.show.at(t), dtype=np.float64)[:, idx]


def show_frames(show: TimedShow) -> Frames:
    """The frames of a timed show (the pipeline's :func:`skyform.pipeline.time_plan` makes one:
    the scenario's limits, takeoff and landing; a show's scenes timed as a show)."""
    return Frames(show)
