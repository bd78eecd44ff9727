"""How a solid moves during the show: a horizontal translation in time, and an active window.

A :class:`Motion` belongs to one obstacle of :class:`skyform.geometry.obstacles.ObstacleArrays`
(its ``motions``). Times are seconds on the exported show's clock (t = 0 where the flight starts
on the ground). The solid keeps its shape; at time t it stands translated by
``offset(t)`` = (dx, dy) from where its packed geometry puts it, ``offset`` piecewise linear
between the knots and held at the ends. Outside its window ``[t0, t1]`` the solid is absent.
See docs/method.md, "Moving obstacles".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# [m] where an absent solid is put in a snapshot (ObstacleArrays.at): further than any drone may
# fly (scenario coordinates are bounded by 1e5 m), so nothing sees it
FAR = 1e7


@dataclass(frozen=True, eq=False)
class Motion:
    """One solid's motion: knots ``times`` (k,) [s], strictly increasing, with offsets ``xy``
    (k, 2) [m] (k >= 1; k = 0: it stands still), and its active window ``window`` [s]."""

    times: np.ndarray
    xy: np.ndarray
    window: tuple[float, float] = (-math.inf, math.inf)

    def __post_init__(self) -> None:
        t = np.ascontiguousarray(self.times, dtype=np.float64).reshape(-1)
        xy = np.ascontiguousarray(self.xy, dtype=np.float64).reshape(-1, 2)
        if t.size != xy.shape[0]:
            raise ValueError(f"motion: {t.size} times for {xy.shape[0]} points")
        if t.size > 1 and not np.all(np.diff(t) > 0):
            raise ValueError("motion: times must increase strictly")
        if not self.window[1] >= self.window[0]:
            raise ValueError(f"motion: window {self.window} ends before it starts")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "xy", xy)

    def offset(self, t) -> np.ndarray:
        """(k, 2) offsets at the times ``t`` (k,) [m]: piecewise linear, held at the ends."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        if self.times.size == 0:
            return np.zeros((t.size, 2))
        return np.stack(
            [np.interp(t, self.times, self.xy[:, 0]), np.interp(t, self.times, self.xy[:, 1])],
            axis=1,
        )

    def active(self, t) -> np.ndarray:
        """(k,) bool: present at the times ``t`` (its window is closed, both ends count)."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        return (t >= self.window[0]) & (t <= self.window[1])

    def breakpoints(self) -> np.ndarray:
        """The sorted times where the offset's slope or the presence may change [s]."""
        w = [x for x in self.window if math.isfinite(x)]
        return np.unique(np.concatenate([self.times, np.asarray(w, dtype=np.float64)]))

    @property
    def speed(self) -> float:
        """The largest horizontal speed of the solid [m/s] (0 standing still)."""
        if self.times.size < 2:
            return 0.0
        v = np.hypot(*np.diff(self.xy, axis=0).T) / np.diff(self.times)
        return float(v.max())

    def to_dict(self) -> dict:
        return {
            "times": self.times.tolist(),
            "offsets": self.xy.tolist(),
            "window": [_num(x) for x in self.window],
        }


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None
