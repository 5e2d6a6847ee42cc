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

from lumptrack.ros2 import require_rclpy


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
