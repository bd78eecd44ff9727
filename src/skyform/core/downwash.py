"""Downwash-aware separation: the drone-drone limit as an ellipsoid, tested as a sphere.

With ``min_vertical_distance`` (``v``) at least ``min_distance`` (``d``), two drones are far
enough apart when

    sqrt(dx^2 + dy^2 + (dz * d / v)^2) >= d,

a flattened sphere: ``d`` apart side by side, ``v`` apart one above the other (a drone's downwash
reaches further down than sideways). With the vertical scale ``s = d / v`` (in (0, 1]) the map
``z -> s z`` (:func:`squash`) turns that test into the plain sphere test ``|x'| >= d`` of the
squashed positions. It is linear, so straight chords stay straight chords, a cubic piece stays a
cubic piece and every acceleration shrinks (``|a'| <= |a|``): every closest approach and every
deviation bound of a separation test holds for the squashed positions unchanged, and a stage keeps
the ellipsoid by squashing the positions it gives to its pair tests (docs/method.md, "Downwash-aware
separation"). ``s = 1`` is the sphere, exactly: :func:`squash` then returns its input.
"""

from __future__ import annotations

import numpy as np


def vertical_scale(min_distance: float, min_vertical_distance: float | None) -> float:
    """``s = min_distance / min_vertical_distance`` in (0, 1]; 1 (a sphere) when the vertical
    distance is None or not larger than ``min_distance``."""
    if min_vertical_distance is None or min_vertical_distance <= min_distance:
        return 1.0
    return float(min_distance) / float(min_vertical_distance)


def squash(points: np.ndarray, s: float) -> np.ndarray:
    """``points`` (..., 3) with the z column times ``s`` (a new array), or ``points`` itself
    when ``s == 1`` (do not write into the result)."""
    if s == 1.0:
        return points
    out = np.array(points, dtype=np.float64, copy=True)
    out[..., 2] *= s
    return out


def ellipsoid_distance(rel: np.ndarray, s: float) -> np.ndarray:
    """(...) the separation metric ``sqrt(dx^2 + dy^2 + (s dz)^2)`` of relative positions
    ``rel`` (..., 3) [m]: compared with ``min_distance``."""
    r = np.asarray(rel, dtype=np.float64)
    return np.sqrt(r[..., 0] ** 2 + r[..., 1] ** 2 + (s * r[..., 2]) ** 2)
