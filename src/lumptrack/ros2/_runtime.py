"""Starting and stopping rclpy for one command: a private context, no rclpy signal handler.

The command's own signal handling (:func:`lumptrack._lifetime.raise_on_termination`)
turns SIGTERM and SIGHUP into an exception in the main thread, and SIGINT is Python's
KeyboardInterrupt; both unwind through :func:`ros_context`, which destroys the nodes
(their DDS participants announce that they leave) and shuts the context down.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Sequence

from lumptrack.ros2._extras import require_rclpy


@contextlib.contextmanager
def ros_context(args: Sequence[str] = ()) -> Iterator[object]:
    """An initialized rclpy context for the block; shut down however the block ends."""
    rclpy = require_rclpy()
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.context.Context()
    rclpy.init(args=["lumptrack", *args], context=context,
               signal_handler_options=SignalHandlerOptions.NO)  # fmt: skip
    try:
        yield context
    finally:
        with contextlib.suppress(Exception):
            rclpy.shutdown(context=context)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[dict]:
    """Within the block, SIGINT, SIGTERM and SIGHUP only ask to stop (``state["signal"]``).

    An exception raised by a signal handler in the middle of rclpy's C++ code (taking a
    message, say) would come out as a RuntimeError; so the loop polls the request and
    stops between two callbacks. After the block the request is raised as
    :class:`~lumptrack._lifetime.Interrupted` (KeyboardInterrupt for SIGINT), so the
    command ends with the usual code.
    """
    import signal
    import threading

    from lumptrack._lifetime import Interrupted

    state: dict = {"signal": None}
    if threading.current_thread() is not threading.main_thread():
        yield state
        return

    def request(signum, frame):
        state["signal"] = signum

    wanted = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    previous = {sig: signal.signal(sig, request) for sig in wanted}
    try:
        yield state
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if state["signal"] == signal.SIGINT:
        raise KeyboardInterrupt
    if state["signal"] is not None:
        raise Interrupted(state["signal"])


def spin(executor, *, until=None, period: float = 0.05) -> None:
    """Spin ``executor`` in the main thread until ``until()`` is true (or forever).

    Short waits keep the main thread responsive to signals.
    """
    while until is None or not until():
        executor.spin_once(timeout_sec=period)


def stamp_ns(stamp) -> int:
    """A ``builtin_interfaces/Time`` as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def now_stamp(node):
    """The node clock's now as a ``builtin_interfaces/Time``."""
    return node.get_clock().now().to_msg()


def monotonic() -> float:
    """The monotonic clock [s]."""
    return time.monotonic()
