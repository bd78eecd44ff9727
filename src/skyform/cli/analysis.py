"""The ``compare`` and ``sweep`` commands: their progress bar, table and what they print."""

from __future__ import annotations

import contextlib
import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path

from skyform.analysis.compare import (
    ABLATIONS,
    CONFIG_BY_KEY,
    CONFIGS,
    Config,
    compare,
    write_compare,
)
from skyform.analysis.parallel import Progress
from skyform.analysis.sweep import SweepOutcome, load_sweep, run_sweep
from skyform.scenario.model import Scenario

# --- the table and the output folder ----------------------------------------------------------

_ROWS = (
    # key, label, format (None: a count "k / shows"), paper claim (traditional -> improved)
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
    ("shows_passing_check", "shows passing skyform check", None, ""),
    ("min_separation_check_m", "  min separation, timed show", "{:.2f} m".format, ""),
    ("median_duration_s", "median show duration", "{:.1f} s".format, ""),
    ("max_duration_s", "  longest", "{:.1f} s".format, ""),
    ("median_duration_ratio", "median duration / ideal", "{:.2f}".format, ""),
    ("max_duration_ratio", "  largest", "{:.2f}".format, ""),
    ("median_path_time_ratio", "median duration / own path's", "{:.2f}".format, ""),
    ("median_formation_error_rms_m", "median formation error (rms)", "{:.2f} m".format, ""),
    ("max_formation_error_max_m", "largest formation error", "{:.2f} m".format, ""),
)
_COUNTS = {k for k, _, fmt, _ in _ROWS if fmt is None}


def _change(key: str, a, b) -> str:
    if a is None or b is None:
        return ""
    if key == "reachability":
        return f"{100 * (b - a):+.1f} pp"
    if key in _COUNTS:
        return f"{b - a:+d}"
    if key.endswith("_m") and ("separation" in key or "clearance" in key):
        return f"{b - a:+.2f} m"
    return f"{100 * (b - a) / a:+.0f} %" if a else ""


def _columns(summary: dict) -> list[tuple[Config, dict]]:
    cols = {**summary.get("ablations", {}), **summary["methods"]}
    cols.update({f"{k}_paper": v for k, v in summary.get("paper_only", {}).items()})
    return [(c, cols[c.key]) for c in CONFIG_BY_KEY.values() if c.key in cols]


def compare_table(summary: dict):
    """A rich Table of a :func:`compare` summary: a row per figure, a column per
    configuration, the change from traditional to improved and the paper's claim."""
    from rich.table import Table

    order = _columns(summary)
    parts = bool(summary.get("ablations"))  # the improved method part by part
    t = Table(
        title=f"{summary['suite']}: {summary['runs']} shows, seed {summary['seed']}",
        title_justify="left",
    )
    t.add_column("metric")
    for c, _ in order:
        t.add_column(c.label if parts or c.key != "improved" else "improved", justify="right")
    t.add_column("improved vs traditional", justify="right")
    t.add_column("paper", justify="right")
    cd = summary["collision_distance_m"]
    m = summary["methods"]
    for key, label, fmt, paper in _ROWS:
        if not any(key in col for _, col in order):
            continue  # e.g. the check's rows with --no-check
        cells = []
        for _, col in order:
            v = col.get(key)
            if v is None:
                cells.append("-")
            elif fmt is None:
                cells.append(f"{v} / {col['shows']}")
            else:
                cells.append(fmt(v))
        ch = ""
        if "traditional" in m and "improved" in m:
            ch = _change(key, m["traditional"].get(key), m["improved"].get(key))
        t.add_row(label.format(cd=cd), *cells, ch, paper)
    return t


def run_compare_command(
    suite: str,
    runs: int,
    seed: int,
    collision_distance: float,
    ablation: bool,
    check: bool,
    workers: int | None,
    scheduler: str | None,
    out_dir: Path | None,
    save_scenarios: Path | None,
    as_json: bool,
    console,
) -> dict:
    """``skyform compare``: validate the options, plan (with a progress bar on stderr), write
    ``out_dir`` and ``save_scenarios``, print the JSON or the table. Bad options raise
    :class:`skyform.analysis.parallel.ClusterError` (one line) before anything is planned or
    written."""
    import yaml
    from rich.console import Console

    from skyform.analysis.parallel import ClusterError, choose
    from skyform.analysis.suites import suite_names
    from skyform.cli.analysis import progress_bar
    from skyform.io.atomic import atomic_file, check_result_target

    if suite not in suite_names():
        raise ClusterError(f"--suite: unknown suite {suite!r} (known: {', '.join(suite_names())})")
    if not (math.isfinite(collision_distance) and collision_distance > 0):
        raise ClusterError(f"--collision-distance: must be > 0 m, got {collision_distance:g}")
    configs = CONFIGS if ablation else tuple(c for c in CONFIGS if c.key not in ABLATIONS[:-1])
    engine = choose(runs * len(configs), workers, scheduler)
    if out_dir is not None:
        check_result_target(out_dir, marker="compare.json")
    if save_scenarios is not None:
        if save_scenarios.exists() and not save_scenarios.is_dir():
            raise ClusterError(f"--save-scenarios: {save_scenarios}: exists and is not a folder")
        parent = save_scenarios.parent if str(save_scenarios.parent) else Path(".")
        if not parent.is_dir():
            raise ClusterError(
                f"--save-scenarios: {save_scenarios}: folder {parent} does not exist"
            )
        save_scenarios.mkdir(exist_ok=True)

    def save(scn: Scenario) -> None:
        if save_scenarios is None:
            return
        head = (
            f"# skyform compare --suite {suite} --seed {seed}: {scn.name}\n"
            f"# rerun: skyform run {scn.name}.yaml --method traditional|improved\n"
        )
        with atomic_file(save_scenarios / f"{scn.name}.yaml") as fh:
            fh.write(head + yaml.safe_dump(scn.to_dict(), sort_keys=False, default_flow_style=None))

    with progress_bar("comparing") as bar:
        summary = compare(
            suite, runs, seed, collision_distance, configs, bar, save, check=check, engine=engine
        )
    if out_dir is not None:
        write_compare(out_dir, summary)
    if as_json:
        print(json.dumps({k: v for k, v in summary.items() if k != "records"}))
        return summary
    # a pipe or a file gets the whole table on one line per row; a terminal gets its width
    wide = console if console.is_terminal else Console(width=200)
    wide.print(compare_table(summary))
    console.print(
        f"same scenarios and the same Params (the paper's table) for every column; planned in "
        f"{engine.describe()}; reproduce: skyform compare --suite {suite} --runs {runs} "
        f"--seed {seed}"
    )
    if out_dir is not None:
        console.print(f"  wrote {out_dir}")
    if save_scenarios is not None:
        console.print(f"  scenarios in {save_scenarios}")
    return summary


def run_sweep_command(
    sweep_file: Path,
    out: Path,
    resume: bool,
    workers: int | None,
    scheduler: str | None,
    console,
) -> SweepOutcome:
    """``skyform sweep``: load and validate, plan with a progress bar on stderr, say what was
    written."""
    from skyform.cli.analysis import progress_bar

    spec, base = load_sweep(sweep_file)
    with progress_bar(f"sweep {spec.name}") as bar:
        res = run_sweep(
            spec, base, out, resume, workers, scheduler, progress=bar, source=str(sweep_file)
        )
    console.print(
        f"{spec.name}: {res.points} points x {res.shows} shows; planned {res.planned} in "
        f"{res.engine}" + (f", {res.resumed} from before" if res.resumed else "")
    )
    for f in res.files:
        console.print(f"  wrote {f}")
    return res


@contextlib.contextmanager
def progress_bar(label: str) -> Iterator[Progress]:
    """A rich progress bar on stderr counting finished plans; yields ``progress(done, total)``.

    Transient: it leaves nothing on the terminal, and on a pipe or a file it draws nothing."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    console = Console(stderr=True)
    if not console.is_terminal:
        yield lambda done, total: None
        return
    bar = Progress(
        TextColumn(f"[bold]{label}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("plans"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    )
    task = bar.add_task(label, total=None)
    with bar:

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield update
    sys.stderr.flush()
