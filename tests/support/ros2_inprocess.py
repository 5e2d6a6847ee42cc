"""The controller node and a simulated robot in the test process, over DDS, in lockstep.

One rclpy context (on a DDS domain of its own, discovery on this machine only) and one
executor spin everything in the main thread: a rig node plays the robot
(:class:`~lumptrack.ros2.sim_node.SimulatedRobot`, advanced one period per sample and
published as ``sensor_msgs/JointState``), listens to the controller's command, state
and status topics, and calls the controller's life-cycle services. A sample waits for
the command that answers it, so plant time is exact however loaded the machine is.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from support.ros2_runs import domain_id

ANSWER_TIMEOUT = 5.0
"""How long a sample waits for its command [s] (wall clock; a loaded machine is slow)."""


class Rig:
    """A context, an executor and the rig node; nodes under test are added to it."""

    def __init__(self):
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        self._previous = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = rclpy.context.Context()
        self.domain = domain_id()
        rclpy.init(context=self.context, domain_id=self.domain,
                   signal_handler_options=SignalHandlerOptions.NO)  # fmt: skip
        try:  # rclpy's C++ executor takes a third of the time per message
            from rclpy.experimental import EventsExecutor as Executor
        except ImportError:
            from rclpy.executors import SingleThreadedExecutor as Executor
        self.executor = Executor(context=self.context)
        self.node = rclpy.create_node("lumptrack_test_rig", context=self.context)
        self.executor.add_node(self.node)
        self._names = iter(range(10**6))

    def close(self) -> None:
        import rclpy

        self.executor.remove_node(self.node)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        if self._previous is None:
            os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
        else:
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = self._previous

    def spin_until(self, done, timeout: float = ANSWER_TIMEOUT) -> bool:
        """Spin until ``done()`` (True) or the timeout (False)."""
        end = time.monotonic() + timeout
        while not done():
            if time.monotonic() > end:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def arm(self, robot: str, settings: dict, *, external: str = "", **sim) -> Arm:
        """A controller node (not configured yet) and a simulated robot behind its topics.

        With ``external`` (a node name), no node is made: the arm talks to that node,
        run elsewhere (``lumptrack ros2 controller --managed`` in a thread, say), with
        the settings given.
        """
        name = f"rig_{next(self._names)}"
        return Arm(self, robot, {"robot": robot, "controller_name": name,
                                 "joint_states_topic": f"/{name}/joint_states", **settings},
                   sim, external=external)  # fmt: skip


class Arm:
    """One controller node and its simulated robot on the rig."""

    def __init__(self, rig: Rig, robot: str, settings: dict, sim: dict, external: str = ""):
        from lifecycle_msgs.srv import ChangeState, GetState
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray, String
        from trajectory_msgs.msg import JointTrajectory

        from lumptrack.ros2.controller_node import ControllerNode
        from lumptrack.ros2.joints import JointMap
        from lumptrack.ros2.settings import ControllerSettings, SimSettings, settings_from
        from lumptrack.ros2.sim_node import SimulatedRobot

        self.rig = rig
        self.config = settings_from(ControllerSettings, settings)
        self.sim = SimulatedRobot(SimSettings(robot=robot, rate=1.0 / self.config.Ts, **sim))
        self.period = self.config.Ts
        self.settings = settings
        self.joint_map = JointMap(self.sim.robot, self.config.joints)
        self.node_name = external or self.config.controller_name
        self.controller = None
        if not external:
            self.controller = ControllerNode(settings, node_name=self.node_name,
                                             context=rig.context)  # fmt: skip
            rig.executor.add_node(self.controller)
        node, c = rig.node, self.config
        self.commands: list[tuple[float, np.ndarray]] = []  # (plant time, message data)
        self.status: list[dict] = []
        self.published = 0
        self._entities = [
            node.create_subscription(Float64MultiArray, c.command_topic, self._on_command, 100),
            node.create_subscription(
                String, c.status_topic, lambda m: self.status.append(json.loads(m.data)), 100
            ),
        ]  # fmt: skip
        self._joint_states = node.create_publisher(JointState, c.joint_states_topic, 10)
        self._trajectory = node.create_publisher(JointTrajectory, c.reference_topic, 10)
        self._entities += [self._joint_states, self._trajectory]
        self._change = node.create_client(ChangeState, f"/{self.node_name}/change_state")
        self._get = node.create_client(GetState, f"/{self.node_name}/get_state")
        self._entities += [self._change, self._get]
        self._origin_ns = 1_800_000_000 * 10**9
        self._closed = False

    @property
    def rows(self) -> list:
        """The controller's updates (its loop's rows; the state topic carries the same)."""
        loop = None if self.controller is None else self.controller.loop
        return [] if loop is None else loop.rows

    def _on_command(self, msg) -> None:
        self.commands.append((self.sim.t, np.array(msg.data)))
        # the effort controller's joints are the node's: back to the robot's order, then
        # a zero-order hold from the sample answered
        loop = None if self.controller is None else self.controller.loop
        joints = self.joint_map if loop is None else loop.joints
        self.sim.command(joints.from_message(msg.data), self.sim.t)

    def close(self) -> None:
        """Destroy the controller node (if the rig made it) and the rig's entities of it."""
        if self._closed:
            return
        self._closed = True
        rig = self.rig
        if self.controller is not None:
            rig.executor.remove_node(self.controller)
            self.controller.destroy_node()
        for entity in self._entities:
            for destroy in ("destroy_subscription", "destroy_publisher", "destroy_client"):
                try:
                    getattr(rig.node, destroy)(entity)
                    break
                except Exception:  # noqa: S112 - not this kind of entity
                    continue

    # -- the life cycle through its services -------------------------------------------

    def transition(self, label: str) -> bool:
        """Ask the controller's ``change_state`` service for a transition; its success."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        ids = {"configure": Transition.TRANSITION_CONFIGURE,
               "activate": Transition.TRANSITION_ACTIVATE,
               "deactivate": Transition.TRANSITION_DEACTIVATE,
               "cleanup": Transition.TRANSITION_CLEANUP}  # fmt: skip
        shutdowns = {"unconfigured": Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
                     "inactive": Transition.TRANSITION_INACTIVE_SHUTDOWN,
                     "active": Transition.TRANSITION_ACTIVE_SHUTDOWN}  # fmt: skip
        if label == "shutdown":  # from the state the node is in
            ids[label] = shutdowns[self.state()]
        assert self.rig.spin_until(lambda: self._change.service_is_ready(), 30.0)
        request = ChangeState.Request()
        request.transition.id = ids[label]
        future = self._change.call_async(request)
        assert self.rig.spin_until(future.done, 60.0), f"no answer to {label}"
        return bool(future.result().success)

    def state(self) -> str:
        """The controller's state label from its ``get_state`` service."""
        from lifecycle_msgs.srv import GetState

        assert self.rig.spin_until(lambda: self._get.service_is_ready(), 30.0)
        future = self._get.call_async(GetState.Request())
        assert self.rig.spin_until(future.done, 30.0)
        return future.result().current_state.label

    # -- the robot ---------------------------------------------------------------------

    def step(self, n: int = 1, *, answered: bool = True) -> int:
        """``n`` periods of the robot; each published sample waits for its command.

        Args:
            n: Periods.
            answered: Wait for the answer (the controller is active); otherwise give the
                controller a moment for each sample and go on.

        Returns:
            Commands received during the steps.
        """
        from sensor_msgs.msg import JointState

        before = len(self.commands)
        names = list(self.sim.robot.joint_names)
        for _ in range(n):
            self.sim.advance(self.sim.t + self.period)
            sample = self.sim.sample()
            if sample is None:
                continue
            theta, v, tau = sample
            msg = JointState()
            stamp = self._origin_ns + round(self.sim.t * 1e9)
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
            msg.name = names
            msg.position, msg.velocity, msg.effort = theta.tolist(), v.tolist(), tau.tolist()
            count = len(self.commands)
            self._joint_states.publish(msg)
            self.published += 1
            if answered:
                assert self.rig.spin_until(lambda n=count: len(self.commands) > n), (
                    f"no command answered the sample at t = {self.sim.t:.3f} s "
                    f"(status {self.status[-3:]})"
                )
            else:
                for _ in range(3):
                    self.rig.executor.spin_once(timeout_sec=0.002)
        return len(self.commands) - before

    def take_over(self) -> None:
        """Samples until the controller takes over (it waits for its command subscriber)."""
        for _ in range(400):
            if self.commands:
                return
            self.step(answered=False)
        raise AssertionError(f"no take-over: {self.status}")

    def send_trajectory(self, names, times, positions, velocities=()) -> None:
        """Publish a ``JointTrajectory`` starting now (zero stamp) and let it arrive."""
        from builtin_interfaces.msg import Duration
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        msg = JointTrajectory()
        msg.joint_names = list(names)
        for k, (t, p) in enumerate(zip(times, positions, strict=True)):
            point = JointTrajectoryPoint()
            point.positions = [float(x) for x in p]
            if velocities:
                point.velocities = [float(x) for x in velocities[k]]
            sec = int(t)
            point.time_from_start = Duration(sec=sec, nanosec=round((t - sec) * 1e9))
            msg.points.append(point)
        events = len(self.status)
        received = self.controller.trajectories_received
        assert self.rig.spin_until(lambda: self._trajectory.get_subscription_count() > 0)
        self._trajectory.publish(msg)
        assert self.rig.spin_until(
            lambda: self.controller.trajectories_received > received and len(self.status) > events
        ), "the controller did not answer the trajectory"
