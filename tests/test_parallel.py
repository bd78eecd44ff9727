"""skyform.analysis.parallel: the engine chosen, results in order wherever they ran, and compare on
a real
Dask cluster (a ``dask scheduler`` and two ``dask worker`` processes) equal to in-process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import SRC, run_cli
from skyform.analysis import parallel

distributed = pytest.importorskip("distributed")


# --- choosing the engine (the rules of the module docstring) ------------------------------------


def test_engine_rules(monkeypatch):
    monkeypatch.setattr(parallel, "cores", lambda: 4)
    assert parallel.choose(parallel.INPROCESS_MAX).kind == "in-process"  # a handful: here
    e = parallel.choose(parallel.INPROCESS_MAX + 1)
    assert (e.kind, e.workers) == ("local", 4)  # more: one worker per core
    assert parallel.choose(2, workers=1).kind == "in-process"
    assert (parallel.choose(1, workers=3).kind, parallel.choose(1, workers=3).workers) == (
        "local",
        3,
    )
    s = parallel.choose(100, scheduler=" tcp://127.0.0.1:8786 ")
    assert (s.kind, s.address) == ("scheduler", "tcp://127.0.0.1:8786")
    monkeypatch.setattr(parallel, "cores", lambda: 1)
    assert parallel.choose(1000).kind == "in-process"  # one core: no point in processes


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"workers": 0}, "--workers"),
        ({"workers": 2, "scheduler": "tcp://h:1"}, "not both"),
        ({"scheduler": "127.0.0.1:8786"}, "tcp://HOST:PORT"),
    ],
)
def test_bad_engine_options(kw, words):
    with pytest.raises(parallel.ClusterError, match=words):
        parallel.choose(10, **kw)


def test_without_the_extra(monkeypatch):
    monkeypatch.setattr(parallel, "have_dask", lambda: False)
    assert parallel.choose(10_000).kind == "in-process"  # compare still runs
    for kw in ({"workers": 2}, {"scheduler": "tcp://h:1"}):
        with pytest.raises(parallel.ClusterError, match=r"skyform\[cluster\]"):
            parallel.choose(10, **kw)


# --- running ------------------------------------------------------------------------------------


def _square_after(x: int, delay: float) -> int:
    time.sleep(delay)
    return x * x


def _fails_on_three(x: int) -> int:
    if x == 3:
        raise ValueError("three is bad")
    return x


def test_in_process_order_progress_and_callbacks():
    seen, ticks = [], []
    out = parallel.run_tasks(
        _square_after,
        [(i, 0.0) for i in range(5)],
        parallel.Engine("in-process"),
        progress=lambda d, t: ticks.append((d, t)),
        on_result=lambda i, r: seen.append((i, r)),
    )
    assert out == [0, 1, 4, 9, 16]
    assert seen == [(i, i * i) for i in range(5)]
    assert ticks == [(d, 5) for d in range(6)]


def test_local_cluster_gathers_in_order_whatever_finishes_first():
    # the first tasks sleep longest, so they finish last; the list is still in input order
    tasks = [(i, 0.3 * (3 - i)) for i in range(4)]
    seen = []
    out = parallel.run_tasks(
        _square_after,
        tasks,
        parallel.Engine("local", workers=2),
        on_result=lambda i, r: seen.append(i),
    )
    assert out == [0, 1, 4, 9]
    assert sorted(seen) == [0, 1, 2, 3]


@pytest.mark.slow
def test_a_failing_task_raises_its_own_error_here():
    with pytest.raises(ValueError, match="three is bad"):
        parallel.run_tasks(
            _fails_on_three, [(i,) for i in range(6)], parallel.Engine("local", workers=2)
        )


def test_unreachable_scheduler_is_one_clear_error():
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    eng = parallel.Engine("scheduler", address=f"tcp://127.0.0.1:{port}", timeout=1.0)
    with pytest.raises(
        parallel.ClusterError, match=r"--scheduler: cannot reach tcp://127\.0\.0\.1"
    ):
        parallel.run_tasks(_square_after, [(1, 0.0), (2, 0.0)], eng)


# --- a real cluster: dask scheduler + two dask worker processes on 127.0.0.1 --------------------


def _env() -> dict:
    return {
        **os.environ,
        "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""),
    }


def _stop(p: subprocess.Popen) -> None:
    """End a process we started, and its children (it leads its own process group)."""
    if p.poll() is None:
        try:
            os.killpg(p.pid, signal.SIGTERM)
        except ProcessLookupError:
            return
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=15)


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """``dask scheduler`` on a free port of 127.0.0.1 and two ``dask worker`` processes; yields
    the scheduler's address; everything is torn down at the end, every wait bounded."""
    from distributed import Client

    tmp = tmp_path_factory.mktemp("dask")
    info = tmp / "scheduler.json"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                [*dask, "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                 "--scheduler-file", str(info)],
                env=_env(), cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                process_group=0,
            )
        )  # fmt: skip
        deadline = time.monotonic() + 60
        while not (info.is_file() and info.stat().st_size > 0):
            assert procs[0].poll() is None, "dask scheduler exited"
            assert time.monotonic() < deadline, "dask scheduler did not start in 60 s"
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-m", "distributed.cli.dask_worker", address,
                     "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
                     "--host", "127.0.0.1", "--local-directory", str(tmp)],
                    env=_env(), cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                    process_group=0,
                )
            )  # fmt: skip
        with Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=90)
            assert len(c.scheduler_info()["workers"]) == 2
        yield address
    finally:
        for p in reversed(procs):
            _stop(p)


TIMINGS = {"step_time_ms", "planning_time_s"}


def _without_timings(x):
    if isinstance(x, dict):
        return {k: _without_timings(v) for k, v in x.items() if k not in TIMINGS}
    if isinstance(x, list):
        return [_without_timings(v) for v in x]
    return x


def _compare_json(*args: str) -> dict:
    r = run_cli("compare", "--suite", "seed-10x5", *args, "--json", timeout=600)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1
    return json.loads(lines[0])


@pytest.mark.slow  # 11 s
def test_compare_on_a_cluster_equals_in_process_small(dask_cluster, tmp_path):
    common = ("--runs", "2", "--seed", "5", "--no-ablation")
    here = _compare_json(*common, "--workers", "1")
    there = _compare_json(*common, "--scheduler", dask_cluster)
    assert _without_timings(there) == _without_timings(here)
    assert here["methods"]["improved"]["shows"] == 2  # something was compared


@pytest.mark.slow  # 13 s and the cluster's start; the default suite has the local cluster's tests
def test_sweep_on_a_cluster_writes_the_rows_of_an_in_process_sweep(dask_cluster, tmp_path):
    import csv

    import yaml

    shows = tmp_path / "shows"
    shows.mkdir()
    for name, dx in (("a", 0.0), ("b", 3.0)):
        (shows / f"{name}.yaml").write_text(
            yaml.safe_dump(
                {"name": name, "drones": [{"start": [0, 0, 5], "goal": [8 + dx, 0, 5]}],
                 "obstacles": [{"type": "cylinder", "x": 4, "y": 0.2, "radius": 1, "height": 9}]}
            )
        )  # fmt: skip
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump({"suite": "shows", "axes": {"params.k_obs": [5, 20]}}))
    rows = {}
    for out, eng in (("here", ("--workers", "1")), ("there", ("--scheduler", dask_cluster))):
        r = run_cli("sweep", str(f), "--out", str(tmp_path / out), *eng, timeout=300)
        assert r.returncode == 0, r.stderr
        with open(tmp_path / out / "runs.csv", newline="") as fh:
            rows[out] = [_without_timings(x) for x in csv.DictReader(fh)]
    assert len(rows["here"]) == 4 and rows["there"] == rows["here"]
    assert "the Dask cluster at tcp://127.0.0.1:" in r.stdout


@pytest.mark.slow
def test_compare_runs_6_on_a_cluster_equals_in_process(dask_cluster):
    """The issue's command, exactly: seed-10x5, 6 runs, every column, checked."""
    here = _compare_json("--runs", "6", "--workers", "1")
    there = _compare_json("--runs", "6", "--scheduler", dask_cluster)
    assert _without_timings(there) == _without_timings(here)
    assert "shows_passing_check" in here["methods"]["improved"]


@pytest.mark.slow
def test_compare_out_records_identical_local_cluster(tmp_path):
    """--out's per-show records (not only the aggregate) do not depend on the engine."""
    a, b = tmp_path / "a", tmp_path / "b"
    common = ("--runs", "3", "--seed", "2", "--no-ablation", "--no-check")
    for out, eng in ((a, ("--workers", "1")), (b, ("--workers", "2"))):
        r = run_cli("compare", *common, *eng, "--json", "--out", str(out), timeout=600)
        assert r.returncode == 0, r.stderr
    ra = json.loads((a / "compare.json").read_text())["records"]
    rb = json.loads((b / "compare.json").read_text())["records"]
    assert _without_timings(ra) == _without_timings(rb)
    assert [r["scenario"] for r in ra["improved"]] == [f"seed-10x5-s2-{i:03d}" for i in range(3)]


def test_worker_preload_ignores_terminal_signals():
    from skyform.analysis import dask_worker as _dask_worker

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGHUP)}
    try:
        _dask_worker.dask_setup(None)
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
    finally:
        for s, h in before.items():
            signal.signal(s, h)


@pytest.mark.slow
def test_a_cluster_without_skyform_is_one_line(tmp_path):
    """A scheduler and worker whose Python cannot import skyform (shadowed by a package that
    refuses to import): one line naming the cluster, exit 2."""
    from distributed import Client

    shadow = tmp_path / "shadow" / "skyform"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('no skyform here (test)')\n")
    env = {**os.environ, "PYTHONPATH": str(shadow.parent)}
    info = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                 "--port", "0", "--no-dashboard", "--scheduler-file", str(info)],
                env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                process_group=0,
            )
        )  # fmt: skip
        deadline = time.monotonic() + 60
        while not (info.is_file() and info.stat().st_size > 0):
            assert procs[0].poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "1",
                 "--nthreads", "1", "--no-dashboard", "--local-directory", str(tmp_path)],
                env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                process_group=0,
            )
        )  # fmt: skip
        with Client(address, timeout=30) as c:
            c.wait_for_workers(1, timeout=90)
        r = run_cli(
            "compare", "--runs", "1", "--no-ablation", "--no-check", "--scheduler", address,
            timeout=300,
        )  # fmt: skip
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and f"the cluster at {address} cannot load skyform" in lines[0]
    finally:
        for p in reversed(procs):
            _stop(p)
