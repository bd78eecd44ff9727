"""Many independent plans at once: in this process, on a local Dask cluster, or on any Dask
cluster (``dask.distributed``).

:func:`run_tasks` runs ``fn(*args)`` for every ``args`` of a list and returns the results in the
order of the list, wherever they ran; so a result never depends on the engine, the number of
workers or the order in which tasks finish (every task is a pure function of its arguments: the
suites seed each show by (seed, index)). ``on_result(index, result)`` is called in this process,
in the main thread, as each task finishes (in completion order) - :mod:`skyform.analysis.sweep`
appends its
rows there, so an interrupt keeps every finished row.

Engines (:func:`choose`):

``in-process``      the default for a handful of tasks (at most :data:`INPROCESS_MAX`), for
                    ``workers=1``, and whenever ``dask.distributed`` is not installed and no
                    engine was asked for;
``local``           a ``LocalCluster`` of ``workers`` processes with one thread each (default:
                    the machine's cores), started here and shut down at the end;
``scheduler``       ``tcp://HOST:PORT`` of a running cluster (``dask scheduler`` /
                    ``dask worker``, or any deployment); its workers must import the same skyform.

An interrupt (the CLI turns SIGINT, SIGTERM and SIGHUP into an exception in the main thread)
cancels every pending future and shuts a local cluster down before it propagates.
"""

from __future__ import annotations

import contextlib
import logging
import os
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

INPROCESS_MAX = 8
"""Without ``--workers`` / ``--scheduler``, up to this many tasks run in this process: starting
worker processes costs more than a handful of plans."""

EXTRA = "cluster"
INSTALL_HINT = "pip install 'skyform[cluster]'"

Progress = Callable[[int, int], None]
"""progress(done, total)"""


class ClusterError(Exception):
    """The engine cannot be used (the extra is missing, the scheduler cannot be reached, bad
    option). ``str()`` is one line."""


def have_dask() -> bool:
    """True if ``dask.distributed`` can be imported (the ``cluster`` extra)."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def missing_extra(what: str) -> ClusterError:
    return ClusterError(
        f"{what} needs dask.distributed and pyarrow, the '{EXTRA}' extra: {INSTALL_HINT}"
    )


def cores() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class Engine:
    """Where tasks run: ``kind`` is ``"in-process"``, ``"local"`` or ``"scheduler"``."""

    kind: str
    workers: int = 1
    address: str | None = None
    timeout: float = 10.0  # seconds to reach a scheduler

    def describe(self) -> str:
        if self.kind == "local":
            return f"a local Dask cluster of {self.workers} processes"
        if self.kind == "scheduler":
            return f"the Dask cluster at {self.address}"
        return "this process"


def check_scheduler_address(address: str) -> str:
    """``tcp://HOST:PORT`` (or another Dask protocol, ``tls://``, ``inproc://``...)."""
    a = address.strip()
    proto, sep, rest = a.partition("://")
    if not sep or not proto or not rest:
        raise ClusterError(f"--scheduler: expected tcp://HOST:PORT, got {address!r}")
    return a


def choose(n_tasks: int, workers: int | None = None, scheduler: str | None = None) -> Engine:
    """The engine for ``n_tasks`` tasks (see the module docstring)."""
    if workers is not None and workers < 1:
        raise ClusterError(f"--workers: must be at least 1, got {workers}")
    if scheduler is not None:
        if workers is not None:
            raise ClusterError("--workers and --scheduler: give one of them, not both")
        if not have_dask():
            raise missing_extra("--scheduler")
        return Engine("scheduler", address=check_scheduler_address(scheduler))
    if workers == 1:
        return Engine("in-process")
    if workers is not None:
        if not have_dask():
            raise missing_extra("--workers")
        return Engine("local", workers=workers)
    if n_tasks <= INPROCESS_MAX or not have_dask() or cores() == 1:
        return Engine("in-process")
    return Engine("local", workers=min(cores(), n_tasks))


@contextlib.contextmanager
def _quiet_distributed() -> Iterator[None]:
    """Dask logs every connection closed at shutdown as a warning; keep stderr for our bar."""
    names = ("distributed", "tornado", "asyncio")
    before = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for n, lvl in before.items():
            logging.getLogger(n).setLevel(lvl)


@contextlib.contextmanager
def _client(engine: Engine):
    from distributed import Client, LocalCluster

    cluster = None
    try:
        if engine.kind == "local":
            cluster = LocalCluster(
                n_workers=engine.workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # the scheduler's HTTP routes on a free port: never "8787 already in use"
                scheduler_kwargs={"dashboard_address": ":0"},
                silence_logs=logging.CRITICAL,
                # the workers ignore the terminal's Ctrl-C: this process handles it
                preload=["skyform.analysis.dask_worker"],
            )
            client = Client(cluster, set_as_default=False)
        else:
            try:
                client = Client(engine.address, timeout=engine.timeout, set_as_default=False)
            except (OSError, TimeoutError) as e:
                raise ClusterError(
                    f"--scheduler: cannot reach {engine.address} ({one_line_error(e)})"
                ) from None
        try:
            yield client
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


def one_line_error(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text or type(e).__name__


def run_tasks(
    fn: Callable[..., Any],
    tasks: Sequence[tuple],
    engine: Engine | None = None,
    progress: Progress | None = None,
    on_result: Callable[[int, Any], None] | None = None,
    label: str = "skyform",
) -> list:
    """``[fn(*t) for t in tasks]``, run on ``engine`` (default :func:`choose`).

    ``fn`` must be a module-level function (workers import it by name) and each task's result
    small (records, not trajectories). ``progress(done, total)`` and ``on_result(i, result)`` are
    called in this process as tasks finish. The first task that raises cancels the rest and its
    exception is raised here.
    """
    tasks = list(tasks)
    engine = engine or choose(len(tasks))
    total = len(tasks)
    results: list[Any] = [None] * total
    if progress is not None:
        progress(0, total)
    if engine.kind == "in-process" or total == 0:
        for i, t in enumerate(tasks):
            results[i] = fn(*t)
            if on_result is not None:
                on_result(i, results[i])
            if progress is not None:
                progress(i + 1, total)
        return results

    from distributed import as_completed

    with _quiet_distributed(), _client(engine) as client:
        tag = f"{label}-{uuid.uuid4().hex[:8]}"
        futures = [
            client.submit(fn, *t, key=f"{tag}-{i}", pure=False, retries=0)
            for i, t in enumerate(tasks)
        ]
        index = {f.key: i for i, f in enumerate(futures)}
        done = 0
        try:
            for fut in as_completed(futures, loop=client.loop):
                i = index[fut.key]
                results[i] = fut.result()  # raises the task's own exception
                fut.release()
                if on_result is not None:
                    on_result(i, results[i])
                done += 1
                if progress is not None:
                    progress(done, total)
        except BaseException as e:
            # Ctrl-C, a failed task, a lost scheduler: nothing more is computed for us
            with contextlib.suppress(Exception):
                client.cancel(futures, force=True)
            if engine.kind == "scheduler" and _foreign_environment(e):
                first = " ".join(str(e).split()).split(". ")[0] or type(e).__name__
                raise ClusterError(
                    f"--scheduler: the cluster at {engine.address} cannot load skyform's tasks "
                    f"({first.rstrip('.')}); install the same skyform where its scheduler and "
                    "workers run"
                ) from None
            raise
    return results


def _foreign_environment(e: BaseException) -> bool:
    """A scheduler or worker that cannot import skyform (another environment)."""
    if isinstance(e, ImportError):
        return True
    return isinstance(e, RuntimeError) and "deserializ" in str(e)
