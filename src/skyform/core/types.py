"""Array aliases with their shapes and units. All arrays are float64 unless said otherwise."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeAlias

import numpy as np
import numpy.typing as npt

Positions: TypeAlias = npt.NDArray[np.float64]
"""(n, 3) drone positions (X front, Y left, Z up) [m]."""

Forces: TypeAlias = npt.NDArray[np.float64]
"""(n, 3) net forces on the drones [potential units / m]."""

Potentials: TypeAlias = npt.NDArray[np.float64]
"""(n,) total potential U_all of each drone [potential units]."""

Progress: TypeAlias = Callable[..., None]
"""``progress(done, total, *extra)``: called during long work (the one progress type)."""

Trajectory: TypeAlias = npt.NDArray[np.float64]
"""(iterations + 1, n, 3) positions at every iteration [m]."""


def as_positions(a, name: str = "positions") -> Positions:
    """Return ``a`` as a C-contiguous (n, 3) float64 array, or raise ValueError naming ``name``."""
    arr = np.ascontiguousarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr
