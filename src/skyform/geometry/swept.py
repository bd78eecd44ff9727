"""Moving solids as standing ones that contain every place they pass (docs/method.md, "Moving
obstacles"): for the stages that judge geometry without time.

A solid translated along a straight leg from offset a to offset b sweeps the Minkowski sum of its
footprint with the segment [a, b], as high as the solid. For a convex footprint F that sum is
the convex hull of F + a and F + b. A prism's footprint is its convex polygon (exact); a
cylinder's or a cone's is a disc, inside the regular ``SIDES``-gon circumscribed about its
bounding circle (a cone lies inside the cylinder of its base and height), so the hull of the two
translated polygons contains the swept disc. Each leg of the motion's path gives one standing
prism; a solid with only an active window stands where it is; the window is ignored (present all
the time: conservative).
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


def swept(obs: ObstacleArrays, sides: int = SIDES) -> ObstacleArrays:
    """``obs`` with every moving solid replaced by standing prisms that contain every position of
    its motion (one per leg of its path); standing solids are kept as they are. Returned as it
    is without moving solids."""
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
        knots = mo.xy if mo.xy.shape[0] else np.zeros((1, 2))
        legs = list(itertools.pairwise(knots)) or [(knots[0], knots[0])]
        if mo.xy.shape[0] <= 1 and not np.any(knots):
            out.append(shape)  # a window only: it stands where it is
            continue
        fp = footprint(shape, sides)
        for a, b in legs:
            pts = np.vstack([fp + a, fp + b])
            hull = ConvexHull(pts)
            out.append(Prism(tuple(map(tuple, pts[hull.vertices])), float(obs.h[j])))
    return ObstacleArrays.of(out)
