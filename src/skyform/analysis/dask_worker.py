"""Preloaded into the worker processes of the local cluster :mod:`skyform.analysis.parallel` starts.

A terminal sends Ctrl-C (SIGINT), and a hang-up (SIGHUP), to every process of its foreground
group. The ``skyform`` process handles it: it cancels the work and shuts its workers down. The
workers themselves must not also stop on it, each printing a KeyboardInterrupt traceback. (A
signal's *ignored* state is the only one that survives the workers' exec, but ignoring it in
``skyform`` while they start would lose a Ctrl-C; hence this preload.)
"""

from __future__ import annotations

import signal
import threading


def dask_setup(worker=None) -> None:
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGHUP):
            signal.signal(sig, signal.SIG_IGN)
