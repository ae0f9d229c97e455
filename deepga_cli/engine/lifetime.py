"""A helper process never outlives the process that started it (evaluation workers, calibration timers)."""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

PR_SET_PDEATHSIG = 1  # linux/prctl.h: the signal a process gets when its parent dies


def watch_parent(ppid: int) -> None:
    """End this process when its parent `ppid` ends, whatever signal ended it (SIGKILL included).

    Linux: the kernel sends SIGKILL on the parent's death (prctl PR_SET_PDEATHSIG).
    Elsewhere, and for a parent already gone before that, a thread polls the parent id.
    """
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass

    def poll():
        while os.getppid() == ppid:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=poll, daemon=True, name="watch-parent").start()
