"""Terminal side of the command line: the one progress bar, and the exit policy (one line per
error, clean exits on signals)."""

from __future__ import annotations

import signal
import sys
import threading
import time
from typing import TYPE_CHECKING, cast

from rich.console import Console

if TYPE_CHECKING:
    from rich.progress import Progress, TaskID

err = Console(stderr=True)


class LazyProgress:
    """A rich progress bar on stderr that only appears once work has taken over a second."""

    def __init__(self, label: str, delay: float = 1.0):
        self.label, self.delay, self.t0 = label, delay, time.perf_counter()
        self.bar: Progress | None = None
        self.task: TaskID | None = None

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
        assert self.task is not None  # added with the bar, just above
        label = f"arrived {extra}" if extra is not None else ""
        self.bar.update(self.task, completed=done, total=total, extra=label)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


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


def _interrupt_in(e: BaseException) -> Interrupted | None:
    """The :class:`Interrupted` that ``e`` was raised from, if any. A signal that arrives while
    numba loads a compiled function (its unpickling runs Python code, our handler raises there)
    reaches us wrapped in a ``SystemError``."""
    seen = set()
    cur: BaseException | None = e
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, Interrupted):
            return cur
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return None


def _say_interrupted(e: Interrupted) -> None:
    how = (
        "interrupted"
        if e.signum == signal.SIGINT
        else f"stopped by {signal.Signals(e.signum).name}"
    )
    print(f"skyform: {how}; nothing half-written was left behind", file=sys.stderr)
    sys.exit(128 + e.signum)


def run_guarded(app, args: list[str], errors: tuple[type[BaseException], ...]) -> None:
    """Run the typer ``app`` on ``args`` and exit: the exceptions in ``errors`` (bad input) and
    usage errors are one line on stderr and exit status 2; SIGINT (Ctrl-C) exits 130, SIGTERM
    143, SIGHUP 129, each with one line, after every clean-up ran."""
    import typer

    from skyform.scenario.errors import one_line

    # typer >= 0.24 vendors its own click; reach its exception classes through typer's names.
    # Both derive from the public typer.TyperException (which has format_message).
    _UsageError = cast("type[typer.TyperException]", typer.BadParameter.__mro__[1])
    _ClickException = cast("type[typer.TyperException]", _UsageError.__mro__[1])
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in _STOPS:
            previous[sig] = signal.signal(sig, _interrupt)
    try:
        rv = app(args=args, prog_name="skyform", standalone_mode=False)
    except errors as e:
        print(f"skyform: error: {one_line(str(e))}", file=sys.stderr)
        sys.exit(2)
    except _UsageError as e:
        msg = e.format_message().replace("\n", " ")
        ctx = getattr(e, "ctx", None)  # a click Context, or None
        cmd = ctx.command_path if ctx else "skyform"
        print(f"{cmd}: error: {msg}", file=sys.stderr)
        sys.exit(2)
    except _ClickException as e:
        print(f"skyform: error: {e.format_message()}", file=sys.stderr)
        sys.exit(2)
    except typer.Exit as e:
        sys.exit(e.exit_code)
    except Interrupted as e:
        _say_interrupted(e)
    except SystemError as e:
        stop = _interrupt_in(e)
        if stop is None:
            raise
        _say_interrupted(stop)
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
