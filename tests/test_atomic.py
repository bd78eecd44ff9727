"""atomic.py: temporary names, the swap, clean-up, permissions, write errors."""

from __future__ import annotations

import os
import signal
import stat

import pytest

from skyform.io import atomic
from skyform.io.atomic import OutputError, atomic_dir, atomic_file, check_result_target


def _result(folder, text):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "metrics.json").write_text(text)


def test_result_folder_and_files_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        with atomic_dir(tmp_path / "R") as tmp:
            (tmp / "metrics.json").write_text("{}")
        with atomic_file(tmp_path / "f.txt") as fh:
            fh.write("x")
    finally:
        os.umask(old)
    # mkdtemp / mkstemp make 0700 / 0600: a result other users could not read
    assert stat.S_IMODE((tmp_path / "R").stat().st_mode) == 0o755
    assert stat.S_IMODE((tmp_path / "f.txt").stat().st_mode) == 0o644


def test_a_write_error_is_one_line_and_keeps_the_previous_result(tmp_path):
    out = tmp_path / "R"
    _result(out, "old")
    with pytest.raises(OutputError, match=r"R: cannot write \(No space left on device\)"):
        with atomic_dir(out):
            raise OSError(28, "No space left on device")
    assert (out / "metrics.json").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["R"]


def test_a_failed_swap_puts_the_previous_result_back(tmp_path, monkeypatch):
    out = tmp_path / "R"
    _result(out, "old")
    real = os.replace
    calls = []

    def flaky(src, dst):
        calls.append((src, dst))
        if len(calls) == 2:  # the new folder onto R, after R was moved aside
            raise OSError(5, "Input/output error")
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", flaky)
    with pytest.raises(OutputError, match="Input/output error"):
        with atomic_dir(out) as tmp:
            (tmp / "metrics.json").write_text("new")
    assert (out / "metrics.json").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["R"]


def test_ctrl_c_during_the_swap_waits_until_it_is_done(tmp_path, monkeypatch):
    """A SIGINT that arrives between 'old moved aside' and 'new in place' is held back: the
    KeyboardInterrupt comes after the swap, the new result is complete, nothing is left over."""
    out = tmp_path / "R"
    _result(out, "old")
    real = os.replace

    def replace_then_ctrl_c(src, dst):
        real(src, dst)
        if str(dst).endswith(".old"):  # R has just been moved aside
            signal.raise_signal(signal.SIGINT)  # delivered to this thread, at once

    monkeypatch.setattr(atomic.os, "replace", replace_then_ctrl_c)
    # Python's own Ctrl-C handler, whatever this process inherited (a shell starts background
    # jobs with SIGINT ignored, and Python then keeps it ignored)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _swap_with_ctrl_c(out)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert (out / "metrics.json").read_text() == "new"
    assert [p.name for p in tmp_path.iterdir()] == ["R"]


def _swap_with_ctrl_c(out):
    with pytest.raises(KeyboardInterrupt):
        with atomic_dir(out) as tmp:
            (tmp / "metrics.json").write_text("new")


def test_contents_are_synced_before_the_rename(tmp_path, monkeypatch):
    synced = []
    real = os.fsync
    monkeypatch.setattr(atomic.os, "fsync", lambda fd: (synced.append(fd), real(fd)))
    with atomic_dir(tmp_path / "R") as tmp:
        for name in ("a.csv", "b.npz", "metrics.json"):
            (tmp / name).write_text(name)
    assert len(synced) >= 3 + 1 + 1  # three files, the folder, its parent


def test_a_symlinked_result_is_replaced_without_leftovers(tmp_path):
    real = tmp_path / "real"
    _result(real, "old")
    link = tmp_path / "R"
    link.symlink_to(real)
    with atomic_dir(link) as tmp:
        (tmp / "metrics.json").write_text("new")
    assert not link.is_symlink() and (link / "metrics.json").read_text() == "new"
    assert (real / "metrics.json").read_text() == "old"  # the link's target is not deleted
    assert sorted(p.name for p in tmp_path.iterdir()) == ["R", "real"]


@pytest.mark.parametrize("name", [".", ".."])
def test_the_current_folder_is_refused(tmp_path, monkeypatch, name):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    with pytest.raises(OutputError, match="current folder"):
        check_result_target(name)


def test_an_unwritable_parent_is_refused_before_planning(tmp_path, monkeypatch):
    monkeypatch.setattr(atomic.os, "access", lambda path, mode: False)
    with pytest.raises(OutputError, match="is not writable"):
        check_result_target(tmp_path / "R")


def test_cli_unwritable_out_is_one_line(cli, tmp_path):
    # a file where the parent folder should be: refused before planning, one line
    (tmp_path / "file").write_text("x")
    r = cli("run", "goal-near-obstacle", "--out", str(tmp_path / "file" / "R"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.splitlines()) == 1 and "does not exist" in r.stderr


@pytest.mark.slow
def test_any_file_system_error_is_one_line(cli, tmp_path):
    # plot makes its folder itself; under a regular file that fails with NotADirectoryError
    r = cli("run", "goal-near-obstacle", "--out", str(tmp_path / "R"))
    assert r.returncode == 0
    bad = tmp_path / "R" / "metrics.json" / "plots"
    r = cli("plot", str(tmp_path / "R"), "--out", str(bad))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.splitlines() == [f"skyform: error: {bad}: Not a directory"]
