"""The ``skyform`` command line: a thin layer, one library call per command."""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from .atomic import OutputError, check_result_target
from .params import Method
from .scenario import ScenarioError, builtin_names, builtin_text, load_scenario, one_line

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


@app.command()
def scenarios() -> None:
    """List the built-in scenarios."""
    import yaml

    for name in builtin_names():
        desc = (yaml.safe_load(builtin_text(name)) or {}).get("description", "")
        first = " ".join(desc.split()).split(": ")[0].split(". ")[0]
        print(f"{name:<20} {first}")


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
    except (ScenarioError, OutputError, UserError) as e:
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
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    sys.exit(rv if isinstance(rv, int) else 0)
