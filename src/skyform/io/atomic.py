"""Writing outputs so that nothing half-written is ever left behind.

Every file goes to a temporary name in the same folder and is renamed when complete; a result
folder is assembled under a temporary name and swapped into place. Interrupts (SIGINT, SIGTERM,
SIGHUP) are held back during the swap and the clean-up, so Ctrl-C can never land between "the
old result moved aside" and "the new one in place". Contents are fsynced before the rename and
the parent folder after it, so a power cut leaves the old result or the new one, not an empty
file under a final name. Permissions follow the umask, as for any file the user creates.

What cannot be covered: SIGKILL (or a crash of the machine) during the write leaves the
temporary ``.NAME.*.tmp`` beside the output; the output itself is still the previous result.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

RESULT_MARKER = "metrics.json"
_HELD = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class OutputError(Exception):
    """An output location that cannot be used. ``str()`` is one line."""


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """Hold SIGINT, SIGTERM and SIGHUP back for the duration: one that arrives is recorded and
    delivered (to the handler in place before) when the block ends.

    Done with Python handlers, not ``pthread_sigmask``: numpy's BLAS threads do not block the
    signal, so the kernel hands it to one of them and Python runs the handler in the main thread
    at once. Python runs signal handlers only in the main thread; elsewhere this is a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []

    def hold(signum, frame):
        pending.append(signum)

    before = {sig: signal.signal(sig, hold) for sig in _HELD}
    try:
        yield
    finally:
        for sig, handler in before.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        if pending:
            signal.raise_signal(pending[0])


def _umask_mode(mode: int) -> int:
    """``mode`` less the process umask: what a plain ``open``/``mkdir`` would have given
    (mkstemp / mkdtemp create 0600 / 0700, meant for the temporary name only)."""
    umask = os.umask(0)
    os.umask(umask)
    return mode & ~umask


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(folder: Path) -> None:
    """fsync every file under ``folder`` and the folders themselves."""
    for root, _dirs, files in os.walk(folder):
        for name in files:
            _fsync_path(Path(root) / name)
        _fsync_path(Path(root))


def _remove(path: Path) -> None:
    if path.is_symlink() or path.is_file():
        path.unlink(missing_ok=True)
    elif path.exists():
        shutil.rmtree(path, ignore_errors=True)


def _write_error(path: Path, e: OSError) -> OutputError:
    return OutputError(f"{path}: cannot write ({e.strerror or e})")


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
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=parent)
        os.close(fd)
    except OSError as e:
        raise _write_error(path, e) from None
    try:
        yield Path(tmp)
        os.chmod(tmp, _umask_mode(0o666))
        _fsync_path(Path(tmp))
        with signals_held():
            os.replace(tmp, path)
        _fsync_path(parent)
    except BaseException as e:
        with signals_held():
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        if isinstance(e, OSError):
            raise _write_error(path, e) from None
        raise


@contextlib.contextmanager
def atomic_file(path: str | Path, mode: str = "w", **kw) -> Iterator:
    """Open a temporary file beside ``path``; rename it onto ``path`` on success
    (:func:`atomic_path` with the file opened for you)."""
    with atomic_path(path) as tmp, open(tmp, mode, **kw) as fh:
        yield fh


def check_result_target(out: str | Path, marker: str = RESULT_MARKER) -> Path:
    """Refuse an output folder we must not replace: a file, a non-empty folder that is not a
    skyform result (holds no ``marker`` file), the current folder (or one holding it), or one in a
    folder we cannot write.

    Called before planning, so that an hour of planning is not lost to a bad ``--out``."""
    out = Path(out)
    full = Path(os.path.abspath(out))
    here = Path.cwd()
    if full == here or full in here.parents:
        raise OutputError(f"{out}: is the current folder or holds it; give a new folder name")
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / marker).is_file():
        raise OutputError(
            f"{out}: folder is not empty and holds no skyform result; not replacing it"
        )
    parent = full.parent
    if not parent.is_dir():
        raise OutputError(f"{out}: parent folder {out.parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{out}: parent folder {out.parent} is not writable")
    return out


@contextlib.contextmanager
def atomic_dir(out: str | Path, marker: str = RESULT_MARKER) -> Iterator[Path]:
    """Yield a temporary folder; on success it replaces ``out`` (the previous result, if any,
    is removed only after the new one is in place).

    Raises
    ------
    OutputError
        For a target :func:`check_result_target` refuses, and for any OSError while writing
        (disk full, permissions); the previous result is then untouched.
    """
    out = check_result_target(out, marker)
    full = Path(os.path.abspath(out))
    parent = full.parent
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{full.name}.", suffix=".tmp", dir=parent))
    except OSError as e:
        raise _write_error(out, e) from None
    old: Path | None = None
    swapped = False
    try:
        os.chmod(tmp, _umask_mode(0o777))  # mkdtemp makes 0700
        yield tmp
        _fsync_tree(tmp)
        with signals_held():
            if full.exists() or full.is_symlink():
                old = Path(tempfile.mkdtemp(prefix=f".{full.name}.", suffix=".old", dir=parent))
                os.rmdir(old)
                os.replace(full, old)
            try:
                os.replace(tmp, full)
            except BaseException:
                if old is not None:
                    os.replace(old, full)  # put the previous result back
                    old = None
                raise
            swapped = True
        _fsync_path(parent)
        if old is not None:
            with signals_held():
                _remove(old)
    except BaseException as e:
        with signals_held():
            if not swapped:
                shutil.rmtree(tmp, ignore_errors=True)
            if old is not None and swapped:
                _remove(old)
        if isinstance(e, OSError):
            raise _write_error(out, e) from None
        raise
