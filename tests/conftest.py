from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"


def run_cli(*args: str, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    """Run ``python -m skyform ARGS`` from this checkout's sources, capturing text output."""
    env = {**os.environ, "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    env.setdefault("MPLBACKEND", "Agg")
    return subprocess.run(
        [sys.executable, "-m", "skyform", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        **kw,
    )


def cli_in_process(*args: str, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    """``skyform ARGS`` through ``cli.main`` in the test process (no interpreter start, the
    compiled kernels already loaded); a call that needs a real process (``cwd``, ``input``,
    ``env``) runs one."""
    if kw:
        return run_cli(*args, timeout=timeout, **kw)
    from cli_helpers import in_process

    return in_process(*args)


@pytest.fixture
def cli():
    """The CLI in this process; tests of process behaviour (signals, exit codes of a real
    interpreter, stderr of imports) call ``run_cli``."""
    return cli_in_process


# --- hypothesis profiles (tests/test_properties.py) ---------------------------------------
# "default": modest, for every test run and CI. "long": HYPOTHESIS_PROFILE=long python -m pytest
# tests/test_properties.py (see README, "Robustness"). No deadline: the machine is shared.
from hypothesis import HealthCheck, settings  # noqa: E402

settings.register_profile(
    "default",
    max_examples=150,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.register_profile(
    "long",
    max_examples=5000,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


# --- compiling on the second core ---------------------------------------------------------
# A fresh checkout has no compiled kernels: the first tests that plan would compile them one
# after the other (about 100 s on this 2-core machine). tests/warm_kernels.py compiles the
# common ones in a second process meanwhile; SKYFORM_NO_WARMUP=1 turns it off.
_warm: list[subprocess.Popen] = []


def pytest_configure(config) -> None:
    if os.environ.get("SKYFORM_NO_WARMUP"):
        return
    from skyform.core.jit import cache_dir

    d = cache_dir()
    if d is None or any(Path(d).rglob("*.nbi")):
        return  # numba's own folder, or kernels already cached
    env = {**os.environ, "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    _warm.append(
        subprocess.Popen(
            [sys.executable, str(ROOT / "tests" / "warm_kernels.py")],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    )


def pytest_unconfigure(config) -> None:
    for p in _warm:
        p.kill()
        p.wait()
