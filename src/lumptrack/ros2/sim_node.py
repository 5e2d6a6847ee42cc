"""A simulated robot behind ros2_control's topics: lumptrack's plant in wall-clock time.

The node integrates the standard scenario's true plant
(:func:`~lumptrack.studies.scenarios.arm_tracking_scenario`: heavier than the URDF, with
friction and a disturbance), or its MuJoCo twin (``plant: mujoco``: the same true
model, disturbance and torque limits, the friction as MuJoCo's damping and dry-friction
constraint, a rotor inertia, joint-limit constraints), over the wall-clock time that
really elapses, holding the
last command it received on ``/<controller_name>/commands`` (saturated at the effort
limits), and publishes ``sensor_msgs/JointState`` (positions, velocities and the applied
efforts) on ``/joint_states`` at ``rate``, stamped with the plant's own time (the
instant the sample shows). Until the first command it holds the arm with the true
gravity torque and a stiff PD about its start, as the robot's previous controller
would, so a take-over sees a held effort.

Faults, as a real robot has them: ``latency`` (a command applies that long after it
arrives), ``drop_rate`` (samples not published), a burst of ``nan_samples`` NaN
positions at ``nan_at``, and a stall of ``stall_duration`` at ``stall_at`` (nothing is
published; the plant runs on with the command it holds); fault times count from the
first command applied, so they hit the controlled arm.
"""

from __future__ import annotations

import collections
import json

import numpy as np

from lumptrack.ros2._extras import require_rclpy
from lumptrack.ros2._runtime import monotonic
from lumptrack.ros2.settings import SimSettings

require_rclpy()

from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

MAX_STEP = 1e-3
"""Longest plant step [s] when catching up with the wall clock."""

HOLD_BANDWIDTH = 20.0
"""Bandwidth [rad/s] of the PD + gravity hold that keeps the arm at its start until the
first command (the robot's previous controller)."""


def _mujoco_twin(scenario, armature_ratio: float):
    """The MuJoCo twin of the scenario's plant (its limits, disturbance and true model)."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        from lumptrack.errors import MissingDependencyError

        raise MissingDependencyError(
            'plant: mujoco needs MuJoCo: pip install "lumptrack[mujoco]" (or plant: pinocchio)'
        ) from None
    from lumptrack.studies.mujoco_study import mujoco_arm_plant

    return mujoco_arm_plant(scenario, armature_ratio=armature_ratio)


class SimulatedRobot:
    """The plant, its held command and its faults, advanced to wall-clock times.

    Args:
        settings: The simulated robot's settings.
    """

    def __init__(self, settings: SimSettings):
        import pinocchio as pin

        from lumptrack.model.robots import load_robot
        from lumptrack.studies.scenarios import arm_tracking_scenario

        self.settings = settings
        self.robot = robot = load_robot(settings.robot)
        scenario = arm_tracking_scenario(
            robot, mass_scale=settings.mass_scale, friction_scale=settings.friction_scale,
            amplitude=settings.amplitude, duration=1.0, tuned=False,  # its plant only
        )  # fmt: skip
        self.plant = scenario.plant
        if settings.plant == "mujoco":
            self.plant = _mujoco_twin(scenario, settings.armature_ratio)
        self.q = np.array(scenario.reference.sample(0.0).q)
        self.v = np.zeros(robot.nv)
        model = self.plant.model
        self._pin, self._model, self._data = pin, model, model.createData()
        self._q_hold = self.q.copy()
        inertia = np.diag(pin.crba(model, self._data, self.q)).copy()
        self._hold_gains = (inertia * HOLD_BANDWIDTH**2, 2.0 * inertia * HOLD_BANDWIDTH)
        self.commanded = False
        self.first_command: float | None = None
        self.tau = self._holding_torque()
        self.t = 0.0
        self.pending: collections.deque = collections.deque()
        self.counts = {"published": 0, "dropped": 0, "nan_samples": 0, "stalled": 0,
                       "commands": 0, "non_finite_commands": 0, "bad_commands": 0,
                       "answer_timeouts": 0}  # fmt: skip
        self._nan_left = int(settings.nan_samples) if settings.nan_at >= 0 else 0
        self._rng = np.random.default_rng(settings.seed)
        self.plant.step(0.0, self.q, self.v, self.tau, 1e-4)  # compile before the clock runs

    def _holding_torque(self) -> np.ndarray:
        """Gravity of the true model plus a stiff PD about the start [N·m], saturated."""
        pin = self._pin
        gravity = pin.computeGeneralizedGravity(self._model, self._data, self.q)
        error = pin.difference(self._model, self.q, self._q_hold)
        kp, kd = self._hold_gains
        return self.plant.saturate(np.array(gravity) + kp * error - kd * self.v)

    def command(self, values, now: float) -> None:
        """A command received at plant time ``now`` [s]: applied after the latency."""
        self.counts["commands"] += 1
        values = np.asarray(values, dtype=float)
        if values.shape != (self.robot.nv,):
            self.counts["bad_commands"] += 1
            return
        if not np.all(np.isfinite(values)):
            self.counts["non_finite_commands"] += 1  # a drive refuses it: the old one holds
            return
        self.pending.append((now + self.settings.latency, self.plant.saturate(values)))

    def advance(self, until: float) -> None:
        """Integrate to plant time ``until`` [s], switching commands when they come due."""
        while self.pending and self.pending[0][0] <= until:
            due, tau = self.pending.popleft()
            self._integrate(max(due, self.t))
            if not self.commanded:
                self.first_command = max(due, self.t)
            self.tau, self.commanded = tau, True
        self._integrate(until)

    def _integrate(self, until: float) -> None:
        while self.t < until - 1e-12:
            dt = min(until - self.t, MAX_STEP)
            if not self.commanded:
                self.tau = self._holding_torque()
            self.q, self.v, _ = self.plant.step(self.t, self.q, self.v, self.tau, dt)
            self.t += dt

    def sample(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(positions, velocities, efforts)`` to publish now, or ``None`` (a fault)."""
        s = self.settings
        since = None if self.first_command is None else self.t - self.first_command
        if since is not None and 0 <= s.stall_at <= since < s.stall_at + s.stall_duration:
            self.counts["stalled"] += 1
            return None
        if s.drop_rate > 0 and self._rng.random() < s.drop_rate:
            self.counts["dropped"] += 1
            return None
        theta = self.robot.joint_coordinates(self.q)
        v = self.v.copy()
        if self._nan_left > 0 and since is not None and since >= s.nan_at:
            self._nan_left -= 1
            self.counts["nan_samples"] += 1
            theta, v = np.full_like(theta, np.nan), np.full_like(v, np.nan)
        self.counts["published"] += 1
        return theta, v, self.tau.copy()


def run_sim(settings: SimSettings, *, ros_args=(), duration: float | None = None,
            report: str | None = None) -> dict:  # fmt: skip
    """Run the simulated robot until a signal (or ``duration`` of plant time).

    Args:
        settings: Its settings.
        ros_args: Extra ROS arguments (remappings).
        duration: Stop after this plant time [s]; default run until a signal.
        report: Write the counters as JSON here when the node stops.

    Returns:
        The counters: samples published, dropped, NaN, stalled; commands received,
        non-finite and of the wrong size.
    """
    from rclpy.executors import SingleThreadedExecutor

    from lumptrack.files import atomic_write
    from lumptrack.ros2._runtime import ros_context, stop_on_signals

    sim = SimulatedRobot(settings)
    names = list(sim.robot.joint_names)
    period = 1.0 / settings.rate
    with stop_on_signals() as stop, ros_context(ros_args) as context:
        node = Node("lumptrack_sim", context=context)
        # a deep, transient-local history: a reliable recorder that joins late or falls
        # behind for a while still gets every sample (a controller takes the newest only)
        from rclpy.qos import DurabilityPolicy, QoSProfile

        history = QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        publisher = node.create_publisher(JointState, settings.joint_states_topic, history)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        clock = {"t0": monotonic(), "waiting": True}

        def on_command(msg: Float64MultiArray) -> None:
            # in lockstep the command answers the sample just published: it applies from
            # that sample's instant, as a zero-order hold does
            sim.command(msg.data, sim.t if settings.lockstep else monotonic() - clock["t0"])
            clock["waiting"] = True

        def take_commands() -> None:
            for _ in range(10):  # late or not, take every command that has arrived
                before = sim.counts["commands"]
                executor.spin_once(timeout_sec=0.0)
                if sim.counts["commands"] == before:
                    break

        def await_answer(before: int) -> None:
            limit = monotonic() + settings.answer_timeout
            while clock["waiting"] and sim.counts["commands"] == before and stop["signal"] is None:
                remaining = limit - monotonic()
                if remaining <= 0:
                    sim.counts["answer_timeouts"] += 1
                    clock["waiting"] = False  # go on unpaced by the controller until it answers
                    return
                executor.spin_once(timeout_sec=min(remaining, 0.05))

        node.create_subscription(Float64MultiArray, settings.command_topic, on_command, 10)
        try:
            origin_ns = node.get_clock().now().nanoseconds
            clock["t0"] = t0 = monotonic()
            deadline = t0
            k = 0
            while (duration is None or sim.t < duration) and stop["signal"] is None:
                k += 1
                deadline = deadline + period if settings.lockstep else t0 + k * period
                while (remaining := deadline - monotonic()) > 0 and stop["signal"] is None:
                    executor.spin_once(timeout_sec=min(remaining, 0.002))
                take_commands()
                if settings.lockstep:
                    now = k * period  # plant time: one period per sample, however late
                    deadline = max(deadline, monotonic() - period)  # no debt to catch up
                else:
                    now = monotonic() - t0
                    k = max(k, int(now / period))  # late: the next deadline ahead
                sim.advance(now)
                sample = sim.sample()
                if sample is None:
                    continue
                theta, v, tau = sample
                msg = JointState()
                stamp = origin_ns + round(sim.t * 1e9)
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                msg.name = names
                msg.position, msg.velocity, msg.effort = theta.tolist(), v.tolist(), tau.tolist()
                before = sim.counts["commands"]
                publisher.publish(msg)
                if settings.lockstep and sim.commanded:
                    await_answer(before)
        finally:
            executor.remove_node(node)
            node.destroy_node()
            if report:
                with atomic_write(report, "w") as file:
                    wall = monotonic() - clock["t0"]
                    counts = {**sim.counts, "plant_time_s": sim.t, "wall_time_s": wall}
                    file.write(json.dumps(counts) + "\n")
    return dict(sim.counts)
