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
