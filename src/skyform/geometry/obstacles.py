"""The obstacle-shape interface: every solid the planner knows; the one place its geometry lives.

Shapes (all vertical solids standing on the ground, Z = 0):

* :class:`Cylinder` (centre, radius, height), :class:`Cone` (base radius, apex at the height),
* :class:`Prism`, a vertical prism over a convex polygon (a building, a stage tower).

Per shape, compiled (numba) scalar kernels, dispatched on the shape's kind by the ``*_one``
functions below and used by everything in the package that needs obstacle geometry:

``rho_grad_one``         the paper's distance rho and d rho / dX (E1/E2): the *horizontal* distance
                         to the lateral surface at the drone's height, ``inf`` above the top::

                             cylinder:  rho = sqrt((X - x)^2 + (Y - y)^2) - r
                             cone:      rho = sqrt((X - x)^2 + (Y - y)^2) - (h - Z) / h * r
                             prism:     rho = signed horizontal distance to the polygon's boundary

                         (negative inside: minus the distance to the nearest wall; see
                         docs/method.md "Prism").
``clearance_normal_one`` the true signed 3D distance to the solid (negative inside) and the
                         outward unit normal at the closest point (the gradient of that distance).
``inside_one``           inside or on the surface (true 3D geometry).
``tangent_one``          the horizontal direction of the Type 1 escape (E9): a tangent from the
                         drone to the obstacle's cross-section at its height, on the chosen side.

plus, per shape object, :meth:`bounding_circle` (x, y, r: the footprint lies inside it) and
:meth:`mesh` (a closed triangle mesh for pictures and the viewer).

Obstacles are packed into arrays for the compiled code (:class:`ObstacleArrays`): ``kind`` (int),
``x, y, r`` the bounding circle, ``h`` the height, and for prisms the polygon's vertices and
outward edge normals in one flat table. ``x, y, r`` of a cylinder or cone are its own axis and base
radius; for every shape the solid lies inside the vertical cylinder (x, y, r, h), which is what
cheap lower bounds elsewhere (metrics, safety, timing) rely on.

Adding a shape: a dataclass here with ``kind``, ``bounding_circle`` and ``mesh``, a branch in
:meth:`ObstacleArrays.of`, and one kernel per ``*_one`` function (see docs/architecture.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import ClassVar, Literal

import numpy as np

from skyform.core.jit import njit
from skyform.core.types import Positions
from skyform.geometry.motion import FAR, Motion


class Kind(IntEnum):
    """Shape kinds, as stored in :attr:`ObstacleArrays.kind`."""

    cylinder = 0
    cone = 1
    prism = 2


CYLINDER, CONE, PRISM = int(Kind.cylinder), int(Kind.cone), int(Kind.prism)


def _check_finite_positive(kind: str, **values: float) -> None:
    for name, v in values.items():
        if not np.isfinite(v):
            raise ValueError(f"{kind}.{name} must be finite, got {v!r}")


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
    kind: ClassVar[Literal["cylinder"]] = "cylinder"

    def __post_init__(self) -> None:
        _check_round(self)

    def bounding_circle(self) -> tuple[float, float, float]:
        return float(self.x), float(self.y), float(self.radius)

    def mesh(self, sides: int = 48) -> tuple[np.ndarray, np.ndarray]:
        """Closed triangle mesh: vertices (v, 3), faces (f, 3) int."""
        return round_mesh(self.x, self.y, self.radius, self.height, False, sides)


@dataclass(frozen=True, slots=True)
class Cone:
    """A vertical solid cone standing on the ground, base radius ``radius``, apex at ``height``."""

    x: float
    y: float
    radius: float
    height: float
    kind: ClassVar[Literal["cone"]] = "cone"

    def __post_init__(self) -> None:
        _check_round(self)

    def bounding_circle(self) -> tuple[float, float, float]:
        return float(self.x), float(self.y), float(self.radius)

    def mesh(self, sides: int = 48) -> tuple[np.ndarray, np.ndarray]:
        return round_mesh(self.x, self.y, self.radius, self.height, True, sides)


def polygon_problem(vertices) -> str | None:
    """Why ``vertices`` (k, 2) is not a valid prism footprint, or None: at least 3 finite
    vertices, counter-clockwise, convex (every turn strictly to the left), no repeated vertex."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2:
        return "must be a list of [x, y] points"
    k = v.shape[0]
    if k < 3:
        return f"a polygon needs at least 3 vertices, got {k}"
    if not np.all(np.isfinite(v)):
        return "vertices must be finite numbers"
    e = np.roll(v, -1, axis=0) - v
    length = np.hypot(e[:, 0], e[:, 1])
    scale = float(np.abs(v - v.mean(axis=0)).max())
    if length.min() <= 1e-9 * max(scale, 1e-300):
        i = int(np.argmin(length))
        return f"vertices {i} and {(i + 1) % k} are the same point"
    area2 = float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
    if area2 <= 0:
        return "vertices must be in counter-clockwise order (seen from above); these are clockwise"
    cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    turn = cross / (length * np.roll(length, -1))
    bad = np.nonzero(turn <= 1e-9)[0]
    if bad.size:
        i = (int(bad[0]) + 1) % k
        why = "straight" if abs(turn[bad[0]]) <= 1e-9 else "a right turn (a dent)"
        return f"polygon is not convex: the boundary at vertex {i} is {why}"
    # a convex polygon's boundary winds once: total turning 2 pi (a star polygon turns more)
    ang = np.arctan2(cross, (e * np.roll(e, -1, axis=0)).sum(axis=1))
    if abs(float(ang.sum()) - 2 * np.pi) > 1e-6:
        return "polygon is not simple (its boundary crosses itself)"
    return None


@dataclass(frozen=True, slots=True)
class Prism:
    """A vertical prism over a convex polygon, standing on the ground, top at ``height``.

    ``vertices`` (k, 2) [m], k >= 3, counter-clockwise seen from above, convex.
    """

    vertices: tuple[tuple[float, float], ...]
    height: float
    kind: ClassVar[Literal["prism"]] = "prism"
    _circle: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), compare=False, repr=False)

    def __post_init__(self) -> None:
        v = tuple((float(a), float(b)) for a, b in self.vertices)
        object.__setattr__(self, "vertices", v)
        why = polygon_problem(v)
        if why:
            raise ValueError(f"prism.vertices: {why}")
        _check_finite_positive("prism", height=self.height)
        if self.height <= 0:
            raise ValueError(f"prism height must be > 0, got {self.height!r}")
        a = np.array(v)
        lo, hi = a.min(axis=0), a.max(axis=0)
        c = (lo + hi) / 2
        r = float(np.hypot(*(a - c).T).max())
        object.__setattr__(self, "_circle", (float(c[0]), float(c[1]), r * (1 + 1e-12)))

    @property
    def x(self) -> float:
        return self._circle[0]

    @property
    def y(self) -> float:
        return self._circle[1]

    @property
    def radius(self) -> float:
        """Radius of the bounding circle [m]."""
        return self._circle[2]

    def bounding_circle(self) -> tuple[float, float, float]:
        return self._circle

    def mesh(self, sides: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Closed triangle mesh: the polygon at z = 0 and z = h, the walls and both caps."""
        a = np.array(self.vertices)
        k = a.shape[0]
        h = float(self.height)
        verts = np.vstack([np.column_stack([a, np.zeros(k)]), np.column_stack([a, np.full(k, h)])])
        i = np.arange(k)
        i1 = (i + 1) % k
        walls = np.vstack([np.stack([i, i1, i1 + k], axis=1), np.stack([i, i1 + k, i + k], axis=1)])
        fan = np.arange(1, k - 1)
        bottom = np.stack([np.zeros(k - 2, int), fan + 1, fan], axis=1)
        top = np.stack([np.full(k - 2, k), fan + k, fan + 1 + k], axis=1)
        return verts, np.vstack([walls, bottom, top]).astype(np.intp)


Obstacle = Cylinder | Cone | Prism


def _check_round(o: Cylinder | Cone) -> None:
    _check_finite_positive(o.kind, x=o.x, y=o.y, radius=o.radius, height=o.height)
    if o.radius <= 0 or o.height <= 0:
        raise ValueError(f"{o.kind} radius and height must be > 0, got {o.radius!r}, {o.height!r}")


def round_mesh(x, y, r, h, cone: bool, sides: int = 48):
    """Cylinder: a ring at z = 0 and at z = h, their centres, side quads and both caps.
    Cone: a ring at z = 0, its centre and the apex."""
    th = np.linspace(0.0, 2.0 * np.pi, sides, endpoint=False)
    ring = np.stack([x + r * np.cos(th), y + r * np.sin(th), np.zeros(sides)], axis=1)
    k = np.arange(sides)
    k1 = (k + 1) % sides
    if cone:
        verts = np.vstack([ring, [[x, y, h]], [[x, y, 0.0]]])
        apex, base = sides, sides + 1
        faces = np.vstack(
            [
                np.stack([k, k1, np.full(sides, apex)], axis=1),
                np.stack([k1, k, np.full(sides, base)], axis=1),
            ]
        )
        return verts, faces
    top = ring + np.array([0.0, 0.0, h])
    verts = np.vstack([ring, top, [[x, y, 0.0]], [[x, y, h]]])
    c0, c1 = 2 * sides, 2 * sides + 1
    faces = np.vstack(
        [
            np.stack([k, k1, k1 + sides], axis=1),
            np.stack([k, k1 + sides, k + sides], axis=1),
            np.stack([k1, k, np.full(sides, c0)], axis=1),
            np.stack([k + sides, k1 + sides, np.full(sides, c1)], axis=1),
        ]
    )
    return verts, faces


@dataclass(frozen=True)
class ObstacleArrays:
    """Struct-of-arrays form of a list of obstacles, for numpy and the compiled kernels.

    ``x, y, r, h, cone`` (m,) as before (``x, y, r``: the bounding circle); ``kind`` (m,) int8
    (:class:`Kind`); ``v0, nv`` (m,) the first row and the count of each prism's vertices in
    ``poly`` (V, 4) = [vx, vy, nx, ny], vertex k and the outward unit normal of the edge from
    vertex k to k + 1. ``shapes`` keeps the shape objects (for meshes). ``motions`` is empty
    (every solid stands still) or one :class:`~skyform.geometry.motion.Motion` or None per
    obstacle: the packed geometry is where a moving solid stands at offset (0, 0).
    """

    x: np.ndarray  # [m]
    y: np.ndarray  # [m]
    r: np.ndarray  # base / bounding radius [m]
    h: np.ndarray  # height [m]
    cone: np.ndarray  # bool: True for a cone
    kind: np.ndarray | None = None  # int8, Kind
    v0: np.ndarray | None = None  # int64
    nv: np.ndarray | None = None  # int64
    poly: np.ndarray | None = None  # (V, 4) float64
    shapes: tuple = ()
    motions: tuple[Motion | None, ...] = ()

    def __post_init__(self) -> None:
        m = self.x.shape[0]
        if self.kind is None:
            object.__setattr__(self, "kind", np.where(self.cone, CONE, CYLINDER).astype(np.int8))
        if self.v0 is None:
            object.__setattr__(self, "v0", np.zeros(m, np.int64))
            object.__setattr__(self, "nv", np.zeros(m, np.int64))
        if self.poly is None:
            object.__setattr__(self, "poly", np.zeros((0, 4)))
        if self.motions and len(self.motions) != m:
            raise ValueError(f"{len(self.motions)} motions for {m} obstacles")
        if not any(mo is not None for mo in self.motions):
            object.__setattr__(self, "motions", ())

    @property
    def moving(self) -> np.ndarray:
        """(m,) bool: the obstacle moves or has an active window."""
        if not self.motions:
            return np.zeros(self.m, dtype=bool)
        return np.array([mo is not None for mo in self.motions], dtype=bool)

    def offsets_at(self, t: float) -> np.ndarray:
        """(m, 2) each solid's horizontal offset at time ``t`` [s] from its packed position
        [m]; an absent solid (outside its window) is put ``FAR`` away."""
        off = np.zeros((self.m, 2))
        for j, mo in enumerate(self.motions):
            if mo is not None:
                off[j] = mo.offset([t])[0] if mo.active([t])[0] else (FAR, FAR)
        return off

    def shift_into(self, off: np.ndarray, flt: np.ndarray, poly: np.ndarray) -> None:
        """Write the packed floats and polygon table (:attr:`table`) of the solids translated by
        ``off`` (m, 2) into ``flt`` (m, 4) and ``poly`` (V, 4), in place (same shapes)."""
        _, base_f, base_p = self.table
        _, _, nv, _ = self._packed()
        flt[:, 0:2] = base_f[:, 0:2] + off
        if base_p.shape[0]:
            poly[:, 0:2] = base_p[:, 0:2] + np.repeat(off, nv, axis=0)

    def at(self, t: float) -> ObstacleArrays:
        """The solids as they stand at time ``t`` [s]: a snapshot that stands still (the
        absent ones put ``FAR`` away)."""
        if not self.motions:
            return self
        off = self.offsets_at(t)
        kind, v0, nv, poly = self._packed()
        new_poly = poly.astype(np.float64, copy=True)
        if new_poly.shape[0]:
            new_poly[:, 0:2] += np.repeat(off, nv, axis=0)
        return ObstacleArrays(
            self.x + off[:, 0], self.y + off[:, 1], self.r.copy(), self.h.copy(), self.cone.copy(),
            kind.copy(), v0.copy(), nv.copy(), new_poly, self.shapes,
        )  # fmt: skip

    @property
    def m(self) -> int:
        return int(self.x.shape[0])

    def _packed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(kind, v0, nv, poly): each an array once :meth:`__post_init__` has run."""
        kind, v0, nv, poly = self.kind, self.v0, self.nv, self.poly
        assert kind is not None and v0 is not None and nv is not None and poly is not None
        return kind, v0, nv, poly

    @property
    def has_prism(self) -> bool:
        return bool(np.any(self.kind == PRISM))

    @property
    def table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ints (m, 3) = kind, v0, nv; floats (m, 4) = x, y, r, h; poly (V, 4)): the packed form
        every compiled kernel takes."""
        t = getattr(self, "_table", None)
        if t is None:
            kind, v0, nv, poly = self._packed()
            ints = np.ascontiguousarray(np.stack([kind, v0, nv], axis=1), np.int64)
            ints = ints.reshape(self.m, 3)
            flt = np.ascontiguousarray(np.stack([self.x, self.y, self.r, self.h], axis=1))
            flt = flt.reshape(self.m, 4).astype(np.float64)
            t = (ints, flt, np.ascontiguousarray(poly, dtype=np.float64).reshape(-1, 4))
            object.__setattr__(self, "_table", t)
        return t

    def subset(self, j) -> ObstacleArrays:
        """The obstacles ``j`` (an index array or slice) alone."""
        idx = np.arange(self.m)[j]
        kind, v0_all, nv_all, poly_all = self._packed()
        parts = [poly_all[v0_all[i] : v0_all[i] + nv_all[i]] for i in idx]
        nv = nv_all[idx]
        v0 = np.concatenate([[0], np.cumsum(nv)[:-1]]).astype(np.int64) if idx.size else nv
        poly = np.vstack(parts) if parts else np.zeros((0, 4))
        shapes = tuple(self.shapes[i] for i in idx) if self.shapes else ()
        motions = tuple(self.motions[i] for i in idx) if self.motions else ()
        return ObstacleArrays(
            self.x[idx], self.y[idx], self.r[idx], self.h[idx], self.cone[idx],
            kind[idx], v0, nv.copy(), poly, shapes, motions,
        )  # fmt: skip

    def mesh(self, j: int, sides: int = 48) -> tuple[np.ndarray, np.ndarray]:
        """Closed triangle mesh of obstacle ``j``: vertices (v, 3), faces (f, 3)."""
        kind, v0, nv, poly = self._packed()
        k = int(kind[j])
        if k == PRISM:
            v = poly[v0[j] : v0[j] + nv[j], :2]
            return Prism(tuple(map(tuple, v)), float(self.h[j])).mesh()
        return round_mesh(
            float(self.x[j]), float(self.y[j]), float(self.r[j]), float(self.h[j]), k == CONE, sides
        )

    @classmethod
    def of(
        cls,
        obstacles: ObstacleArrays | list[Obstacle] | tuple[Obstacle, ...],
        motions: tuple[Motion | None, ...] = (),
    ) -> ObstacleArrays:
        """The packed form of ``obstacles`` (returned as it is if already packed), with one
        motion or None per obstacle (default: all stand still)."""
        if isinstance(obstacles, ObstacleArrays):
            return obstacles
        obs = list(obstacles)
        circles = [o.bounding_circle() for o in obs]
        kind = np.array([int(Kind[o.kind]) for o in obs], dtype=np.int8)
        nv = np.array([len(o.vertices) if o.kind == "prism" else 0 for o in obs], np.int64)
        v0 = np.concatenate([[0], np.cumsum(nv)[:-1]]).astype(np.int64) if obs else nv
        rows = []
        for o in obs:
            if o.kind == "prism":
                a = np.array(o.vertices)
                e = np.roll(a, -1, axis=0) - a
                ln = np.hypot(e[:, 0], e[:, 1])
                rows.append(np.column_stack([a, e[:, 1] / ln, -e[:, 0] / ln]))
        return cls(
            x=np.array([c[0] for c in circles], dtype=np.float64),
            y=np.array([c[1] for c in circles], dtype=np.float64),
            r=np.array([c[2] for c in circles], dtype=np.float64),
            h=np.array([o.height for o in obs], dtype=np.float64),
            cone=kind == CONE,
            kind=kind,
            v0=v0,
            nv=nv,
            poly=np.vstack(rows) if rows else np.zeros((0, 4)),
            shapes=tuple(obs),
            motions=tuple(motions),
        )


# --- compiled kernels: one drone, one obstacle --------------------------------------------------
# Every kernel takes the packed table (oi, of, poly) of ObstacleArrays.table and an obstacle j.


@njit
def _polygon_sd(poly, v0, nv, X, Y):
    """Signed horizontal distance from (X, Y) to a convex polygon's boundary and its gradient
    (a unit horizontal vector): outside the distance to the nearest boundary point, inside minus
    the distance to the nearest edge (whose outward normal is then the gradient)."""
    best_s = -math.inf
    best_e = 0
    for e in range(nv):
        q = poly[v0 + e]
        s = (X - q[0]) * q[2] + (Y - q[1]) * q[3]
        if s > best_s:
            best_s = s
            best_e = e
    if best_s <= 0.0:
        q = poly[v0 + best_e]
        return best_s, q[2], q[3]
    dmin = math.inf
    gx = 0.0
    gy = 0.0
    for e in range(nv):
        a = poly[v0 + e]
        b = poly[v0 + (e + 1) % nv]
        ux = b[0] - a[0]
        uy = b[1] - a[1]
        wx = X - a[0]
        wy = Y - a[1]
        t = (wx * ux + wy * uy) / (ux * ux + uy * uy)
        t = min(max(t, 0.0), 1.0)
        cx = wx - t * ux
        cy = wy - t * uy
        d = math.sqrt(cx * cx + cy * cy)
        if d < dmin:
            dmin = d
            if d > 0.0:
                gx = cx / d
                gy = cy / d
            else:
                gx = a[2]
                gy = a[3]
    return dmin, gx, gy


@njit
def rho_grad_one(oi, of, poly, j, X, Y, Z):
    """(E1/E2) The paper's distance rho of point (X, Y, Z) to obstacle j and d rho / d(X, Y, Z).

    ``inf`` and a zero gradient above the top (Z > h). A cylinder's or a cone's gradient is the
    unit horizontal direction away from the axis (zero on the axis itself), plus for a cone the
    vertical r / h (rising narrows it); a prism's is the gradient of the signed horizontal
    distance to its polygon (vertical walls: no vertical part)."""
    kind = oi[j, 0]
    x = of[j, 0]
    y = of[j, 1]
    r = of[j, 2]
    h = of[j, 3]
    if Z > h:
        return math.inf, 0.0, 0.0, 0.0
    if kind == PRISM:
        s, gx, gy = _polygon_sd(poly, oi[j, 1], oi[j, 2], X, Y)
        return s, gx, gy, 0.0
    dx = X - x
    dy = Y - y
    d = math.sqrt(dx * dx + dy * dy)
    ux = dx / d if d > 0.0 else 0.0
    uy = dy / d if d > 0.0 else 0.0
    if kind == CONE:
        return d - (h - Z) / h * r, ux, uy, r / h
    return d - r, ux, uy, 0.0


@njit
def _box_sd(qx, qz):
    """Signed distance to a quadrant-shaped region {qx <= 0, qz <= 0} and its gradient (gx, gz):
    the 2D box SDF used for a cylinder (qx = d - r) and a prism (qx = polygon distance), both with
    qz = |Z - h/2| - h/2."""
    if qx > 0.0 or qz > 0.0:
        a = max(qx, 0.0)
        b = max(qz, 0.0)
        n = math.sqrt(a * a + b * b)
        return n, a / n, b / n
    if qx >= qz:
        return qx, 1.0, 0.0
    return qz, 0.0, 1.0


@njit
def _seg_closest(pd, pz, ad, az, bd, bz):
    ux = bd - ad
    uz = bz - az
    t = ((pd - ad) * ux + (pz - az) * uz) / (ux * ux + uz * uz)
    t = min(max(t, 0.0), 1.0)
    cd = ad + t * ux
    cz = az + t * uz
    return math.sqrt((pd - cd) ** 2 + (pz - cz) ** 2), cd, cz


@njit
def clearance_normal_one(oi, of, poly, j, X, Y, Z):
    """True signed 3D distance from (X, Y, Z) to the solid obstacle j (positive outside, negative
    inside) and the outward unit normal (nx, ny, nz) at the closest point, i.e. the gradient of
    that distance."""
    kind = oi[j, 0]
    x = of[j, 0]
    y = of[j, 1]
    r = of[j, 2]
    h = of[j, 3]
    qz = abs(Z - 0.5 * h) - 0.5 * h
    sz = 1.0 if Z >= 0.5 * h else -1.0
    if kind == PRISM:
        s, hx, hy = _polygon_sd(poly, oi[j, 1], oi[j, 2], X, Y)
        c, gh, gz = _box_sd(s, qz)
        return c, gh * hx, gh * hy, gz * sz
    dx = X - x
    dy = Y - y
    d = math.sqrt(dx * dx + dy * dy)
    ux = dx / d if d > 0.0 else 1.0
    uy = dy / d if d > 0.0 else 0.0
    if kind == CYLINDER:
        c, gh, gz = _box_sd(d - r, qz)
        return c, gh * ux, gh * uy, gz * sz
    # cone: the triangle (0, 0), (r, 0), (0, h) of the (d, z) half-plane
    db, bd, bz = _seg_closest(d, Z, 0.0, 0.0, r, 0.0)
    ds, sd, szz = _seg_closest(d, Z, r, 0.0, 0.0, h)
    if db <= ds:
        dist, cd, cz = db, bd, bz
        nd0, nz0 = 0.0, -1.0  # the base's outward normal
    else:
        dist, cd, cz = ds, sd, szz
        ln = math.sqrt(h * h + r * r)
        nd0, nz0 = h / ln, r / ln
    inside = Z >= 0.0 and Z <= h and d <= r * (h - Z) / h
    if dist > 0.0:
        nd = (d - cd) / dist
        nz = (Z - cz) / dist
        if inside:
            nd = -nd
            nz = -nz
            dist = -dist
    else:
        nd, nz = nd0, nz0
    return dist, nd * ux, nd * uy, nz


@njit
def inside_one(oi, of, poly, j, X, Y, Z):
    """True where (X, Y, Z) is inside obstacle j or on its surface (true 3D geometry)."""
    kind = oi[j, 0]
    h = of[j, 3]
    if Z > h or Z < 0.0:
        return False
    dx = X - of[j, 0]
    dy = Y - of[j, 1]
    d2 = dx * dx + dy * dy
    r = of[j, 2]
    if d2 > r * r:
        return False  # outside the bounding circle
    if kind == PRISM:
        s, _, _ = _polygon_sd(poly, oi[j, 1], oi[j, 2], X, Y)
        return s <= 0.0
    if kind == CONE:
        ra = r * (h - Z) / h
        return d2 <= ra * ra
    return True


@njit
def tangent_one(oi, of, poly, j, X, Y, Z, side):
    """(E9) The horizontal unit direction (ex, ey) of the Type 1 escape around obstacle j from
    (X, Y, Z), turned to the left (``side`` = +1, counter-clockwise seen from above) or the right
    (-1) of the line of sight to the obstacle's centre, and whether it exists (False inside the
    cross-section, above the top, or on the centre).

    Cylinder / cone: theta = arcsin(r_Z / distance-to-axis) from the line of sight, r_Z the
    radius at the drone's height (the paper's tangent to the circle). Prism: the direction to the
    extreme vertex on that side, i.e. along the supporting line of the polygon through it."""
    kind = oi[j, 0]
    h = of[j, 3]
    cx = of[j, 0] - X
    cy = of[j, 1] - Y
    dist = math.sqrt(cx * cx + cy * cy)
    if Z > h or dist <= 0.0:
        return 0.0, 0.0, False
    ux = cx / dist
    uy = cy / dist
    if kind == PRISM:
        v0 = oi[j, 1]
        nv = oi[j, 2]
        s, _, _ = _polygon_sd(poly, v0, nv, X, Y)
        if s <= 0.0:
            return 0.0, 0.0, False
        best = -math.inf
        ex = 0.0
        ey = 0.0
        for k in range(nv):
            vx = poly[v0 + k, 0] - X
            vy = poly[v0 + k, 1] - Y
            ang = side * math.atan2(ux * vy - uy * vx, ux * vx + uy * vy)
            if ang > best:
                best = ang
                ln = math.sqrt(vx * vx + vy * vy)
                ex = vx / ln
                ey = vy / ln
        return ex, ey, True
    r = of[j, 2]
    if kind == CONE:
        r = r * (h - Z) / h
    if r <= 0.0:
        return 0.0, 0.0, False
    theta = side * math.asin(min(r / dist, 1.0))
    c = math.cos(theta)
    s = math.sin(theta)
    return c * ux - s * uy, s * ux + c * uy, True


# --- vectorised forms (loops over points x obstacles) --------------------------------------------


@njit
def _paper_distance(p, oi, of, poly):
    n = p.shape[0]
    m = oi.shape[0]
    rho = np.empty((n, m))
    grad = np.empty((n, m, 3))
    for i in range(n):
        for j in range(m):
            r, gx, gy, gz = rho_grad_one(oi, of, poly, j, p[i, 0], p[i, 1], p[i, 2])
            rho[i, j] = r
            grad[i, j, 0] = gx
            grad[i, j, 1] = gy
            grad[i, j, 2] = gz
    return rho, grad


@njit
def _clearance_normal(p, oi, of, poly, want_normal):
    n = p.shape[0]
    m = oi.shape[0]
    c = np.empty((n, m))
    nrm = np.empty((n if want_normal else 0, m, 3))
    for i in range(n):
        for j in range(m):
            d, nx, ny, nz = clearance_normal_one(oi, of, poly, j, p[i, 0], p[i, 1], p[i, 2])
            c[i, j] = d
            if want_normal:
                nrm[i, j, 0] = nx
                nrm[i, j, 1] = ny
                nrm[i, j, 2] = nz
    return c, nrm


@njit
def _clearance_to(p, oi, of, poly, jj):
    out = np.empty(p.shape[0])
    for k in range(p.shape[0]):
        out[k] = clearance_normal_one(oi, of, poly, jj[k], p[k, 0], p[k, 1], p[k, 2])[0]
    return out


@njit
def _inside_any(p, oi, of, poly):
    out = np.zeros(p.shape[0], dtype=np.bool_)
    for k in range(p.shape[0]):
        for j in range(oi.shape[0]):
            if inside_one(oi, of, poly, j, p[k, 0], p[k, 1], p[k, 2]):
                out[k] = True
                break
    return out


def _points(positions) -> np.ndarray:
    return np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)


def paper_distance(positions: Positions, obstacles) -> tuple[np.ndarray, np.ndarray]:
    """The paper's obstacle distance rho_obs^{i,j} (E1) and its gradient d rho / d X_i (E2).

    Parameters
    ----------
    positions : (n, 3) float array [m]
    obstacles : list of shapes or ObstacleArrays

    Returns
    -------
    rho : (n, m) [m], ``inf`` above the top, negative inside.
    grad : (n, m, 3), zero above the top (rho is constant there) and on a round shape's axis.
    """
    obs = ObstacleArrays.of(obstacles)
    return _paper_distance(_points(positions), *obs.table)


def clearance(positions: Positions, obstacles) -> np.ndarray:
    """True signed 3D distance from each point to each solid obstacle [m], shape (n, m).

    Positive outside, zero on the surface, negative inside. Unlike :func:`paper_distance` this sees
    the top of a cylinder or prism and the apex of a cone: a drone 1 m above a lid is 1 m away."""
    obs = ObstacleArrays.of(obstacles)
    return _clearance_normal(_points(positions), *obs.table, False)[0]


def clearance_bound(positions: Positions, obstacles) -> np.ndarray:
    """A cheap lower bound of :func:`clearance` wherever it is > 0, shape (n, m) [m].

    The distance from each point to the vertical cylinder (x, y, r) from the ground to the
    height ``h`` of each obstacle: every solid lies inside that cylinder (module docstring), so
    a point at a positive distance from it is outside the solid and at least that far from it.
    Zero inside the cylinder (the true clearance may be negative there)."""
    obs = ObstacleArrays.of(obstacles)
    p = _points(positions)
    dxy = np.maximum(np.hypot(p[:, 0:1] - obs.x, p[:, 1:2] - obs.y) - obs.r, 0.0)
    dz = np.maximum(np.maximum(p[:, 2:3] - obs.h, -p[:, 2:3]), 0.0)
    return np.hypot(dxy, dz)


def clearance_normal(positions: Positions, obstacles) -> tuple[np.ndarray, np.ndarray]:
    """:func:`clearance` (n, m) and the outward unit normal at the closest point (n, m, 3)."""
    obs = ObstacleArrays.of(obstacles)
    return _clearance_normal(_points(positions), *obs.table, True)


def clearance_to(positions: Positions, obstacles, j: np.ndarray) -> np.ndarray:
    """:func:`clearance` of each point ``positions[k]`` to the one obstacle ``j[k]`` only, (k,)."""
    obs = ObstacleArrays.of(obstacles)
    jj = np.ascontiguousarray(j, dtype=np.int64).reshape(-1)
    return _clearance_to(_points(positions), *obs.table, jj)


def inside(positions: Positions, obstacles) -> np.ndarray:
    """(n,) bool: the point is inside, or on the surface of, some solid obstacle."""
    obs = ObstacleArrays.of(obstacles)
    return _inside_any(_points(positions), *obs.table)


def radius_at_height(z: np.ndarray, obs: ObstacleArrays) -> np.ndarray:
    """Radius of each round obstacle's cross-section at height ``z`` [m], shape (n, m) (a prism:
    its bounding radius). A cylinder has its radius at every height up to its top; a cone narrows
    linearly, r (h - Z) / h. Above the top the section is empty (radius 0)."""
    z = np.asarray(z, dtype=np.float64)[:, None]
    r = np.where(obs.cone, obs.r * (obs.h - z) / obs.h, obs.r)
    return np.where(z > obs.h, 0.0, r)


def clearance_lower_bound(at, j, dev, obstacles, limit: float, depth: int = 3, parts: int = 8,
                          min_length: float = 0.0, tight: float | None = None):  # fmt: skip
    """Lower bounds of the clearance of a point moving on a curve, over the curve's whole
    parameter range u in [0, 1], one per item (a curve and an obstacle ``j[k]``).

    ``at(items, u)`` gives the positions (c, q, 3) of the items (c,) at the parameters u (c, q);
    ``dev(items, du)`` (c,) bounds how far the curve strays from its chord on any sub-range of
    length du (0 for a straight line). Clearance is 1-Lipschitz, so on a sub-range whose chord
    has length L between clearances c_a and c_b it is at least ``(c_a + c_b - L) / 2 - dev``;
    sub-ranges whose bound is below ``limit`` while both ends are not are cut in ``parts``, up to
    ``depth`` times (and not below a chord of ``min_length``); with ``tight`` (a length), also
    those whose ends are below ``limit`` while the bound is more than ``tight`` below them (a
    violation's worst value made tight). Returns (lower bound (c,), the u
    of the smallest bound (c,)); the bound of a sub-range is never above its end values."""
    obs = ObstacleArrays.of(obstacles)
    c = int(np.asarray(j).size)
    jj = np.asarray(j, dtype=np.int64).reshape(-1)
    item = np.arange(c)
    u0 = np.zeros(c)
    du = np.ones(c)
    lb_out = np.full(c, np.inf)
    u_out = np.zeros(c)
    for d in range(depth + 1):
        q = 1 if d == 0 else parts
        uu = u0[:, None] + du[:, None] * (np.arange(q + 1) / q)
        pos = at(item, uu)
        cl = clearance_to(pos.reshape(-1, 3), obs, np.repeat(jj[item], q + 1)).reshape(-1, q + 1)
        seg = pos[:, 1:] - pos[:, :-1]
        length = np.sqrt(np.einsum("...i,...i->...", seg, seg))
        dsub = du / q
        e = dev(item, dsub)[:, None]
        ends = np.minimum(cl[:, :-1], cl[:, 1:])
        lb = np.minimum(0.5 * (cl[:, :-1] + cl[:, 1:] - length) - e, ends)
        open_ = (ends >= limit) if tight is None else (ends >= limit) | (ends - lb > tight)
        undecided = (lb < limit) & open_ & (length + 2 * e > min_length)
        final = ~undecided | (d == depth)
        owner = np.repeat(item[:, None], q, axis=1)
        np.minimum.at(lb_out, owner[final], lb[final])
        cand = np.where(final, lb, np.inf)
        k = np.argmin(cand, axis=1)
        rows = np.arange(cand.shape[0])
        best = cand[rows, k]
        # rows of one item: the smallest bound written last (numpy keeps the last write)
        order = np.argsort(-best, kind="stable")
        order = order[best[order] <= lb_out[item[order]]]
        u_out[item[order]] = uu[order, k[order]] + 0.5 * dsub[order]
        if d == depth or not undecided.any():
            break
        rr, cc = np.nonzero(undecided)
        item = item[rr]
        u0 = uu[rr, cc]
        du = dsub[rr]
    return lb_out, u_out
