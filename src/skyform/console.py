"""Terminal output of the command line: the one progress bar."""

from __future__ import annotations

import time

from rich.console import Console

err = Console(stderr=True)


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
