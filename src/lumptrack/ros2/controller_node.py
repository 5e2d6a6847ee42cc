"""The robust controller as a managed ROS 2 node in front of a ros2_control effort controller.

Topics (``<c>`` is ``controller_name``):

- subscribes ``/joint_states`` (``sensor_msgs/JointState``, as ros2_control's
  ``joint_state_broadcaster`` publishes it) and, with ``reference: topic``,
  ``/<c>/joint_trajectory`` (``trajectory_msgs/JointTrajectory``);
- publishes ``/<c>/commands`` (``std_msgs/Float64MultiArray``, one effort per joint in
  the order of the ``joints`` parameter: what ``effort_controllers/
  JointGroupEffortController`` takes), ``/<c>/lumptrack_state`` (one
  :class:`~lumptrack.ros2.loop.StateRow` per update, packed as numbers) and
  ``/<c>/lumptrack_status`` (``std_msgs/String``, JSON: take-over, gaps, trips; a trip
  of the safety monitor as ``tripped`` with its ``reason`` and ``trip``: joint, time,
  value, bound).

Life cycle (``rclpy.lifecycle``): *configure* reads the parameters, loads the robot,
matches the joints and builds the controller (a bad setting fails the transition with
its message); *activate* arms the take-over: the next complete joint state, once the
command topic has a subscriber, is taken over bumplessly from its efforts (which
re-arms the safety monitor after a trip);
*deactivate* stops publishing commands; *cleanup* drops the topics. The effort
controller holds the last command it received when this node stops publishing (that is
ros2_control's behaviour, not this node's).
"""

from __future__ import annotations

import json

import numpy as np

from lumptrack.ros2._extras import require_rclpy
from lumptrack.ros2._runtime import now_stamp, stamp_ns
from lumptrack.ros2.loop import TAKEOVER, StateRow, TrackingLoop
from lumptrack.ros2.settings import ControllerSettings, defaults, settings_from
from lumptrack.ros2.trajectory import TrajectoryReference

require_rclpy()

from rcl_interfaces.msg import ParameterDescriptor  # noqa: E402
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402


def _ros_value(value):
    """A setting as a ROS parameter value (None for an empty list: not set)."""
    if isinstance(value, tuple | list):
        if len(value) == 0:
            return None
        if all(isinstance(x, str) for x in value):
            return [str(x) for x in value]
        if all(isinstance(x, list | tuple) for x in value):
            return [float(x) for row in value for x in row]  # a matrix, flattened
        return [float(x) for x in value]
    return value


class ControllerNode(LifecycleNode):
    """The managed controller node.

    Args:
        settings: Settings from a YAML file (names of
            :class:`~lumptrack.ros2.settings.ControllerSettings`); ROS parameters of the
            same names override them.
        node_name: The node's name.
        context: The rclpy context.
        on_tripped: Called with the message when the loop trips.
    """

    def __init__(self, settings: dict | None = None, *, node_name: str = "lumptrack_controller",
                 context=None, on_tripped=None):  # fmt: skip
        super().__init__(node_name, context=context)
        given = dict(settings or {})
        unknown = sorted(set(given) - set(defaults(ControllerSettings)))
        if unknown:
            settings_from(ControllerSettings, given, where="params")  # raises, naming them
        for name, default in defaults(ControllerSettings).items():
            self.declare_parameter(
                name, _ros_value(given.get(name, default)),
                ParameterDescriptor(dynamic_typing=True),
            )  # fmt: skip
        self.loop: TrackingLoop | None = None
        self.settings: ControllerSettings | None = None
        self.error: Exception | None = None
        self._on_tripped = on_tripped
        self._reported_trip = None
        self._entities = []
        self.trajectories_received = 0

    # -- life cycle --------------------------------------------------------------------

    def _read_settings(self) -> ControllerSettings:
        values = {}
        for name in defaults(ControllerSettings):
            value = self.get_parameter(name).value
            if value is None:
                continue
            if name == "A_e" and isinstance(value, list | tuple) and not isinstance(value, str):
                value = list(value)
            values[name] = value
        return settings_from(ControllerSettings, values, where="parameters")

    def on_configure(self, state) -> TransitionCallbackReturn:
        """Read the settings, load the robot, match the joints, build the controller."""
        from lumptrack.errors import LumptrackError
        from lumptrack.model.robots import load_robot

        try:
            settings = self._read_settings()
            robot = load_robot(settings.robot)
            if isinstance(settings.A_e, list) and len(settings.A_e) == robot.nv**2 > robot.nv:
                settings = settings.__class__(
                    **{**settings.__dict__, "A_e": np.reshape(settings.A_e, (robot.nv,) * 2)}
                )
            reference = None
            if settings.reference == "topic":
                from lumptrack.ros2.joints import JointMap

                reference = TrajectoryReference(JointMap(robot, settings.joints))
            loop = TrackingLoop(robot, settings, reference=reference)
            loop.warm_up()
        except LumptrackError as exc:
            self.error = exc
            self.get_logger().error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        self.settings, self.loop, self.error = settings, loop, None
        from rclpy.qos import qos_profile_sensor_data

        qos = qos_profile_sensor_data  # best effort, the newest few: never a backlog
        self._commands = self.create_publisher(Float64MultiArray, settings.command_topic, 10)
        self._state = self.create_publisher(Float64MultiArray, settings.state_topic, 100)
        self._state_subscribers = int(settings.state_subscribers)
        self._status = self.create_publisher(String, settings.status_topic, 10)
        self._joint_states = self.create_subscription(
            JointState, settings.joint_states_topic, self._on_joint_state, qos
        )
        self._entities = [self._commands, self._state, self._status, self._joint_states]
        if settings.reference == "topic":
            self._entities.append(self.create_subscription(
                JointTrajectory, settings.reference_topic, self._on_trajectory, 10
            ))  # fmt: skip
        self.get_logger().info(
            f"configured: robot {robot.name}, joints {loop.joints.joints}, Ts = {settings.Ts:g} s, "
            f"commands on {settings.command_topic}; gains {loop.gains.description}"
        )
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        """Arm the take-over at the next complete joint state."""
        self.loop.arm()
        self._reported_trip = None
        self.get_logger().info("active: taking over at the next complete joint state")
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        """Stop commanding."""
        self.loop.disarm()
        self._publish_status("deactivated")
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        """Drop the topics and the controller."""
        for entity in self._entities:
            if hasattr(entity, "publish"):
                self.destroy_publisher(entity)
            else:
                self.destroy_subscription(entity)
        self._entities = []
        self.loop = None
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        """Stop commanding."""
        if self.loop is not None:
            self.loop.disarm()
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        """Destroy the node and its life-cycle state machine, so it leaves the graph now.

        rclpy's ``LifecycleNode.destroy_node`` leaves the state machine, which holds the
        node's handle: the node stayed in the graph (and its context's DDS participant
        alive) until the garbage collector came by.
        """
        super().destroy_node()
        machine = getattr(self, "_state_machine", None)
        if machine is not None:
            machine.destroy_when_not_in_use()

    # -- topics ------------------------------------------------------------------------

    def _publish_status(self, event: str, **fields) -> None:
        if self.loop is None:
            return
        message = String()
        message.data = json.dumps({"event": event, **fields, **self.loop.info()})
        self._status.publish(message)

    def _on_joint_state(self, msg: JointState) -> None:
        loop = self.loop
        if loop is None:
            return
        stamp = stamp_ns(msg.header.stamp) or stamp_ns(now_stamp(self))
        y, v, effort = loop.joints.read(msg.name, msg.position, msg.velocity, msg.effort)
        reference = loop.reference
        if (isinstance(reference, TrajectoryReference) and loop.origin_ns is None
                and np.all(np.isfinite(y))):  # fmt: skip
            reference.hold(loop.joints.coordinates(y), 0.0)
        if loop.origin_ns is None and (
            self._commands.get_subscription_count() == 0
            or self._state.get_subscription_count() < self._state_subscribers
        ):
            return  # nobody takes the commands (or records) yet: no take-over into the void
        row = loop.step(stamp, y, v, effort)
        if row is not None:
            self._publish(row)
            if loop.trip is not None and self._reported_trip is None:
                self._reported_trip = message = loop.trip.describe()
                self.get_logger().error(
                    f"{message}; publishing the safe command (the applied torque decaying to "
                    "zero) until activated again"
                )
                self._publish_status("tripped", message=message,
                                     reason=loop.trip.reason.name)  # fmt: skip
                if self._on_tripped is not None:
                    self._on_tripped(message)
        elif loop.tripped is not None and self._reported_trip != loop.tripped:
            self._reported_trip = loop.tripped
            self.get_logger().error(f"tripped, no more commands: {loop.tripped}")
            self._publish_status("tripped", message=loop.tripped)
            if self._on_tripped is not None:
                self._on_tripped(loop.tripped)

    def _publish(self, row: StateRow) -> None:
        loop = self.loop
        command = Float64MultiArray()
        command.data = loop.joints.to_message(row.command)
        self._commands.publish(command)
        state = Float64MultiArray()
        data = row.pack()
        state.layout.dim = [MultiArrayDimension(
            label=f"lumptrack_state nq={loop.robot.nq} nv={loop.robot.nv}", size=len(data),
            stride=len(data),
        )]  # fmt: skip
        state.data = data
        self._state.publish(state)
        if row.kind != 0:
            self._publish_status("took over" if row.kind == TAKEOVER else "took over after a gap",
                                 stamp_ns=row.stamp_ns)  # fmt: skip

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        """Take a new trajectory from its stamp (or the last sample's instant), or refuse it.

        The answer goes to the status topic: ``trajectory accepted`` (its points and
        duration) or ``trajectory refused`` (why; the reference goes on as it was).
        """
        self.trajectories_received += 1
        loop = self.loop
        if loop is None or loop.origin_ns is None:
            reason = ("the controller has not taken over yet (activate it; a trajectory then "
                      "starts from the held position)")  # fmt: skip
            self.get_logger().warning(f"trajectory refused: {reason}")
            self._publish_status("trajectory refused", message=reason)
            return
        from lumptrack.errors import SettingsError

        start_ns = stamp_ns(msg.header.stamp) or (loop._last_ns or loop.origin_ns)
        points = msg.points
        times = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in points]
        try:
            loop.reference.set_trajectory(
                loop.time_of(start_ns), msg.joint_names, times,
                [list(p.positions) for p in points], [list(p.velocities) for p in points],
                [list(p.accelerations) for p in points],
            )  # fmt: skip
        except SettingsError as exc:
            self.get_logger().error(f"trajectory refused: {exc}")
            self._publish_status("trajectory refused", message=str(exc))
            return
        self._publish_status("trajectory accepted", points=len(points),
                             start_s=loop.time_of(start_ns), duration_s=times[-1])  # fmt: skip


def run_controller(settings: dict, *, ros_args=(), autostart: bool = True,
                   duration: float | None = None, out: str | None = None) -> dict:  # fmt: skip
    """Run the controller node until a signal (or ``duration`` after the take-over).

    Args:
        settings: Settings by name (from the YAML file and the command line).
        ros_args: Extra ROS arguments (remappings, parameters).
        autostart: Configure and activate at once, as ros2_control's spawner would;
            otherwise wait for a life-cycle manager.
        duration: Stop this long after the take-over [s]; default run until a signal.
        out: Write the run as a result ``.npz`` here when the node stops.

    Returns:
        The loop's counters (:meth:`TrackingLoop.info`).

    Raises:
        SettingsError: The configuration failed (the message says why).
    """
    from rclpy.executors import SingleThreadedExecutor

    from lumptrack.ros2._runtime import ros_context, spin, stop_on_signals

    if out:
        from lumptrack.files import check_output_file

        check_output_file(out)
    with stop_on_signals() as stop, ros_context(ros_args) as context:
        node = ControllerNode(settings, context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        try:
            if autostart:
                node.trigger_configure()
                if node.error is not None:
                    raise node.error
                node.trigger_activate()

            def done() -> bool:
                if stop["signal"] is not None:
                    return True
                loop = node.loop
                if loop is None or duration is None or not loop.rows:
                    return False
                return loop.rows[-1].t >= duration or loop.tripped is not None

            spin(executor, until=done)
        finally:
            loop = node.loop
            if loop is not None:
                loop.disarm()
                if out and loop.rows:
                    loop.result(source="lumptrack ros2 controller").save(out)
            executor.remove_node(node)
            node.destroy_node()
        return {} if loop is None else loop.info()
