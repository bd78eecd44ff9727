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


def _umask_mode(mode: int) -> int:
    """``mode`` less the process umask: what a plain ``open``/``mkdir`` would have given
    (mkstemp / mkdtemp create 0600 / 0700, meant for the temporary name only)."""
    umask = os.umask(0)
    os.umask(umask)
    return mode & ~umask


def _file_target(path: Path) -> Path:
    if path.is_dir():
        raise OutputError(f"{path}: is a folder, expected a file name")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{path}: folder {parent} does not exist")
    return parent


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` with the same suffix; rename it onto ``path`` when
    the block succeeds, remove it otherwise (for writers that want a file name, not a handle)."""
    path = Path(path)
    parent = _file_target(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, _umask_mode(0o666))
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_file(path: str | Path, mode: str = "w", **kw) -> Iterator:
    """Open a temporary file beside ``path``; rename it onto ``path`` on success."""
    path = Path(path)
    parent = _file_target(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    try:
        with os.fdopen(fd, mode, **kw) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _umask_mode(0o666))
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
        os.chmod(tmp, _umask_mode(0o777))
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
