"""The ``skyform`` command line: a thin layer, one library call per command."""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from .atomic import OutputError, check_result_target
from .params import Method
from .scenario import ScenarioError, builtin_names, builtin_text, one_line
from .viz._common import VizDependencyError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Collision-free 3D paths for formation drone light shows (improved APF).",
)
# typer >= 0.24 vendors its own click; reach its exception classes through typer's names.
_UsageError = typer.BadParameter.__mro__[1]
_ClickException = _UsageError.__mro__[1]
err = Console(stderr=True)
out = Console(soft_wrap=True)


class UserError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""


class LazyProgress:
    """A rich progress bar on stderr that only appears once work has taken over a second."""

    def __init__(self, label: str, delay: float = 1.0):
        self.label, self.delay, self.t0 = label, delay, time.perf_counter()
        self.bar = None
        self.task = None

    def __call__(self, done: int, total: int, extra: int | None = None) -> None:
        if self.bar is None:
            # Not on a terminal (a pipe, a log file) the bar cannot redraw; rich would only
            # leave an empty line on stderr when it stops.
            if time.perf_counter() - self.t0 < self.delay or not err.is_terminal:
                return
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self.bar = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total}"),
                TextColumn("{task.fields[extra]}"),
                TimeElapsedColumn(),
                console=err,
                transient=True,
            )
            self.bar.start()
            self.task = self.bar.add_task(self.label, total=total, extra="")
        label = f"arrived {extra}" if extra is not None else ""
        self.bar.update(self.task, completed=done, total=total, extra=label)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def with_switches(
    scn, no_escape: bool, no_weighted: bool, no_goal_scaled: bool, no_safety: bool = False
):
    """The scenario with the improved method's parts (and the safety layer) switched off as
    asked."""
    off = {
        k: False
        for k, flag in (
            ("escape", no_escape),
            ("weighted", no_weighted),
            ("goal_scaled", no_goal_scaled),
            ("safety", no_safety),
        )
        if flag
    }
    if not off:
        return scn
    return scn.model_copy(update={"params": scn.params.model_copy(update=off)})


MethodOpt = Annotated[
    Method | None,
    typer.Option("--method", "-m", help="traditional or improved (default: the scenario's)"),
]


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
        bool, typer.Option("--no-safety", help="without the safety layer (the paper's bare loop)")
    ] = False,
) -> None:
    """Plan a scenario (or a show: a file with a `scenes` key) and report its metrics."""
    from .planner import plan
    from .results import save_result
    from .scenario import scenario_from_data
    from .show.model import is_show_data, read_show_or_scenario

    data, source, base = read_show_or_scenario(scenario)
    if is_show_data(data):
        from .show.run import run_show

        run_show(data, source, base, method, out_dir, as_json, no_escape, no_weighted,
                 no_goal_scaled, out, LazyProgress, no_safety)  # fmt: skip
        return
    scn = with_switches(
        scenario_from_data(data, source), no_escape, no_weighted, no_goal_scaled, no_safety
    )
    if out_dir is not None:
        check_result_target(out_dir)
    with LazyProgress(f"planning {scn.name}") as bar:
        result = plan(scn, method, progress=bar)
    if out_dir is not None:
        save_result(result, out_dir)
    m = result.metrics
    if as_json:
        print(json.dumps(m))
        return
    verdict = "all arrived" if m["reached"] == m["drones"] else "NOT all arrived"
    out.print(
        f"[bold]{m['scenario']}[/] ({m['method']}): {m['reached']}/{m['drones']} drones "
        f"reached their goals ({verdict}) in {m['iterations']} iterations"
    )
    out.print(
        f"  mean path {m['mean_path_length_m']} m, min separation {m['min_separation_m']} m, "
        f"min obstacle clearance {m['min_obstacle_clearance_m']} m, "
        f"local minima {m['local_minima']}, {m['step_time_ms']} ms/step"
    )
    lim = f"{m['min_distance_limit_m']:g} m apart, {m['min_clearance_limit_m']:g} m from solids"
    if m["safe"]:
        out.print(
            f"  [green]safe[/] as planned ({lim}): closest approach "
            f"{m['min_separation_continuous_m']} m between iterations, "
            f"layer interventions {m['safety_interventions']}"
        )
    else:
        wp, wc = m["worst_pair"], m["worst_clearance"]
        why = []
        if wp is not None and (m["min_separation_continuous_m"] or 0) < m["min_distance_limit_m"]:
            why.append(
                f"{wp[0]} and {wp[1]} come within {m['min_separation_continuous_m']} m "
                f"between iterations {wp[2]} and {wp[2] + 1}"
            )
        clr = m["min_clearance_continuous_m"]
        if wc is not None and clr is not None and clr < m["min_clearance_limit_m"]:
            why.append(
                f"{wc[0]} comes within {clr} m of obstacles[{wc[1]}] between iterations "
                f"{wc[2]} and {wc[2] + 1}"
            )
        if m["min_altitude_m"] is not None and m["min_altitude_m"] < 0:
            why.append(f"a drone goes below the ground (z = {m['min_altitude_m']} m)")
        out.print(f"  [red]NOT safe[/] as planned ({lim}): " + "; ".join(why))
    if out_dir is not None:
        out.print(f"  wrote {out_dir}")


_COMPARE_ROWS = (
    # key, label, format, paper claim (traditional -> improved)
    ("reachability", "target reachability", lambda v: f"{100 * v:.1f} %", "70 % -> 98 %"),
    ("local_minima_per_show", "local minima per show", "{:.2f}".format, "15 -> 2"),
    ("type1_minima_per_show", "  of which Type 1", "{:.2f}".format, ""),
    ("type2_minima_per_show", "  of which Type 2", "{:.2f}".format, ""),
    ("mean_path_length_m", "mean path length", "{:.1f} m".format, "120 -> 110 m"),
    ("mean_path_length_arrived_m", "  of the drones that arrived", "{:.1f} m".format, ""),
    ("step_time_ms", "computation time per step", "{:.3f} ms".format, "5 -> 6 ms"),
    ("reversals_per_drone", "heading reversals per drone", "{:.2f}".format, "oscillation -30 %"),
    ("turning_rad", "total turning per drone", "{:.2f} rad".format, "oscillation -30 %"),
    ("min_separation_m", "min separation (any show)", "{:.2f} m".format, ""),
    ("shows_with_collision", "shows with a pair < {cd:g} m", None, ""),
    ("shows_all_arrived", "shows where all arrived", None, ""),
    ("min_obstacle_clearance_m", "min obstacle clearance", "{:.2f} m".format, ""),
    ("shows_inside_obstacle", "shows entering a solid", None, ""),
)


def _change(key: str, a, b) -> str:
    if a is None or b is None:
        return ""
    if key == "reachability":
        return f"{100 * (b - a):+.1f} pp"
    if key in ("shows_with_collision", "shows_all_arrived", "shows_inside_obstacle"):
        return f"{b - a:+d}"
    if key in ("min_separation_m", "min_obstacle_clearance_m"):
        return f"{b - a:+.2f} m"
    return f"{100 * (b - a) / a:+.0f} %" if a else ""


def compare_table(summary: dict):
    """A rich Table of a :func:`skyform.compare.compare` summary."""
    from rich.table import Table

    from .compare import CONFIGS

    cols = {**summary.get("ablations", {}), **summary["methods"]}
    order = [c for c in CONFIGS if c.key in cols]
    parts = "repulsion_only" in cols  # the improved method part by part
    t = Table(
        title=f"{summary['suite']}: {summary['runs']} shows, seed {summary['seed']}",
        title_justify="left",
    )
    t.add_column("metric")
    for c in order:
        t.add_column(c.label if parts or c.key != "improved" else "improved", justify="right")
    t.add_column("improved vs traditional", justify="right")
    t.add_column("paper", justify="right")
    cd = summary["collision_distance_m"]
    for key, label, fmt, paper in _COMPARE_ROWS:
        cells = []
        for c in order:
            v = cols[c.key].get(key)
            if v is None:
                cells.append("-")
            elif fmt is None:
                cells.append(f"{v} / {cols[c.key]['shows']}")
            else:
                cells.append(fmt(v))
        m = summary["methods"]
        ch = ""
        if "traditional" in m and "improved" in m:
            ch = _change(key, m["traditional"].get(key), m["improved"].get(key))
        t.add_row(label.format(cd=cd), *cells, ch, paper)
    return t


def _compare_progress():
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("[bold]comparing"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TextColumn("{task.fields[what]}"),
        TimeElapsedColumn(),
        console=err,
        transient=True,
    )


def _write_compare(out_dir: Path, summary: dict) -> None:
    import csv

    from .atomic import atomic_dir

    with atomic_dir(out_dir, marker="compare.json") as tmp:
        (tmp / "compare.json").write_text(json.dumps(summary, indent=2) + "\n")
        rows = [{"config": key, **rec} for key, recs in summary["records"].items() for rec in recs]
        with open(tmp / "runs.csv", "w", newline="") as fh:
            if rows:
                w = csv.DictWriter(fh, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)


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
) -> None:
    """Plan traditional and improved on the same generated scenarios; print the paper's table."""
    import math

    import yaml

    from .atomic import atomic_file
    from .compare import CONFIGS, METHODS
    from .compare import compare as run_compare
    from .suites import suite_names

    if suite not in suite_names():
        raise UserError(f"--suite: unknown suite {suite!r} (known: {', '.join(suite_names())})")
    if not (math.isfinite(collision_distance) and collision_distance > 0):
        raise UserError(f"--collision-distance: must be > 0 m, got {collision_distance:g}")
    if out_dir is not None:
        check_result_target(out_dir, marker="compare.json")
    if save_scenarios is not None:
        if save_scenarios.exists() and not save_scenarios.is_dir():
            raise UserError(f"--save-scenarios: {save_scenarios}: exists and is not a folder")
        parent = save_scenarios.parent if str(save_scenarios.parent) else Path(".")
        if not parent.is_dir():
            raise UserError(f"--save-scenarios: {save_scenarios}: folder {parent} does not exist")
        save_scenarios.mkdir(exist_ok=True)

    def save(scn) -> None:
        if save_scenarios is None:
            return
        head = (
            f"# skyform compare --suite {suite} --seed {seed}: {scn.name}\n"
            f"# rerun: skyform run {scn.name}.yaml --method traditional|improved\n"
        )
        with atomic_file(save_scenarios / f"{scn.name}.yaml") as fh:
            fh.write(head + yaml.safe_dump(scn.to_dict(), sort_keys=False, default_flow_style=None))

    configs = CONFIGS if ablation else tuple(c for c in CONFIGS if c.key in METHODS)
    with _compare_progress() as bar:
        task = bar.add_task("compare", total=runs * len(configs), what="")

        def progress(done: int, total: int, what: str) -> None:
            bar.update(task, completed=done, total=total, what=what)

        summary = run_compare(suite, runs, seed, collision_distance, configs, progress, save)
    if out_dir is not None:
        _write_compare(out_dir, summary)
    if as_json:
        print(json.dumps({k: v for k, v in summary.items() if k != "records"}))
        return
    # a pipe or a file gets the whole table on one line per row; a terminal gets its width
    wide = out if out.is_terminal else Console(width=160)
    wide.print(compare_table(summary))
    out.print(
        f"same scenarios and the same Params (the paper's table) for every column; "
        f"reproduce: skyform compare --suite {suite} --runs {runs} --seed {seed}"
    )
    if out_dir is not None:
        out.print(f"  wrote {out_dir}")
    if save_scenarios is not None:
        out.print(f"  scenarios in {save_scenarios}")


def _top_level_description(text: str, yaml) -> str:
    """The top-level ``description`` of a scenario file, read from the parser's event stream
    (nothing is constructed), stopping there: a 10,000-drone file need not be parsed whole."""
    depth, is_key, want = 0, False, False
    for ev in yaml.parse(text, Loader=yaml.SafeLoader):
        if isinstance(ev, yaml.ScalarEvent) and depth == 1:
            if want:
                return ev.value
            if is_key and ev.value == "description":
                want = True
            is_key = not is_key
        elif isinstance(ev, yaml.CollectionStartEvent):
            if want:
                return ""
            if depth == 1:
                is_key = True  # the collection is a value; a key comes next
            depth += 1
        elif isinstance(ev, yaml.CollectionEndEvent):
            depth -= 1
            if depth == 0:
                break
        if depth == 1 and isinstance(ev, yaml.MappingStartEvent):
            is_key = True
    return ""


# --- check and export (timing, safety, export) ----------------------------------------------

ResultArg = Annotated[Path, typer.Argument(help="a result folder written by skyform run --out")]
_LIMIT_OPTS = {
    "min_distance": "--min-distance",
    "min_clearance": "--min-clearance",
    "max_altitude": "--max-altitude",
    "max_speed_xy": "--max-speed-xy",
    "max_speed_z": "--max-speed-z",
    "max_acceleration": "--max-acceleration",
}
MinDistanceOpt = Annotated[
    float | None,
    typer.Option("--min-distance", help="smallest drone-drone distance, m (default 2)"),
]
MinClearanceOpt = Annotated[
    float | None,
    typer.Option(
        "--min-clearance", help="smallest distance to an obstacle's solid, m (default 0.2)"
    ),
]
MaxAltitudeOpt = Annotated[
    float | None, typer.Option("--max-altitude", help="highest Z, m (default 150)")
]
MaxSpeedXYOpt = Annotated[
    float | None, typer.Option("--max-speed-xy", help="m/s (default: the scenario's limits, 8)")
]
MaxSpeedZOpt = Annotated[
    float | None, typer.Option("--max-speed-z", help="m/s (default: the scenario's limits, 3)")
]
MaxAccelerationOpt = Annotated[
    float | None,
    typer.Option("--max-acceleration", help="m/s^2 (default: the scenario's limits, 4)"),
]
RateOpt = Annotated[float, typer.Option("--rate", help="samples per second of the timed show")]


def _limit_overrides(**values) -> dict:
    """Validate the limit options one by one, so an error names the option."""
    from pydantic import ValidationError

    from .safety import SafetyLimits

    for key, v in values.items():
        if v is None:
            continue
        try:
            SafetyLimits(**{key: v})
        except ValidationError as e:
            msg = e.errors(include_url=False)[0]["msg"]
            raise UserError(f"{_LIMIT_OPTS[key]}: {msg[0].lower()}{msg[1:]}, got {v!r}") from None
    return values


def _check_rate(rate: float) -> None:
    if not (rate > 0 and rate <= 100):
        raise UserError(f"--rate: must be > 0 and <= 100 samples per second, got {rate!r}")


def _print_report(report, console: Console) -> None:
    from rich.table import Table

    from .safety import _where

    verdict = "[bold green]SAFE[/]" if report.safe else "[bold red]UNSAFE[/]"
    console.print(
        f"{verdict}: {report.drones} drones, {report.duration:.1f} s, {report.samples} samples "
        f"(checked in {report.elapsed_s:.2f} s)"
    )
    table = Table(show_edge=False)
    for col in ("check", "", "worst", "limit", "where"):
        table.add_column(col)
    for c in report.checks:
        worst = "-" if c.worst is None else f"{c.worst:.3f} {c.unit}"
        op = ">=" if c.kind == "min" else "<="
        table.add_row(
            c.name,
            "[green]ok[/]" if c.ok else "[red]FAIL[/]",
            worst,
            f"{op} {c.limit:g} {c.unit}",
            _where(c) + (f" [{c.violations} intervals]" if c.violations else ""),
        )
    console.print(table)
    units = {c.name: c.unit for c in report.checks}
    shown = report.violations[:20]
    for v in shown:
        console.print("  " + v.line(units.get(v.check, "")), markup=False, highlight=False)
    if report.total_violations > len(shown):
        console.print(f"  ... and {report.total_violations - len(shown)} more (see --json)")
    for s in report.extra.get("scenes", []):  # a show: the tightest moment of each scene
        sep = s["min_separation_m"]
        cl = s["min_clearance_m"]
        console.print(
            f"  {s['segment']:16} {s['start_s']:7.1f}-{s['end_s']:7.1f} s  closest pair "
            + (f"{sep:.2f} m ({' and '.join(s['separation_drones'])}, t = "
               f"{s['separation_time_s']:.1f} s)" if sep is not None else "-")
            + (f", obstacle clearance {cl:.2f} m ({s['clearance_drone']}, t = "
               f"{s['clearance_time_s']:.1f} s)" if cl is not None else ""),
            markup=False, highlight=False,
        )  # fmt: skip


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
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
) -> None:
    """Time a result and check what would fly. Exit 0 when safe, 1 when not."""
    from .safety import check_folder

    _check_rate(rate)
    overrides = _limit_overrides(
        min_distance=min_distance,
        min_clearance=min_clearance,
        max_altitude=max_altitude,
        max_speed_xy=max_speed_xy,
        max_speed_z=max_speed_z,
        max_acceleration=max_acceleration,
    )
    with LazyProgress(f"checking {result_dir}") as bar:
        _, report = check_folder(result_dir, rate_hz=rate, progress=bar, **overrides)
    if as_json:
        print(json.dumps(report.to_dict()))
    else:
        _print_report(report, out)
    raise typer.Exit(0 if report.safe else 1)


class ExportFormat(StrEnum):
    skyc = "skyc"
    csv = "csv"


@app.command()
def export(
    result_dir: ResultArg,
    fmt: Annotated[ExportFormat, typer.Option("--format", "-f", help="skyc or csv")],
    output: Annotated[
        Path, typer.Option("--output", "-o", help="file to write (.skyc, or .zip for csv)")
    ],
    force: Annotated[
        bool, typer.Option("--force", help="write even if the show fails the safety check")
    ] = False,
    min_distance: MinDistanceOpt = None,
    min_clearance: MinClearanceOpt = None,
    max_altitude: MaxAltitudeOpt = None,
    max_speed_xy: MaxSpeedXYOpt = None,
    max_speed_z: MaxSpeedZOpt = None,
    max_acceleration: MaxAccelerationOpt = None,
    rate: RateOpt = 5.0,
) -> None:
    """Write a checked show as a Skybrush .skyc or a ZIP of per-drone CSV files.

    A show that fails the safety check is refused (exit 1, nothing written) unless --force.
    """
    from .export import ExportError, UnsafeShowError, export_folder

    _check_rate(rate)
    overrides = _limit_overrides(
        min_distance=min_distance,
        min_clearance=min_clearance,
        max_altitude=max_altitude,
        max_speed_xy=max_speed_xy,
        max_speed_z=max_speed_z,
        max_acceleration=max_acceleration,
    )
    try:
        with LazyProgress(f"exporting {result_dir}") as bar:
            report = export_folder(
                result_dir, fmt.value, output, force=force, rate_hz=rate, progress=bar, **overrides
            )
    except ExportError as e:
        raise UserError(str(e)) from None
    except UnsafeShowError as e:
        for line in e.report.summary_lines(max_violations=10)[1:]:
            print(line, file=sys.stderr)
        print(f"skyform: refused: {e} (use --force to write it anyway)", file=sys.stderr)
        raise typer.Exit(1) from None
    state = "safe" if report.safe else "UNSAFE, written because of --force"
    out.print(f"wrote {output} ({report.drones} drones, {report.duration:.1f} s, {state})")


@app.command()
def scenarios() -> None:
    """List the built-in scenarios."""
    import yaml

    for name in builtin_names():
        desc = _top_level_description(builtin_text(name), yaml)
        first = " ".join(desc.split()).split(": ")[0].split(". ")[0]
        print(f"{name:<20} {first}")


def _timed(result, label: str = "timing"):
    from .timing import time_result

    with LazyProgress(f"{label} {result.scenario.name}") as bar:
        return time_result(result, progress=bar)


@app.command()
def plot(
    result_dir: ResultArg,
    out_dir: Annotated[
        Path | None, typer.Option("--out", "-o", help="folder for the PNGs (default RESULT/plots)")
    ] = None,
    min_distance: Annotated[
        float | None,
        typer.Option("--min-distance", min=0.0, help="separation limit drawn [m] (default 2)"),
    ] = None,
    max_paths: Annotated[
        int, typer.Option("--max-paths", min=1, help="draw at most this many drones' paths")
    ] = 300,
) -> None:
    """Write PNG pictures: 3D view, top view, distance to goal, minimum separation."""
    from .results import load_result
    from .viz import plot_result

    result = load_result(result_dir)
    target = out_dir if out_dir is not None else result_dir / "plots"
    if target.exists() and not target.is_dir():
        raise UserError(f"{target}: exists and is not a folder")
    for path in plot_result(result, target, min_distance=min_distance, max_paths=max_paths):
        print(path)


@app.command()
def animate(
    result_dir: ResultArg,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="the GIF (default RESULT/show.gif)")
    ] = None,
    fps: Annotated[int, typer.Option("--fps", min=1, max=50, help="frames per second")] = 10,
    max_frames: Annotated[
        int, typer.Option("--max-frames", min=2, max=5000, help="at most this many frames")
    ] = 150,
    max_drones: Annotated[
        int, typer.Option("--max-drones", min=1, help="draw at most this many drones")
    ] = 3000,
    mp4: Annotated[
        bool, typer.Option("--mp4/--no-mp4", help="also write an MP4 where ffmpeg is installed")
    ] = True,
) -> None:
    """Write an animated GIF of the timed show (and an MP4 where ffmpeg is installed)."""
    from .results import load_result
    from .viz import animate_result

    target = out if out is not None else result_dir / "show.gif"
    if target.suffix.lower() != ".gif":
        raise UserError(f"{target}: the animation's file name must end in .gif")
    result = load_result(result_dir)
    show = _timed(result)
    with LazyProgress(f"animating {result.scenario.name}") as bar:
        written = animate_result(
            result,
            target,
            fps=fps,
            max_frames=max_frames,
            max_drones=max_drones,
            mp4=mp4,
            show=show,
            progress=bar,
        )
    for path in written:
        print(path)
    if mp4 and len(written) == 1:
        print("no MP4: ffmpeg is not installed", file=sys.stderr)


@app.command()
def view(
    result_dir: ResultArg,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="the HTML page (default RESULT/show.html)")
    ] = None,
    min_distance: Annotated[
        float | None, typer.Option("--min-distance", help="for the verdict [m] (default 2)")
    ] = None,
    max_altitude: Annotated[
        float | None, typer.Option("--max-altitude", help="for the verdict [m] (default 150)")
    ] = None,
    max_frames: Annotated[
        int, typer.Option("--max-frames", min=2, max=2000, help="at most this many frames")
    ] = 120,
    max_drones: Annotated[
        int, typer.Option("--max-drones", min=1, help="draw at most this many drones")
    ] = 1000,
) -> None:
    """Write the interactive viewer: one HTML file that works offline, with the safety verdict."""
    from pydantic import ValidationError

    from .results import load_result
    from .safety import SafetyLimits
    from .viz import write_viewer
    from .viz.viewer import safety_report

    target = out if out is not None else result_dir / "show.html"
    result = load_result(result_dir)
    try:
        limits = SafetyLimits.from_scenario(
            result.scenario.limits, min_distance=min_distance, max_altitude=max_altitude
        )
    except ValidationError as e:
        err0 = e.errors(include_url=False)[0]
        raise UserError(f"--{str(err0['loc'][0]).replace('_', '-')}: {err0['msg']}") from None
    show = _timed(result)
    with LazyProgress(f"checking {result.scenario.name}") as bar:
        report = safety_report(result, show, limits, progress=bar)
    path = write_viewer(
        result, target, show=show, report=report, max_frames=max_frames, max_drones=max_drones
    )
    print(path)
    print(report.summary_lines()[0], file=sys.stderr)


class Interrupted(BaseException):
    """SIGINT, SIGTERM or SIGHUP, raised by our handler. Not a KeyboardInterrupt: typer turns
    that into a silent exit status 130 before :func:`main` could say anything. A BaseException,
    so that every ``except Exception`` lets it through and every clean-up runs."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _interrupt(signum, frame):
    # one is enough: a second Ctrl-C must not cut short the clean-up of the first
    for sig in _STOPS:
        signal.signal(sig, signal.SIG_IGN)
    raise Interrupted(signum)


_STOPS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def main(argv: list[str] | None = None) -> None:
    """Entry point: every user error is one line on stderr and exit status 2; SIGINT (Ctrl-C)
    exits 130, SIGTERM 143, SIGHUP 129, each with one line, after removing temporary output."""
    args = sys.argv[1:] if argv is None else argv
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in _STOPS:
            previous[sig] = signal.signal(sig, _interrupt)
    try:
        rv = app(args=args, prog_name="skyform", standalone_mode=False)
    except (ScenarioError, OutputError, UserError, VizDependencyError) as e:
        print(f"skyform: error: {one_line(str(e))}", file=sys.stderr)
        sys.exit(2)
    except _UsageError as e:
        msg = e.format_message().replace("\n", " ")
        cmd = e.ctx.command_path if getattr(e, "ctx", None) else "skyform"
        print(f"{cmd}: error: {msg}", file=sys.stderr)
        sys.exit(2)
    except _ClickException as e:
        print(f"skyform: error: {e.format_message()}", file=sys.stderr)
        sys.exit(2)
    except typer.Exit as e:
        sys.exit(e.exit_code)
    except Interrupted as e:
        how = (
            "interrupted"
            if e.signum == signal.SIGINT
            else f"stopped by {signal.Signals(e.signum).name}"
        )
        print(f"skyform: {how}; nothing half-written was left behind", file=sys.stderr)
        sys.exit(128 + e.signum)
    except (KeyboardInterrupt, typer.Abort):
        print("skyform: interrupted; nothing half-written was left behind", file=sys.stderr)
        sys.exit(130)
    except BrokenPipeError:
        sys.exit(1)
    except OSError as e:
        # the safety net for every command: a file-system error (a folder that cannot be made,
        # permissions, a full disk) is one line naming the path, not a traceback
        where = e.filename if e.filename is not None else "skyform"
        print(f"skyform: error: {one_line(str(where))}: {e.strerror or e}", file=sys.stderr)
        sys.exit(2)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    sys.exit(rv if isinstance(rv, int) else 0)
