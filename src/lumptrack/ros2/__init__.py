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
- :mod:`lumptrack.ros2.bag`: record a bag (rosbags' writer), replay one offline, and
  identify A_e from a bag, a result or a result file
  (:func:`lumptrack.ros2.bag.identify_A_e`, also ``lumptrack.ros2.identify_A_e``).
"""

from __future__ import annotations

from lumptrack.ros2._extras import INSTALL_HINT as INSTALL_HINT
from lumptrack.ros2._extras import require_rclpy as require_rclpy
from lumptrack.ros2._extras import require_rosbags as require_rosbags
from lumptrack.ros2.bag import identify_A_e as identify_A_e
