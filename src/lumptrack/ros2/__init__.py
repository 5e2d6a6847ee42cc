"""ROS 2 nodes: the robust controller and a simulated robot behind ros2_control's topics.

The optional extra ``ros`` (``pip install "lumptrack[ros]"``) brings ``rclpy``, the
message packages and Fast DDS as wheels, and ``rosbags`` for rosbag2 files; the core of
lumptrack never imports this package.

- :mod:`lumptrack.ros2.settings`: the controller's and the simulated robot's settings,
  from a YAML file and ROS parameters;
- :mod:`lumptrack.ros2.joints`: ``JointState`` entries matched by name to the robot;
- :mod:`lumptrack.ros2.loop`: the per-sample logic (take-over, measured periods, trips,
  the log), free of ROS, so a bag replays through the very same code;
- :mod:`lumptrack.ros2.trajectory`: a ``JointTrajectory`` interpolated as a joint
  trajectory controller would;
- :mod:`lumptrack.ros2.controller_node` and :mod:`lumptrack.ros2.sim_node`: the nodes;
- :mod:`lumptrack.ros2.bag`: record a bag (rosbags' writer) and replay one offline.
"""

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
