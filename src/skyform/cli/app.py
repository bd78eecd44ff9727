"""The ``skyform`` command line: a thin layer, one library call per command."""

from __future__ import annotations

import json
import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from skyform.analysis.parallel import ClusterError
from skyform.cli.console import LazyProgress
from skyform.cli.options import (  # fmt: skip
    LIMIT_OPTIONS,
    DronesOpt,
    FramesOpt,
    MaxAccelerationOpt,
    MaxAltitudeOpt,
    MaxSpeedXYOpt,
    MaxSpeedZOpt,
    MethodOpt,
    MinClearanceOpt,
    MinDistanceOpt,
    RateOpt,
    ResultArg,
    SchedulerOpt,
    ToleranceOpt,
    WorkersOpt,
    limit_options,
)
from skyform.io.atomic import OutputError, check_result_target
from skyform.pipeline import PipelineError, with_switches
from skyform.scenario.errors import ScenarioError
from skyform.viz.common import VizDependencyError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Collision-free 3D paths for formation drone light shows (improved APF).",
)
out = Console(soft_wrap=True)


class UserError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""


@app.command()
def run(
    scenario: Annotated[str, typer.Argument(help="a scenario file or a built-in name")],
    method: MethodOpt = None,
    out_dir: Annotated[
        Path | None, typer.Option("--out", "-o", help="write the result to this folder")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
    no_escape: Annotated[
        bool, typer.Option("--no-escape", help="improved method without the Type 1 escape")
    ] = False,
    no_weighted: Annotated[
        bool, typer.Option("--no-weighted", help="improved method without the Type 2 weighting")
    ] = False,
    no_goal_scaled: Annotated[
        bool,
        typer.Option("--no-goal-scaled", help="improved method with the traditional repulsion"),
    ] = False,
    no_safety: Annotated[
        bool, typer.Option("--no-safety", help="without the safety layer (ours)")
    ] = False,
    paper_only: Annotated[
        bool, typer.Option("--paper-only", help="the paper's bare loop: every addition of ours off")
    ] = False,
) -> None:
    """Plan a scenario (or a show: a file with a `scenes` key) and report its metrics."""
    from skyform.apf.planner import plan
    from skyform.cli.summary import run_summary
    from skyform.io.results import save_result
    from skyform.pipeline import plan_flight_metrics
    from skyform.scenario.load import scenario_from_data
    from skyform.show.model import is_show_data, read_show_or_scenario

    data, source, base = read_show_or_scenario(scenario)
    if is_show_data(data):
        from skyform.cli.run_show import run_show

        run_show(data, source, base, method, out_dir, as_json, no_escape, no_weighted,
                 no_goal_scaled, out, LazyProgress, no_safety, paper_only)  # fmt: skip
        return
    scn = with_switches(
        scenario_from_data(data, source), no_escape=no_escape, no_weighted=no_weighted,
        no_goal_scaled=no_goal_scaled, no_safety=no_safety, paper_only=paper_only,
    )  # fmt: skip
    if out_dir is not None:
        check_result_target(out_dir)
    with LazyProgress(f"planning {scn.name}") as bar:
        result = plan(scn, method, progress=bar)
    if out_dir is not None:
        save_result(result, out_dir)
    with LazyProgress(f"timing {scn.name}") as bar:
        m = {**result.metrics, **plan_flight_metrics(result, progress=bar)}
    if as_json:
        print(json.dumps(m))
        return
    for line in run_summary(m):
        out.print(line)
    if out_dir is not None:
        out.print(f"  wrote {out_dir}")


@app.command()
def compare(
    suite: Annotated[str, typer.Option("--suite", help="seed-10x5 or seed-50")] = "seed-10x5",
    runs: Annotated[int, typer.Option("--runs", min=1, max=10000, help="shows")] = 20,
    seed: Annotated[int, typer.Option("--seed", min=0, help="the suite's seed")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
    out_dir: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="write compare.json and runs.csv (one row per show)"),
    ] = None,
    save_scenarios: Annotated[
        Path | None,
        typer.Option("--save-scenarios", help="write each generated scenario as YAML here"),
    ] = None,
    collision_distance: Annotated[
        float, typer.Option("--collision-distance", help="a pair closer than this collides [m]")
    ] = 1.0,
    ablation: Annotated[
        bool,
        typer.Option(
            "--ablation/--no-ablation",
            help="also the improved method part by part (repulsion only; + Type 1 escape)",
        ),
    ] = True,
    check: Annotated[
        bool,
        typer.Option("--check/--no-check", help="time and check every show (skyform check)"),
    ] = True,
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
) -> None:
    """Plan traditional and improved on the same generated scenarios; print the paper's table."""
    from skyform.cli.analysis import run_compare_command

    run_compare_command(
        suite, runs, seed, collision_distance, ablation, check, workers, scheduler,
        out_dir, save_scenarios, as_json, out,
    )  # fmt: skip


@app.command()
def sweep(
    sweep_file: Annotated[Path, typer.Argument(help="a sweep file (YAML): suite, methods, axes")],
    out_dir: Annotated[Path, typer.Option("--out", "-o", help="the sweep's folder")],
    resume: Annotated[
        bool, typer.Option("--resume", help="continue the sweep this folder holds")
    ] = False,
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
) -> None:
    """Plan a suite at every point of a parameter grid; rows, a summary per point, heat maps."""
    from skyform.cli.analysis import run_sweep_command

    run_sweep_command(sweep_file, out_dir, resume, workers, scheduler, out)


# --- check, export, view: one pipeline (load -> time -> check -> write) -----------------------


@app.command()
def check(
    result_dir: ResultArg,
    min_distance: MinDistanceOpt = None,
    min_clearance: MinClearanceOpt = None,
    max_altitude: MaxAltitudeOpt = None,
    max_speed_xy: MaxSpeedXYOpt = None,
    max_speed_z: MaxSpeedZOpt = None,
    max_acceleration: MaxAccelerationOpt = None,
    rate: RateOpt = 5.0,
    tolerance: ToleranceOpt = 0.05,
    rth: Annotated[
        bool,
        typer.Option("--rth", help="also the return-to-home plan from every second (ours)"),
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
) -> None:
    """Time a result and check what would fly (takeoff to landing, the exported curve).
    With --rth, also build the return-to-home plan and check it from every trigger moment.
    Exit 0 when safe, 1 when not."""
    from skyform import pipeline
    from skyform.cli.summary import rth_summary

    lim = pipeline.check_overrides(limit_options(locals()), LIMIT_OPTIONS)
    with LazyProgress(f"checking {result_dir}") as bar:
        timing = pipeline.TimingOptions(rate_hz=rate, fit_tolerance_m=tolerance, brake=rth)
        flight = pipeline.fly(result_dir, None, bar, timing, **lim)
    report = flight.report
    rth_report = None
    if rth:
        with LazyProgress(f"return-to-home plan of {result_dir}") as bar:
            _, rth_report = pipeline.rth(flight)
    safe = report.safe and (rth_report is None or rth_report.safe)
    if as_json:
        extra = {"rth": rth_report.to_dict()} if rth_report is not None else {}
        print(json.dumps({**report.to_dict(), **report.extra.get("flight", {}), **extra}))
    else:
        for line in report.summary_lines():
            out.print(line, markup=False, highlight=False)
        brake = report.extra.get("brake", {})
        if brake.get("used"):
            out.print(
                "slowed for the return to home (beside walls, and where two stops close in): "
                f"{brake['duration_s']:.1f} s -> {report.duration:.1f} s "
                f"(+{brake['added_s']:.2f} s)",
                markup=False,
                highlight=False,
            )
        if rth_report is not None:
            for line in rth_summary(rth_report):
                out.print(line, markup=False, highlight=False)
    raise typer.Exit(0 if safe else 1)


class ExportFormat(StrEnum):
    skyc = "skyc"
    csv = "csv"


@app.command()
def export(
    result_dir: ResultArg,
    output: Annotated[
        Path, typer.Option("--output", "-o", help="file to write (.skyc, or .zip for csv)")
    ],
    fmt: Annotated[
        ExportFormat | None,
        typer.Option("--format", "-f", help="skyc or csv (default: from the output's suffix)"),
    ] = None,
    force: Annotated[
        bool,
        typer.Option("--force", help="write even if unsafe or over Skybrush's size limit"),
    ] = False,
    min_distance: MinDistanceOpt = None,
    min_clearance: MinClearanceOpt = None,
    max_altitude: MaxAltitudeOpt = None,
    max_speed_xy: MaxSpeedXYOpt = None,
    max_speed_z: MaxSpeedZOpt = None,
    max_acceleration: MaxAccelerationOpt = None,
    rate: RateOpt = 5.0,
    tolerance: ToleranceOpt = 0.05,
    rth: Annotated[
        bool,
        typer.Option("--rth", help="write each drone's return-to-home plan (.skyc; ours)"),
    ] = False,
) -> None:
    """Write a checked show as a Skybrush .skyc or a ZIP of per-drone CSV files.

    A show that fails the safety check (with --rth: or whose return-to-home plan fails its
    check), or a .skyc drone over 65,535 bytes in Skybrush's binary trajectory encoding, is
    refused (exit 1, nothing written) unless --force.
    """
    from skyform import pipeline
    from skyform.io.export import ExportError, TooLargeError, UnsafeShowError

    lim = limit_options(locals())
    pipeline.check_overrides(lim, LIMIT_OPTIONS)
    if fmt is None:
        by_suffix = {".skyc": ExportFormat.skyc, ".zip": ExportFormat.csv}
        fmt = by_suffix.get(output.suffix.lower())
        if fmt is None:
            raise UserError(
                f"--format: not given, and {output} ends in neither .skyc nor .zip "
                "(give --format skyc or --format csv)"
            )
    try:
        with LazyProgress(f"exporting {result_dir}") as bar:
            timing = pipeline.TimingOptions(rate_hz=rate, fit_tolerance_m=tolerance)
            report = pipeline.export(
                result_dir, fmt.value, output, force, bar, timing, with_rth=rth, **lim
            )
    except ExportError as e:
        raise UserError(str(e)) from None
    except (UnsafeShowError, TooLargeError) as e:
        lines = e.report.summary_lines(max_violations=10)[1:] if hasattr(e, "report") else []
        print(*lines, f"skyform: refused: {e} (use --force to write it anyway)", sep="\n",
              file=sys.stderr)  # fmt: skip
        raise typer.Exit(1) from None
    state = "safe" if report.safe else "UNSAFE, written because of --force"
    files = report.extra["written"]
    parts = f" as {len(files)} files, one per console: {', '.join(files)}" if len(files) > 1 else ""
    out.print(f"wrote {output}{parts} ({report.drones} drones, {report.duration:.1f} s, {state})")


@app.command()
def scenarios() -> None:
    """List the built-in scenarios."""
    from skyform.scenario.catalog import builtin_summaries

    for name, first in builtin_summaries():
        print(f"{name:<20} {first}")


@app.command()
def plot(
    result_dir: ResultArg,
    out_dir: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="folder for the PNGs (default RESULT/plots)"),
    ] = None,
    min_distance: Annotated[
        float | None, typer.Option("--min-distance", min=0.0, help="limit drawn [m]")
    ] = None,
    max_paths: Annotated[
        int, typer.Option("--max-paths", min=1, help="draw at most this many paths")
    ] = 300,
) -> None:
    """Write PNG pictures: 3D view, top view, distance to goal, minimum separation."""
    from skyform.io.results import load_result
    from skyform.viz import plot_result

    result = load_result(result_dir)
    target = out_dir if out_dir is not None else result_dir / "plots"
    if target.exists() and not target.is_dir():
        raise UserError(f"{target}: exists and is not a folder")
    if min_distance is None:
        min_distance = result.scenario.limits.min_distance
    for path in plot_result(result, target, min_distance=min_distance, max_paths=max_paths):
        print(path)


@app.command()
def animate(
    result_dir: ResultArg,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="the GIF (default RESULT/show.gif)")
    ] = None,
    fps: Annotated[int, typer.Option("--fps", min=1, max=50, help="frames per second")] = 10,
    max_frames: FramesOpt = 150,
    max_drones: DronesOpt = 3000,
    mp4: Annotated[
        bool, typer.Option("--mp4/--no-mp4", help="also write an MP4 where ffmpeg is installed")
    ] = True,
) -> None:
    """Write an animated GIF of the timed show (and an MP4 where ffmpeg is installed)."""
    from skyform.io.results import load_result
    from skyform.pipeline import time_plan
    from skyform.viz import animate_result

    target = out if out is not None else result_dir / "show.gif"
    if target.suffix.lower() != ".gif":
        raise UserError(f"{target}: the animation's file name must end in .gif")
    result = load_result(result_dir)
    with LazyProgress(f"timing {result.scenario.name}") as bar:
        show = time_plan(result, progress=bar)
    with LazyProgress(f"animating {result.scenario.name}") as bar:
        written = animate_result(
            result, target, fps=fps, max_frames=max_frames, max_drones=max_drones, mp4=mp4,
            show=show, progress=bar,
        )  # fmt: skip
    print(*written, sep="\n")
    if mp4 and len(written) == 1:
        print("no MP4: ffmpeg is not installed", file=sys.stderr)


@app.command()
def view(
    result_dir: ResultArg,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="the HTML page (default RESULT/show.html)")
    ] = None,
    min_distance: MinDistanceOpt = None,
    max_altitude: MaxAltitudeOpt = None,
    max_frames: Annotated[
        int, typer.Option("--max-frames", min=2, max=2000, help="at most this many frames")
    ] = 120,
    max_drones: DronesOpt = 1000,
    rth: Annotated[
        bool,
        typer.Option("--rth", help="also draw what return to home would fly (ours)"),
    ] = False,
) -> None:
    """Write the interactive viewer: one HTML file that works offline, with the safety verdict.
    With --rth it also draws what return to home would fly from the time on its slider."""
    from skyform import pipeline

    lim = pipeline.check_overrides(limit_options(locals()), LIMIT_OPTIONS)
    with LazyProgress(f"viewing {result_dir}") as bar:
        path, report = pipeline.view(
            result_dir, out, max_frames=max_frames, max_drones=max_drones, progress=bar,
            with_rth=rth, **lim,
        )  # fmt: skip
    print(path)
    print(report.summary_lines()[0], file=sys.stderr)


class LostMode(StrEnum):
    descend = "descend"
    hover = "hover"


@app.command()
def replan(
    result_dir: ResultArg,
    lost: Annotated[str, typer.Option("--lost", help="the name of the drone that is lost")],
    at: Annotated[float, typer.Option("--at", help="when it is lost [s from the takeoff]")],
    out_dir: Annotated[Path, typer.Option("--out", "-o", help="the new show's result folder")],
    spare: Annotated[
        str | None, typer.Option("--spare", help="the drone that takes its place (dark at T)")
    ] = None,
    lost_mode: Annotated[
        LostMode, typer.Option("--lost-mode", help="the lost drone descends, or hovers")
    ] = LostMode.descend,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
) -> None:
    """Re-plan a show around a drone lost at T (ours): identical up to T, the lost drone
    brakes and descends (or hovers), a spare takes its place, the others step aside where they
    must; the new show must pass the check. Exit 0 when written, 1 when no safe re-plan."""
    from skyform import pipeline
    from skyform.contingency.replan import ReplanInputError

    try:
        with LazyProgress(f"re-planning {result_dir}") as bar:
            rp = pipeline.replan(
                result_dir, lost, at, spare=spare, lost_mode=lost_mode.value, out=out_dir,
                progress=bar,
            )  # fmt: skip
    except ReplanInputError as e:
        raise UserError(f"{result_dir}: {e}") from None
    except pipeline.ReplanError as e:
        print(f"skyform: {e}; nothing written", file=sys.stderr)
        raise typer.Exit(1) from None
    info = rp.info
    if as_json:
        print(json.dumps({"replan": info, **rp.report.to_dict(), "written": str(out_dir)}))
        return
    stop = "descends to the ground" if info["mode"] == "descend" else "hovers where it stops"
    if info.get("descent_moved_m"):
        stop = f"moves {info['descent_moved_m']:.1f} m level (a solid below) and {stop}"
    line = (
        f"{info['lost']} lost at t = {info['at_s']:g} s: brakes {info['brake_m']:.2f} m in "
        f"{info['brake_s']:.2f} s, then {stop}"
    )
    if info["landed_s"] is not None:
        line += f" (on the ground at t = {info['landed_s']:.1f} s)"
    out.print(line, markup=False, highlight=False)
    if info["spare"] is not None:
        out.print(
            f"spare: {info['spare']} ({info['spare_rule']}) takes its place from t = "
            f"{info['join_s']:.1f} s",
            markup=False, highlight=False,
        )  # fmt: skip
    else:
        why = "" if info["spare_rule"] == "none" else f" ({info['spare_rule']})"
        out.print(f"spare: none{why}: the formations go on one point short",
                  markup=False, highlight=False)  # fmt: skip
    moved = info["stepped_aside"]
    out.print(f"{len(moved)} other drones step aside" + (f": {', '.join(moved)}" if moved else ""),
              markup=False, highlight=False)  # fmt: skip
    slowed = info.get("slowed") or []
    if slowed:
        back = info["slowed_caught_up_s"]
        out.print(
            f"{len(slowed)} drones slow down along their paths, {info['slowed_lag_s']:.2f} s late"
            + (f" until t = {back:.1f} s" if back is not None else " to the end")
            + f": {', '.join(slowed)}",
            markup=False, highlight=False,
        )  # fmt: skip
    out.print(f"computed in {info['compute_s']:.3f} s, checked in {info['check_s']:.2f} s",
              markup=False, highlight=False)  # fmt: skip
    out.print(rp.report.summary_lines()[0], markup=False, highlight=False)
    out.print(f"  wrote {out_dir}", markup=False, highlight=False)


def main(argv: list[str] | None = None) -> None:
    """Entry point: every user error is one line on stderr and exit status 2; SIGINT (Ctrl-C)
    exits 130, SIGTERM 143, SIGHUP 129, each with one line, after removing temporary output."""
    from skyform.cli.console import run_guarded

    errors = (
        ScenarioError, OutputError, UserError, PipelineError, VizDependencyError, ClusterError,
    )  # fmt: skip
    run_guarded(app, sys.argv[1:] if argv is None else argv, errors)
