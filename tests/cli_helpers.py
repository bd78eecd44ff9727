"""Running ``skyform ARGV`` through ``cli.main`` in the test process (no interpreter start)."""

from __future__ import annotations

import contextlib
import io
import subprocess
import traceback

from skyform.cli.app import main


def in_process(*argv: str) -> subprocess.CompletedProcess:
    """``skyform ARGV`` through cli.main in this process: exit status, stdout, stderr."""
    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(list(argv))
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 1
        except BaseException:  # what would have been a traceback
            err.write(traceback.format_exc())
            code = 1
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())


LINE_OF_THREE = """
name: line-of-three
drones:
  - {start: [0, 0, 10], goal: [0, 20, 10]}
  - {start: [6, 0, 10], goal: [6, 20, 10]}
  - {start: [12, 0, 10], goal: [12, 20, 10]}
stop: {max_iterations: 1000}
"""


def planned_line_of_three(folder):
    """Three drones 6 m apart flying 20 m side by side, planned by ``skyform run`` into
    ``folder / "R"`` (returned)."""
    from pathlib import Path

    folder = Path(folder)
    (folder / "s.yaml").write_text(LINE_OF_THREE)
    r = in_process("run", str(folder / "s.yaml"), "--out", str(folder / "R"))
    assert r.returncode == 0, r.stderr
    return folder / "R"
