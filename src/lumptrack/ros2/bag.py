"""rosbag2 files: record the nodes' topics with rosbags' writer, replay the estimator offline.

:class:`BagRecorder` subscribes to topics as serialized messages and writes them, as
they arrive, into a rosbag2 folder (MCAP storage by default) with ``rosbags``: no ROS
installation and no ``ros2 bag`` needed. :func:`replay_bag` reads a bag's
``sensor_msgs/JointState`` samples and runs the robust controller's estimator over their
stamps, with the recorded efforts as the applied torques:

- when the bag also holds the lumptrack controller's state topic
  (``/<controller_name>/lumptrack_state``), the replay takes over at the same sample and
  uses the same reference samples, so it computes the online controller's estimates
  again, to rounding (the same code on the same numbers);
- otherwise (a bag of another controller) the estimator starts fresh at the first
  complete sample (ẑ2 = η̂ = 0: allow a few 1/λ before trusting η̂), with the
  reference held there (it only matters for the commands). A sample without efforts
  takes the last command recorded on ``/<controller_name>/commands`` before it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lumptrack.errors import ResultFileError, SettingsError
from lumptrack.ros2._extras import require_rosbags

JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64_ARRAY = "std_msgs/msg/Float64MultiArray"
STRING = "std_msgs/msg/String"


def _typestore():
    require_rosbags()
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.LATEST)


def _message_class(msgtype: str):
    """The rclpy message class of ``"package/msg/Name"``."""
    import importlib

    package, kind, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ImportError, AttributeError):
        raise SettingsError(f"unknown message type {msgtype!r}") from None


class BagRecorder:
    """Record topics of a running rclpy node into a rosbag2 folder.

    Args:
        node: An rclpy node to subscribe with (its executor must spin).
        path: The bag folder to create (it must not exist).
        topics: ``{topic: message type}``, types as ``"sensor_msgs/msg/JointState"``.
        storage: ``"mcap"`` (rosbag2's default) or ``"sqlite3"``.
        late_joining: Topics whose publishers keep a transient-local history: the
            recorder asks for it, so samples published before it matched are recorded
            too (a publisher without one would not match such a subscription).

    Use it as a context manager: the bag is closed (and complete) at the end.
    """

    def __init__(self, node, path: str | os.PathLike[str], topics: dict[str, str], *,
                 storage: str = "mcap", late_joining=()):  # fmt: skip
        require_rosbags()
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugins = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
        if storage not in plugins:
            raise SettingsError(f"storage must be 'mcap' or 'sqlite3', got {storage!r}")
        self.path = Path(path)
        self.counts = dict.fromkeys(topics, 0)
        typestore = _typestore()
        self._writer = Writer(self.path, version=9, storage_plugin=plugins[storage])
        self._writer.open()
        self._node = node
        self._subscriptions = []
        for topic, msgtype in topics.items():
            durability = (DurabilityPolicy.TRANSIENT_LOCAL if topic in late_joining
                          else DurabilityPolicy.VOLATILE)  # fmt: skip
            qos = QoSProfile(depth=1000, durability=durability)
            connection = self._writer.add_connection(topic, msgtype, typestore=typestore)
            self._subscriptions.append(node.create_subscription(
                _message_class(msgtype), topic, self._writer_of(topic, connection), qos, raw=True
            ))  # fmt: skip

    def _writer_of(self, topic, connection):
        clock = self._node.get_clock()

        def write(data: bytes) -> None:
            self._writer.write(connection, clock.now().nanoseconds, data)
            self.counts[topic] += 1

        return write

    def close(self) -> None:
        """Stop recording and close the bag."""
        for subscription in self._subscriptions:
            self._node.destroy_subscription(subscription)
        self._subscriptions = []
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_bag(path: str | os.PathLike[str]) -> dict[str, list[tuple[int, object]]]:
    """Every message of the bag's JointState, Float64MultiArray and String topics.

    Returns:
        ``{topic: [(receive time [ns], message), ...]}`` in recording order.

    Raises:
        ResultFileError: Not a readable rosbag2 folder.
    """
    require_rosbags()
    from rosbags.rosbag2 import Reader

    typestore = _typestore()
    out: dict[str, list] = {}
    try:
        with Reader(Path(path)) as reader:
            wanted = [c for c in reader.connections
                      if c.msgtype in (JOINT_STATE, FLOAT64_ARRAY, STRING)]  # fmt: skip
            for connection, time_ns, raw in reader.messages(connections=wanted):
                message = typestore.deserialize_cdr(raw, connection.msgtype)
                out.setdefault(connection.topic, []).append((int(time_ns), message))
    except ResultFileError:
        raise
    except Exception as exc:  # rosbags' own errors: a missing or foreign folder
        raise ResultFileError(
            f"'{path}' is not a readable rosbag2 folder ({type(exc).__name__}: {exc})"
        ) from None
    return out


def replay_bag(path: str | os.PathLike[str], settings: dict):
    """Run the estimator over a bag's joint states; the run as a result.

    Args:
        path: The rosbag2 folder.
        settings: The controller's settings by name (as in its YAML file): the robot,
            the gains and the topics must be those of the recorded run.

    Returns:
        A :class:`~lumptrack.sim.simulate.SimulationResult` (``info["replay"]`` says
        which mode: ``"controller"`` or ``"estimator"``).

    Raises:
        ResultFileError: The bag has no joint states on the topic, or lacks a sample
            the controller's state topic refers to.
        SettingsError: A setting is wrong, or the samples have no efforts and the bag
            no commands (the estimator needs the applied torque).
    """
    from lumptrack.control.controllers import ReferenceSample
    from lumptrack.model.robots import load_robot
    from lumptrack.ros2._runtime import stamp_ns
    from lumptrack.ros2.loop import FRESH, TrackingLoop, loop_gains, unpack_row
    from lumptrack.ros2.settings import ControllerSettings, replace, settings_from

    config = settings_from(ControllerSettings, settings, where="replay settings")
    robot = load_robot(config.robot)
    topics = read_bag(path)
    samples = topics.get(config.joint_states_topic, [])
    if not samples:
        raise ResultFileError(
            f"bag '{path}' has no {JOINT_STATE} on {config.joint_states_topic} (topics: "
            f"{sorted(topics)}); set joint_states_topic to the one it has"
        )
    rows = [unpack_row(m.data, robot.nq, robot.nv) for _, m in topics.get(config.state_topic, [])]
    held = _HeldReference()
    gains = loop_gains(robot, config)  # the recorded run's (tuned for its reference kind)
    loop = TrackingLoop(robot, replace(config, reference="builtin") if config.reference ==
                        "topic" else config, reference=held, gains=gains)  # fmt: skip
    loop.arm()
    joints = loop.joints
    by_stamp = {}
    for _, message in samples:
        y, v, effort = joints.read(message.name, message.position, message.velocity,
                                   message.effort)  # fmt: skip
        by_stamp[stamp_ns(message.header.stamp)] = (y, v, effort)
    if rows:
        # a recording stopped mid-run may hold the last state rows but not yet their joint
        # states (the two topics arrive independently): those rows end the replay; a hole
        # before the end is refused
        last = rows[-1]
        while rows and rows[-1].stamp_ns not in by_stamp:
            rows.pop()
        for row in rows or [last]:
            sample = by_stamp.get(row.stamp_ns)
            if sample is None:
                raise ResultFileError(
                    f"bag '{path}': the controller's state refers to the joint state stamped "
                    f"{row.stamp_ns} ns, which the bag lacks on {config.joint_states_topic}; "
                    "record both topics for the whole run"
                )
            if row.kind == 1 and loop.origin_ns is not None:  # a take-over again (re-armed)
                loop.arm()
            loop.step(row.stamp_ns, *sample, reference=ReferenceSample(*row.reference),
                      kind=row.kind)  # fmt: skip
        mode = "controller"
    else:
        commands = [(t, joints.from_message(m.data))
                    for t, m in topics.get(config.command_topic, [])]  # fmt: skip
        times = np.array([t for t, _ in commands], dtype=np.int64)
        for receive_ns, message in samples:
            stamp = stamp_ns(message.header.stamp)
            y, v, effort = by_stamp[stamp]
            if not np.all(np.isfinite(effort)):
                k = int(np.searchsorted(times, receive_ns, side="right")) - 1
                if k < 0 and loop.origin_ns is None and not commands:
                    raise SettingsError(
                        f"bag '{path}': the joint states carry no efforts and the bag has no "
                        f"commands on {config.command_topic}: the estimator needs the applied "
                        "torque; record the command topic or set command_topic's controller_name"
                    )
                if k >= 0:
                    effort = np.where(np.isfinite(effort), effort, commands[k][1])
            if loop.origin_ns is None:
                if not (np.all(np.isfinite(y)) and np.all(np.isfinite(effort))):
                    continue
                held.hold(joints.coordinates(y), robot)
                loop.step(stamp, y, v, effort, kind=FRESH)
            else:
                loop.step(stamp, y, v, effort)
        mode = "estimator"
    result = loop.result(source=f"lumptrack replay of {Path(path).name}")
    result.info["replay"] = mode
    return result


class _HeldReference:
    """A reference that holds one configuration (a replay without the controller's)."""

    def __init__(self):
        self._sample = None

    def hold(self, theta, robot) -> None:
        from lumptrack.control.controllers import ReferenceSample

        zero = np.zeros(robot.nv)
        self._sample = ReferenceSample(robot.configuration(theta), zero, zero.copy())

    def sample(self, t: float):
        if self._sample is None:
            raise SettingsError("the replay's reference holds nothing yet")
        return self._sample


@dataclass(frozen=True)
class RecordedRun:
    """A bag's joint-state samples as arrays, as a robot recorded them (no estimator run).

    What :func:`~lumptrack.control.identification.identify_A_e` reads, under the names
    of a :class:`~lumptrack.sim.simulate.SimulationResult` and with its convention:
    ``tau[k]`` is the torque applied from sample ``k`` to sample ``k + 1``.

    Attributes:
        t: Time of each sample since the first [s], ``(K,)``, from the stamps.
        q: Measured configuration ``(K, nq)`` (NaN where a sample had none).
        v: Measured velocity ``(K, nv)`` [rad/s] (NaN where none).
        tau: Torque applied from each sample to the next [N·m], ``(K, nv)``: the effort
            the *next* sample reports (a joint state reports the effort being applied as
            it is read, i.e. the command of the period that just ended), or where it has
            none the last command recorded before that next sample. The last sample's
            is unknown and its row is left out of every array.
        stamp_ns: The stamps [ns], ``(K,)``.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    stamp_ns: np.ndarray


def recorded_run(path: str | os.PathLike[str], settings: dict | None = None, *,
                 robot=None) -> RecordedRun:  # fmt: skip
    """The joint states of a bag, in stamp order, with the torque applied after each.

    Args:
        path: The rosbag2 folder.
        settings: The controller's settings by name (``robot``, ``joint_states_topic``,
            ``joints``, ``controller_name`` for the command topic); the defaults otherwise.
        robot: The robot, if loaded already (default ``settings["robot"]``).

    Raises:
        ResultFileError: Not a bag, or fewer than two joint states on the topic.
        SettingsError: A sample without effort and no command recorded before it.
    """
    from lumptrack.model.robots import load_robot
    from lumptrack.ros2._runtime import stamp_ns
    from lumptrack.ros2.joints import JointMap
    from lumptrack.ros2.settings import ControllerSettings, settings_from

    values = dict(settings or {})
    if robot is not None:
        values.setdefault("robot", robot.name)
    config = settings_from(ControllerSettings, values, where="bag settings")
    robot = load_robot(config.robot) if robot is None else robot
    topics = read_bag(path)
    samples = topics.get(config.joint_states_topic, [])
    if len(samples) < 2:
        raise ResultFileError(
            f"bag '{path}' has {len(samples)} {JOINT_STATE} on {config.joint_states_topic} "
            f"(topics: {sorted(topics)}); set joint_states_topic to the one it has"
        )
    joints = JointMap(robot, config.joints)
    commands = [(t, joints.from_message(m.data)) for t, m in topics.get(config.command_topic, [])]
    times = np.array([t for t, _ in commands], dtype=np.int64)
    by_stamp = {}
    for receive_ns, message in samples:
        y, v, effort = joints.read(message.name, message.position, message.velocity,
                                   message.effort)  # fmt: skip
        if not np.all(np.isfinite(effort)):
            k = int(np.searchsorted(times, receive_ns, side="right")) - 1
            if k >= 0:
                effort = np.where(np.isfinite(effort), effort, commands[k][1])
        by_stamp.setdefault(stamp_ns(message.header.stamp), (y, v, effort))
    stamps = np.array(sorted(by_stamp), dtype=np.int64)
    y, v, effort = (np.array([by_stamp[s][i] for s in stamps], dtype=float) for i in range(3))
    applied = effort[1:]  # reported by the next sample
    unknown = np.flatnonzero(~np.all(np.isfinite(applied), axis=1))
    if unknown.size:
        raise SettingsError(
            f"bag '{path}': the joint state stamped {stamps[unknown[0] + 1]} ns carries no "
            f"effort and no command was recorded before it on {config.command_topic}: the "
            "applied torque is unknown; record the efforts or the command topic"
        )
    stamps = stamps[:-1]
    return RecordedRun(t=(stamps - stamps[0]) * 1e-9, q=y[:-1], v=v[:-1], tau=applied,
                       stamp_ns=stamps)  # fmt: skip


def identify_A_e_from_bag(path: str | os.PathLike[str], settings: dict | None = None, *,
                          robot=None, **options):  # fmt: skip
    """:func:`~lumptrack.control.identification.identify_A_e` on a bag's recorded samples.

    The fit reads the recorded positions, velocities and efforts (:func:`recorded_run`);
    no estimator runs, so no gains are needed to read the bag.

    Args:
        path: The rosbag2 folder of a run with a torque dither (see the identification's
            excitation).
        settings: The controller's settings by name: the robot (unless ``robot`` is
            given) and the topics if not the defaults.
        robot: The robot, if loaded already.
        **options: Passed to ``identify_A_e`` (``estimator_gains``, ``tracking_gains``,
            ``Ts`` to certify the estimate, ``window``, ...).
    """
    from lumptrack.control.identification import identify_A_e as identify
    from lumptrack.model.robots import load_robot
    from lumptrack.ros2.settings import ControllerSettings, settings_from

    if robot is None:
        robot = load_robot(settings_from(ControllerSettings, dict(settings or {})).robot)
    return identify(recorded_run(path, settings, robot=robot), robot, **options)


def identify_A_e(data, robot, *, settings: dict | None = None, **options):
    """:func:`~lumptrack.control.identification.identify_A_e` of a run, a result file or a bag.

    Also reachable as ``lumptrack.ros2.identify_A_e``.

    Args:
        data: A :class:`~lumptrack.sim.simulate.SimulationResult` (or anything with
            ``t``, ``q``, ``v``, ``tau``), the path of a result ``.npz``
            (``lumptrack simulate``'s, ``lumptrack replay``'s, the controller node's
            ``out``), or a rosbag2 folder (its joint states: :func:`recorded_run`).
        robot: The robot the run is of (a :class:`~lumptrack.model.robots.Robot`, or a
            registry name or URDF path).
        settings: For a bag, the controller's settings by name (its topics).
        **options: Passed to ``identify_A_e``.

    Raises:
        ResultFileError: A path that is neither a result file nor a bag.
    """
    from lumptrack.control.identification import identify_A_e as identify
    from lumptrack.model.robots import Robot, load_robot

    robot = robot if isinstance(robot, Robot) else load_robot(robot)
    if isinstance(data, str | os.PathLike):
        path = Path(data)
        if path.is_dir():
            return identify_A_e_from_bag(path, settings, robot=robot, **options)
        from lumptrack.sim.simulate import SimulationResult

        data = SimulationResult.load(path)
    return identify(data, robot, **options)
