"""Child processes that end with their parent, and signals that end a command cleanly.

Two independent ways tie a child's life to its parent's (Linux):

- the *parent-death signal*: ``prctl(PR_SET_PDEATHSIG, sig)`` asks the kernel to send
  ``sig`` to the calling process when the thread that forked it ends, however it ends
  (SIGKILL included). :func:`die_with_parent` sets it in the child;
- the *watchdog pipe*: the parent keeps the write end of a pipe whose read end only the
  child holds; when the parent dies, for any reason, the kernel closes the write end and
  the child's read returns end-of-file (:func:`watch_parent_pipe`). This one also works
  where ``prctl`` does not exist, and survives a parent that forks threads.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import signal
import sys
import threading

_PR_SET_PDEATHSIG = 1


class Interrupted(BaseException):  # noqa: N818 - it is a signal, like KeyboardInterrupt
    """A termination signal (SIGTERM, SIGHUP) turned into an exception.

    Raised from the signal handler, it unwinds the stack so that every ``finally`` block
    runs (child processes stopped, temporary files removed).

    Attributes:
        signum: The signal number.
    """

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum

    @property
    def name(self) -> str:
        """The signal's name, e.g. ``"SIGTERM"``."""
        return signal.Signals(self.signum).name


def die_with_parent(sig: int = signal.SIGTERM, *, parent: int | None = None) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent dies.

    Args:
        sig: Signal to receive.
        parent: The expected parent's pid: if the parent is already gone (this process
            was reparented before the call), the process exits at once.

    Returns:
        Whether the parent-death signal is set (``False`` off Linux).
    """
    if not sys.platform.startswith("linux"):  # pragma: no cover
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:  # pragma: no cover
        return False
    if parent is not None and os.getppid() != parent:  # the parent died before prctl
        os._exit(0)
    return True


def watch_parent_pipe(fd: int, on_parent_death=None) -> threading.Thread:
    """Start a daemon thread that ends the process when the pipe ``fd`` reaches EOF.

    Args:
        fd: Read end of a pipe whose write end only the parent holds.
        on_parent_death: Called before exiting; default nothing.
    """

    def watch() -> None:
        with contextlib.suppress(OSError):
            while os.read(fd, 1):
                pass
        if on_parent_death is not None:
            with contextlib.suppress(Exception):
                on_parent_death()
        os._exit(0)

    thread = threading.Thread(target=watch, name="lumptrack-parent-watchdog", daemon=True)
    thread.start()
    return thread


TERMINATION_SIGNALS = (signal.SIGTERM, signal.SIGHUP)
"""Signals :func:`raise_on_termination` turns into :class:`Interrupted`."""


def _raise(signum, frame):
    raise Interrupted(signum)


@contextlib.contextmanager
def raise_on_termination():
    """Within the block, SIGTERM and SIGHUP raise :class:`Interrupted` (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, _raise) for sig in TERMINATION_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
