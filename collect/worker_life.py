"""Worker processes end with the process that started them.

A "spawn" worker of ``collect run`` (or of the vision step) outlives a driver killed with
SIGKILL (the OOM killer, ``kill -9 PID`` of the driver alone): it is re-parented to PID 1
and goes on writing into the corpus, where a rerun trips over its sample. ``die_with_parent``
(called first in every worker's initializer) asks Linux to send the worker SIGKILL when its
parent ends (``prctl(PR_SET_PDEATHSIG)``), and, where that is not available, starts a
daemon thread that ends the worker once its parent is gone.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import sys
import threading
import time

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_POLL_S = 1.0


def _set_parent_death_signal(sig: int) -> bool:
    """``prctl(PR_SET_PDEATHSIG, sig)``; False where the call does not exist (not Linux)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:
        return False
    return libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(_POLL_S)
    os._exit(1)  # no cleanup: what the worker was writing is a temporary entry, removed by a rerun


def die_with_parent() -> None:
    """Make this process end as soon as its parent does (call it in the child, first)."""
    started_by = multiprocessing.parent_process()
    parent = started_by.pid if started_by is not None else os.getppid()
    if _set_parent_death_signal(signal.SIGKILL):
        if os.getppid() != parent:  # the parent died before the call: the signal never comes
            os._exit(1)
        return
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="die-with-parent").start()
