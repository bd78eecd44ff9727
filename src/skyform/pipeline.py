"""The way from a plan to what flies: load -> time -> check -> write.

``skyform check``, ``export`` and ``view`` (and the library) go through these functions, so the
three judge and write the same curve:

1. **load** a result folder (:func:`skyform.results.load_result`), or take a PlanResult;
2. **time** it (:func:`time_plan`): the plan's iterations become seconds within the speed and
   acceleration limits (:mod:`skyform.timing`), with takeoff from the ground and landing
   (:mod:`skyform.takeoff`), and the curve fitted with as few cubic segments as the export
   tolerance allows (:mod:`skyform.fit`);
3. **check** the fitted curve — exactly what is written — against the one limits model
   (:class:`skyform.scenario.LimitsSpec`: the scenario's ``limits``, single fields overridden);
4. **write** a ``.skyc``, a CSV ZIP, or the viewer page.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from .safety import SafetyReport, check_show
from .scenario import LimitsSpec
from .timing import TimedShow, scaled_progress
from .types import Progress

# CLI option of each limit, for error messages that name what the user typed.
LIMIT_OPTIONS = {
    "min_distance": "--min-distance",
    "min_clearance": "--min-clearance",
    "max_altitude": "--max-altitude",
    "max_speed_xy": "--max-speed-xy",
    "max_speed_z": "--max-speed-z",
    "max_acceleration": "--max-acceleration",
}
DEFAULT_RATE_HZ = 5.0
DEFAULT_FIT_TOLERANCE_M = 0.05


class PipelineError(ValueError):
    """Bad options for the pipeline (a limit out of its bounds, a bad rate). One line."""


@dataclass
class Flight:
    """What the pipeline made: the plan, the show that flies, its check and the limits used."""

    result: object  # PlanResult
    show: TimedShow
    report: SafetyReport
    limits: LimitsSpec


def check_overrides(**values) -> dict:
    """The limit overrides that are not None, each validated alone so that an error names its
    option (``PipelineError``: ``--min-distance: input should be greater than 0, got -1``)."""
    from pydantic import ValidationError

    out = {}
    for key, v in values.items():
        if v is None:
            continue
        if key not in LIMIT_OPTIONS:
            raise PipelineError(f"unknown limit {key!r}")
        try:
            LimitsSpec(**{key: v})
        except ValidationError as e:
            msg = e.errors(include_url=False)[0]["msg"]
            raise PipelineError(
                f"{LIMIT_OPTIONS[key]}: {msg[0].lower()}{msg[1:]}, got {v!r}"
            ) from None
        out[key] = v
    return out


SWITCHES = {
    "no_escape": ("escape", False),
    "no_weighted": ("weighted", False),
    "no_goal_scaled": ("goal_scaled", False),
    "no_safety": ("safety", False),
    "paper_only": ("paper_only", True),
}
"""The command line's switches: flag -> (``Params`` field, the value the flag sets)."""


def switch_updates(**flags: bool) -> dict:
    """The ``Params`` updates of the command line's switches that are set (see SWITCHES)."""
    return {SWITCHES[k][0]: SWITCHES[k][1] for k, on in flags.items() if on}


def with_switches(scn, **flags: bool):
    """The scenario with the switches that are set applied to its ``params``."""
    upd = switch_updates(**flags)
    if not upd:
        return scn
    return scn.model_copy(update={"params": scn.params.model_copy(update=upd)})


def run_summary(m: dict) -> list[str]:
    """``skyform run``'s lines (rich markup) from a plan's metrics."""
    from .separation import safety_verdict

    verdict = "all arrived" if m["reached"] == m["drones"] else "NOT all arrived"
    lines = [
        f"[bold]{m['scenario']}[/] ({m['method']}): {m['reached']}/{m['drones']} drones "
        f"reached their goals ({verdict}) in {m['iterations']} iterations",
        f"  mean path {m['mean_path_length_m']} m, min separation {m['min_separation_m']} m, "
        f"min obstacle clearance {m['min_obstacle_clearance_m']} m, "
        f"local minima {m['local_minima']}, {m['step_time_ms']} ms/step",
    ]
    if m["duration_s"] is not None:
        lines.append(
            f"  flies in {m['duration_s']} s, {m['duration_ratio']} x the straight-line minimum "
            f"{m['ideal_duration_s']} s (takeoff and landing not counted)"
        )
    lines.append("  " + safety_verdict(m))
    return lines


def limit_options(values: dict) -> dict:
    """The limit options among ``values`` (e.g. a command's ``locals()``), None ones dropped."""
    return {k: v for k, v in values.items() if k in LIMIT_OPTIONS and v is not None}


def check_rate(rate_hz: float) -> float:
    if not (isinstance(rate_hz, int | float) and math.isfinite(rate_hz) and 0 < rate_hz <= 100):
        raise PipelineError(f"--rate: must be > 0 and <= 100 samples per second, got {rate_hz!r}")
    return float(rate_hz)


def load(folder: str | Path):
    """A result folder written by ``skyform run --out`` (ScenarioError if it is not one),
    without the plan's own verdict (the pipeline checks the flown curve itself, see
    :func:`skyform.results.load_result`)."""
    from .results import load_result

    return load_result(folder, plan_safety=False)


def limits_of(result, **overrides) -> LimitsSpec:
    """The scenario's limits with the overrides that are not None."""
    return result.scenario.limits.with_overrides(**check_overrides(**overrides))


def time_plan(
    result,
    limits: LimitsSpec | None = None,
    rate_hz: float = DEFAULT_RATE_HZ,
    progress: Progress | None = None,
    *,
    ground: bool = True,
    fit_tolerance_m: float | None = DEFAULT_FIT_TOLERANCE_M,
    shortcut: bool = True,
    elastic: bool = True,
) -> TimedShow:
    """The time step: a plan's iterations as the show that flies.

    ``limits`` are the flight limits (default: the scenario's). With ``ground`` the show starts
    and ends on the ground (takeoff and landing, :mod:`skyform.takeoff`). With
    ``fit_tolerance_m`` the curve is refitted with as few cubic segments as the tolerance
    allows (:func:`skyform.fit.fit_show`); None keeps the timed samples. With ``shortcut``
    (default) a plan's paths are first shortened where that keeps its guarantees
    (:mod:`skyform.shortcut`); False flies every planned point in order. With ``elastic``
    (default) the shortened frames are then relaxed as a whole (:mod:`skyform.elastic`).
    """
    lim = limits if limits is not None else result.scenario.limits
    scenes = getattr(result, "scenes", None)
    if scenes:
        # a show file's scenes (issue 12) are timed phase by phase by skyform.show.time_show,
        # its own takeoff and landing included
        from .show import time_show  # type: ignore[import-not-found]

        show = time_show(result, lim, rate_hz=rate_hz, progress=progress)
    else:
        from .retime import time_plan_fast

        show = time_plan_fast(
            result, lim, rate_hz=rate_hz, progress=progress, shortcut=shortcut, elastic=elastic
        )
    if ground and show.segment("takeoff") is None:
        from .takeoff import with_takeoff_and_landing

        show = with_takeoff_and_landing(show, result, lim, rate_hz=rate_hz)
    if fit_tolerance_m is not None:
        from .fit import fit_show

        show = fit_show(show, fit_tolerance_m, lim)
    return show


def fly(
    source,
    limits: LimitsSpec | None = None,
    rate_hz: float = DEFAULT_RATE_HZ,
    progress: Progress | None = None,
    *,
    ground: bool = True,
    fit_tolerance_m: float | None = DEFAULT_FIT_TOLERANCE_M,
    shortcut: bool = True,
    elastic: bool = True,
    **overrides,
) -> Flight:
    """load -> time -> check: a result folder (or a PlanResult) as a checked :class:`Flight`.

    The show is timed under the scenario's limits; it is checked against ``limits`` (default:
    the scenario's limits with ``overrides`` such as ``min_distance=3.0``).
    """
    rate_hz = check_rate(rate_hz)
    result = load(source) if isinstance(source, str | Path) else source
    check_lim = limits if limits is not None else limits_of(result, **overrides)
    timed = time_plan(
        result,
        result.scenario.limits,
        rate_hz,
        scaled_progress(progress, 0, 50),
        ground=ground,
        fit_tolerance_m=None,
        shortcut=shortcut,
        elastic=elastic,
    )
    show, report = _fit_and_check(
        timed, result, check_lim, fit_tolerance_m, scaled_progress(progress, 50, 100)
    )
    if isinstance(source, str | Path):
        report.extra["result"] = str(source)
    report.extra["scenario"] = result.scenario.name
    if getattr(result, "scenes", None) and show.segments:
        from .show.timed import scene_worst  # a show: the tightest moment of each scene

        report.extra["scenes"] = scene_worst(show, result.setup.obstacles)
    from .flight_metrics import flight_metrics

    report.extra["flight"] = {
        **flight_metrics(result, show),
        "show_start_s": round((show.segment("show") or (0.0, 0.0))[0], 3),
        "flight_duration_s": round(show.duration, 3),
        "pieces": int(show.n_samples - 1),
    }
    return Flight(result, show, report, check_lim)


def _fit_and_check(timed, result, check_lim, tol, progress):
    """Fit (if ``tol``), check what is fitted; if the fit fails a check the timed curve passes,
    fit again 4 and 16 times tighter, then keep the timed curve itself (verify and fall back)."""
    from .fit import fit_show

    obstacles = result.setup.obstacles
    if tol is None:
        return timed, check_show(timed, obstacles, check_lim, progress=progress)
    lim = result.scenario.limits
    show = fit_show(timed, tol, lim)
    report = check_show(show, obstacles, check_lim, progress=progress)
    if report.safe:
        return show, report
    base = check_show(timed, obstacles, check_lim)
    if not base.safe:
        return show, report  # the timed curve fails too: report the fitted one honestly
    for factor in (4, 16):
        show = fit_show(timed, tol / factor, lim)
        report = check_show(show, obstacles, check_lim)
        if report.safe:
            show.info["fit"]["tightened"] = factor
            return show, report
    timed.info["fit"] = {"tolerance_m": 0.0, "fallback": "the timed samples, unfitted"}
    return timed, base


def export(
    source,
    fmt: str,
    out: str | Path,
    force: bool = False,
    rate_hz: float = DEFAULT_RATE_HZ,
    progress: Progress | None = None,
    *,
    fit_tolerance_m: float | None = DEFAULT_FIT_TOLERANCE_M,
    **overrides,
) -> SafetyReport:
    """load -> time -> check -> write ``fmt`` (``skyc`` or ``csv``) to ``out``.

    Raises
    ------
    ExportError
        Unknown format, a file name without the format's suffix, too many drones for .skyc
        (before anything is computed), or a drone's trajectory over Skybrush's size limit.
    UnsafeShowError
        The show fails the safety check and ``force`` is False; nothing is written.
    """
    from . import export as ex

    out = ex.check_target(source, fmt, out)
    check_overrides(**overrides)
    flight = fly(
        source,
        rate_hz=rate_hz,
        progress=scaled_progress(progress, 0, 80),
        fit_tolerance_m=fit_tolerance_m,
        **overrides,
    )
    report = flight.report
    if not report.safe and not force:
        raise ex.UnsafeShowError(report)
    if fmt == "skyc":
        report.extra["trajectory_bytes_max"] = int(ex.check_sizes(flight.show, force).max())
        ex.write_skyc(
            flight.show,
            out,
            flight.limits,
            title=flight.result.scenario.name,
            progress=scaled_progress(progress, 80, 100),
        )
    else:
        ex.write_csv_zip(flight.show, out, scaled_progress(progress, 80, 100), rate_hz)
    report.extra["written"] = str(out)
    return report


def view(
    source,
    out: str | Path | None = None,
    *,
    max_frames: int = 120,
    max_drones: int = 1000,
    progress: Progress | None = None,
    **overrides,
) -> tuple[Path, SafetyReport]:
    """load -> time -> check -> the viewer page (default ``RESULT/show.html``)."""
    from .viz import write_viewer

    if out is None:
        if not isinstance(source, str | Path):
            raise PipelineError("view: give the page's file name")
        out = Path(source) / "show.html"
    flight = fly(source, progress=progress, **overrides)
    path = write_viewer(
        flight.result,
        out,
        show=flight.show,
        report=flight.report,
        max_frames=max_frames,
        max_drones=max_drones,
    )
    return path, flight.report
