"""No output lost: interrupting ``skyform run --out`` while it plans and while it writes.

The output folder must hold either the previous complete result or nothing, no temporary
``.R.*`` beside it, and the process must say so in one line and exit 128 + the signal number.
"""

from __future__ import annotations

import os
import pty
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from conftest import SRC, run_cli

MESSAGE = "nothing half-written was left behind"
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\r")

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture
def long_plan(tmp_path) -> Path:
    """One drone that never arrives (the traditional method holds it off its goal) for a
    million iterations: over a minute of planning."""
    f = tmp_path / "long.yaml"
    f.write_text(
        "name: long-run\nmethod: traditional\n"
        "drones:\n  - {start: [0, 0, 5], goal: [10, 0, 5]}\n"
        "obstacles:\n  - {type: cylinder, x: 12.5, y: 0, radius: 1.5, height: 15}\n"
        "stop: {goal_tolerance: 0.1, max_iterations: 1000000}\n"
    )
    return f


@pytest.fixture
def previous(tmp_path) -> tuple[Path, dict[str, bytes]]:
    """A complete earlier result in tmp_path/results/R."""
    out = tmp_path / "results" / "R"
    out.parent.mkdir()
    r = run_cli("run", "goal-near-obstacle", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out, _snapshot(out)


def _run_on_a_terminal(args, until: bytes, sig: int, timeout: float = 120):
    """Run ``python -m skyform ARGS`` with stderr on a pseudo-terminal (so the progress bar
    shows, as for an operator), send ``sig`` once ``until`` has appeared on it; return
    (exit status, stderr text without terminal control codes)."""
    master, slave = pty.openpty()
    p = subprocess.Popen(
        [sys.executable, "-m", "skyform", *args],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=slave,
        env=_env(),
    )
    os.close(slave)
    seen = bytearray()
    ready = threading.Event()

    def read():
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:  # EIO: the child closed the terminal
                break
            if not chunk:
                break
            seen.extend(chunk)
            if until in seen:
                ready.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert ready.wait(timeout), f"never saw {until!r}: {bytes(seen)!r}"
        time.sleep(0.3)  # well inside the loop
        p.send_signal(sig)
        p.wait(timeout)
    finally:
        if p.poll() is None:
            p.kill()
        reader.join(10)
        os.close(master)
    assert p.stdout is not None
    assert p.stdout.read() == b""
    return p.returncode, ANSI.sub("", seen.decode("utf-8", "replace"))


def _only_the_message(text: str, words: str) -> None:
    """Apart from the progress bar's redraws, stderr holds exactly one line: the message."""
    assert "Traceback" not in text
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    rest = [ln for ln in lines if "planning long-run" not in ln]
    assert rest == [f"skyform: {words}; {MESSAGE}"], lines
    assert lines[-1] == rest[0]


def test_sigint_while_planning_keeps_the_previous_result(long_plan, previous):
    out, before = previous
    code, text = _run_on_a_terminal(
        ["run", str(long_plan), "--out", str(out)], b"planning long-run", signal.SIGINT
    )
    assert code == 130
    _only_the_message(text, "interrupted")
    assert _snapshot(out) == before
    assert [p.name for p in out.parent.iterdir()] == ["R"]


def test_sigterm_while_planning_writes_nothing(long_plan, tmp_path):
    out = tmp_path / "results" / "R"
    out.parent.mkdir()
    code, text = _run_on_a_terminal(
        ["run", str(long_plan), "--out", str(out)], b"planning long-run", signal.SIGTERM
    )
    assert code == 143
    _only_the_message(text, "stopped by SIGTERM")
    assert list(out.parent.iterdir()) == []


@pytest.mark.slow
def test_sigint_while_writing_keeps_the_previous_result(tmp_path, previous):
    """1,000 drones x 1,000 iterations: ~60 MB of result, seconds of writing. The signal goes
    as soon as the temporary folder appears, i.e. while the files are being written."""
    out, before = previous
    n = 1000
    drones = [
        {
            "start": [4.0 * (i % 40), 4.0 * (i // 40), 1.0],
            "goal": [4.0 * (i % 40) + 900, 4.0 * (i // 40), 30.0],
        }
        for i in range(n)
    ]
    big = tmp_path / "big.yaml"
    big.write_text(
        yaml.safe_dump(
            {
                "name": "big",
                "method": "traditional",
                "drones": drones,
                "stop": {"max_iterations": 1000},
                "params": {"safety": False},  # planning time is not what this tests
            },
            default_flow_style=None,
        )
    )
    p = subprocess.Popen(
        [sys.executable, "-m", "skyform", "run", str(big), "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    t0 = time.monotonic()
    try:
        while not any(q.name.endswith(".tmp") for q in out.parent.iterdir()):
            assert p.poll() is None, p.communicate()
            assert time.monotonic() - t0 < 120, "never started writing"
            time.sleep(0.005)
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, stderr
    assert stderr == f"skyform: interrupted; {MESSAGE}\n"
    assert stdout == ""
    assert _snapshot(out) == before
    assert [q.name for q in out.parent.iterdir()] == ["R"]
