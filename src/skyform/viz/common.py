"""What the pictures, the animation and the viewer share: optional imports, atomic output paths,
subsampling for big shows, colours, resampling in time and obstacle meshes.

Only numpy here; matplotlib, plotly and pillow are imported inside the functions that use them.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from skyform.geometry.obstacles import Obstacle

EXTRA_HINT = "install the viz extra: pip install 'skyform[viz]'"


class VizDependencyError(ImportError):
    """A package of the ``viz`` extra is missing. ``str()`` is one line."""


def require(module: str):
    """Import ``module`` or raise :class:`VizDependencyError` naming the ``viz`` extra."""
    try:
        return importlib.import_module(module)
    except ImportError:
        top = module.split(".")[0]
        raise VizDependencyError(f"{top} is not installed; {EXTRA_HINT}") from None


def agg_figure(**kw):
    """A matplotlib Figure on the Agg canvas (headless, no pyplot global state)."""
    require("matplotlib")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def spread(n: int, k: int) -> np.ndarray:
    """``min(n, k)`` indices spread evenly over ``range(n)``, first and last included."""
    if n <= k:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, k)).astype(np.intp))


def frame_stride(frames: int, k: int) -> np.ndarray:
    """Indices of at most ``k`` frames out of ``frames`` at a constant stride, last one kept."""
    if frames <= k:
        return np.arange(frames)
    stride = int(np.ceil((frames - 1) / (k - 1)))
    idx = np.arange(0, frames, stride)
    if idx[-1] != frames - 1:
        idx = np.append(idx[: k - 1], frames - 1)
    return idx


def resample(times: np.ndarray, positions: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Positions linearly interpolated at times ``at``.

    Parameters
    ----------
    times : (k,) increasing sample times [s]
    positions : (k, n, 3) positions at those times [m]
    at : (q,) query times [s], clipped to [times[0], times[-1]]

    Returns
    -------
    (q, n, 3) positions [m]
    """
    times = np.asarray(times, dtype=np.float64)
    at = np.clip(np.asarray(at, dtype=np.float64), times[0], times[-1])
    if times.size == 1:
        return np.repeat(positions[:1], at.size, axis=0)
    i = np.clip(np.searchsorted(times, at, side="right") - 1, 0, times.size - 2)
    span = times[i + 1] - times[i]
    w = np.where(span > 0, (at - times[i]) / np.where(span > 0, span, 1.0), 0.0)
    return positions[i] + w[:, None, None] * (positions[i + 1] - positions[i])


# --- colours --------------------------------------------------------------------------------

TAB10 = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)


def rgb(hex_colors) -> np.ndarray:
    """(n, 3) floats in [0, 1] from '#rrggbb' strings."""
    if len(hex_colors) == 0:
        return np.zeros((0, 3))
    v = np.array([int(h[1:7], 16) for h in hex_colors], dtype=np.int64)
    return np.stack([(v >> 16) & 255, (v >> 8) & 255, v & 255], axis=1) / 255.0


def path_colors(hex_colors, index=None) -> list[str]:
    """Colours for drawing paths on a white page: the scenario's colour unless it is too light
    to see (relative luminance > 0.8, e.g. the default white), then the tab10 colour of the
    drone's index (``index[i]``, default ``i``)."""
    c = rgb(hex_colors)
    lum = c @ np.array([0.2126, 0.7152, 0.0722])
    index = np.arange(len(hex_colors)) if index is None else np.asarray(index)
    return [
        TAB10[int(index[i]) % len(TAB10)] if lum[i] > 0.8 else hx for i, hx in enumerate(hex_colors)
    ]


# --- which drones to draw -------------------------------------------------------------------


@dataclass(frozen=True)
class Drawn:
    """The drones a picture draws: all of them, or a sample of a big show."""

    idx: np.ndarray  # (k,) drone indices, increasing
    total: int

    @property
    def all(self) -> bool:
        return self.idx.size == self.total

    def note(self, what: str = "paths") -> str:
        """'' when everything is drawn, else e.g. ' (300 of 10000 paths drawn)'."""
        return "" if self.all else f" ({self.idx.size} of {self.total} {what} drawn)"


def drawn(n: int, limit: int, seed: int = 0) -> Drawn:
    """All ``n`` drones, or ``limit`` of them drawn uniformly without replacement.

    A uniform sample (a fixed ``seed``, so the same drones every time) rather than every k-th
    index: drone indices often follow a grid, and a stride over them draws stripes that are not
    in the show.
    """
    limit = max(1, int(limit))
    if n <= limit:
        return Drawn(np.arange(n), n)
    idx = np.random.default_rng(seed).choice(n, size=limit, replace=False)
    return Drawn(np.sort(idx), n)


# --- obstacle geometry ----------------------------------------------------------------------


class ShapeTag(int):
    """The ``is_cone`` flag :func:`obstacles_of` yields (1 for a cone, else 0), carrying the shape
    (``.shape``, ``.kind``) so that meshes and grids can draw any shape of
    :mod:`skyform.geometry.obstacles` (a prism: its polygon)."""

    shape: Obstacle
    kind: str

    def __new__(cls, shape):
        tag = super().__new__(cls, 1 if shape.kind == "cone" else 0)
        tag.shape = shape
        tag.kind = shape.kind
        return tag


def _prism_grid(shape):
    v = np.array(shape.vertices + shape.vertices[:1])
    c = v[:-1].mean(axis=0)
    h = float(shape.height)
    walls = (np.stack([v[:, 0], v[:, 0]]), np.stack([v[:, 1], v[:, 1]]),
             np.stack([np.zeros(len(v)), np.full(len(v), h)]))  # fmt: skip
    s = np.array([0.0, 1.0])[:, None]
    lid = (c[0] + s * (v[:, 0] - c[0]), c[1] + s * (v[:, 1] - c[1]), np.full((2, len(v)), h))
    return [walls, lid]


def obstacle_grid(x, y, r, h, cone: bool | ShapeTag, sides: int = 48):
    """Surfaces of a solid obstacle as (X, Y, Z) grids for a surface plot.

    A cylinder gives its side (r at every height up to h) and its lid (a disc at z = h); a cone
    gives its side, narrowing from r at z = 0 to the apex at z = h; a prism (``cone`` a
    :class:`ShapeTag` of one) its walls and lid. Returns a list of grids.
    """
    if isinstance(cone, ShapeTag) and cone.kind == "prism":
        return _prism_grid(cone.shape)
    th = np.linspace(0.0, 2.0 * np.pi, sides + 1)
    s = np.linspace(0.0, 1.0, 2 if not cone else 12)
    T, S = np.meshgrid(th, s)
    rad = r * (1.0 - S) if cone else np.full_like(S, r)
    side = (x + rad * np.cos(T), y + rad * np.sin(T), h * S)
    if cone:
        return [side]
    R = np.linspace(0.0, r, 2)
    T2, R2 = np.meshgrid(th, R)
    lid = (x + R2 * np.cos(T2), y + R2 * np.sin(T2), np.full_like(T2, h))
    return [side, lid]


def obstacle_mesh(x, y, r, h, cone: bool | ShapeTag, sides: int = 48):
    """A closed triangle mesh of a solid obstacle: vertices (v, 3) and faces (f, 3) int.

    Cylinder: a ring at z = 0 and at z = h, their centres, side quads and both caps.
    Cone: a ring at z = 0, its centre and the apex. Other shapes: their own ``mesh()``.
    """
    if isinstance(cone, ShapeTag) and cone.kind not in ("cylinder", "cone"):
        return cone.shape.mesh()
    from skyform.geometry.obstacles import round_mesh

    return round_mesh(x, y, r, h, bool(cone), sides)


def obstacles_of(result):
    """Iterate (index, x, y, r, h, is_cone) over the result's obstacles; x, y, r: the bounding
    circle; is_cone: a :class:`ShapeTag` (truthy for a cone) that carries the shape."""
    o = result.setup.obstacles
    for j in range(o.m):
        tag = ShapeTag(o.shapes[j]) if o.shapes else bool(o.cone[j])
        yield j, float(o.x[j]), float(o.y[j]), float(o.r[j]), float(o.h[j]), tag


def distance_to_goal(result, idx: np.ndarray) -> np.ndarray:
    """(iterations + 1, len(idx)) distance of drones ``idx`` to their current goal [m].

    The same as ``result.distance_to_goal()[:, idx]`` without building the whole (T+1, n, 3)
    goal trajectory of a big show.
    """
    if idx.size == result.trajectory.shape[1]:
        return result.distance_to_goal()
    s = result.setup
    traj = result.trajectory[:, idx]
    goal = np.broadcast_to(s.goals[idx], traj.shape).copy()
    lead = s.leader_of[idx]
    f = np.nonzero(lead >= 0)[0]
    if f.size:
        goal[:, f] = result.trajectory[:, lead[f]] + s.offsets[idx[f]]
    return np.linalg.norm(traj - goal, axis=-1)
