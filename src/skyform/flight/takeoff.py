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
  columns never come closer than that; the horizontal legs are judged by the check. Above
  :data:`skyform.flight.retime.MAX_DRONES` drones (one time law for all) the takeoff is instead the
  layered return below, from the first positions to the homes, flown backwards (safe by
  construction as the landing is), unless its layers would not fit below the ceiling.
- **Landing: back home by a layered return** (:func:`return_home_legs`): climb vertically at
  the last position to the drone's layer, fly level to above its home, descend onto it; each
  phase with one common progress for all drones, so every pair's closest approach is that of
  two straight motions (exact). Drones whose level legs would meet fly in different layers
  (``min_distance`` + 0.1 m apart in height), stacked drones climb without closing in, the
  layers rise above the solids if a leg would pass one (solids are closed downward: climbing
  never lowers a clearance). If the layers would not fit below the ceiling, the drones land
  below their last positions (a grid again where two would stand too close) and
  ``info["ground"]["landing"]`` says why.
- **A big fleet whose layers do not fit** (above :data:`skyform.flight.retime.MAX_DRONES`, no homes
  given): synchronised straight lines (:mod:`skyform.flight.straight`): homes on a grid at least
  sqrt(2) (``min_distance`` + 0.1 m) apart, a vertical 2.5 m climb, then every drone's straight
  line to its first position with one common progress, the assignment repaired until no pair
  comes closer than ``min_distance`` + 0.1 m; the landing likewise onto the takeoff grid, or a
  second grid near the last positions if those lines would pass a solid.
- **Clear columns** (ours): a home or landing spot whose vertical column would pass within
  ``min_clearance`` + 0.3 m of a solid (a drone that starts, or ends short of its goal, above
  or beside an obstacle) moves straight away from the nearest obstacle's axis to the first
  clear point (0.5 m steps, up to 50 m), else to the nearest clear point of rings around it (16
  directions); grid nodes are chosen among clear points too.
  Every obstacle stands on the ground and is widest at its base, so a column is clear when its
  foot is clear of the base footprint.

Each phase is timed rest to rest per drone (:func:`skyform.flight.retime.time_groups`, one group per
drone; above :data:`skyform.flight.retime.MAX_DRONES` drones one group for all, the longest climb at
the limits and the others slower, all arriving together) and joined with
:func:`skyform.core.timed.concat`; ``segments`` name ``takeoff``, ``show``
and ``landing``. The safety check then covers the whole flight, ground to ground.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.spatial import KDTree

from skyform.core.timed import TimedShow, concat
from skyform.geometry.legs import common_leg_conflicts
from skyform.scenario.errors import ScenarioError
from skyform.scenario.model import Limits

FRAME_STEP = 0.1  # [m] spacing of the frames of a takeoff or landing path
GRID_FACTOR = 1.25
COLUMN_MARGIN = 0.3  # [m] a column's foot keeps min_clearance + this from a base footprint


def _column_clearance(obstacles, xy: np.ndarray) -> np.ndarray:
    """(k,) horizontal distance from the points ``xy`` (k, 2) to the nearest obstacle base
    (inf without obstacles): the clearance of the vertical column above each point."""
    shapes = getattr(obstacles, "shapes", ()) if obstacles is not None else ()
    if not shapes:
        return np.full(xy.shape[0], np.inf)
    from skyform.apf.subgoal import clearance_2d, footprints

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
    taken = KDTree(xy[~moved])
    extra: dict[tuple[int, int], np.ndarray] = {}  # grid node -> spot of the drones moved so far
    first_ring: dict[tuple[int, int], int] = {}  # grid centre -> rings below it are all full
    # with a spacing above min_distance (beyond float rounding) two distinct nodes are always far
    # enough apart: a node is then free of the moved drones unless one stands on it
    exact_nodes = sp - min_distance > 1e-9 * (1.0 + float(np.abs(xy).max()) + sp)
    for i in clash.tolist():
        c = np.round(xy[i] / sp)
        key = (int(c[0]), int(c[1]))
        for ring in range(first_ring.get(key, 0), 10_000):
            rng = np.arange(-ring, ring + 1)
            gx, gy = np.meshgrid(rng, rng)
            edge = (np.abs(gx) == ring) | (np.abs(gy) == ring)
            node = np.stack([gx[edge], gy[edge]], axis=1)
            cand = (c + node) * sp
            order = np.argsort(np.linalg.norm(cand - xy[i], axis=1))
            cand, node = cand[order], node[order] + np.array(key)
            d, _ = taken.query(cand)
            ok = (d >= min_distance) & (_column_clearance(obstacles, cand) >= need)
            if extra and exact_nodes:
                ok &= np.fromiter(
                    ((a, b) not in extra for a, b in node.tolist()), bool, node.shape[0]
                )
            elif extra:
                ok &= _far_from_extra(cand, node, extra, min_distance)
            if ok.any():
                k = int(np.argmax(ok))
                extra[(int(node[k, 0]), int(node[k, 1]))] = cand[k]
                xy[i] = cand[k]
                first_ring[key] = ring
                break
    return xy, moved


def _far_from_extra(cand, node, extra, min_distance) -> np.ndarray:
    """(k,) bool: each grid candidate is ``min_distance`` or more from every spot in ``extra``
    (grid node -> spot). Spots are nodes of the same grid, whose spacing is at least
    ``min_distance``: only the 3 x 3 nodes around a candidate can be closer (the same test as
    against all of them, without the loop over every spot)."""
    # (a grid spacing of exactly min_distance: a neighbour may be closer by float rounding)
    ok = np.ones(cand.shape[0], dtype=bool)
    for k in range(cand.shape[0]):
        a, b = int(node[k, 0]), int(node[k, 1])
        for da in (-1, 0, 1):
            for db in (-1, 0, 1):
                e = extra.get((a + da, b + db))
                if e is not None and np.linalg.norm(cand[k] - e) < min_distance:
                    ok[k] = False
    return ok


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


LAND_MARGIN = 0.1  # [m] added to min_distance between layers and legs, and to min_clearance
LEG_MAX_FRAMES = 400  # frames per return leg at most (the legs are straight: spacing is free)


def landing_layers(
    last: np.ndarray, homes: np.ndarray, thr: float, layer_gap: float | None = None
) -> np.ndarray:
    """(n,) layer index of every drone for the return home (docs/method.md, "Takeoff and
    landing"): two drones whose horizontal legs (from above their last position to above their
    home, one common progress) come closer than ``thr`` fly in different layers; and a drone
    whose last position is horizontally within ``thr`` of a lower one's climbs to a layer at
    least as much higher as it already is (so the climb never brings the two closer). Layers
    are ``layer_gap`` apart in height (default ``thr``; the downwash ellipsoid's vertical
    distance plus the margin with ``limits.min_vertical_distance``)."""
    gap = thr if layer_gap is None else layer_gap
    n = last.shape[0]
    c = np.zeros(n, dtype=np.intp)
    if n < 2:
        return c
    same = common_leg_conflicts(last[:, :2], homes[:, :2], thr)
    close = KDTree(last[:, :2]).query_pairs(thr, output_type="ndarray").reshape(-1, 2)
    nb_same: list[list[int]] = [[] for _ in range(n)]
    for i, j in same.tolist():
        nb_same[i].append(j)
        nb_same[j].append(i)
    nb_below: list[list[int]] = [[] for _ in range(n)]
    order = np.lexsort((np.arange(n), last[:, 2]))
    rank = np.empty(n, dtype=np.intp)
    rank[order] = np.arange(n)
    for i, j in close.tolist():
        lo, hi = (i, j) if rank[i] < rank[j] else (j, i)
        nb_below[hi].append(lo)
    done = np.zeros(n, dtype=bool)
    for i in order.tolist():
        lo = 0
        for j in nb_below[i]:
            lo = max(lo, int(c[j]) + math.ceil((last[i, 2] - last[j, 2]) / gap - 1e-9))
        taken = {int(c[j]) for j in nb_same[i] if done[j]}
        while lo in taken:
            lo += 1
        c[i] = lo
        done[i] = True
    return c


def _legs_clear(a: np.ndarray, b: np.ndarray, obstacles, need: float) -> bool:
    """Whether every straight leg a -> b (n, 3) keeps ``need`` from every solid (clearance at
    points at most 0.5 m apart and its 1-Lipschitz bound between them)."""
    from skyform.geometry.obstacles import ObstacleArrays, clearance

    obs = ObstacleArrays.of(obstacles if obstacles is not None else [])
    if obs.m == 0:
        return True
    length = float(np.linalg.norm(b - a, axis=1).max())
    k = max(2, math.ceil(length / 0.5) + 1)
    u = np.linspace(0.0, 1.0, k)[:, None, None]
    pts = (a[None] + u * (b - a)[None]).reshape(-1, 3)
    cheap = np.hypot(pts[:, 0:1] - obs.x, pts[:, 1:2] - obs.y) - obs.r
    near = np.nonzero((cheap < need + 1.0).any(axis=1))[0]
    c = np.full(pts.shape[0], np.inf)
    if near.size:
        c[near] = clearance(pts[near], obs).min(axis=1)
    c = c.reshape(k, -1)
    piece = np.linalg.norm(b - a, axis=1)[None] / (k - 1)
    return bool((0.5 * (c[:-1] + c[1:] - piece)).min() >= need)


def return_home_legs(last: np.ndarray, homes: np.ndarray, obstacles, limits: Limits):
    """The three legs home from the show's last positions (climb at the last position to the
    drone's layer, fly level to above its home, descend onto it), each as (a, b) (n, 3), and a
    dict of how; or (None, why) if the layers would not fit below the ceiling."""
    thr = limits.min_distance + LAND_MARGIN
    # layers one above the other: the vertical distance of the downwash ellipsoid (the same as
    # thr for a sphere); drones in different layers are at least that apart in height
    gap = limits.min_distance / limits.vertical_scale + LAND_MARGIN
    need = limits.min_clearance + LAND_MARGIN
    layer = landing_layers(last, homes, thr, gap)
    base = float(last[:, 2].max())
    top_layer = float(layer.max()) * gap
    z = base + layer * gap
    a2 = np.concatenate([last[:, :2], z[:, None]], axis=1)
    b2 = np.concatenate([homes[:, :2], z[:, None]], axis=1)
    above = False
    if base + top_layer > limits.max_altitude - LAND_MARGIN:
        # does not fit even at the lowest base (raising it above the solids only adds): the same
        # answer as below, without judging the level legs against the solids
        return None, (
            f"{int(layer.max()) + 1} layers from {base:.1f} m would rise above max_altitude "
            f"{limits.max_altitude:g} m"
        )
    if not _legs_clear(a2, b2, obstacles, need):
        from skyform.geometry.obstacles import ObstacleArrays

        obs = ObstacleArrays.of(obstacles)
        base = max(base, float(obs.h.max()) + need)
        z = base + layer * gap
        a2[:, 2] = b2[:, 2] = z
        above = True
    if base + top_layer > limits.max_altitude - LAND_MARGIN:
        return None, (
            f"{int(layer.max()) + 1} layers from {base:.1f} m would rise above max_altitude "
            f"{limits.max_altitude:g} m"
        )
    legs = [(last, a2), (a2, b2), (b2, homes)]
    info = {
        "layers": int(layer.max()) + 1,
        "layer_base_m": round(base, 3),
        "above_obstacles": above,
    }
    return legs, info


def _leg_frames(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(K, n, 3) frames evenly in one common progress from a to b (at most FRAME_STEP apart on
    the longest leg, at most LEG_MAX_FRAMES frames)."""
    length = float(np.linalg.norm(b - a, axis=1).max()) if a.size else 0.0
    k = min(LEG_MAX_FRAMES, max(2, math.ceil(length / FRAME_STEP) + 1))
    u = np.linspace(0.0, 1.0, k)[:, None, None]
    f = a[None] + u * (b - a)[None]
    f[-1] = b
    return f


def homes_of(result, limits: Limits, first: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


CAPT_LIFT = 2.5  # [m] the vertical climb before (and descent after) the straight lines
CAPT_GRID_MARGIN = 0.05  # [m] added to sqrt(2) x (min_distance + LAND_MARGIN) for the grid


def _lifted(spots: np.ndarray) -> np.ndarray:
    """The ground spots (n, 3) lifted by :data:`CAPT_LIFT`."""
    out = spots.copy()
    out[:, 2] += CAPT_LIFT
    return out


def _straight_phases(legs, limits: Limits, rate_hz: float, show: TimedShow) -> TimedShow:
    """The legs [(a, b), ...] (n, 3) flown one after the other, each as straight lines with one
    common progress for all drones (one time law), joined rest to rest."""
    from skyform.flight.retime import time_groups

    one = np.zeros(legs[0][0].shape[0], dtype=np.intp)
    phases = [
        time_groups(_leg_frames(a, b), one, limits, rate_hz, show.names, show.colors,
                    exact=True)[0]
        for a, b in legs
    ]  # fmt: skip
    return concat(phases, [0.0] * (len(phases) - 1))


def _capt_args(result, limits: Limits, spec) -> dict:
    thr = limits.min_distance + LAND_MARGIN
    spacing = math.sqrt(2.0) * thr + CAPT_GRID_MARGIN
    if spec is not None and spec.grid_spacing is not None:
        spacing = max(spacing, float(spec.grid_spacing))
    return dict(
        obstacles=result.setup.obstacles,
        thr=thr,
        need=limits.min_clearance + LAND_MARGIN,
        spacing=spacing,
        ground_z=limits.min_altitude,
        lift=CAPT_LIFT,
        max_altitude=limits.max_altitude,
        vertical_scale=limits.vertical_scale,
    )


def _capt_end(points: np.ndarray, result, limits: Limits, spec, candidates=None):
    """Ground spots for a CAPT takeoff from them or landing on them (:func:`skyform.flight.straight.
    plan_end`): ``(spots, info)`` or ``(None, why)``."""
    from skyform.flight.straight import plan_end

    return plan_end(points, candidates=candidates, **_capt_args(result, limits, spec))


def _capt_landing(last: np.ndarray, result, limits: Limits, grid):
    """A CAPT landing: on the takeoff grid ``grid`` if its legs are clear, else on a second
    grid near the last positions. ``(spots, landing info)`` or ``(None, why)``."""
    spec = getattr(result.scenario, "takeoff", None)
    why_home = "the takeoff was not by straight lines"
    if grid is not None:
        spots, how = _capt_end(last, result, limits, spec, candidates=grid)
        if spots is not None:
            how.pop("grid", None)
            return spots, {"to": "the takeoff grid (CAPT)", **how}
        why_home = how
    spots, how = _capt_end(last, result, limits, spec)
    if spots is None:
        return None, how
    how.pop("grid", None)
    return spots, {"to": "a second grid near the last positions (CAPT)", "why_not_home": why_home,
                   **how}  # fmt: skip


def with_takeoff_and_landing(
    show: TimedShow,
    result,
    limits: Limits,
    rate_hz: float = 5.0,
    hold_s: float = 1.0,
    home: bool = True,
) -> TimedShow:
    """``show`` with a takeoff from the homes before it and a landing after it (module
    docstring). With ``home`` (default) every drone lands back at its home by the layered return
    (:func:`return_home_legs`); else, or if the layers would not fit below the ceiling, below its
    last position. Above :data:`skyform.flight.retime.MAX_DRONES` drones an end whose layers would
    not
    fit flies synchronised straight lines instead (:mod:`skyform.flight.straight`; module
    docstring) where
    their conditions hold. ``info["ground"]`` records the homes, the landing spots, which drones
    use a grid and how the takeoff and the landing went."""
    from skyform.flight.retime import time_groups

    landing_res = result
    if result.setup.obstacles.motions:
        # a moving solid: the prisms it sweeps (conservative); for the landing only from the
        # show part's length on (the landing starts at least that late on the flown clock)
        from dataclasses import replace

        from skyform.geometry.swept import swept

        obs = result.setup.obstacles
        landing_res = replace(
            result, setup=replace(result.setup, obstacles=swept(obs, float(show.duration)))
        )
        result = replace(result, setup=replace(result.setup, obstacles=swept(obs)))
    first = np.asarray(show.positions[0], dtype=np.float64)
    last = np.asarray(show.positions[-1], dtype=np.float64)
    n = first.shape[0]
    homes, on_grid = homes_of(result, limits, first)
    # each drone on its own time law (each climbs at the limits); a big fleet shares one
    from skyform.flight.retime import MAX_DRONES

    labels = np.arange(n) if n <= MAX_DRONES else np.zeros(n, dtype=np.intp)
    one = np.zeros(n, dtype=np.intp)
    up = None
    takeoff_how: str | dict[str, Any] = "climb, then level to the first position"
    grid = None  # the takeoff grid of a CAPT takeoff (nodes column by column, rows)
    capt_land = (None, "not tried")
    if n > MAX_DRONES:
        # a big fleet shares one time law: the two-leg paths would be flown at the pace of
        # the sharpest corner of any drone at every frame (measured on show-10k: 450 s); it
        # takes off instead by the layered return flown backwards (safe by construction,
        # module docstring), if the layers fit below the ceiling
        rev, why = return_home_legs(first, homes, result.setup.obstacles, limits)
        if rev is not None:
            phases = [
                time_groups(_leg_frames(b, a), one, limits, rate_hz, show.names, show.colors,
                            exact=True)[0]
                for a, b in reversed(rev)
            ]  # fmt: skip
            up = concat(phases, [0.0, 0.0])
            takeoff_how = {"by": "the layered return, backwards", **why}
        else:
            takeoff_how = {"by": "climb, then level to the first position", "why": why}
            spec = getattr(result.scenario, "takeoff", None)
            if spec is None or spec.homes is None:
                got, capt_how = _capt_end(first, result, limits, spec)
                if got is not None:
                    homes, on_grid, grid = got, np.ones(n, dtype=bool), capt_how.pop("grid")
                    up = _straight_phases(
                        [(homes, _lifted(homes)), (_lifted(homes), first)], limits, rate_hz, show
                    )
                    takeoff_how = {**capt_how, "why_not_layered": why}
                else:
                    takeoff_how["why_not_capt"] = capt_how
    if up is None:
        up, _ = time_groups(
            _legs(homes, first, vertical_first=True), labels, limits, rate_hz, show.names,
            show.colors, exact=True,
        )  # fmt: skip
    legs, how = (None, "not asked") if not home else return_home_legs(
        last, homes, landing_res.setup.obstacles, limits
    )  # fmt: skip
    if legs is not None:
        # three phases, each with one common progress for all drones (docs/method.md)
        phases = [
            time_groups(_leg_frames(a, b), one, limits, rate_hz, show.names, show.colors,
                        exact=True)[0]
            for a, b in legs
        ]  # fmt: skip
        down = concat(phases, [0.0, 0.0])
        spots, land_grid = homes, on_grid
        assert isinstance(how, dict)  # return_home_legs gave legs, and with them its dict
        landing = {"to": "home", **how}
    elif (
        n > MAX_DRONES
        and (capt_land := _capt_landing(last, landing_res, limits, grid))[0] is not None
    ):
        spots, landing = capt_land
        down = _straight_phases([(last, _lifted(spots)), (_lifted(spots), spots)], limits,
                                rate_hz, show)  # fmt: skip
        land_grid = np.ones(n, dtype=bool)
        landing["why_not_layered"] = how
    else:
        xy_land, land_grid = ground_spots(
            last,
            limits.min_distance,
            getattr(getattr(result.scenario, "takeoff", None), "grid_spacing", None),
            landing_res.setup.obstacles,
            limits.min_clearance + COLUMN_MARGIN,
        )
        spots = np.concatenate([xy_land, np.full((n, 1), limits.min_altitude)], axis=1)
        down, _ = time_groups(
            _legs(last, spots, vertical_first=False), labels, limits, rate_hz, show.names,
            show.colors, exact=True,
        )  # fmt: skip
        landing = {"to": "below the last positions", "why": how}
        if n > MAX_DRONES:
            landing["why_not_capt"] = capt_land[1]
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
        "landing": landing,
        "takeoff": takeoff_how,
        "homes": np.round(homes, 3).tolist(),
        "landing_spots": np.round(spots, 3).tolist(),
    }
    return out.with_(info=info)
