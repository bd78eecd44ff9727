"""Scenario files: pydantic models, loading (YAML/TOML/JSON), and validation with one-line errors.

A scenario is either a formation (``leader`` + ``followers``) or a set of independent ``drones``
(each planned as a leader of its own). Lengths in metres, angles in degrees.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from skyform.core.downwash import squash, vertical_scale
from skyform.core.formation import slot_offsets
from skyform.core.params import FiniteFloat, Method, Params, not_bool
from skyform.geometry.motion import Motion
from skyform.geometry.obstacles import (
    Cone,
    Cylinder,
    Obstacle,
    ObstacleArrays,
    Prism,
    clearance,
    clearance_lower_bound,
    polygon_problem,
)
from skyform.scenario.errors import ScenarioError

# --- documented limits that protect memory (docs/method.md, "Limits") ---
MAX_DRONES = 20_000
MAX_OBSTACLES = 1_000
MAX_PRISM_VERTICES = 256
MAX_ITERATIONS = 1_000_000
MAX_TRAJECTORY_BYTES = 4 * 2**30  # (iterations + 1) x drones x 3 x 8 bytes
MAX_FILE_BYTES = 20 * 2**20
MAX_COORD = 1e5  # [m] |x|, |y|, z of any start, goal or obstacle
SAME_POINT = 1e-3  # [m] two starts closer than this are "the same point"
# [m] smallest obstacle radius and height: a cone's slope r / h overflows to inf for a subnormal h,
# and its force becomes NaN (found by tests/test_properties.py); nothing real is smaller than 1 mm.
MIN_OBSTACLE_SIZE = 1e-3
MAX_MOTION_POINTS = 10_000  # knots of one obstacle's motion path
MAX_TIME = 1e6  # [s] any time in a motion or an active window
# [m] how finely a start or home is checked against a moving solid's whole motion (the chord
# bound decides almost everywhere; where it cannot, the path is cut down to this length)
MOTION_CHECK_RESOLUTION = 1e-3

Coord = Annotated[FiniteFloat, Field(ge=-MAX_COORD, le=MAX_COORD)]
Vec3 = tuple[Coord, Coord, Coord]
COLOR_PATTERN = r"^#[0-9a-fA-F]{6}$"
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"
Color = Annotated[str, Field(pattern=COLOR_PATTERN, description="#rrggbb")]
# A name may become part of a file name (exports): no '/', no leading '.', at most 64 characters.
Name = Annotated[str, Field(pattern=NAME_PATTERN)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class LeaderSpec(_Model):
    start: Vec3 = Field(description="start position [m]")
    goal: Vec3 = Field(description="goal position [m]")
    name: Name | None = None
    color: Color | None = None


class FollowerSpec(_Model):
    l: FiniteFloat = Field(gt=0, le=1e4, description="desired distance to the formation leader [m]")
    alpha_deg: FiniteFloat = Field(0.0, ge=-360, le=360, description="horizontal angle [deg]")
    beta_deg: FiniteFloat = Field(0.0, ge=-90, le=90, description="vertical angle [deg]")
    start: Vec3 | None = Field(
        None, description="start [m]; default: its slot at the formation leader's start"
    )
    name: Name | None = None
    color: Color | None = None


class DroneSpec(_Model):
    start: Vec3
    goal: Vec3
    name: Name | None = None
    color: Color | None = None


Time = Annotated[FiniteFloat, Field(ge=0, le=MAX_TIME)]


class MotionSpec(_Model):
    """``{path: [[t, x, y], ...]}``: where the solid stands at the times t [s] of the exported
    show's clock (t = 0 where the flight starts on the ground); piecewise linear, held at the
    ends. ``x, y`` is a cylinder's or cone's axis; a prism's vertices move with it, as written at
    the path's first point."""

    path: list[tuple[Time, Coord, Coord]] = Field(
        min_length=1, max_length=MAX_MOTION_POINTS, description="[[t, x, y], ...] [s, m, m]"
    )

    @field_validator("path")
    @classmethod
    def _increasing(cls, v):
        for k in range(1, len(v)):
            if not v[k][0] > v[k - 1][0]:
                raise PydanticCustomError(
                    "motion_times",
                    f"times must increase: point {k} has t = {v[k][0]:g} s after "
                    f"t = {v[k - 1][0]:g} s at point {k - 1}",
                )
        return v


class ObstacleSpec(_Model):
    """One obstacle: ``{type: cylinder | cone, x, y, radius, height}`` or
    ``{type: prism, vertices: [[x, y], ...], height}`` (convex, counter-clockwise, >= 3).

    Any obstacle may move (``motion: {path: [[t, x, y], ...]}``; a round solid then needs no
    ``x, y``) and be there only for a while (``active: [t0, t1]``, seconds)."""

    type: Literal["cylinder", "cone", "prism"]
    x: Coord | None = None
    y: Coord | None = None
    radius: FiniteFloat | None = Field(
        None, ge=MIN_OBSTACLE_SIZE, le=1e4, description="base radius [m]"
    )
    vertices: list[tuple[Coord, Coord]] | None = Field(
        None, max_length=MAX_PRISM_VERTICES, description="prism footprint [[x, y], ...] [m]"
    )
    height: FiniteFloat = Field(
        ge=MIN_OBSTACLE_SIZE, le=1e4, description="height of the top above the ground [m]"
    )
    name: Name | None = None
    motion: MotionSpec | None = None
    active: tuple[Time, Time] | None = Field(
        None, description="[t0, t1]: the solid is there only from t0 to t1 [s]"
    )

    @field_validator("active")
    @classmethod
    def _window(cls, v):
        if v is not None and not v[1] > v[0]:
            raise PydanticCustomError(
                "active_window",
                f"the window ends (t1 = {v[1]:g} s) {'before' if v[1] < v[0] else 'as'} it "
                f"starts (t0 = {v[0]:g} s); give [t0, t1] with t1 > t0",
            )
        return v

    @field_validator("vertices")
    @classmethod
    def _convex(cls, v):
        if v is not None:
            why = polygon_problem(v)
            if why:
                raise PydanticCustomError("obstacle_shape", why)
        return v

    @model_validator(mode="after")
    def _shape_keys(self) -> ObstacleSpec:
        if self.type == "prism":
            for key in ("x", "y", "radius"):
                if getattr(self, key) is not None:
                    raise PydanticCustomError(
                        "obstacle_shape", f"a prism has no {key!r}; give its vertices [[x, y], ...]"
                    )
            if self.vertices is None:
                raise PydanticCustomError("obstacle_shape", "a prism needs vertices [[x, y], ...]")
        else:
            if self.vertices is not None:
                raise PydanticCustomError(
                    "obstacle_shape", f"a {self.type} has no vertices (only a prism has)"
                )
            for key in ("x", "y", "radius"):
                if key != "radius" and self.motion is not None:
                    continue  # a moving round solid's axis is on its path
                if getattr(self, key) is None:
                    raise PydanticCustomError("obstacle_shape", f"a {self.type} needs {key!r}")
            if self.motion is not None and (self.x is not None or self.y is not None):
                x0, y0 = self.motion.path[0][1:]
                if (self.x, self.y) != (x0, y0):
                    raise PydanticCustomError(
                        "obstacle_shape",
                        f"a moving {self.type}'s x, y ({self.x}, {self.y}) differ from its "
                        f"motion.path[0] ({x0:g}, {y0:g}); leave x, y out (the path says where "
                        "it is)",
                    )
        return self

    def to_motion(self) -> Motion | None:
        """The motion as offsets from :meth:`to_obstacle`'s position, or None (it stands still
        and is always there)."""
        if self.motion is None and self.active is None:
            return None
        window = self.active if self.active is not None else (-np.inf, np.inf)
        if self.motion is None:
            return Motion(np.zeros(0), np.zeros((0, 2)), window)
        pts = np.array(self.motion.path, dtype=np.float64)
        return Motion(pts[:, 0], pts[:, 1:] - pts[0, 1:], window)

    def to_obstacle(self) -> Obstacle:
        # _shape_keys made sure a prism has its vertices and a round solid its x, y and radius
        if self.type == "prism":
            assert self.vertices is not None
            return Prism(tuple(self.vertices), self.height)
        x, y = self.x, self.y
        if self.motion is not None:
            x, y = self.motion.path[0][1:]
        assert x is not None and y is not None and self.radius is not None
        cls = Cylinder if self.type == "cylinder" else Cone
        return cls(x, y, self.radius, self.height)


class StopSpec(_Model):
    goal_tolerance: FiniteFloat = Field(0.1, gt=0, le=100, description="arrival radius [m]")
    max_iterations: Annotated[int, BeforeValidator(not_bool)] = Field(5000, ge=1, le=MAX_ITERATIONS)


class Limits(_Model):
    """The one limits model: what planning keeps (``min_distance``, ``min_clearance``), what
    timing obeys (speeds, acceleration), and what ``check``, ``export`` and the viewer judge.

    One set of defaults and bounds for all of them; the CLI's limit options override single
    fields for checking (:meth:`with_overrides`). ``skyform.safety.check.Limits`` is this class.
    """

    max_speed_xy: FiniteFloat = Field(8.0, gt=0, le=100, description="horizontal speed [m/s]")
    max_speed_z: FiniteFloat = Field(3.0, gt=0, le=100, description="vertical speed [m/s]")
    max_acceleration: FiniteFloat = Field(
        4.0, gt=0, le=1000, description="norm of the 3D acceleration [m/s^2]"
    )
    min_distance: FiniteFloat = Field(
        2.0, gt=0, le=1000, description="smallest drone-drone distance [m]"
    )
    min_vertical_distance: FiniteFloat | None = Field(
        None,
        gt=0,
        le=1000,
        description="smallest drone-drone distance straight above or below (downwash) [m]; "
        "default min_distance (a sphere); larger makes the separation an ellipsoid",
    )
    min_clearance: FiniteFloat = Field(
        0.2,
        ge=0,
        le=1000,
        description="smallest true 3D distance from a drone's centre to an obstacle's solid [m]",
    )
    max_altitude: FiniteFloat = Field(150.0, gt=0, le=1e5, description="highest Z [m]")
    min_altitude: FiniteFloat = Field(0.0, ge=-1e5, le=1e5, description="the ground, Z [m]")

    @field_validator("min_vertical_distance")
    @classmethod
    def _not_below_horizontal(cls, v, info: ValidationInfo):
        md = info.data.get("min_distance")
        if v is not None and md is not None and v < md:
            raise PydanticCustomError(
                "vertical_distance",
                f"{v:g} m is below limits.min_distance = {md:g} m; the vertical distance must be "
                "at least min_distance (equal: a sphere, larger: an ellipsoid)",
            )
        return v

    @property
    def vertical_scale(self) -> float:
        """``s = min_distance / min_vertical_distance`` in (0, 1] (1: a sphere): the factor on
        z that makes the separation ellipsoid a sphere (:mod:`skyform.core.downwash`)."""
        return vertical_scale(self.min_distance, self.min_vertical_distance)

    @classmethod
    def from_scenario(cls, limits: Limits | None = None, **overrides) -> Limits:
        """``limits`` (default: the defaults) with the overrides that are not None."""
        base = limits if limits is not None else cls()
        return base.with_overrides(**overrides)

    def with_overrides(self, **overrides) -> Limits:
        """A copy with the given fields replaced (None values are ignored), validated."""
        upd = {k: v for k, v in overrides.items() if v is not None}
        if not upd:
            return self
        return type(self).model_validate({**self.model_dump(), **upd})

    def skyc_validation(self) -> dict:
        """The limits as Skybrush's ``settings.validation``."""
        return {
            "maxAltitude": self.max_altitude,
            "maxVelocityXY": self.max_speed_xy,
            "maxVelocityZ": self.max_speed_z,
            "maxAccelerationXY": self.max_acceleration,
            "maxAccelerationZ": self.max_acceleration,
            "minDistance": self.min_distance,
            "minClearance": self.min_clearance,
        }


class TakeoffSpec(_Model):
    """Where the drones stand on the ground before the show (their ``.skyc`` homes).

    Default: below each drone's start, or on a takeoff grid (``grid_spacing`` apart, default
    1.25 x ``limits.min_distance``) for those drones whose homes would stand closer than
    ``limits.min_distance``. ``homes`` gives every drone's home explicitly ([x, y] on the
    ground, one per drone in the order of the drones).
    """

    homes: list[tuple[Coord, Coord]] | None = Field(
        None, max_length=MAX_DRONES, description="[x, y] of every drone's home [m]"
    )
    grid_spacing: FiniteFloat | None = Field(
        None, gt=0, le=1000, description="spacing of the takeoff grid [m]"
    )


class Scenario(_Model):
    """A validated scenario. Build with :func:`load_scenario` or ``Scenario.model_validate``."""

    name: Name = "scenario"
    description: str = Field("", max_length=2000)
    method: Method = Method.improved
    params: Params = Field(default_factory=Params)
    leader: LeaderSpec | None = None
    followers: list[FollowerSpec] = Field(default_factory=list, max_length=MAX_DRONES - 1)
    drones: list[DroneSpec] | None = Field(None, max_length=MAX_DRONES)
    obstacles: list[ObstacleSpec] = Field(default_factory=list, max_length=MAX_OBSTACLES)
    stop: StopSpec = Field(default_factory=StopSpec)
    limits: Limits = Field(default_factory=Limits)
    takeoff: TakeoffSpec = Field(default_factory=TakeoffSpec)

    @model_validator(mode="after")
    def _semantics(self) -> Scenario:
        check_semantics(self)
        return self

    # --- derived arrays -------------------------------------------------------------------
    @property
    def is_formation(self) -> bool:
        return self.leader is not None

    @property
    def n_drones(self) -> int:
        return 1 + len(self.followers) if self.leader is not None else len(self.drones or [])

    def obstacle_list(self) -> list[Obstacle]:
        return [o.to_obstacle() for o in self.obstacles]

    def obstacle_arrays(self) -> ObstacleArrays:
        """The obstacles packed, with their motions."""
        return ObstacleArrays.of(self.obstacle_list(), tuple(o.to_motion() for o in self.obstacles))

    def setup(self) -> Setup:
        """The arrays the planner works on."""
        return _setup(self)

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json", exclude_none=True)


@dataclass(frozen=True)
class Setup:
    """A scenario as arrays: drone 0 is the formation leader of a formation; followers follow it."""

    starts: np.ndarray  # (n, 3) [m]
    goals: np.ndarray  # (n, 3) final goals [m]
    leader_of: np.ndarray  # (n,) int: index of the drone's leader, -1 for a leader
    offsets: np.ndarray  # (n, 3) slot offset from the formation leader (zeros for leaders) [m]
    names: tuple[str, ...]
    colors: tuple[str, ...]
    obstacles: ObstacleArrays


DEFAULT_COLOR = "#ffffff"


def _setup(s: Scenario) -> Setup:
    specs: Sequence[LeaderSpec | FollowerSpec | DroneSpec]
    if s.leader is not None:
        lead = np.array(s.leader.goal, dtype=np.float64)
        off = np.vstack([np.zeros((1, 3)), _offsets(s.followers)])
        start0 = np.array(s.leader.start, dtype=np.float64)
        starts = start0 + off
        for i, f in enumerate(s.followers, start=1):
            if f.start is not None:
                starts[i] = f.start
        goals = lead + off
        leader_of = np.array([-1] + [0] * len(s.followers), dtype=np.intp)
        specs = [s.leader, *s.followers]
        default_names = ["leader"] + [f"f{i:03d}" for i in range(1, len(specs))]
    else:
        ds = s.drones or []
        starts = np.array([d.start for d in ds], dtype=np.float64).reshape(-1, 3)
        goals = np.array([d.goal for d in ds], dtype=np.float64).reshape(-1, 3)
        off = np.zeros_like(starts)
        leader_of = np.full(len(ds), -1, dtype=np.intp)
        specs = ds
        default_names = [f"d{i:04d}" for i in range(1, len(ds) + 1)]
    names = tuple(sp.name or dn for sp, dn in zip(specs, default_names, strict=True))
    colors = tuple(sp.color or DEFAULT_COLOR for sp in specs)
    return Setup(starts, goals, leader_of, off, names, colors, s.obstacle_arrays())


def _offsets(followers: list[FollowerSpec]) -> np.ndarray:
    if not followers:
        return np.zeros((0, 3))
    return slot_offsets(
        [f.l for f in followers], [f.alpha_deg for f in followers], [f.beta_deg for f in followers]
    )


def closest_pair(points: np.ndarray) -> tuple[float, int, int]:
    from scipy.spatial import KDTree

    if points.shape[0] < 2:
        return np.inf, -1, -1
    d, idx = KDTree(points).query(points, k=2)
    i = int(np.argmin(d[:, 1]))
    j = int(idx[i, 1]) if int(idx[i, 1]) != i else int(idx[i, 0])  # duplicates: either order
    return float(d[i, 1]), min(i, j), max(i, j)


def _first_inside(
    points: np.ndarray, obstacles: ObstacleArrays, margin: float = 0.0
) -> tuple[int, int] | None:
    """(point, obstacle) of the first point not more than ``margin`` outside an obstacle (not
    strictly outside for margin 0), or None.

    Chunked so that 20,000 points x 1,000 obstacles never holds more than ~2e6 distances at once
    (an unchunked (n, m) clearance and its temporaries took 1.8 GB at the limits). A NaN
    clearance counts as inside: what cannot be shown to be outside is refused."""
    m = obstacles.m
    per = max(1, 2_000_000 // max(m, 1))
    for a in range(0, points.shape[0], per):
        c = clearance(points[a : a + per], obstacles)
        bad = np.argwhere(~(c > 0) | ~(c >= margin))
        if bad.size:
            return a + int(bad[0, 0]), int(bad[0, 1])
    return None


def check_semantics(s: Scenario) -> None:
    """Checks that need more than one field. Raises ScenarioError naming the field."""
    if s.leader is not None and s.drones is not None:
        raise ScenarioError(
            "give either a formation (leader, followers) or independent drones, not both",
            "drones",
        )
    if s.leader is None and s.drones is None:
        raise ScenarioError(
            "no drones: give a formation (leader, followers) or independent drones (drones)",
            "drones",
        )
    if s.drones is not None and s.followers:
        raise ScenarioError("followers need a leader; independent drones have none", "followers")
    n = s.n_drones
    if n == 0:
        raise ScenarioError("no drones: give at least one", "drones")
    if n > MAX_DRONES:
        raise ScenarioError(f"{n} drones is more than the limit of {MAX_DRONES}", "drones")
    iters = s.stop.max_iterations
    need = (iters + 1) * n * 3 * 8
    if need > MAX_TRAJECTORY_BYTES:
        raise ScenarioError(
            f"{iters} iterations x {n} drones needs {need / 2**30:.1f} GiB of trajectory "
            f"(limit {MAX_TRAJECTORY_BYTES / 2**30:.0f} GiB); lower max_iterations",
            "stop.max_iterations",
        )
    if s.takeoff.homes is not None and len(s.takeoff.homes) != n:
        raise ScenarioError(
            f"{len(s.takeoff.homes)} homes for {n} drones; give one [x, y] per drone",
            "takeoff.homes",
        )
    setup = _setup(s)
    if s.leader is not None:
        where = ["leader"] + [f"followers[{i}]" for i in range(len(s.followers))]
    else:
        where = [f"drones[{i}]" for i in range(n)]
    seen: dict[str, int] = {}
    for i, name in enumerate(setup.names):
        first = seen.setdefault(name.lower(), i)
        if first != i:
            raise ScenarioError(
                f"name {name!r} is already used by {where[first]} (names are compared ignoring "
                "case; each drone needs its own, show files are keyed by it)",
                f"{where[i]}.name",
            )
    p = s.params
    for what, pts in (("start", setup.starts), ("goal", setup.goals)):
        low = np.nonzero(pts[:, 2] < 0)[0]
        if low.size:
            i = int(low[0])
            at = "slot at its leader's goal" if what == "goal" and i and s.leader else what
            raise ScenarioError(
                f"{at} z = {pts[i, 2]:g} is below the ground (z >= 0)", _f(where[i], what, s)
            )
        fixed = np.nonzero(~setup.obstacles.moving)[0]
        if fixed.size:
            still = setup.obstacles.subset(fixed)
            hit = _first_inside(pts, still, s.limits.min_clearance)
            if hit is not None:
                i, j = hit
                c = float(clearance(pts[i : i + 1], still)[0, j])
                j = int(fixed[j])
                at = "slot at its leader's goal" if what == "goal" and i and s.leader else what
                o = f"obstacles[{j}] ({s.obstacles[j].type})"
                if not c > 0:
                    why = f"lies inside {o}"
                else:  # infeasible for the safety layer and the check
                    why = (
                        f"is {c:.3g} m from the solid of {o}, closer than "
                        f"limits.min_clearance = {s.limits.min_clearance:g} m"
                    )
                raise ScenarioError(f"{at} {_fmt(pts[i])} {why}", _f(where[i], what, s))
    _moving_onto(s, setup, where)
    # Goals before starts: a follower's start defaults to its slot, so two equal slots would
    # otherwise be reported as equal starts.
    # the drone-drone limit is the ellipsoid of min_vertical_distance: a sphere test of the
    # squashed points (skyform.core.downwash); the repulsion's rho_rep is a sphere's
    sv = s.limits.vertical_scale
    ell = "" if sv == 1.0 else " (with limits.min_vertical_distance, measured as an ellipsoid)"
    d, i, j = closest_pair(setup.goals)
    de, ie, je = closest_pair(squash(setup.goals, sv))
    md = s.limits.min_distance
    if de < md and md > p.rho_rep and not d < p.rho_rep:
        d, i, j = de, ie, je
    for too_close, limit in (
        (d < md and md > p.rho_rep, f"limits.min_distance = {md:g} m{ell}"),  # (else rho_rep's)
        (
            d < p.rho_rep,
            f"params.rho_rep = {p.rho_rep:g} m: the repulsion would never let them arrive",
        ),
    ):
        if too_close:
            kind = "formation slots" if s.leader is not None else "goals"
            how = "coincide" if d < SAME_POINT else f"are {d:.3g} m apart"
            raise ScenarioError(
                f"{kind} of {where[i]} and {where[j]} {how}, closer than {limit}",
                _f(where[j], "goal" if s.leader is None else "l", s),
            )
    d, i, j = closest_pair(setup.starts)
    if d < SAME_POINT:
        raise ScenarioError(
            f"starts at the same point as {where[i]} ({_fmt(setup.starts[i])}); drones need "
            f"distinct starts",
            _f(where[j], "start", s),
        )
    if sv != 1.0:
        d, i, j = closest_pair(squash(setup.starts, sv))
    if d < md:  # (infeasible for the layer and the check)
        raise ScenarioError(
            f"starts {d:.3g} m from {where[i]}'s start, closer than limits.min_distance = "
            f"{md:g} m{ell}",
            _f(where[j], "start", s),
        )


def _moving_onto(s: Scenario, setup: Setup, where: list[str]) -> None:
    """Refuse a solid that moves onto (or closer than limits.min_clearance to) a drone's start
    or its home (:func:`refuse_moving_onto`). Homes: ``takeoff.homes`` if given, else the point
    on the ground below each start."""
    if not setup.obstacles.moving.any():
        return
    if s.takeoff.homes is not None:
        homes = np.column_stack([np.array(s.takeoff.homes, np.float64), np.zeros(s.n_drones)])
        home_field = [f"takeoff.homes[{i}]" for i in range(s.n_drones)]
    else:
        homes = setup.starts * np.array([1.0, 1.0, 0.0])
        home_field = [_f(w, "start", s) for w in where]
    groups = (
        ("start", setup.starts, [_f(w, "start", s) for w in where]),
        ("home", homes, home_field),
    )
    refuse_moving_onto(setup.obstacles, [o.type for o in s.obstacles], groups,
                       s.limits.min_clearance)  # fmt: skip


def refuse_moving_onto(obs: ObstacleArrays, kinds: list[str], groups, lim: float) -> None:
    """Raise ScenarioError if a moving solid of ``obs`` comes closer than ``lim`` [m] to a point
    of ``groups`` ((what, points (n, 3), field of each point), ...) at any position on its path,
    whether or not its window is open then. A start is occupied from t = 0 until its drone leaves
    and a home from the landing on, times only the timed show knows, so they are checked against
    the solid's whole motion (the chord bound of :func:`clearance_lower_bound`, cut down to
    MOTION_CHECK_RESOLUTION). ``kinds`` names each obstacle's type."""
    moving = np.nonzero(obs.moving)[0]
    for j in moving.tolist():
        mo = obs.motions[j]
        assert mo is not None
        knots = mo.xy if mo.xy.shape[0] else np.zeros((1, 2))
        ka, kb = knots[:-1], knots[1:]
        if not ka.shape[0]:
            ka = kb = knots
        for what, pts, fields in groups:
            n, k = pts.shape[0], ka.shape[0]
            per = max(1, 200_000 // k)
            for a in range(0, n, per):
                p = pts[a : a + per]
                i = np.repeat(np.arange(p.shape[0]), k)
                oa = np.tile(ka, (p.shape[0], 1))
                ob = np.tile(kb, (p.shape[0], 1))

                def at(item, u, p=p, i=i, oa=oa, ob=ob):
                    off = oa[item, None] + u[..., None] * (ob[item, None] - oa[item, None])
                    rel = np.repeat(p[i[item], None, :], u.shape[1], axis=1)
                    rel[..., :2] -= off
                    return rel

                lb, _ = clearance_lower_bound(
                    at, np.full(i.size, j), lambda item, du: np.zeros(item.size), obs, lim,
                    depth=64, min_length=MOTION_CHECK_RESOLUTION,
                )  # fmt: skip
                bad = np.nonzero(~(lb >= lim - MOTION_CHECK_RESOLUTION))[0]
                if bad.size:
                    b = int(bad[0])
                    d, seg = a + int(i[b]), b % k
                    # the message: the closest of 1001 points on the failing leg, exactly
                    uu = np.linspace(0.0, 1.0, 1001)[None, :]
                    cl = clearance(at(np.array([b]), uu)[0], obs)[:, j]
                    w = int(np.argmin(cl))
                    tk = mo.times if mo.times.size else np.zeros(1)
                    t = tk[seg] + uu[0, w] * (tk[min(seg + 1, tk.size - 1)] - tk[seg])
                    c_w = float(cl[w])
                    kind = kinds[j]
                    how = (
                        "inside"
                        if not c_w > 0
                        else f"closer than {lim:g} m (limits.min_clearance) to"
                    )
                    raise ScenarioError(
                        f"this {kind} moves onto {fields[d]} = {_fmt(pts[d])}: at t = {t:.3g} s "
                        f"the {what} is {how} its solid (a start and a home are checked against "
                        "the solid's whole motion)",
                        f"obstacles[{j}].motion" if mo.times.size else f"obstacles[{j}].active",
                    )


def _f(where: str, what: str, s: Scenario) -> str:
    # A follower's goal is its slot (l, alpha, beta); a defaulted start is its slot too.
    if where.startswith("followers") and what == "goal":
        return f"{where}.l"
    if where.startswith("followers") and what == "start":
        idx = int(where[len("followers[") : -1])
        if s.followers[idx].start is None:
            return f"{where}.l"
    return f"{where}.{what}"


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:g}" for x in v) + ")"
