"""The ``skyform`` command line: a thin layer, one library call per command."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from .atomic import OutputError, check_result_target
from .params import Method
from .scenario import ScenarioError, builtin_names, builtin_text, load_scenario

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
            if time.perf_counter() - self.t0 < self.delay:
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


def with_switches(scn, no_escape: bool, no_weighted: bool, no_goal_scaled: bool):
    """The scenario with the improved method's parts switched off as asked."""
    off = {
        k: False
        for k, flag in (
            ("escape", no_escape),
            ("weighted", no_weighted),
            ("goal_scaled", no_goal_scaled),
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
) -> None:
    """Plan a scenario and report its metrics."""
    from .planner import plan
    from .results import save_result

    scn = with_switches(load_scenario(scenario), no_escape, no_weighted, no_goal_scaled)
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


@app.command()
def scenarios() -> None:
    """List the built-in scenarios."""
    import yaml

    for name in builtin_names():
        desc = _top_level_description(builtin_text(name), yaml)
        first = " ".join(desc.split()).split(": ")[0].split(". ")[0]
        print(f"{name:<20} {first}")


def main(argv: list[str] | None = None) -> None:
    """Entry point: every user error is one line on stderr and exit status 2."""
    args = sys.argv[1:] if argv is None else argv
    try:
        rv = app(args=args, prog_name="skyform", standalone_mode=False)
    except (ScenarioError, OutputError, UserError) as e:
        print(f"skyform: error: {e}", file=sys.stderr)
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
    except (KeyboardInterrupt, typer.Abort):
        print("skyform: interrupted; nothing half-written was left behind", file=sys.stderr)
        sys.exit(130)
    except BrokenPipeError:
        sys.exit(1)
    sys.exit(rv if isinstance(rv, int) else 0)
