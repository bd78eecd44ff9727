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

import numpy as np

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
    brake : the show's clock is slowed where a straight stop on a return-to-home command would
        come too close to a solid (:mod:`skyform.flight.brake`); set when a return-to-home
        plan is asked for (``check --rth``, ``export --rth``, ``view --rth``).
    """

    rate_hz: float = DEFAULT_RATE_HZ
    ground: bool = True
    fit_tolerance_m: float | None = DEFAULT_FIT_TOLERANCE_M
    shortcut: bool = True
    elastic: bool = True
    brake: bool = False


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
    without the plan's own verdict and metrics (the pipeline checks and measures the flown
    curve itself, see :func:`skyform.io.results.load_result`)."""
    from skyform.io.results import load_result

    return load_result(folder, plan_safety=False, plan_metrics=False)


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

        show = time_show(result, lim, rate_hz=rate_hz, progress=progress, firmware=timing.ground)
    elif result.setup.obstacles.motions:
        # moving solids: every drone flies iteration k at the planner's tau_k
        return _time_on_clock(result, lim, rate_hz, timing)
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
    if timing.ground:
        from skyform.flight.firmware import firmware_start

        show = firmware_start(show, lim)
    if timing.fit_tolerance_m is not None:
        from skyform.flight.fit import fit_show

        show = fit_show(show, timing.fit_tolerance_m, lim)
    return show


def _time_on_clock(result, lim: Limits, rate_hz: float, timing: TimingOptions) -> TimedShow:
    """A plan against moving solids, timed on its clock (:mod:`skyform.flight.clocked`): the
    plan's iteration 0 at the clock's tau_0 on the show's clock. After the takeoff (and the
    firmware's start) the show part starts at some t_s <= tau_0 (the nominal clock's tau_0 is
    an upper bound of the takeoff's length); the drones hover at their starts for tau_0 - t_s
    first, so that iteration k is flown at tau_k."""
    from skyform.apf.clock import extend, nominal_clock
    from skyform.flight.clocked import SIGMAS_S, time_clocked
    from skyform.flight.firmware import firmware_start
    from skyform.flight.takeoff import with_takeoff_and_landing

    clock = getattr(result, "clock", None)
    if clock is None:
        clock = nominal_clock(result.scenario, result.iterations)
    clock = extend(clock, result.iterations)

    def grounded(part: TimedShow) -> TimedShow:
        if not timing.ground:
            return part
        return firmware_start(with_takeoff_and_landing(part, result, lim, rate_hz=rate_hz), lim)

    hold = 0.0
    if timing.ground:
        full = grounded(time_clocked(result, clock, lim, rate_hz=rate_hz))
        t_s = (full.segment("show") or (0.0, 0.0))[0]
        pad = full.info["clock_start_in_show_s"]  # the show part's own hover before tau_0
        hold = max(0.0, float(clock[0]) - t_s - pad)  # (the takeoff does not depend on it)
    # the Gaussians in time, widest first: the first whose show passes the check (verify and
    # fall back; none passes: the last, and the check says so)
    candidates: list[np.ndarray | None] = [None]
    if timing.shortcut:
        # the plan's paths shortened by chords that keep the same frames (frame k at tau_k),
        # then relaxed; each piece of either judged against the moving solids where they are
        # when it is flown (docs/method.md, "Moving obstacles")
        from skyform.flight.shortcut import shortcut

        obs = result.setup.obstacles
        args = (obs, lim.min_distance, lim.min_clearance, lim.min_altitude, lim.max_altitude)
        traj = result.trajectory
        tau = np.asarray(clock)[: traj.shape[0]]
        short, _ = shortcut(traj, *args, clock=tau)
        if timing.elastic:
            from skyform.flight.elastic import relax

            short, _ = relax(short, *args, clock=tau)
        candidates.insert(0, short)
    found = False
    for frames in candidates:
        for sigma in SIGMAS_S:
            show = grounded(time_clocked(result, clock, lim, rate_hz=rate_hz, hold=hold,
                                         sigma_s=sigma, frames=frames))  # fmt: skip
            if check_show(show, result.setup.obstacles, lim).safe:
                found = True
                break
        if found:
            break
    show.info["clock_hold_s"] = round(hold, 6)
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

    The report's ``extra`` also gets how the show flies (``extra["flight"]``, and for a show
    file the tightest moment of each scene, ``extra["scenes"]``); :func:`export` does without
    them (:func:`_fly` with ``figures`` False). A show file's flight figures are
    its scenes' (each transition against its own lower bound, in ``extra["scenes"]``): the
    figures of one plan from start to goal (:func:`skyform.flight.metrics.flight_metrics`:
    the ideal straight line from home to home, each drone's own path smoothed over the whole
    show) are None for it.
    """
    return _fly(source, limits, progress, timing, True, overrides)


def _fly(source, limits, progress, timing: TimingOptions, figures: bool, overrides) -> Flight:
    """:func:`fly`; without the figures when ``figures`` is False."""
    check_rate(timing.rate_hz)
    result = load(source) if isinstance(source, str | Path) else source
    check_lim = limits if limits is not None else limits_of(result, **overrides)
    flown = _flown(source, result)
    if flown is not None:  # a re-planned show: it is what flies, checked as it is
        show = flown
        report = check_show(show, result.setup.obstacles, check_lim, progress=progress)
    else:
        timed = time_plan(
            result,
            result.scenario.limits,
            scaled_progress(progress, 0, 50),
            replace(timing, fit_tolerance_m=None),
        )
        show, report = _fit_and_check(
            timed, result, check_lim, timing.fit_tolerance_m, scaled_progress(progress, 50, 100)
        )
    if timing.brake:
        show, report = _braked(show, report, result, check_lim)
    if isinstance(source, str | Path):
        report.extra["result"] = str(source)
    report.extra["scenario"] = result.scenario.name
    if not figures:
        return Flight(result, show, report, check_lim)
    is_show = bool(getattr(result, "scenes", None))
    if is_show and show.segments:
        from skyform.show.timed import scene_worst  # a show: the tightest moment of each scene

        report.extra["scenes"] = scene_worst(show, result.setup.obstacles)
    if "moving_solids" in show.info:  # a show's waits for its moving solids (skyform.show.moving)
        report.extra["moving_solids"] = show.info["moving_solids"]
    if is_show:
        sh = show.segment("show") or (0.0, show.duration)
        metrics = {
            **dict.fromkeys(FLIGHT_KEYS),
            "duration_s": round(sh[1] - sh[0], 3),
        }
    else:
        metrics = flight_metrics(result, show)
    report.extra["flight"] = {
        **metrics,
        "show_start_s": round((show.segment("show") or (0.0, 0.0))[0], 3),
        "flight_duration_s": round(show.duration, 3),
        "pieces": int(show.n_samples - 1),
    }
    return Flight(result, show, report, check_lim)


def _braked(show: TimedShow, report: SafetyReport, result, check_lim: Limits):
    """The show slowed beside walls (:func:`skyform.flight.brake.brake_for_rth`) and its
    check; the given show if the slowed one fails a check the given one passes (verify and fall
    back). ``report.extra["brake"]`` says what was done."""
    from skyform.flight.brake import brake_for_rth

    obstacles = result.setup.obstacles
    slowed = brake_for_rth(show, obstacles, check_lim)
    info = dict(slowed.info.get("brake", {}))
    if slowed is show:
        report.extra["brake"] = {**info, "used": False}
        return show, report
    rep = check_show(slowed, obstacles, check_lim)
    if report.safe and not rep.safe:
        report.extra["brake"] = {**info, "used": False, "why": "the slowed show fails its check"}
        return show, report
    rep.extra.update(report.extra)
    rep.extra["brake"] = {**info, "used": True}
    return slowed, rep


def _flown(source, result) -> TimedShow | None:
    """The flown show a result folder holds (``skyform replan`` writes one), or None."""
    if not isinstance(source, str | Path):
        return None
    from skyform.io.flown import has_flown, read_flown

    if not has_flown(source):
        return None
    show, _ = read_flown(source, result.setup.starts.shape[0])
    return show


class ReplanError(ValueError):
    """No safe re-plan was found (or the show itself fails its check); nothing is written.
    One line."""


def replan(
    source: str | Path,
    lost: str,
    at: float,
    *,
    spare: str | None = None,
    lost_mode: str = "descend",
    out: str | Path | None = None,
    progress: Progress | None = None,
):
    """load -> time -> check -> re-plan around the drone ``lost`` lost at ``at`` s -> check ->
    write the new show to the result folder ``out`` (if given).

    The new show is the flown show up to ``at``; from there the lost drone brakes and descends
    (``lost_mode="descend"``) or hovers (``"hover"``), a spare takes its place (``spare``, else
    a dark drone, else none) and the others side-step where they must
    (:func:`skyform.contingency.replan.replan`; docs/method.md, "Re-planning around a lost
    drone"). Returns the :class:`~skyform.contingency.replan.Replan` (``info`` says which
    spare, ``report`` is the new show's check).

    Raises
    ------
    ReplanInputError (a ValueError)
        An unknown drone, a time outside the flight, a lit spare, a bad mode.
    ReplanError
        The show fails its own check, or the re-planned show fails the check: nothing written.
    ScenarioError, OutputError
        ``source`` is not a result folder; ``out`` cannot be written.
    """
    from skyform.contingency.replan import replan as replan_show
    from skyform.io.atomic import check_result_target
    from skyform.io.flown import save_flown

    if out is not None:
        check_result_target(out)
    flight = fly(source, progress=scaled_progress(progress, 0, 80))
    if not flight.report.safe:
        raise ReplanError(f"{source}: the show itself fails its check; not re-planning it")
    rp = replan_show(
        flight.show, flight.result.setup.obstacles, flight.limits, lost, at, spare, lost_mode
    )
    if not rp.safe:
        failed = ", ".join(c.name for c in rp.report.failed())
        raise ReplanError(
            f"no safe re-plan found for {lost} lost at t = {at:g} s (the new show fails {failed})"
        )
    if out is not None:
        save_flown(out, source, rp.show, {"replan": rp.info, "source": str(source)})
        rp.extra["written"] = str(out)
    return rp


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
        Unknown format, a file name without the format's suffix (before anything is
        computed), or a drone's trajectory over Skybrush's size limit.
    UnsafeShowError
        The show fails the safety check (or, ``with_rth``, its return-to-home plan fails its
        check) and ``force`` is False; nothing is written.

    With ``with_rth`` (``.skyc`` only) every drone's ``settings.rthPlan`` is written from
    :func:`rth`, and the plan's check is in ``report.extra["rth"]``. The files written are in
    ``report.extra["written"]``: one, or a ``.skyc`` of more than
    :data:`skyform.io.export.SKYC_DRONES_PER_FILE` drones in parts
    (:func:`skyform.io.export.skyc_paths`)."""
    from skyform.io import export as ex

    out = ex.check_target(fmt, out)
    check_overrides(overrides)
    if with_rth and fmt == "skyc":
        timing = replace(timing, brake=True)  # the show that flies with an RTH plan
    flight = _fly(source, None, scaled_progress(progress, 0, 80), timing, False, overrides)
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
        written = ex.write_skyc(
            flight.show,
            out,
            flight.limits,
            title=flight.result.scenario.name,
            progress=scaled_progress(progress, 80, 100),
            rth_plan=plan,
        )
    else:
        written = [
            ex.write_csv_zip(flight.show, out, scaled_progress(progress, 80, 100), timing.rate_hz)
        ]
    report.extra["written"] = [str(w) for w in written]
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
    with_rth: bool = False,
    **overrides,
) -> tuple[Path, SafetyReport]:
    """load -> time -> check -> the viewer page (default ``RESULT/show.html``).

    With ``with_rth`` the page also draws what return to home would fly from the time on its
    slider (:func:`rth` builds and checks the plan; the label says whether it passes)."""
    from skyform.viz import write_viewer

    if out is None:
        if not isinstance(source, str | Path):
            raise PipelineError("view: give the page's file name")
        out = Path(source) / "show.html"
    timing = replace(DEFAULT_TIMING, brake=with_rth)
    flight = fly(source, progress=progress, timing=timing, **overrides)
    paths, label = None, "return to home"
    if with_rth:
        from skyform.contingency.rth import rth_paths
        from skyform.viz.viewer import viewer_times

        plan, rep = rth(flight)
        show = flight.show
        t = viewer_times(show.duration, show.n_samples, max_frames)
        paths = rth_paths(show, plan, flight.limits, t)
        label += " (plan passes its check)" if rep.safe else " (plan FAILS its check)"
        flight.report.extra["rth"] = rep.to_dict()
    path = write_viewer(
        flight.result,
        out,
        show=flight.show,
        report=flight.report,
        max_frames=max_frames,
        max_drones=max_drones,
        rth=paths,
        rth_label=label,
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
    if result.setup.obstacles.motions:  # moving solids: the show part on the plan's clock
        lim = limits if limits is not None else result.scenario.limits
        show = _time_on_clock(result, lim, rate_hz, replace(DEFAULT_TIMING, ground=False))
    else:
        show = time_grouped(result, limits, rate_hz=rate_hz, progress=progress)
    return flight_metrics(result, show, limits)
