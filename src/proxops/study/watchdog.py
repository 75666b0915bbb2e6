"""The per-chunk progress watchdog: a chunk whose trials make no progress for too long is stopped, naming it.

A chunk counts as making progress each time its batch of trials has advanced another 100 steps (the
engine's progress report), and when it starts and ends. Where no progress comes for `DEFAULT_S`
seconds (``proxops study --stall-timeout``), the chunk stops with `ChunkStalled`, naming the chunk,
its trials and its controller's plugin file: a controller that hangs (sleeps, waits for input, loops
forever in Python) stops the study with exit status 2, and the finished chunks stay. A plugin file's
import is watched the same way wherever it is imported (`proxops.gnc.plugins.load`).

The watchdog is a real-time interval timer (``SIGALRM``) re-armed at each report, in the process that
runs the chunk (the driver for one worker, each pool worker otherwise); it needs the process's main
thread, so chunks that a Dask worker runs on its threads are not watched.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

DEFAULT_S = 600.0
"""Seconds a chunk may go without progress before it is stopped (``--stall-timeout``; 0 turns the watchdog off)."""


class ChunkStalled(BaseException):
    """A chunk that made no progress within its limit. A BaseException, as KeyboardInterrupt is, so that the
    `except Exception` around a user's controller does not take it for the controller's own error."""

    def __reduce__(self):  # pickled from a pool worker with its message
        return (type(self), self.args)


_active = False
"""Whether a watch is running in this process (one at a time: the interval timer is the process's)."""


def unwatched(*_args) -> None:
    """What `watch` yields where it does not watch."""
    return None


@contextmanager
def watch(what: str, limit_s: float | None):
    """Within the block, stop with `ChunkStalled` ("`what` made no progress for ...") unless the function it
    yields is called at least every `limit_s` seconds. No watchdog (the function does nothing) for a
    `limit_s` of None or 0, off the main thread, or where the platform has no interval timers."""
    global _active
    if (_active or not limit_s or threading.current_thread() is not threading.main_thread()
            or not hasattr(signal, "setitimer")):  # a watch within a watch: the outer one keeps watching
        yield unwatched
        return

    def expired(_signum, _frame):
        raise ChunkStalled(f"{what} made no progress for {limit_s:g} s (a controller that hangs?)")

    def beat(*_args) -> None:
        signal.setitimer(signal.ITIMER_REAL, limit_s)

    old = signal.signal(signal.SIGALRM, expired)
    _active = True
    beat()
    try:
        yield beat
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        _active = False
