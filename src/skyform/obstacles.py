"""Vertical cylinder and cone obstacles: the paper's distance, its gradient, and true 3D clearance.

The paper measures a drone's distance to obstacle j as a *horizontal* distance to the obstacle's
surface at the drone's height, and as infinity above the obstacle's top::

    cylinder:  rho = sqrt((X - x)^2 + (Y - y)^2) - r                 if Z <= h, else inf
    cone:      rho = sqrt((X - x)^2 + (Y - y)^2) - (h - Z) / h * r   if Z <= h, else inf

That model drives the planner (it is what the repulsive potential is a function of). It is blind
above an obstacle's top, so everything that *judges* a path (metrics, the safety check) uses
:func:`clearance` instead: the true Euclidean distance from a point to the solid, negative inside.
All functions are vectorised over ``n`` drones x ``m`` obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from .types import Positions


@dataclass(frozen=True, slots=True)
class Cylinder:
    """A vertical solid cylinder standing on the ground (Z = 0).

    Parameters
    ----------
    x, y : float
        Centre of the base [m].
    radius : float
        Radius [m], > 0.
    height : float
        Height of the top above the ground [m], > 0.
    """

    x: float
    y: float
    radius: float
    height: float
    kind: Literal["cylinder"] = "cylinder"

    def __post_init__(self) -> None:
        _check_shape(self)


@dataclass(frozen=True, slots=True)
class Cone:
    """A vertical solid cone standing on the ground, base radius ``radius``, apex at ``height``."""

    x: float
    y: float
    radius: float
    height: float
    kind: Literal["cone"] = "cone"

    def __post_init__(self) -> None:
        _check_shape(self)


Obstacle = Cylinder | Cone


def _check_shape(o: Cylinder | Cone) -> None:
    for name in ("x", "y", "radius", "height"):
        v = getattr(o, name)
        if not np.isfinite(v):
            raise ValueError(f"{o.kind}.{name} must be finite, got {v!r}")
    if o.radius <= 0 or o.height <= 0:
        raise ValueError(f"{o.kind} radius and height must be > 0, got {o.radius!r}, {o.height!r}")


@dataclass(frozen=True)
class ObstacleArrays:
    """Struct-of-arrays form of a list of obstacles, shape (m,) each."""

    x: np.ndarray  # [m]
    y: np.ndarray  # [m]
    r: np.ndarray  # base radius [m]
    h: np.ndarray  # height [m]
    cone: np.ndarray  # bool: True for a cone

    @property
    def m(self) -> int:
        return int(self.x.shape[0])

    @classmethod
    def of(
        cls, obstacles: ObstacleArrays | list[Obstacle] | tuple[Obstacle, ...]
    ) -> ObstacleArrays:
        if isinstance(obstacles, ObstacleArrays):
            return obstacles
        obs = list(obstacles)
        return cls(
            x=np.array([o.x for o in obs], dtype=np.float64),
            y=np.array([o.y for o in obs], dtype=np.float64),
            r=np.array([o.radius for o in obs], dtype=np.float64),
            h=np.array([o.height for o in obs], dtype=np.float64),
            cone=np.array([o.kind == "cone" for o in obs], dtype=bool),
        )


def radius_at_height(z: np.ndarray, obs: ObstacleArrays) -> np.ndarray:
    """Radius of each obstacle's cross-section at height ``z`` [m], shape (n, m).

    A cylinder has its radius at every height up to its top; a cone narrows linearly,
    r (h - Z) / h. Above the top the section is empty (radius 0).
    """
    z = np.asarray(z, dtype=np.float64)[:, None]
    r = np.where(obs.cone, obs.r * (obs.h - z) / obs.h, obs.r)
    return np.where(z > obs.h, 0.0, r)


def paper_distance(positions: Positions, obstacles) -> tuple[np.ndarray, np.ndarray]:
    """The paper's obstacle distance rho_obs^{i,j} and its gradient d rho / d X_i.

    Parameters
    ----------
    positions : (n, 3) float array [m]
    obstacles : list of Cylinder/Cone or ObstacleArrays

    Returns
    -------
    rho : (n, m) float array [m]
        Horizontal distance to the surface at the drone's height; ``inf`` above the top (Z > h).
        Negative inside.
    grad : (n, m, 3) float array
        ``d rho / d (X, Y, Z)``: the unit horizontal direction away from the axis, and for a cone
        the vertical component r / h (rising lowers the cone's radius). Zero above the top, where
        rho is constant (infinite), and on the axis itself, where the horizontal direction is
        undefined.
    """
    obs = ObstacleArrays.of(obstacles)
    p = np.asarray(positions, dtype=np.float64)
    n, m = p.shape[0], obs.m
    if m == 0:
        return np.empty((n, 0)), np.empty((n, 0, 3))
    dx = p[:, 0:1] - obs.x
    dy = p[:, 1:2] - obs.y
    d = np.hypot(dx, dy)
    z = p[:, 2:3]
    above = z > obs.h
    r_at = np.where(obs.cone, obs.r * (obs.h - z) / obs.h, obs.r)
    rho = np.where(above, np.inf, d - r_at)
    grad = np.empty((n, m, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        inv_d = np.where(d > 0, 1.0 / d, 0.0)
    live = ~above
    grad[..., 0] = dx * inv_d * live
    grad[..., 1] = dy * inv_d * live
    grad[..., 2] = np.where(obs.cone, obs.r / obs.h, 0.0) * live
    return rho, grad


def _segment_distance(pd, pz, ad, az, bd, bz):
    """Distance in the (d, z) half-plane from points to segments a-b (broadcasting)."""
    ux, uz = bd - ad, bz - az
    wx, wz = pd - ad, pz - az
    t = np.clip((wx * ux + wz * uz) / (ux * ux + uz * uz), 0.0, 1.0)
    return np.hypot(wx - t * ux, wz - t * uz)


def clearance(positions: Positions, obstacles) -> np.ndarray:
    """True signed 3D distance from each point to each solid obstacle [m], shape (n, m).

    Positive outside, zero on the surface, negative inside. Unlike :func:`paper_distance` this sees
    the top of a cylinder and the apex of a cone: a drone 1 m above a cylinder's lid is 1 m away.

    The solid is axisymmetric, so the distance is computed in the half-plane (d, z) with d the
    horizontal distance to the axis: a rectangle [0, r] x [0, h] for a cylinder, the triangle
    (0, 0), (r, 0), (0, h) for a cone.
    """
    obs = ObstacleArrays.of(obstacles)
    p = np.asarray(positions, dtype=np.float64)
    n, m = p.shape[0], obs.m
    if m == 0:
        return np.empty((n, 0))
    d = np.hypot(p[:, 0:1] - obs.x, p[:, 1:2] - obs.y)
    return _clearance_dz(d, p[:, 2:3], obs.r, obs.h, obs.cone)


def clearance_to(positions: Positions, obstacles, j: np.ndarray) -> np.ndarray:
    """:func:`clearance` of each point ``positions[k]`` to the one obstacle ``j[k]`` only, (k,)."""
    obs = ObstacleArrays.of(obstacles)
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    j = np.asarray(j, dtype=np.intp)
    d = np.hypot(p[:, 0] - obs.x[j], p[:, 1] - obs.y[j])
    return _clearance_dz(d, p[:, 2], obs.r[j], obs.h[j], obs.cone[j])


def _clearance_dz(d, z, r, h, cone):
    """Signed distance in the (d, z) half-plane to a cylinder's rectangle or a cone's triangle
    (broadcasting)."""
    # Cylinder: signed distance to a box of half-extents (r, h/2) centred at (0, h/2).
    qx = d - r
    qz = np.abs(z - h / 2) - h / 2
    cyl = np.hypot(np.maximum(qx, 0), np.maximum(qz, 0)) + np.minimum(np.maximum(qx, qz), 0)
    # Cone: distance to the base segment and the slanted side, sign from an inside test.
    base = _segment_distance(d, z, 0.0, 0.0, r, 0.0)
    side = _segment_distance(d, z, r, 0.0, 0.0, h)
    dist = np.minimum(base, side)
    inside = (z >= 0) & (z <= h) & (d <= r * (h - z) / h)
    con = np.where(inside, -dist, dist)
    return np.where(cone, con, cyl)
