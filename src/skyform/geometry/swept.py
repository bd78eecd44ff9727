"""Moving solids as standing ones that contain every place they pass (docs/method.md, "Moving
obstacles"): for the stages that judge geometry without time.

A solid translated along a straight leg from offset a to offset b sweeps the Minkowski sum of its
footprint with the segment [a, b], as high as the solid. For a convex footprint F that sum is
the convex hull of F + a and F + b. A prism's footprint is its convex polygon (exact); a
cylinder's or a cone's is a disc, inside the regular ``SIDES``-gon circumscribed about its
bounding circle (a cone lies inside the cylinder of its base and height), so the hull of the two
translated polygons contains the swept disc. Each leg of the motion's path gives one standing
prism; a solid with only an active window stands where it is; the window is ignored (present all
the time: conservative), except that a span of time may be given: then only the places the solid
passes during it count, and a solid absent during it is left out.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.spatial import ConvexHull

from skyform.geometry.obstacles import ObstacleArrays, Prism

SIDES = 32  # sides of the polygon circumscribed about a round solid's footprint


def footprint(shape, sides: int = SIDES) -> np.ndarray:
    """(k, 2) a convex polygon [m] containing the footprint of ``shape`` (a prism's vertices,
    else the regular polygon circumscribed about the bounding circle)."""
    if getattr(shape, "kind", None) == "prism":
        return np.asarray(shape.vertices, dtype=np.float64)
    x, y, r = shape.bounding_circle()
    a = 2.0 * math.pi * np.arange(sides) / sides
    big = r / math.cos(math.pi / sides)
    return np.column_stack([x + big * np.cos(a), y + big * np.sin(a)])


def offsets_during(mo, t0: float = -math.inf, t1: float = math.inf) -> np.ndarray:
    """(k, 2) the offsets of motion ``mo`` at its path's points inside [t0, t1] [s] and at both
    ends of that span: the polyline of every place it passes then (held at the path's ends)."""
    ts = mo.times
    if ts.size == 0:
        return np.zeros((1, 2))
    ends = np.clip(np.array([t0, t1]), ts[0], ts[-1])
    inner = ts[(ts > ends[0]) & (ts < ends[1])]
    return mo.offset(np.concatenate([ends[:1], inner, ends[1:]]))


def swept(obs: ObstacleArrays, t0: float = -math.inf, t1: float = math.inf,
          sides: int = SIDES) -> ObstacleArrays:  # fmt: skip
    """``obs`` with every moving solid replaced by standing prisms that contain every position of
    its motion from ``t0`` to ``t1`` [s] (one per leg of its path then; a solid whose window
    misses that span is left out); standing solids are kept as they are. Returned as it is
    without moving solids."""
    if not obs.motions:
        return obs
    if len(obs.shapes) != obs.m:
        raise ValueError("swept needs the obstacles' shapes (ObstacleArrays.of a list)")
    out = []
    for j in range(obs.m):
        shape, mo = obs.shapes[j], obs.motions[j]
        if mo is None:
            out.append(shape)
            continue
        if mo.window[1] < t0 or mo.window[0] > t1:
            continue  # not there during the span
        knots = offsets_during(mo, t0, t1)
        legs = list(itertools.pairwise(knots)) or [(knots[0], knots[0])]
        if not np.any(knots):
            out.append(shape)  # it stands where it is (a window only, or held there)
            continue
        fp = footprint(shape, sides)
        for a, b in legs:
            pts = np.vstack([fp + a, fp + b])
            hull = ConvexHull(pts)
            out.append(Prism(tuple(map(tuple, pts[hull.vertices])), float(obs.h[j])))
    return ObstacleArrays.of(out)
