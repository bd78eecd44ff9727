"""Local-minimum detection and escapes (filled in by the local-minima work)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Event:
    iteration: int
    drone: int
    position: tuple[float, float, float]
    type: int
    obstacles: tuple[int, ...]
    escape: str


class MinimaTracker:
    def __init__(self, planner) -> None:
        self.planner = planner
        self.events: list[Event] = []

    def adjust(self, idx: np.ndarray, u: np.ndarray, f: np.ndarray, parts) -> np.ndarray:
        return f
