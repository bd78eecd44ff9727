"""Takeoff from the ground and landing on it (docs/method.md, "Takeoff and landing").

A plan starts and ends in the air. :func:`with_takeoff_and_landing` puts a takeoff before the
timed show and a landing after it:

- **Homes** on the ground (z = 0): below each drone's first position, unless two such homes
  would stand closer than ``min_distance``; then the drones involved get the nearest free points
  of a square takeoff grid (spacing ``takeoff.grid_spacing``, default 1.25 x ``min_distance``),
  every home at least ``min_distance`` from every other. A scenario may give the homes
  (``takeoff: {homes: [[x, y], ...]}``).
- **Takeoff**: every drone climbs vertically from its home at the vertical speed limit to the
  altitude of its first position, then (if its home is not below it) flies horizontally to it;
  all start at t = 0 (each drone's ``takeoffTime``), and a drone that is up early hovers at its
  first position until the show starts. Homes are ``min_distance`` apart, so the vertical
  columns never come closer than that; the horizontal legs are judged by the check.
- **Landing**: the same in reverse, onto landing spots below the last positions (a grid again
  where two would stand too close); all start at the end of the show.
- **Clear columns** (ours): a home or landing spot whose vertical column would pass within
  ``min_clearance`` + 0.3 m of a solid (a drone that starts, or ends short of its goal, above
  or beside an obstacle) moves straight away from the nearest obstacle's axis to the first
  clear point (0.5 m steps, up to 50 m), else to the nearest clear point of rings around it (16
  directions); grid nodes are chosen among clear points too.
  Every obstacle stands on the ground and is widest at its base, so a column is clear when its
  foot is clear of the base footprint.

Each phase is timed rest to rest per drone (:func:`skyform.retime.time_groups`, one group per
drone; above :data:`skyform.retime.MAX_DRONES` drones one group for all, the longest climb at
the limits and the others slower, all arriving together) and joined with
:func:`skyform.timing.concat`; ``segments`` name ``takeoff``, ``show``
and ``landing``. The safety check then covers the whole flight, ground to ground.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import KDTree

from .scenario import LimitsSpec, ScenarioError
from .timing import TimedShow, concat

FRAME_STEP = 0.1  # [m] spacing of the frames of a takeoff or landing path
GRID_FACTOR = 1.25
COLUMN_MARGIN = 0.3  # [m] a column's foot keeps min_clearance + this from a base footprint


def _column_clearance(obstacles, xy: np.ndarray) -> np.ndarray:
    """(k,) horizontal distance from the points ``xy`` (k, 2) to the nearest obstacle base
    (inf without obstacles): the clearance of the vertical column above each point."""
    shapes = getattr(obstacles, "shapes", ()) if obstacles is not None else ()
    if not shapes:
        return np.full(xy.shape[0], np.inf)
    from .subgoal import clearance_2d, footprints

    return clearance_2d(xy[:, 0], xy[:, 1], footprints(list(shapes), 0.0))


def clear_columns(xy: np.ndarray, obstacles, need: float) -> np.ndarray:
    """``xy`` (n, 2) with every point whose column is within ``need`` of a solid moved to the
    nearest clear point of rings around it (module docstring)."""
    xy = np.asarray(xy, dtype=np.float64).copy()
    bad = np.nonzero(_column_clearance(obstacles, xy) < need)[0]
    if bad.size == 0:
        return xy
    th = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    rings = np.arange(0.5, 50.01, 0.5)
    offs = (rings[:, None, None] * np.stack([np.cos(th), np.sin(th)], axis=1)[None]).reshape(
        -1, 2
    )  # nearest rings first
    for i in bad.tolist():
        # first straight away from the nearest obstacle's axis (the horizontal leg to the spot
        # then leaves that obstacle instead of crossing it), else the nearest clear ring point
        j = int(np.argmin(np.hypot(xy[i, 0] - obstacles.x, xy[i, 1] - obstacles.y)))
        away = xy[i] - np.array([obstacles.x[j], obstacles.y[j]])
        norm = float(np.hypot(*away))
        away = away / norm if norm > 0 else np.array([1.0, 0.0])
        for cand in (xy[i] + rings[:, None] * away, xy[i] + offs):
            ok = _column_clearance(obstacles, cand) >= need
            if ok.any():
                xy[i] = cand[np.argmax(ok)]
                break
    return xy


def ground_spots(
    points: np.ndarray,
    min_distance: float,
    spacing: float | None = None,
    obstacles=None,
    need: float = 0.0,
):
    """(n, 2) spots on the ground for the (n, 3) points: below each point (moved off any solid's
    base by :func:`clear_columns` with ``obstacles`` and ``need``) where that keeps every two
    spots ``min_distance`` apart, else the nearest free, clear node of a grid of ``spacing``.
    Returns the spots and a (n,) bool of the drones moved to the grid."""
    xy = clear_columns(np.asarray(points, dtype=np.float64)[:, :2], obstacles, need)
    n = xy.shape[0]
    moved = np.zeros(n, dtype=bool)
    if n < 2:
        return xy, moved
    pairs = KDTree(xy).query_pairs(min_distance * (1 - 1e-9), output_type="ndarray")
    if pairs.size == 0:
        return xy, moved
    sp = float(spacing) if spacing is not None else GRID_FACTOR * min_distance
    sp = max(sp, min_distance)
    # keep one drone of every clashing pair where it is (the lower index), move the rest
    clash = np.unique(pairs[:, 1])
    moved[clash] = True
    fixed = [xy[i] for i in range(n) if not moved[i]]
    taken = KDTree(np.array(fixed))
    extra: list[np.ndarray] = []
    for i in clash.tolist():
        c = np.round(xy[i] / sp)
        for ring in range(0, 10_000):
            rng = np.arange(-ring, ring + 1)
            gx, gy = np.meshgrid(rng, rng)
            edge = (np.abs(gx) == ring) | (np.abs(gy) == ring)
            cand = (c + np.stack([gx[edge], gy[edge]], axis=1)) * sp
            cand = cand[np.argsort(np.linalg.norm(cand - xy[i], axis=1))]
            d, _ = taken.query(cand)
            ok = (d >= min_distance) & (_column_clearance(obstacles, cand) >= need)
            if extra:
                ok &= np.linalg.norm(cand[:, None] - np.array(extra)[None], axis=2).min(1) >= (
                    min_distance
                )
            if ok.any():
                spot = cand[np.argmax(ok)]
                extra.append(spot)
                xy[i] = spot
                break
    return xy, moved


def _legs(a: np.ndarray, b: np.ndarray, vertical_first: bool) -> np.ndarray:
    """(K, n, 3) frames along each drone's two-leg path from a to b (vertical then horizontal,
    or horizontal then vertical), at most FRAME_STEP apart, evenly along each path."""
    if vertical_first:
        mid = np.concatenate([a[:, :2], b[:, 2:]], axis=1)
    else:
        mid = np.concatenate([b[:, :2], a[:, 2:]], axis=1)
    l1 = np.linalg.norm(mid - a, axis=1)
    l2 = np.linalg.norm(b - mid, axis=1)
    total = l1 + l2
    k = max(2, math.ceil(float(total.max()) / FRAME_STEP) + 1)
    # evenly spaced along each drone's own path (uneven spacing makes Catmull-Rom overshoot)
    s = np.linspace(0.0, 1.0, k)[:, None] * total[None]  # (K, n) arc length
    u1 = np.divide(np.minimum(s, l1), l1, out=np.zeros_like(s), where=l1 > 0)
    u2 = np.divide(np.maximum(s - l1, 0.0), l2, out=np.zeros_like(s), where=l2 > 0)
    f = a[None] + u1[..., None] * (mid - a)[None] + u2[..., None] * (b - mid)[None]
    f[-1] = b
    return f


def homes_of(result, limits: LimitsSpec, first: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) homes on the ground and a (n,) bool of those on the takeoff grid."""
    spec = getattr(result.scenario, "takeoff", None)
    if spec is not None and spec.homes is not None:
        xy = np.asarray(spec.homes, dtype=np.float64)
        if xy.shape[0] != first.shape[0]:
            raise ScenarioError(f"{xy.shape[0]} homes for {first.shape[0]} drones", "takeoff.homes")
        if xy.shape[0] > 1:
            close = KDTree(xy).query_pairs(limits.min_distance * (1 - 1e-9), output_type="ndarray")
            if close.size:
                i, j = close[0]
                raise ScenarioError(
                    f"homes {i} and {j} are closer than min_distance {limits.min_distance:g} m",
                    "takeoff.homes",
                )
        moved = np.any(np.abs(xy - first[:, :2]) > 1e-9, axis=1)
    else:
        xy, moved = ground_spots(
            first, limits.min_distance, spec.grid_spacing if spec is not None else None,
            result.setup.obstacles, limits.min_clearance + COLUMN_MARGIN,
        )  # fmt: skip
    ground = np.full((xy.shape[0], 1), limits.min_altitude)
    return np.concatenate([xy, ground], axis=1), moved


def with_takeoff_and_landing(
    show: TimedShow, result, limits: LimitsSpec, rate_hz: float = 5.0, hold_s: float = 1.0
) -> TimedShow:
    """``show`` with a takeoff from the homes before it and a landing after it (module
    docstring). ``info["ground"]`` records the homes, the landing spots and which drones use a
    grid."""
    from .retime import time_groups

    first = np.asarray(show.positions[0], dtype=np.float64)
    last = np.asarray(show.positions[-1], dtype=np.float64)
    n = first.shape[0]
    homes, on_grid = homes_of(result, limits, first)
    xy_land, land_grid = ground_spots(
        last,
        limits.min_distance,
        getattr(getattr(result.scenario, "takeoff", None), "grid_spacing", None),
        result.setup.obstacles,
        limits.min_clearance + COLUMN_MARGIN,
    )
    spots = np.concatenate([xy_land, np.full((n, 1), limits.min_altitude)], axis=1)
    # each drone on its own time law (each climbs at the limits); a big fleet shares one
    from .retime import MAX_DRONES

    labels = np.arange(n) if n <= MAX_DRONES else np.zeros(n, dtype=np.intp)
    up, _ = time_groups(
        _legs(homes, first, vertical_first=True), labels, limits, rate_hz, show.names,
        show.colors, exact=True,
    )  # fmt: skip
    down, _ = time_groups(
        _legs(last, spots, vertical_first=False), labels, limits, rate_hz, show.names,
        show.colors, exact=True,
    )  # fmt: skip
    middle = show if show.segments else show.with_(segments=(("show", 0.0, show.duration),))
    up = up.with_(segments=(("takeoff", 0.0, up.duration),))
    down = down.with_(segments=(("landing", 0.0, down.duration),))
    out = concat([up, middle, down], [hold_s, hold_s])
    info = dict(show.info)
    info["ground"] = {
        "homes_on_grid": int(on_grid.sum()),
        "landing_on_grid": int(land_grid.sum()),
        "takeoff_s": up.duration,
        "landing_s": down.duration,
        "hold_s": hold_s,
        "homes": np.round(homes, 3).tolist(),
        "landing_spots": np.round(spots, 3).tolist(),
    }
    return out.with_(info=info)
