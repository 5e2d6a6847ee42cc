"""The optional extra ``ros``: its imports, or a clear error with the fix."""

from __future__ import annotations

from lumptrack.errors import MissingDependencyError

INSTALL_HINT = 'pip install "lumptrack[ros]"'


def require_rclpy():
    """Import and return ``rclpy``, or raise :class:`MissingDependencyError` with the fix."""
    try:
        import rclpy
        import rclpy.lifecycle  # noqa: F401 - the controller is a managed node
        import sensor_msgs.msg  # noqa: F401
        import std_msgs.msg  # noqa: F401
        import trajectory_msgs.msg  # noqa: F401
    except ImportError as exc:
        raise MissingDependencyError(
            f"the ROS 2 nodes need rclpy and the ROS message packages ({exc}); install "
            f"them with: {INSTALL_HINT}"
        ) from None
    return rclpy


def require_rosbags():
    """Import and return ``rosbags``, or raise :class:`MissingDependencyError` with the fix."""
    try:
        import rosbags.rosbag2  # noqa: F401
        import rosbags.typesys  # noqa: F401
    except ImportError as exc:
        raise MissingDependencyError(
            f"reading or writing a rosbag2 file needs rosbags ({exc}); install it with: "
            f"{INSTALL_HINT}"
        ) from None
    import rosbags

    return rosbags
