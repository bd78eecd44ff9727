"""Writing outputs so that nothing half-written is ever left behind.

Every file goes to a temporary name in the same folder and is renamed when complete; a result
folder is assembled under a temporary name and swapped into place.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

RESULT_MARKER = "metrics.json"


class OutputError(Exception):
    """An output location that cannot be used. ``str()`` is one line."""


@contextlib.contextmanager
def atomic_file(path: str | Path, mode: str = "w", **kw) -> Iterator:
    """Open a temporary file beside ``path``; rename it onto ``path`` on success."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder, expected a file name")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{path}: folder {parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    try:
        with os.fdopen(fd, mode, **kw) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def check_result_target(out: str | Path, marker: str = RESULT_MARKER) -> Path:
    """Refuse an output folder we must not replace: a file, or a non-empty folder that is not
    a skyform result (holds no ``marker`` file)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / marker).is_file():
        raise OutputError(
            f"{out}: folder is not empty and holds no skyform result; not replacing it"
        )
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{out}: parent folder {parent} does not exist")
    return out


@contextlib.contextmanager
def atomic_dir(out: str | Path, marker: str = RESULT_MARKER) -> Iterator[Path]:
    """Yield a temporary folder; on success it replaces ``out`` (the previous result, if any,
    is removed only after the new one is complete)."""
    out = check_result_target(out, marker)
    parent = out.parent if str(out.parent) else Path(".")
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    try:
        yield tmp
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=parent))
            os.rmdir(old)
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
