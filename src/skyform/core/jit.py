"""``njit``: numba's ``njit(cache=True)`` with a cache keyed by the compiled modules' sources.

numba invalidates a cached function when *its own* file changes, not when a function it calls
(and inlined) from another file does: after an edit of ``kernels.py`` the cached step of
``stepper.py`` would still run the old kernels. So every compiled function of skyform is cached
in one folder named after a hash of all the files that hold compiled code (``__pycache__`` of the
package, or the user's cache folder where that is read-only). ``NUMBA_CACHE_DIR``, when set,
wins. The first call after an install or an edit compiles (see docs/guide/cli.md); later processes
load the machine code from the cache.
"""

from __future__ import annotations

import functools
import hashlib
import os
import tempfile
from pathlib import Path
from typing import Literal

import numba
from numba.core import config

SOURCES = (
    "core/jit.py",
    "core/curve.py",
    "geometry/obstacles.py",
    "geometry/neighbours.py",
    "safety/layer.py",
    "safety/verdict.py",
    "safety/moving.py",
    "safety/rth.py",
    "contingency/rth.py",
    "apf/kernels.py",
    "apf/minima.py",
    "apf/stepper.py",
    "apf/field.py",
    "flight/smooth.py",
    "flight/profile.py",
    "flight/fit.py",
    "flight/elastic.py",
    "flight/brake.py",
    "show/straight.py",
    "show/bottleneck.py",
)
"""The files that hold compiled code, relative to the package folder."""


def _writable(d: Path) -> bool:
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=d):
            pass
        return True
    except OSError:
        return False


@functools.cache
def cache_dir() -> str | None:
    """The folder of skyform's compiled code, or None for numba's default."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    here = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for name in SOURCES:
        try:
            h.update((here / name).read_bytes())
        except OSError:
            return None
    tag = f"numba-{numba.__version__}-{h.hexdigest()[:16]}"
    for base in (
        here / "__pycache__",
        Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "skyform",
    ):
        if _writable(base / tag):
            return str(base / tag)
    return None


def njit(fn=None, *, inline: bool = False):
    """``numba.njit(cache=True)(fn)``, cached in :func:`cache_dir`. ``inline=True``: numba inlines
    the function into its compiled callers (``inline="always"``): a per-drone call then costs
    nothing (a call passing many arrays costs about a microsecond in reference counting)."""
    if fn is None:
        return functools.partial(njit, inline=inline)
    d = cache_dir()
    # numba's config module makes its settings with globals() (one per NUMBA_* variable), so
    # its stubs list none of them
    old = config.CACHE_DIR  # type: ignore[attr-defined]
    if d:
        config.CACHE_DIR = d  # type: ignore[attr-defined]
    try:
        inl: Literal["always", "never"] = "always" if inline else "never"
        # error_model="numpy": x / 0 gives inf or nan as in numpy (every division the kernels
        # rely on is guarded); the default "python" model checks every division for zero
        return numba.njit(cache=True, error_model="numpy", inline=inl)(fn)
    finally:
        config.CACHE_DIR = old  # type: ignore[attr-defined]
