"""Parameter sweeps: a suite of shows planned at every point of a grid of parameters.

A sweep file (YAML, JSON or TOML; validated, unknown keys are errors)::

    name: repulsion                 # optional (default: the file's name)
    suite: seed-10x5                # a built-in suite, or a folder of scenario files
    runs: 3                         # shows of a built-in suite (a folder: all, or the first N)
    seed: 0                         # the built-in suite's seed
    methods: [traditional, improved]  # compare's configurations (skyform.analysis.compare.CONFIGS
    keys)
    axes:                           # params.KEY / limits.KEY: a list, or a range
      params.k_rep: [5, 10, 20]
      params.step: {start: 0.05, stop: 0.2, num: 4}       # 4 values, both ends included
      limits.max_speed_xy: {start: 4, stop: 10, step: 2}  # 4, 6, 8, 10
    check: true                     # time and check every show (skyform check)
    heatmap:                        # optional; default: the first two axes,
      axes: [params.k_rep, params.step]          # reachability and shows_passing_check
      metrics: [reachability, shows_passing_check]

A *point* is one method and one value on every axis (the grid is the product, in the file's
order); every point plans every show of the suite. ``run_sweep`` writes to its folder:

``sweep.json``      the sweep as understood (points, shows) - what ``--resume`` checks against
``runs.csv``        one row per (point, show), appended (and fsynced) as each plan finishes, so
                    an interrupt keeps every finished row; rewritten in (point, show) order at
                    the end
``runs.parquet``    the same rows, typed (pyarrow)
``summary.csv``     one row per point: :func:`skyform.analysis.compare.aggregate` of its shows
                    (reachability, local-minimum episodes per show, shows passing check,
                    show duration, min separation, planning time, ...)
``heatmap-METRIC.png``  each heat-map metric over the two heat-map axes, one panel per method
                    (over further axes, the shows of all their values are pooled)

``--resume`` plans only the (point, show) pairs ``runs.csv`` does not hold yet: no row is
missing or doubled. The plans run on :mod:`skyform.analysis.parallel` (a local Dask cluster or a
running
one); rows do not depend on where they ran, except the planning times.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from skyform.analysis.compare import CONFIG_BY_KEY, CONFIGS, aggregate, configured, plan_case
from skyform.core.params import FiniteFloat, Params
from skyform.io.atomic import (
    OutputError,
    atomic_file,
    atomic_path,
    check_result_target,
    signals_held,
)
from skyform.scenario.errors import ScenarioError
from skyform.scenario.load import (
    scenario_from_data,
)
from skyform.scenario.model import Limits, Scenario

MARKER = "sweep.json"
MAX_POINTS = 10_000
MAX_TASKS = 1_000_000
SCENARIO_SUFFIXES = (".yaml", ".yml", ".json", ".toml")
SECTIONS: dict[str, type[BaseModel]] = {"params": Params, "limits": Limits}
HEATMAP_METRICS = (
    "reachability",
    "local_minima_per_show",
    "shows_passing_check",
    "shows_all_arrived",
    "shows_with_collision",
    "mean_path_length_m",
    "min_separation_m",
    "min_separation_check_m",
    "median_duration_s",
    "median_duration_ratio",
    "median_path_time_ratio",
    "mean_planning_time_s",
    "step_time_ms",
    "mean_iterations",
)
"""What a heat map may show: per-point figures of :func:`summarise`."""
CHECK_METRICS = {
    "shows_passing_check",
    "min_separation_check_m",
    "median_duration_s",
    "median_duration_ratio",
    "median_path_time_ratio",
}
"""Measured only with ``check: true``."""
COUNTS = {"shows_passing_check", "shows_all_arrived", "shows_with_collision"}
"""Counts, drawn as fractions of the point's shows."""
STR_COLUMNS = {"method", "scenario", "failed_checks"}


class SweepError(ScenarioError):
    """A sweep file or folder that cannot be used: one line, ``FILE: FIELD: reason``."""


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Range(_Spec):
    """``start`` to ``stop`` (both included) in ``num`` values, or by ``step``."""

    start: FiniteFloat
    stop: FiniteFloat
    num: Annotated[int, Field(ge=1, le=MAX_POINTS)] | None = None
    step: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = None

    @model_validator(mode="after")
    def _one(self) -> Range:
        if (self.num is None) == (self.step is None):
            raise ValueError("give exactly one of num and step")
        if self.stop < self.start:
            raise ValueError(f"stop ({self.stop:g}) is below start ({self.start:g})")
        if self.step is not None and (self.stop - self.start) / self.step > MAX_POINTS:
            raise ValueError(f"more than {MAX_POINTS} values")
        return self

    def values(self) -> list[float]:
        if self.num is not None:
            if self.num == 1:
                return [self.start]
            return [float(v) for v in np.linspace(self.start, self.stop, self.num)]
        assert self.step is not None  # _one: exactly one of num and step
        k = math.floor((self.stop - self.start) / self.step + 1e-9)
        return [round(self.start + i * self.step, 12) for i in range(k + 1)]


class HeatmapSpec(_Spec):
    axes: list[str] = Field(min_length=1, max_length=2)
    metrics: list[str] = Field(default_factory=lambda: ["reachability", "shows_passing_check"])


class SweepSpec(_Spec):
    """A validated sweep file (see the module docstring)."""

    name: str = Field("sweep", pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
    suite: str = Field(min_length=1)
    runs: Annotated[int, Field(ge=1, le=100_000)] | None = None
    seed: Annotated[int, Field(ge=0)] = 0
    methods: list[str] = Field(default_factory=lambda: ["improved"], min_length=1)
    axes: dict[str, Any] = Field(default_factory=dict)  # values: a list, or a Range
    check: bool = True
    collision_distance: Annotated[float, Field(gt=0, allow_inf_nan=False)] = 1.0
    heatmap: HeatmapSpec | None = None

    @field_validator("axes", mode="before")
    @classmethod
    def _axes(cls, axes: Any) -> Any:
        if not isinstance(axes, dict):
            return axes  # pydantic says it must be a mapping
        out: dict[str, Range | list[Any]] = {}
        for key, vals in axes.items():
            where = f"axes.{key}"
            if isinstance(vals, dict):
                try:
                    out[key] = Range.model_validate(vals)
                except ValidationError as e:
                    err = e.errors(include_url=False)[0]
                    loc = ".".join(str(x) for x in err["loc"])
                    msg = err["msg"].removeprefix("Value error, ")
                    raise _FieldError(where + (f".{loc}" if loc else ""), msg) from None
            elif isinstance(vals, list):
                for j, v in enumerate(vals):
                    if not isinstance(v, int | float) or (
                        isinstance(v, float) and not math.isfinite(v)
                    ):
                        raise _FieldError(
                            f"{where}[{j}]", f"must be a finite number or true/false, got {v!r}"
                        )
                out[key] = list(vals)
            else:
                raise _FieldError(
                    where, "must be a list of values or a range {start, stop, num or step}"
                )
        return out

    @model_validator(mode="after")
    def _meaning(self) -> SweepSpec:
        known = [c.key for c in CONFIGS]
        for i, m in enumerate(self.methods):
            if m not in known:
                raise _FieldError(f"methods[{i}]", f"unknown {m!r} (known: {', '.join(known)})")
        if len(set(self.methods)) != len(self.methods):
            raise _FieldError("methods", "a method is given twice")
        for key, vals in self.axes.items():
            section, _, name = key.partition(".")
            model = SECTIONS.get(section)
            if model is None or name not in model.model_fields:
                allowed = ", ".join(f"{s}.KEY" for s in SECTIONS)
                what = f" (keys of {section}: {', '.join(model.model_fields)})" if model else ""
                raise _FieldError(f"axes.{key}", f"not a parameter ({allowed}){what}")
            values = vals.values() if isinstance(vals, Range) else vals
            if not values:
                raise _FieldError(f"axes.{key}", "no values")
            if len(set(map(repr, values))) != len(values):
                raise _FieldError(f"axes.{key}", "a value is given twice")
            for j, v in enumerate(values):
                try:
                    model(**{name: v})
                except ValidationError as e:
                    msg = e.errors(include_url=False)[0]["msg"]
                    raise _FieldError(
                        f"axes.{key}[{j}]", f"{msg[0].lower()}{msg[1:]}, got {v!r}"
                    ) from None
        n_points = len(self.methods) * math.prod(len(v) for v in self.axis_values().values())
        if n_points > MAX_POINTS:
            raise _FieldError("axes", f"{n_points} points is more than {MAX_POINTS}")
        hm = self.heatmap
        if hm is not None:
            for i, a in enumerate(hm.axes):
                if a not in self.axes:
                    raise _FieldError(f"heatmap.axes[{i}]", f"{a!r} is not one of the axes")
            if len(set(hm.axes)) != len(hm.axes):
                raise _FieldError("heatmap.axes", "an axis is given twice")
            for i, m in enumerate(hm.metrics):
                if m not in HEATMAP_METRICS:
                    raise _FieldError(
                        f"heatmap.metrics[{i}]",
                        f"unknown {m!r} (known: {', '.join(HEATMAP_METRICS)})",
                    )
                if m in CHECK_METRICS and not self.check:
                    raise _FieldError(
                        f"heatmap.metrics[{i}]", f"{m!r} is measured only with check: true"
                    )
        return self

    def axis_values(self) -> dict[str, list]:
        return {k: (v.values() if isinstance(v, Range) else list(v)) for k, v in self.axes.items()}

    def heatmap_spec(self) -> HeatmapSpec | None:
        """The heat maps to draw: the file's, or the first two axes' default (none without an
        axis)."""
        if self.heatmap is not None:
            return self.heatmap
        if not self.axes:
            return None
        metrics = ["reachability"] + (["shows_passing_check"] if self.check else [])
        return HeatmapSpec(axes=list(self.axes)[:2], metrics=metrics)


class _FieldError(ValueError):
    """Raised inside validation: carries the field, so the message names it."""

    def __init__(self, field: str, reason: str):
        super().__init__(f"{field}: {reason}")
        self.field, self.reason = field, reason


def load_sweep(path: str | Path) -> tuple[SweepSpec, Path]:
    """Read and validate a sweep file; returns (spec, the folder relative paths start from).

    Raises
    ------
    SweepError
        One line naming the file, the field and the reason.
    """
    from skyform.scenario.load import format_validation_error, parse_text, read_scenario_text

    p = Path(path)
    if not p.is_file():
        raise SweepError("no such file" if not p.exists() else "not a regular file", source=str(p))
    try:
        text, suffix, source = read_scenario_text(p)
        data = parse_text(text, suffix, source)
    except ScenarioError as e:
        raise SweepError(e.reason, e.field, e.source) from None
    if not isinstance(data, dict):
        raise SweepError("top level must be a mapping of keys", source=str(p))
    data = {"name": p.stem if _name_ok(p.stem) else "sweep", **data}
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as e:
        err = e.errors(include_url=False)[0]
        ctx_err = (err.get("ctx") or {}).get("error")
        if isinstance(ctx_err, _FieldError):
            raise SweepError(ctx_err.reason, ctx_err.field, str(p)) from None
        if err.get("type") == "extra_forbidden":
            loc = tuple(err["loc"])
            model = _spec_model_at(loc[:-1])
            allowed = f" (allowed: {', '.join(model.model_fields)})" if model else ""
            field = ".".join(str(x) for x in loc)
            raise SweepError(f"unknown key {loc[-1]!r}{allowed}", field, str(p)) from None
        field, reason = format_validation_error(e)
        if reason.startswith("value error, "):
            reason = reason[len("value error, ") :]
        raise SweepError(reason, field, str(p)) from None
    return spec, p.resolve().parent


def _name_ok(s: str) -> bool:
    import re

    return re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}", s) is not None


def _spec_model_at(loc: tuple) -> type[BaseModel] | None:
    if not loc:
        return SweepSpec
    if loc == ("heatmap",):
        return HeatmapSpec
    if len(loc) >= 2 and loc[0] == "axes":
        return Range
    return None


# --- the grid -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Point:
    index: int
    method: str
    values: dict[str, Any]  # axis key -> value

    def row(self) -> dict[str, Any]:
        return {"point": self.index, "method": self.method, **self.values}


def points(spec: SweepSpec) -> list[Point]:
    """Every (method, axis values), methods outermost, axes in the file's order."""
    axes = spec.axis_values()
    combos = list(itertools.product(*axes.values())) if axes else [()]
    out: list[Point] = []
    for m in spec.methods:
        for combo in combos:
            out.append(Point(len(out), m, dict(zip(axes, combo, strict=True))))
    return out


def shows(spec: SweepSpec, base: Path) -> list[Scenario]:
    """The suite's scenarios: a built-in suite's first ``runs`` cases, or the scenario files of
    a folder (sorted by name; the first ``runs`` if given)."""
    from skyform.analysis.suites import generate, suite_names
    from skyform.scenario.load import load_scenario

    if spec.suite in suite_names():
        return [generate(spec.suite, spec.seed, i) for i in range(spec.runs or 10)]
    folder = Path(spec.suite)
    folder = folder if folder.is_absolute() else base / folder
    if not folder.is_dir():
        raise SweepError(
            f"{spec.suite!r} is neither a built-in suite ({', '.join(suite_names())}) nor a folder",
            "suite",
        )
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in SCENARIO_SUFFIXES)
    if spec.runs is not None:
        files = files[: spec.runs]
    if not files:
        raise SweepError(f"folder {spec.suite!r} holds no scenario files", "suite")
    out = [load_scenario(f) for f in files]
    names = [s.name for s in out]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise SweepError(f"two scenario files in {spec.suite!r} are named {dup!r}", "suite")
    return out


def at_point(scn: Scenario, point: Point) -> Scenario:
    """The scenario with its method's configuration applied, then the point's values set (an
    axis over a switch the configuration sets, e.g. ``params.escape``, wins: it is what the
    sweep asks for). Validated again: a value may make the scenario invalid, e.g. slots closer
    than a larger ``rho_rep``."""
    scn = configured(scn, CONFIG_BY_KEY[point.method])
    if not point.values:
        return scn
    data = scn.to_dict()
    for key, v in point.values.items():
        section, _, name = key.partition(".")
        data.setdefault(section, {})[name] = v
    try:
        return scenario_from_data(data, f"<{scn.name}>")
    except ScenarioError as e:
        where = ", ".join(f"{k} = {v!r}" for k, v in point.values.items())
        raise SweepError(f"{scn.name} at {where}: {e.reason}", e.field) from None


# --- rows on disk ---------------------------------------------------------------------------


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _typed(key: str, s: str) -> Any:
    """A CSV cell back to its value (what :func:`_cell` wrote)."""
    if s == "":
        return None
    if key in STR_COLUMNS:
        return s
    if s in ("True", "False"):
        return s == "True"
    for conv in (int, float):
        try:
            return conv(s)
        except ValueError:
            pass
    return s


class RowLog:
    """``runs.csv`` opened for appending: every row is written whole and fsynced, with
    interrupts held, so the file only ever holds complete rows (a torn last line, left only by
    a kill -9 or a crash, is dropped when the file is read back)."""

    def __init__(self, path: Path, fields: list[str]):
        self.path, self.fields = path, fields
        new = not path.exists() or path.stat().st_size == 0
        self.fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        if new:
            self._write(fields)

    def _write(self, values: list) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([_cell(v) for v in values])
        data = buf.getvalue().encode()
        with signals_held():
            os.write(self.fd, data)
            os.fsync(self.fd)

    def append(self, row: dict) -> None:
        self._write([row.get(k) for k in self.fields])

    def close(self) -> None:
        os.close(self.fd)


def read_rows(path: Path) -> tuple[list[str], list[dict]]:
    """(header, rows) of a ``runs.csv``; a torn last line is cut off the file first."""
    if not path.exists():
        return [], []
    raw = path.read_bytes()
    if raw and not raw.endswith(b"\n"):
        cut = raw.rfind(b"\n") + 1
        with signals_held(), open(path, "r+b") as fh:
            fh.truncate(cut)
            os.fsync(fh.fileno())
        raw = raw[:cut]
    reader = csv.reader(io.StringIO(raw.decode("utf-8")))
    header = next(reader, [])
    rows = []
    for cells in reader:
        if len(cells) != len(header):
            raise OutputError(f"{path}: a row has {len(cells)} cells, the header {len(header)}")
        rows.append({k: _typed(k, c) for k, c in zip(header, cells, strict=True)})
    return header, rows


# --- the run --------------------------------------------------------------------------------


def _plan_row(scn: Scenario, method: str, cd: float, check: bool, key: tuple[int, int]) -> dict:
    """The worker's task: one (point, show)."""
    rec = plan_case(scn, method, cd, check)
    return {"_key": key, **rec}


def describe(spec: SweepSpec, pts: list[Point], scns: list[Scenario]) -> dict:
    """What ``sweep.json`` holds: enough to refuse resuming a different sweep."""
    return {
        "format": "skyform-sweep/1",
        "spec": spec.model_dump(mode="json"),
        "points": [p.row() for p in pts],
        "shows": [s.name for s in scns],
    }


@dataclass
class SweepOutcome:
    out: Path
    points: int
    shows: int
    planned: int  # (point, show) pairs planned in this run
    resumed: int  # rows found from before
    engine: str
    files: list[Path]


def check_target(out: Path, resume: bool) -> None:
    """Refuse an output folder that is not ours, or a sweep folder without ``--resume``."""
    check_result_target(out, marker=MARKER)
    if out.is_dir() and (out / MARKER).is_file() and not resume:
        raise OutputError(
            f"{out}: holds a sweep already; --resume continues it, or give a new folder"
        )


def run_sweep(
    spec: SweepSpec,
    base: Path,
    out: str | Path,
    resume: bool = False,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    source: str | None = None,
) -> SweepOutcome:
    """Plan every (point, show) not yet in ``out/runs.csv`` and write the sweep's files.
    ``source`` (the sweep file) is named in errors.

    Raises
    ------
    SweepError
        A suite or a point that makes no valid scenario (before anything is planned).
    OutputError
        An output folder that is not a sweep's, or a different sweep than ``spec``.
    skyform.analysis.parallel.ClusterError
        dask / pyarrow missing, a bad engine option, an unreachable scheduler.
    """
    from skyform.analysis.parallel import choose, have_dask, missing_extra, run_tasks

    if not have_dask() or not _have_pyarrow():
        raise missing_extra("skyform sweep")
    out = Path(out)
    check_target(out, resume)
    try:
        pts = points(spec)
        scns = shows(spec, base)
        if len(pts) * len(scns) > MAX_TASKS:
            raise SweepError(
                f"{len(pts)} points x {len(scns)} shows is more than {MAX_TASKS} plans"
            )
        grid = {(p.index, s): at_point(scn, p) for p in pts for s, scn in enumerate(scns)}
    except SweepError as e:
        if e.source or source is None:
            raise
        raise SweepError(e.reason, e.field, source) from None
    info = describe(spec, pts, scns)

    out.mkdir(exist_ok=True)
    meta = out / MARKER
    if meta.is_file():
        try:
            before = json.loads(meta.read_text())
        except (OSError, ValueError) as e:
            raise OutputError(f"{meta}: cannot be read ({e})") from None
        if before != info:
            raise OutputError(
                f"{out}: holds a different sweep (its {MARKER} differs from this sweep file); "
                "give a new folder"
            )
    else:
        with atomic_file(meta) as fh:
            fh.write(json.dumps(info, indent=2) + "\n")

    runs_csv = out / "runs.csv"
    header, old = read_rows(runs_csv)
    done: dict[tuple[int, int], dict] = {}
    for r in old:
        done.setdefault((r["point"], r["show"]), r)  # a doubled row (not expected) counts once
    todo = [k for k in grid if k not in done]
    axis_keys = list(spec.axes)
    engine = choose(len(todo), workers, scheduler)

    log: RowLog | None = RowLog(runs_csv, header) if header else None
    fresh: dict[tuple[int, int], dict] = {}

    def on_result(_i: int, res: dict) -> None:
        nonlocal log
        key = res.pop("_key")
        p = pts[key[0]]
        row = {**p.row(), "show": key[1], **res}
        if log is None:
            log = RowLog(runs_csv, list(row))
        log.append(row)
        # typed as a row read back from the file, so a resumed sweep writes the same
        fresh[key] = {k: _typed(k, _cell(row.get(k))) for k in log.fields}

    tasks = [
        (grid[k], CONFIG_BY_KEY[pts[k[0]].method].method.value, spec.collision_distance,
         spec.check, k)
        for k in todo
    ]  # fmt: skip
    try:
        run_tasks(_plan_row, tasks, engine, progress=progress, on_result=on_result, label="sweep")
    finally:
        if log is not None:
            log.close()

    rows = [done.get(k) or fresh[k] for k in sorted(grid)]
    files = write_outputs(out, spec, pts, rows, axis_keys)
    return SweepOutcome(out, len(pts), len(scns), len(fresh), len(done), engine.describe(), files)


def _have_pyarrow() -> bool:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def summarise(rows: list[dict]) -> dict:
    """A point's figures: :func:`skyform.analysis.compare.aggregate` of its shows, and the mean
    planning time per show."""
    g = aggregate(rows)
    g["mean_planning_time_s"] = round(float(np.mean([r["planning_time_s"] for r in rows])), 6)
    return g


def _write_rows(path: Path, fields: list[str], rows: list[dict]) -> Path:
    """``rows`` as a CSV file with the columns ``fields`` (atomically); returns ``path``."""
    with atomic_file(path, newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(fields)
        for r in rows:
            w.writerow([_cell(r.get(k)) for k in fields])
    return path


def write_outputs(
    out: Path, spec: SweepSpec, pts: list[Point], rows: list[dict], axis_keys: list[str]
) -> list[Path]:
    """runs.csv (in order), runs.parquet, summary.csv and the heat maps; each file atomic."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields = list(dict.fromkeys(k for r in rows for k in r))
    written = []
    written.append(_write_rows(out / "runs.csv", fields, rows))
    table = pa.Table.from_pylist([{k: r.get(k) for k in fields} for r in rows])
    with atomic_path(out / "runs.parquet") as tmp:
        pq.write_table(table, tmp)
    written.append(out / "runs.parquet")

    by_point: dict[int, list[dict]] = {}
    for r in rows:
        by_point.setdefault(r["point"], []).append(r)
    summary = [{**p.row(), **summarise(by_point[p.index])} for p in pts]
    names = list(dict.fromkeys(k for s in summary for k in s))
    written.append(_write_rows(out / "summary.csv", names, summary))

    hm = spec.heatmap_spec()
    if hm is not None:
        for metric in hm.metrics:
            written.append(heatmap(out / f"heatmap-{metric}.png", spec, rows, hm.axes, metric))
    return written


def pooled(rows: list[dict], method: str, axes: list[str], metric: str) -> dict[tuple, float]:
    """``metric`` per value pair of ``axes`` for one method, shows of other axes pooled."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        if r["method"] == method:
            groups.setdefault(tuple(r[a] for a in axes), []).append(r)
    out = {}
    for key, rs in groups.items():
        v = summarise(rs).get(metric)
        if v is not None and metric in COUNTS:
            v = v / len(rs)
        out[key] = math.nan if v is None else float(v)
    return out


def heatmap(path: Path, spec: SweepSpec, rows: list[dict], axes: list[str], metric: str) -> Path:
    """A PNG: ``metric`` over ``axes`` (x: the first, y: the second), one panel per method."""
    from skyform.viz.heatmap import draw_heatmap

    values = spec.axis_values()
    xs = values[axes[0]]
    ys = values[axes[1]] if len(axes) > 1 else [None]
    grids = []
    for m in spec.methods:
        cell = pooled(rows, m, axes, metric)
        grids.append(
            np.array(
                [[cell.get((x, y) if y is not None else (x,), math.nan) for x in xs] for y in ys]
            )
        )
    label = metric + (" (fraction of shows)" if metric in COUNTS else "")
    unit = metric in COUNTS or metric == "reachability"
    return draw_heatmap(path, spec.name, axes, xs, ys, spec.methods, grids, label, unit)
