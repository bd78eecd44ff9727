"""Show files: pydantic models, loading and validation (the scenario loader's strictness).

A show file is a YAML/TOML/JSON mapping recognised by its ``scenes`` key. Every key is documented
in the README ("Show files"). Bad input raises :class:`~skyform.scenario.errors.ScenarioError`
whose line
is ``FILE: FIELD: reason``, the field naming the scene (``scenes[2].formation.radius``) and the
reason ending with the scene's name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError
from pydantic_core import InitErrorDetails

from skyform.core.downwash import squash
from skyform.core.params import FiniteFloat, Method, Params, not_bool
from skyform.geometry.obstacles import clearance
from skyform.scenario.errors import ScenarioError
from skyform.scenario.load import (
    builtin_names,
    format_validation_error,
    parse_text,
    read_scenario_text,
    require_mapping,
)
from skyform.scenario.model import (
    MAX_DRONES,
    MAX_OBSTACLES,
    Color,
    Coord,
    Limits,
    Name,
    ObstacleArrays,
    ObstacleSpec,
    StopSpec,
    Vec3,
    closest_pair,
    refuse_moving_onto,
)
from skyform.show import shapes

MAX_SCENES = 200
MAX_HOLD_S = 3600.0
Int = Annotated[int, BeforeValidator(not_bool)]
Count = Annotated[Int, Field(ge=1, le=MAX_DRONES)]
Plane = Literal["xz", "yz", "xy"]
VPlane = Literal["xz", "yz"]
Vec2 = tuple[Coord, Coord]
Length = Annotated[FiniteFloat, Field(gt=0, le=1e4)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class HomesGrid(_Model):
    spacing: Length = Field(3.0, description="distance between neighbouring homes [m]")
    origin: Vec2 = Field((0.0, 0.0), description="centre of the grid on the ground [m]")
    columns: Count | None = Field(None, description="default: a square grid")


class HomesSpec(_Model):
    grid: HomesGrid | None = None
    points: list[Vec2] | None = Field(None, max_length=MAX_DRONES)


class GridShape(_Model):
    shape: Literal["grid"]
    center: Vec3
    spacing: Length = 3.0
    rows: Count | None = None
    columns: Count | None = None
    count: Count | None = None
    plane: Plane = "xz"


class RingShape(_Model):
    shape: Literal["ring"]
    center: Vec3
    radius: Length
    count: Count | None = None
    plane: Plane = "xz"


class SphereShape(_Model):
    shape: Literal["sphere"]
    center: Vec3
    radius: Length
    count: Count | None = None


class PointsShape(_Model):
    shape: Literal["points"]
    points: list[Vec3] = Field(min_length=1, max_length=MAX_DRONES)
    colors: list[Color] | None = Field(None, max_length=MAX_DRONES)


class CsvShape(_Model):
    shape: Literal["csv"]
    file: str = Field(min_length=1, max_length=1000)
    offset: Vec3 = (0.0, 0.0, 0.0)
    scale: Length = 1.0


class ImageShape(_Model):
    shape: Literal["image"]
    file: str = Field(min_length=1, max_length=1000)
    center: Vec3
    width: Length
    count: Count | None = None
    plane: VPlane = "xz"
    threshold: FiniteFloat = Field(0.2, ge=0, le=1)


class TextShape(_Model):
    shape: Literal["text"]
    text: str = Field(min_length=1, max_length=200)
    center: Vec3
    height: Length
    count: Count | None = None
    plane: VPlane = "xz"


Formation = Annotated[
    GridShape | RingShape | SphereShape | PointsShape | CsvShape | ImageShape | TextShape,
    Field(discriminator="shape"),
]
SHAPES = {
    "grid": GridShape,
    "ring": RingShape,
    "sphere": SphereShape,
    "points": PointsShape,
    "csv": CsvShape,
    "image": ImageShape,
    "text": TextShape,
}


class SceneSpec(_Model):
    name: Name
    formation: Formation | None = None
    fly_to: Vec3 | None = None
    hold_s: FiniteFloat = Field(0.0, ge=0, le=MAX_HOLD_S)
    color: Color | None = None


class ShowSpec(_Model):
    name: Name = "show"
    description: str = Field("", max_length=2000)
    fleet: Count
    homes: HomesSpec = Field(default_factory=lambda: HomesSpec(grid=HomesGrid()))
    standby_altitude: FiniteFloat = Field(5.0, ge=1, le=100)
    scenes: list[SceneSpec] = Field(min_length=1, max_length=MAX_SCENES)
    # the landing (docs/method.md, "Landing on any home"): every drone back to its own home
    # (default), or ``any``: the drones assigned to the homes like to a formation's points
    landing: Literal["home", "any"] = "home"
    # transitions and spares (docs/method.md, "Transitions at scale"): ``straight`` (default)
    # synchronised straight legs where safe else the planner, ``timed`` the timed straight-line
    # planner (opt-in: far slower to plan on a 1,000-drone show with spares), ``planned`` the
    # planner; spares ``stay`` near where they are (default), wait at ``standby``, or ``home``
    transition: Literal["timed", "straight", "planned"] = "straight"
    spares: Literal["stay", "standby", "home"] = "stay"
    obstacles: list[ObstacleSpec] = Field(default_factory=list, max_length=MAX_OBSTACLES)
    limits: Limits = Field(default_factory=Limits)
    params: Params = Field(default_factory=Params)
    method: Method = Method.improved
    stop: StopSpec = Field(default_factory=StopSpec)

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json", exclude_none=True)


# --- the built show -------------------------------------------------------------------------


@dataclass(frozen=True)
class Scene:
    """A scene as arrays: ``points`` (k, 3) [m] and ``colors`` (k, 3) uint8 for a formation,
    None for a ``fly_to`` (then ``target`` (3,) [m])."""

    index: int
    name: str
    hold_s: float
    color: str | None
    points: np.ndarray | None = None
    colors: np.ndarray | None = None
    target: np.ndarray | None = None


@dataclass(frozen=True)
class Show:
    """A validated show: the spec, the homes (n, 3) on the ground, the standby points (n, 3)
    above them, and every scene's points.

    ``obstacles`` are the solids that stand still and are always there: the ones the straight
    legs, the layers, the spares and the planner avoid. ``solids`` are all of them, with the
    motions of those that move or have an active window (in the file's order): the show is
    timed against those at the same instant (:func:`skyform.show.timed.time_show`, docs/
    method.md "Moving solids in shows")."""

    spec: ShowSpec
    source: str
    homes: np.ndarray
    standby: np.ndarray
    scenes: tuple[Scene, ...]
    obstacles: ObstacleArrays
    solids: ObstacleArrays | None = None

    @property
    def n(self) -> int:
        return int(self.homes.shape[0])


def is_show_data(data: Any) -> bool:
    return isinstance(data, dict) and "scenes" in data


def _where(i: int, name: str | None) -> str:
    return f" (scene {name!r})" if name else f" (scene {i + 1})"


def _strip_tags(err: ValidationError) -> ValidationError:
    """The error with the discriminator's tag removed from locations
    (``scenes.0.formation.ring.radius`` -> ``scenes.0.formation.radius``)."""
    out: list[InitErrorDetails] = []
    for e in err.errors(include_url=False):
        loc = list(e["loc"])
        for k in range(len(loc) - 1):
            if loc[k] == "formation" and loc[k + 1] in SHAPES:
                del loc[k + 1]
                break
        d = InitErrorDetails(type=e["type"], loc=tuple(loc), input=e.get("input"))
        if e.get("ctx"):
            d["ctx"] = e["ctx"]
        out.append(d)
    try:
        return ValidationError.from_exception_data(err.title, out)
    except (TypeError, KeyError, ValueError):  # a custom error type pydantic cannot rebuild
        return err


def _scene_name(data: dict, loc: tuple) -> tuple[int, str | None] | None:
    if len(loc) >= 2 and loc[0] == "scenes" and isinstance(loc[1], int):
        scenes = data.get("scenes")
        name = None
        if isinstance(scenes, list) and loc[1] < len(scenes) and isinstance(scenes[loc[1]], dict):
            n = scenes[loc[1]].get("name")
            name = n if isinstance(n, str) and len(n) <= 64 else None
        return loc[1], name
    return None


def _validation_line(data: dict, err: ValidationError) -> tuple[str, str]:
    first = err.errors(include_url=False)[0]
    raw_loc = tuple(first.get("loc", ()))
    stripped = _strip_tags(err)
    field, reason = format_validation_error(stripped)
    loc = tuple(stripped.errors(include_url=False)[0].get("loc", ()))
    if first["type"] == "extra_forbidden":
        model = _show_model_at(raw_loc[:-1])
        if model is not None:
            allowed = ", ".join(model.model_fields)
            reason = f"unknown key {raw_loc[-1]!r} (allowed: {allowed})"
    if first["type"] in ("union_tag_invalid", "union_tag_not_found"):
        shape = (first.get("ctx") or {}).get("tag")
        if first["type"] == "union_tag_invalid":
            reason = f"unknown shape {shape!r} (allowed: {', '.join(SHAPES)})"
            field = field + ".shape"
        else:
            reason = f"a formation needs a shape (allowed: {', '.join(SHAPES)})"
            field = field + ".shape"
    sc = _scene_name(data, loc)
    if sc is not None:
        reason += _where(*sc)
    return field, reason


def _show_model_at(loc: tuple) -> type[BaseModel] | None:
    model: Any = ShowSpec
    for part in loc:
        if isinstance(part, int):
            continue
        if model is SceneSpec and part == "formation":
            model = "formation"
            continue
        if model == "formation":
            model = SHAPES.get(part)
            if model is None:
                return None
            continue
        field = getattr(model, "model_fields", {}).get(part)
        if field is None:
            return None
        ann = field.annotation
        found = None
        for cand in (ann, *getattr(ann, "__args__", ())):
            for inner in (cand, *getattr(cand, "__args__", ())):
                if isinstance(inner, type) and issubclass(inner, BaseModel):
                    found = inner
                    break
            if found:
                break
        if found is None:
            return None
        model = found
    return model if isinstance(model, type) else None


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:g}" for x in v) + ")"


def _homes(spec: ShowSpec) -> tuple[np.ndarray, str]:
    n = spec.fleet
    h = spec.homes
    if (h.grid is None) == (h.points is None):
        raise ScenarioError("give exactly one of grid or points", "homes")
    if h.points is not None:
        if len(h.points) != n:
            raise ScenarioError(
                f"{len(h.points)} homes for a fleet of {n} drones (one home per drone)",
                "homes.points",
            )
        xy = np.asarray(h.points, dtype=np.float64).reshape(-1, 2)
        return np.column_stack([xy, np.zeros(n)]), "homes.points"
    g = h.grid
    assert g is not None  # exactly one of grid and points, and points returned above
    cols = g.columns or math.ceil(math.sqrt(n))
    pts = shapes.grid_points((g.origin[0], g.origin[1], 0.0), n, g.spacing, cols, "xy")
    return pts, "homes.grid"


def _formation_points(f, n: int, base: Path, key: str) -> tuple[np.ndarray, np.ndarray | None]:
    count = getattr(f, "count", None) or n
    if isinstance(f, GridShape):
        if f.rows is not None and f.columns is not None:
            if f.count is not None and f.count != f.rows * f.columns:
                raise shapes.ShapeError(
                    "count", f"count {f.count} is not rows x columns = {f.rows * f.columns}"
                )
            count = f.rows * f.columns
            cols = f.columns
        elif f.columns is not None:
            cols = f.columns
        elif f.rows is not None:
            cols = math.ceil(count / f.rows)
        else:
            cols = math.ceil(math.sqrt(count))
        if count > n:
            raise shapes.ShapeError("rows", f"{count} points for a fleet of {n} drones")
        return shapes.grid_points(f.center, count, f.spacing, cols, f.plane), None
    if count > n:
        raise shapes.ShapeError("count", f"{count} points for a fleet of {n} drones")
    if isinstance(f, RingShape):
        return shapes.ring_points(f.center, f.radius, count, f.plane), None
    if isinstance(f, SphereShape):
        return shapes.sphere_points(f.center, f.radius, count), None
    if isinstance(f, PointsShape):
        pts = np.asarray(f.points, dtype=np.float64).reshape(-1, 3)
        if pts.shape[0] > n:
            raise shapes.ShapeError("points", f"{pts.shape[0]} points for a fleet of {n} drones")
        colors = None
        if f.colors is not None:
            if len(f.colors) != pts.shape[0]:
                raise shapes.ShapeError(
                    "colors", f"{len(f.colors)} colours for {pts.shape[0]} points"
                )
            colors = np.array([_rgb(c) for c in f.colors], dtype=np.uint8)
        return pts, colors
    if isinstance(f, CsvShape):
        pts, colors = shapes.csv_points(_file(base, f.file), f.offset, f.scale, MAX_DRONES)
        if pts.shape[0] > n:
            raise shapes.ShapeError("file", f"{pts.shape[0]} points for a fleet of {n} drones")
        return pts, colors
    if isinstance(f, ImageShape):
        return shapes.image_points(
            _file(base, f.file), f.center, f.width, count, f.plane, f.threshold
        )
    if isinstance(f, TextShape):
        return shapes.text_points(f.text, f.center, f.height, count, f.plane), None
    raise AssertionError(type(f))  # pragma: no cover


def _file(base: Path, name: str) -> Path:
    p = Path(name)
    path = p if p.is_absolute() else base / p
    if not path.is_file():
        raise shapes.ShapeError("file", f"{name}: no such file (relative to the show file)")
    return path


def _rgb(color: str) -> tuple[int, int, int]:
    c = color.lstrip("#")
    return int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16)


def is_moving(o: ObstacleSpec) -> bool:
    """The obstacle moves or is there only for a while."""
    return o.motion is not None or o.active is not None


def _check_points(
    pts: np.ndarray, spec: ShowSpec, obstacles: ObstacleArrays, field: str, what: str, tail: str,
    index: list[int],
) -> None:  # fmt: skip
    """``obstacles`` are the file's obstacles ``index``."""
    lim = spec.limits
    if not np.isfinite(pts).all() or (np.abs(pts) > 1e5).any():
        raise ScenarioError(f"{what} lie beyond +-100 km" + tail, field)
    low = np.nonzero(pts[:, 2] < 0)[0]
    if low.size:
        i = int(low[0])
        raise ScenarioError(f"{what} {i} {_fmt(pts[i])} is below the ground (z >= 0)" + tail, field)
    # the downwash ellipsoid with limits.min_vertical_distance: a sphere of the squashed points
    vs = lim.vertical_scale
    d, i, j = closest_pair(squash(pts, vs))
    if d < lim.min_distance:
        ell = "" if vs == 1.0 else " (with limits.min_vertical_distance, measured as an ellipsoid)"
        raise ScenarioError(
            f"{what} {i} {_fmt(pts[i])} and {j} {_fmt(pts[j])} are {d:.4g} m apart, closer "
            f"than limits.min_distance = {lim.min_distance:g} m{ell}" + tail,
            field,
        )
    if obstacles.m:
        for a in range(0, pts.shape[0], max(1, 2_000_000 // obstacles.m)):
            c = clearance(pts[a : a + 2_000_000 // obstacles.m], obstacles)
            bad = np.argwhere(~(c >= lim.min_clearance))
            if bad.size:
                i, k = a + int(bad[0, 0]), int(bad[0, 1])
                how = "inside" if c[bad[0, 0], k] <= 0 else "too close to"
                raise ScenarioError(
                    f"{what} {i} {_fmt(pts[i])} lies {how} obstacles[{index[k]}] "
                    f"({spec.obstacles[index[k]].type}; clearance {c[bad[0, 0], k]:.3g} m, limits."
                    f"min_clearance = {lim.min_clearance:g} m)" + tail,
                    field,
                )


def build_show(spec: ShowSpec, source: str = "<show>", base: Path | None = None) -> Show:
    """Check what needs more than one key and compute every scene's points.

    Raises ScenarioError (one line: the field names the scene and the key)."""
    base = base if base is not None else Path(".")
    n = spec.fleet
    standing = [j for j, o in enumerate(spec.obstacles) if not is_moving(o)]
    obstacles = ObstacleArrays.of([spec.obstacles[j].to_obstacle() for j in standing])
    solids = ObstacleArrays.of([o.to_obstacle() for o in spec.obstacles],
                               tuple(o.to_motion() for o in spec.obstacles))  # fmt: skip
    homes, hfield = _homes(spec)
    _check_points(homes, spec, obstacles, hfield, "home", "", standing)
    if solids.moving.any():  # on the ground before the takeoff and after the landing
        fields = [f"{hfield}[{i}]" if hfield == "homes.points" else f"home {i}" for i in range(n)]
        refuse_moving_onto(solids, [o.type for o in spec.obstacles],
                           (("home", homes, fields),), spec.limits.min_clearance)  # fmt: skip
    standby = homes.copy()
    standby[:, 2] = spec.standby_altitude
    _check_points(standby, spec, obstacles, "standby_altitude", "standby point", "", standing)
    seen: dict[str, int] = {}
    scenes = []
    have_shape = False
    for i, sc in enumerate(spec.scenes):
        tail = _where(i, sc.name)
        at = f"scenes[{i}]"
        first = seen.setdefault(sc.name.lower(), i)
        if first != i:
            raise ScenarioError(
                f"name {sc.name!r} is already used by scenes[{first}]" + tail, f"{at}.name"
            )
        if (sc.formation is None) == (sc.fly_to is None):
            raise ScenarioError(
                "a scene needs exactly one of formation or fly_to" + tail, f"{at}.formation"
            )
        if sc.fly_to is not None:
            if not have_shape:
                raise ScenarioError(
                    "fly_to moves the current formation, and there is none yet: put a "
                    "formation scene before it" + tail,
                    f"{at}.fly_to",
                )
            if sc.fly_to[2] < 0:
                raise ScenarioError("fly_to is below the ground (z >= 0)" + tail, f"{at}.fly_to")
            scenes.append(Scene(i, sc.name, sc.hold_s, sc.color, target=np.array(sc.fly_to)))
            continue
        try:
            pts, colors = _formation_points(sc.formation, n, base, f"{at}.formation")
        except shapes.ShapeError as e:
            raise ScenarioError(e.reason + tail, f"{at}.formation.{e.key}") from None
        _check_points(pts, spec, obstacles, f"{at}.formation", "point", tail, standing)
        if pts.shape[0] < n and spec.spares == "standby":
            # spare drones wait at their standby points: formations keep clear of them
            from scipy.spatial import KDTree

            d, j = KDTree(standby).query(pts, k=1)
            k = int(np.argmin(d))
            if d[k] < spec.limits.min_distance:
                raise ScenarioError(
                    f"point {k} {_fmt(pts[k])} is {d[k]:.3g} m from the standby point of drone "
                    f"{int(j[k])}, where the {n - pts.shape[0]} spare drones wait (closer than "
                    f"limits.min_distance = {spec.limits.min_distance:g} m)" + tail,
                    f"{at}.formation",
                )
        if colors is None and sc.color is not None:
            colors = np.tile(np.array(_rgb(sc.color), dtype=np.uint8), (pts.shape[0], 1))
        scenes.append(Scene(i, sc.name, sc.hold_s, sc.color, points=pts, colors=colors))
        have_shape = True
    return Show(spec, source, homes, standby, tuple(scenes), obstacles, solids)


def show_from_data(data: Any, source: str = "<show>", base: Path | None = None) -> Show:
    """Validate parsed data into a :class:`Show`, raising ScenarioError with one line."""
    require_mapping(data, source)
    try:
        spec = ShowSpec.model_validate(data)
    except ValidationError as e:
        field, reason = _validation_line(data, e)
        raise ScenarioError(reason, field, source) from None
    try:
        return build_show(spec, source, base)
    except ScenarioError as e:
        raise e.at(source) from None


def read_show_or_scenario(name_or_path: str | Path) -> tuple[Any, str, Path]:
    """(parsed data, display name, base folder for relative files)."""
    text, suffix, source = read_scenario_text(name_or_path)
    data = parse_text(text, suffix, source)
    p = Path(str(name_or_path))
    base = p.parent if p.is_file() else Path(".")
    return data, source, base


def load_show(name_or_path: str | Path) -> Show:
    """Load a show file (.yaml, .yml, .toml, .json) or a built-in show by name."""
    data, source, base = read_show_or_scenario(name_or_path)
    if not is_show_data(data):
        raise ScenarioError("not a show file (no 'scenes' key)", source=source)
    return show_from_data(data, source, base)


__all__ = ["Show", "ShowSpec", "build_show", "builtin_names", "is_show_data", "load_show"]
