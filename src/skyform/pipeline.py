"""The way from a plan to what flies: load -> time -> check -> write.

``skyform check``, ``export`` and ``view`` (and the library) go through these functions, so the
three judge and write the same curve:

1. **load** a result folder (:func:`skyform.io.results.load_result`), or take a PlanResult;
2. **time** it (:func:`time_plan`): the plan's iterations become seconds within the speed and
   acceleration limits (:mod:`skyform.flight.profile`), with takeoff from the ground and landing
   (:mod:`skyform.flight.takeoff`), and the curve fitted with as few cubic segments as the export
   tolerance allows (:mod:`skyform.flight.fit`);
3. **check** the fitted curve — exactly what is written — against the one limits model
   (:class:`skyform.scenario.model.Limits`: the scenario's ``limits``, single fields overridden);
4. **write** a ``.skyc``, a CSV ZIP, or the viewer page.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from skyform.core.timed import TimedShow, scaled_progress
from skyform.core.types import Progress
from skyform.flight.metrics import FLIGHT_KEYS, flight_metrics
from skyform.flight.retime import MAX_DRONES, time_grouped
from skyform.safety.check import SafetyReport, check_show
from skyform.scenario.model import Limits

if TYPE_CHECKING:
    from skyform.apf.result import PlanResult
    from skyform.contingency.rth import RthPlan
    from skyform.safety.rth import RthReport

DEFAULT_RATE_HZ = 5.0
DEFAULT_FIT_TOLERANCE_M = 0.05


@dataclass(frozen=True)
class TimingOptions:
    """How a plan is timed into the show that flies (one set for ``time_plan``, ``fly``,
    ``export`` and ``view``).

    Attributes
    ----------
    rate_hz : samples per second of the timed show [1/s], in (0, 100].
    ground : the show starts and ends on the ground (takeoff and landing,
        :mod:`skyform.flight.takeoff`).
    fit_tolerance_m : the curve is refitted with as few cubic segments as this tolerance [m]
        allows (:func:`skyform.flight.fit.fit_show`); None keeps the timed samples.
    shortcut : a plan's paths are first shortened where that keeps its guarantees
        (:mod:`skyform.flight.shortcut`); False flies every planned point in order.
    elastic : the shortened frames are then relaxed as a whole (:mod:`skyform.flight.elastic`).
    """

    rate_hz: float = DEFAULT_RATE_HZ
    ground: bool = True
    fit_tolerance_m: float | None = DEFAULT_FIT_TOLERANCE_M
    shortcut: bool = True
    elastic: bool = True


DEFAULT_TIMING = TimingOptions()


class PipelineError(ValueError):
    """Bad options for the pipeline (a limit out of its bounds, a bad rate). One line."""


@dataclass
class Flight:
    """What the pipeline made: the plan, the show that flies, its check and the limits used."""

    result: PlanResult
    show: TimedShow
    report: SafetyReport
    limits: Limits


LIMIT_FIELDS = (
    "min_distance",
    "min_clearance",
    "max_altitude",
    "max_speed_xy",
    "max_speed_z",
    "max_acceleration",
)
"""The limits a check may override, one at a time."""


def check_overrides(
    values: dict[str, float | None], names: dict[str, str] | None = None
) -> dict[str, float]:
    """The limit overrides that are not None, each validated alone so that an error names it.

    Parameters
    ----------
    values : limit fields (:data:`LIMIT_FIELDS`) and their values; None ones are dropped.
    names : how an error names each field (the command line passes its options, so that the
        error reads ``--min-distance: input should be greater than 0, got -1``); default the
        field's own name.

    Raises
    ------
    PipelineError
        An unknown field, or a value out of its bounds.
    """
    from pydantic import ValidationError

    out = {}
    for key, v in values.items():
        if v is None:
            continue
        if key not in LIMIT_FIELDS:
            raise PipelineError(f"unknown limit {key!r}")
        try:
            Limits(**{key: v})
        except ValidationError as e:
            msg = e.errors(include_url=False)[0]["msg"]
            raise PipelineError(
                f"{(names or {}).get(key, key)}: {msg[0].lower()}{msg[1:]}, got {v!r}"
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


def check_rate(rate_hz: float) -> float:
    if not (isinstance(rate_hz, int | float) and math.isfinite(rate_hz) and 0 < rate_hz <= 100):
        raise PipelineError(f"--rate: must be > 0 and <= 100 samples per second, got {rate_hz!r}")
    return float(rate_hz)


def load(folder: str | Path):
    """A result folder written by ``skyform run --out`` (ScenarioError if it is not one),
    without the plan's own verdict (the pipeline checks the flown curve itself, see
    :func:`skyform.io.results.load_result`)."""
    from skyform.io.results import load_result

    return load_result(folder, plan_safety=False)


def limits_of(result, **overrides) -> Limits:
    """The scenario's limits with the overrides that are not None. Raises PipelineError when
    the overrides, each valid alone, do not fit the scenario's other limits (a ``min_distance``
    above its ``min_vertical_distance``)."""
    from pydantic import ValidationError

    try:
        return result.scenario.limits.with_overrides(**check_overrides(overrides))
    except ValidationError as e:
        err = e.errors(include_url=False)[0]
        where = ".".join(str(x) for x in err["loc"])
        raise PipelineError(f"limits.{where}: {err['msg']}") from None


def time_plan(
    result: PlanResult,
    limits: Limits | None = None,
    progress: Progress | None = None,
    timing: TimingOptions = DEFAULT_TIMING,
) -> TimedShow:
    """The time step: a plan's iterations as the show that flies.

    Parameters
    ----------
    result : the plan (a show's plan is timed scene by scene, its lights with it).
    limits : the flight limits; default the scenario's.
    progress : called as ``progress(done, total)``.
    timing : :class:`TimingOptions` (rate, takeoff and landing, fit, shortcuts, relaxation).

    Returns
    -------
    The :class:`~skyform.core.timed.TimedShow`: samples (k,) [s], positions (k, n, 3) [m].
    """
    rate_hz = timing.rate_hz
    lim = limits if limits is not None else result.scenario.limits
    scenes = getattr(result, "scenes", None)
    if scenes:
        # a show file's scenes are timed phase by phase by skyform.show.time_show,
        # its own takeoff and landing included
        from skyform.show import time_show  # type: ignore[import-not-found]

        show = time_show(result, lim, rate_hz=rate_hz, progress=progress)
    else:
        from skyform.flight.retime import time_grouped

        show = time_grouped(
            result,
            lim,
            rate_hz=rate_hz,
            progress=progress,
            shortcut=timing.shortcut,
            elastic=timing.elastic,
        )
    if timing.ground and show.segment("takeoff") is None:
        from skyform.flight.takeoff import with_takeoff_and_landing

        show = with_takeoff_and_landing(show, result, lim, rate_hz=rate_hz)
    if timing.fit_tolerance_m is not None:
        from skyform.flight.fit import fit_show

        show = fit_show(show, timing.fit_tolerance_m, lim)
    return show


def fly(
    source: str | Path | PlanResult,
    limits: Limits | None = None,
    progress: Progress | None = None,
    timing: TimingOptions = DEFAULT_TIMING,
    **overrides: float | None,
) -> Flight:
    """load -> time -> check: a result folder (or a PlanResult) as a checked :class:`Flight`.

    The show is timed under the scenario's limits (:func:`time_plan` with ``timing``); it is
    checked against ``limits`` (default: the scenario's limits with ``overrides`` such as
    ``min_distance=3.0``): the fitted curve, exactly what an export writes.
    """
    check_rate(timing.rate_hz)
    result = load(source) if isinstance(source, str | Path) else source
    check_lim = limits if limits is not None else limits_of(result, **overrides)
    timed = time_plan(
        result,
        result.scenario.limits,
        scaled_progress(progress, 0, 50),
        replace(timing, fit_tolerance_m=None),
    )
    show, report = _fit_and_check(
        timed, result, check_lim, timing.fit_tolerance_m, scaled_progress(progress, 50, 100)
    )
    if isinstance(source, str | Path):
        report.extra["result"] = str(source)
    report.extra["scenario"] = result.scenario.name
    if getattr(result, "scenes", None) and show.segments:
        from skyform.show.timed import scene_worst  # a show: the tightest moment of each scene

        report.extra["scenes"] = scene_worst(show, result.setup.obstacles)
    from skyform.flight.metrics import flight_metrics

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
    from skyform.flight.fit import fit_show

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
    progress: Progress | None = None,
    timing: TimingOptions = DEFAULT_TIMING,
    *,
    with_rth: bool = False,
    **overrides: float | None,
) -> SafetyReport:
    """load -> time -> check -> write ``fmt`` (``skyc`` or ``csv``) to ``out``.

    Raises
    ------
    ExportError
        Unknown format, a file name without the format's suffix, too many drones for .skyc
        (before anything is computed), or a drone's trajectory over Skybrush's size limit.
    UnsafeShowError
        The show fails the safety check (or, ``with_rth``, its return-to-home plan fails its
        check) and ``force`` is False; nothing is written.

    With ``with_rth`` (``.skyc`` only) every drone's ``settings.rthPlan`` is written from
    :func:`rth`, and the plan's check is in ``report.extra["rth"]``.
    """
    from skyform.io import export as ex

    out = ex.check_target(source, fmt, out)
    check_overrides(overrides)
    flight = fly(source, None, scaled_progress(progress, 0, 80), timing, **overrides)
    report = flight.report
    if not report.safe and not force:
        raise ex.UnsafeShowError(report)
    plan = None
    if with_rth and fmt == "skyc":
        plan, rth_report = rth(flight)
        report.extra["rth"] = rth_report.to_dict()
        if not rth_report.safe and not force:
            raise ex.UnsafeShowError(report, "its return-to-home plan fails its check")
    if fmt == "skyc":
        report.extra["trajectory_bytes_max"] = int(ex.check_sizes(flight.show, force).max())
        ex.write_skyc(
            flight.show,
            out,
            flight.limits,
            title=flight.result.scenario.name,
            progress=scaled_progress(progress, 80, 100),
            rth_plan=plan,
        )
    else:
        ex.write_csv_zip(flight.show, out, scaled_progress(progress, 80, 100), timing.rate_hz)
    report.extra["written"] = str(out)
    return report


def rth(flight: Flight) -> tuple[RthPlan, RthReport]:
    """The return-to-home plan of a checked flight, and its independent check.

    :func:`skyform.contingency.rth.plan_rth` builds each drone's entry for every whole second
    of the flight; :func:`skyform.safety.rth.check_rth` re-simulates the plan from every trigger
    moment (docs/method.md, "Return to home"). Only a plan whose report is safe may be flown.
    """
    from skyform.contingency.rth import plan_rth
    from skyform.safety.rth import check_rth

    obstacles = flight.result.setup.obstacles
    plan = plan_rth(flight.show, obstacles, flight.limits)
    return plan, check_rth(flight.show, plan, obstacles, flight.limits)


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
    from skyform.viz import write_viewer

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


def plan_flight_metrics(
    result,
    limits: Limits | None = None,
    rate_hz: float = 5.0,
    progress=None,
    max_drones: int | None = None,
) -> dict:
    """Time ``result`` as the pipeline does (the show part: takeoff, landing and the export
    fit do not change it) and return its :func:`flight_metrics`. One call per plan, for
    ``run --json`` and ``compare``. Above ``max_drones`` (default
    :data:`skyform.flight.retime.MAX_DRONES`) every value is None: timing a big show costs more
    time and
    memory than planning it (``skyform check`` measures it)."""
    if result.setup.starts.shape[0] > (MAX_DRONES if max_drones is None else max_drones):
        return dict.fromkeys(FLIGHT_KEYS)
    show = time_grouped(result, limits, rate_hz=rate_hz, progress=progress)
    return flight_metrics(result, show, limits)
