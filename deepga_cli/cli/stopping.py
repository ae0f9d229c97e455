"""Stopping a run from outside: SIGINT (Ctrl-C) or SIGTERM (a batch scheduler) asks the run to stop cleanly.

The first signal sets a flag the run loop watches: it finishes writing the
checkpoint (the episodes finished so far included) and the command exits
128 + the signal's number (130 for SIGINT, 143 for SIGTERM), the shell's
convention. A second signal exits at once with the same code: every file is
replaced atomically, so none is left damaged (a log line cut short is
dropped by `deepga resume`), and the workers die with the driver.
"""

from __future__ import annotations

import os
import signal
import sys
import threading

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopOnSignal:
    """A context in which SIGINT/SIGTERM set `event` (once) instead of ending the process."""

    def __init__(self):
        self.event = threading.Event()
        self.signum: int | None = None
        self._old: dict = {}

    @property
    def exit_code(self) -> int:
        return 128 + (self.signum or signal.SIGINT)

    def _handle(self, signum, frame) -> None:
        if self.event.is_set():  # the second signal: leave now
            try:
                sys.stderr.write("deepga: stopped at once; the last checkpoint is intact\n")
                sys.stderr.flush()
            finally:
                os._exit(128 + signum)
        self.signum = signum
        self.event.set()  # the run prints its one "stopped in generation ..." line once the checkpoint is written

    def __enter__(self) -> StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> bool:
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old = {}
        return False
