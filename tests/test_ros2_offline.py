"""The ROS 2 package's logic without DDS: joints, settings, trajectories, the loop, replay.

The loop runs against lumptrack's plant in simulated time here, and a bag is written
with rosbags' writer from the very samples the loop took, so the replay can be compared
with the loop to the bit without any middleware.
"""

from __future__ import annotations

import numpy as np
import pytest

from lumptrack.errors import ResultFileError, SettingsError
from lumptrack.model.robots import load_robot
from lumptrack.ros2.joints import JointMap, check_joints
from lumptrack.ros2.loop import TAKEOVER, TrackingLoop, unpack_row
from lumptrack.ros2.settings import ControllerSettings, SimSettings, read_yaml, settings_from
from lumptrack.ros2.trajectory import TrajectoryReference
from lumptrack.studies.scenarios import arm_tracking_scenario


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def test_a_missing_extra_or_repeated_joint_is_named(ur5):
    names = list(ur5.joint_names)
    assert check_joints(ur5, names[::-1]) == names[::-1]
    with pytest.raises(SettingsError, match=r"missing \['wrist_3_joint'\]"):
        check_joints(ur5, names[:-1])
    with pytest.raises(SettingsError, match=r"not joints of the robot \['gripper'\]"):
        check_joints(ur5, [*names, "gripper"])
    with pytest.raises(SettingsError, match="repeated"):
        check_joints(ur5, [*names[:-1], names[0]])
    with pytest.raises(SettingsError, match="missing"):
        TrackingLoop(ur5, ControllerSettings(robot="ur5", joints=tuple(names[:2])))


def test_joint_states_are_read_by_name_and_commands_written_in_joint_order(ur5):
    order = list(ur5.joint_names)[::-1]
    joints = JointMap(ur5, order)
    theta = np.arange(ur5.nv, dtype=float) / 10
    message_names = ["gripper", *order]  # another joint first, any order
    position = [9.0, *theta[::-1]]
    y, v, tau = joints.read(message_names, position, [], [0.0, *range(ur5.nv)])
    np.testing.assert_array_equal(y, theta)
    assert np.all(np.isnan(v))  # ROS allows empty velocity arrays
    np.testing.assert_array_equal(tau, np.arange(ur5.nv)[::-1])
    y, _, _ = joints.read(message_names[:-1], position[:-1])  # a joint missing: NaN there
    assert np.isnan(y[0]) and np.all(np.isfinite(y[1:]))
    command = np.arange(ur5.nv, dtype=float)
    assert joints.to_message(command) == command[::-1].tolist()
    np.testing.assert_array_equal(joints.from_message(joints.to_message(command)), command)


def test_settings_from_a_ros_parameter_file_and_unknown_names(tmp_path):
    pytest.importorskip("yaml", reason="YAML settings need the 'ros' extra (pyyaml)")
    path = tmp_path / "params.yaml"
    path.write_text("lumptrack_controller:\n  ros__parameters:\n    robot: rr\n    lam: 80\n"
                    "    omega_c: 8.0\n    joints: [joint1, joint2]\n")  # fmt: skip
    settings = settings_from(ControllerSettings, read_yaml(path))
    assert (settings.robot, settings.lam, settings.joints) == ("rr", 80.0, ("joint1", "joint2"))
    assert isinstance(settings.lam, float)
    assert settings.command_topic == "/effort_controller/commands"
    with pytest.raises(SettingsError, match="unknown setting"):
        settings_from(ControllerSettings, {"lamda": 3})
    with pytest.raises(SettingsError, match="reference must be one of"):
        ControllerSettings(reference="file")
    with pytest.raises(SettingsError, match="lam is set but omega_c is not"):
        settings_from(ControllerSettings, {"lam": 80})
    with pytest.raises(SettingsError, match="A_e is set .* but lam and omega_c are not"):
        settings_from(ControllerSettings, {"A_e": "tune"})
    with pytest.raises(SettingsError, match="lockstep must be true or false"):
        settings_from(SimSettings, {"lockstep": "sometimes"})


def test_command_limits_anti_peaking_and_guard_from_yaml_reach_the_law(tmp_path):
    pytest.importorskip("yaml", reason="YAML settings need the 'ros' extra (pyyaml)")
    from lumptrack.control.controllers import CommandLimits, EstimateLimits, nominal_diagonal_A_e
    from lumptrack.ros2.loop import build_controller

    ur5 = load_robot("ur5")
    path = tmp_path / "limits.yaml"
    path.write_text("robot: ur5\nlam: 150\nomega_c: 10\ntorque_limits: [50, 50, 40, 10, 10, .inf]\n"
                    "rate_limits: 2000\nvelocity_margin: 2.0\neta_margin: 0.5\n"
                    "jump_margin: 3.0\nmax_consecutive: 7\n")  # fmt: skip
    law = build_controller(ur5, settings_from(ControllerSettings, read_yaml(path))).settings
    np.testing.assert_array_equal(law.command_limits.torque, [50, 50, 40, 10, 10, np.inf])
    np.testing.assert_array_equal(law.command_limits.rate, np.full(6, 2000.0))
    A_e = nominal_diagonal_A_e(ur5)
    tau_max = np.array([50, 50, 40, 10, 10, ur5.effort_limits[5]])  # inf: the URDF's for η̂
    expected = EstimateLimits.from_limits(ur5, A_e, torque_limits=tau_max, velocity_margin=2.0,
                                          eta_margin=0.5)  # fmt: skip
    np.testing.assert_allclose(law.estimate_limits.eta, expected.eta, rtol=1e-12)
    np.testing.assert_allclose(law.estimate_limits.velocity, 2.0 * ur5.model.velocityLimit)
    np.testing.assert_allclose(law.sample_guard.jump_speed, 3.0 * ur5.model.velocityLimit)
    assert law.sample_guard.max_consecutive == 7

    # the defaults: the description's effort limits, no rate limit; YAML's off (false) and
    # the string "off" switch the torque limits off
    default = build_controller(ur5, ControllerSettings(lam=150.0, omega_c=10.0)).settings
    np.testing.assert_array_equal(default.command_limits.torque,
                                  CommandLimits.from_robot(ur5).torque)  # fmt: skip
    assert np.all(np.isinf(default.command_limits.rate))
    path.write_text("lam: 150\nomega_c: 10\ntorque_limits: off\n")
    for values in (read_yaml(path), {"lam": 150, "omega_c": 10, "torque_limits": "off"}):
        off = build_controller(ur5, settings_from(ControllerSettings, values)).settings
        assert off.command_limits.off
    with pytest.raises(SettingsError, match=r"torque_limits must be one number per joint \(6"):
        build_controller(ur5, ControllerSettings(lam=150.0, omega_c=10.0, torque_limits=(1, 2)))
    for bad in ([5, -1], "fast", [True]):
        with pytest.raises(SettingsError, match="rate_limits must be numbers > 0|rate_limits "
                           "must be a list"):  # fmt: skip
            settings_from(ControllerSettings, {"rate_limits": bad})


def test_the_simulated_robot_on_mujoco_moves_as_the_pinocchio_plant_without_drive_effects():
    pytest.importorskip("mujoco", reason="plant: mujoco needs the 'mujoco' extra")
    from lumptrack.ros2.sim_node import SimulatedRobot
    from lumptrack.sim.mujoco_plant import MujocoPlant

    # without friction and rotor inertia the two engines integrate the same true arm: the
    # same hold, the same command (saturated at the same limits), the same motion
    sims = {}
    for plant in ("pinocchio", "mujoco"):
        settings = SimSettings(robot="ur5", plant=plant, armature_ratio=0.0,
                               friction_scale=0.0, nan_at=0.1, nan_samples=2)  # fmt: skip
        sim = SimulatedRobot(settings)
        sim.advance(0.05)  # held by its PD until the first command
        sim.command(sim.tau + np.array([0.5, -0.5, 0.5, 0.2, -0.2, 0.1]), sim.t)
        published = []
        for k in range(1, 61):
            sim.advance(0.05 + k * 0.005)
            published.append(sim.sample())
        sims[plant] = sim, published
    (pin_sim, _), (mj_sim, _) = sims["pinocchio"], sims["mujoco"]
    assert isinstance(mj_sim.plant, MujocoPlant) and not isinstance(pin_sim.plant, MujocoPlant)
    np.testing.assert_array_equal(mj_sim.plant.torque_limits, pin_sim.plant.torque_limits)
    for sim, _ in sims.values():  # a command beyond the limits is saturated alike
        assert sim.plant.saturate(np.full(6, 500.0))[5] == load_robot("ur5").effort_limits[5]
    assert np.abs(mj_sim.q - pin_sim.q).max() < 1e-5, np.abs(mj_sim.q - pin_sim.q).max()
    assert np.abs(mj_sim.v - pin_sim.v).max() < 1e-4
    assert np.abs(mj_sim.q - mj_sim.robot.home()).max() > 0.05  # it moved
    for sim, samples in sims.values():  # the same faults: two NaN samples 0.1 s in
        assert sim.counts["nan_samples"] == 2
        assert [k for k, (y, _, _) in enumerate(samples) if np.isnan(y).all()] == [19, 20]
    # the drive effects make the twin another arm
    twin = SimulatedRobot(SimSettings(robot="ur5", plant="mujoco"))
    assert np.all(twin.plant.armature > 0) and np.all(twin.plant.frictionloss > 0)
    with pytest.raises(SettingsError, match="plant must be one of"):
        SimSettings(plant="bullet")


def test_monitor_settings_from_yaml_build_the_laws_safety_monitor(tmp_path):
    pytest.importorskip("yaml", reason="YAML settings need the 'ros' extra (pyyaml)")
    from lumptrack.control.controllers import SafetyMonitor
    from lumptrack.ros2.loop import build_controller

    ur5 = load_robot("ur5")
    gains = "lam: 150\nomega_c: 10\n"
    assert build_controller(ur5, ControllerSettings(lam=150.0, omega_c=10.0)).monitor is None
    path = tmp_path / "monitor.yaml"
    path.write_text(gains + "monitor: true\nmonitor_following_error: 0.1\n"
                    "monitor_no_good_sample: 0.05\nmonitor_position_margin: 0.02\n"
                    "monitor_velocity_margin: 1.5\n"
                    "monitor_eta_estimate: [900, 900, 900, 1e4, 1e4, .inf]\n"
                    "monitor_decay: 0.1\n")  # fmt: skip
    monitor = build_controller(ur5, settings_from(ControllerSettings, read_yaml(path))).monitor
    expected = SafetyMonitor.from_robot(
        ur5, position_margin=0.02, velocity_margin=1.5, following_error=np.full(6, 0.1),
        no_good_sample=0.05, eta_estimate=np.array([900, 900, 900, 1e4, 1e4, np.inf]),
        decay=0.1,
    )  # fmt: skip
    assert monitor.to_dict() == expected.to_dict() and monitor.on_trip == "command"
    # a negative position margin and a zero velocity margin leave those bounds out
    path.write_text(gains + "monitor: true\nmonitor_position_margin: -1\n"
                    "monitor_velocity_margin: 0\n")  # fmt: skip
    loose = build_controller(ur5, settings_from(ControllerSettings, read_yaml(path))).monitor
    assert np.all(np.isinf(loose.velocity_estimate)) and np.all(np.isinf(loose.position_bounds[1]))
    assert np.all(np.isfinite(loose.reference_bounds[1]))  # the UR5's joint limits
    cases = [("monitor", "maybe", "monitor must be true or false"),
             ("monitor_velocity_margin", 0.5, "monitor_velocity_margin must be"),
             ("monitor_decay", -1.0, "monitor_decay must be finite"),
             ("monitor_following_error", [0.1, -1], "monitor_following_error must be")]  # fmt: skip
    for name, value, message in cases:
        with pytest.raises(SettingsError, match=message):
            settings_from(ControllerSettings, {name: value})
    with pytest.raises(SettingsError, match=r"monitor_following_error must be one number per"):
        build_controller(ur5, ControllerSettings(lam=150.0, omega_c=10.0, monitor=True,
                                                 monitor_following_error=(0.1, 0.2)))  # fmt: skip


def test_given_gains_are_used_as_given_with_the_nominal_A_e():
    from lumptrack.control.controllers import nominal_diagonal_A_e
    from lumptrack.ros2.loop import loop_gains

    robot = load_robot("rr")
    given = loop_gains(robot, ControllerSettings(robot="rr", lam=100.0, omega_c=8.0))
    assert (given.source, given.lam, given.omega_c) == ("given", 100.0, 8.0)
    np.testing.assert_array_equal(given.A_e, nominal_diagonal_A_e(robot))


@pytest.mark.parametrize("given", ["positions", "velocities", "accelerations"])
def test_trajectory_interpolation_meets_its_points_and_is_consistent(ur5, given):
    joints = JointMap(ur5)
    nv = ur5.nv
    reference = TrajectoryReference(joints, hold=ur5.home_theta)
    points = [ur5.home_theta + 0.2, ur5.home_theta - 0.1]
    velocities = [np.full(nv, 0.3), np.zeros(nv)] if given != "positions" else [(), ()]
    accelerations = [np.full(nv, -0.5), np.zeros(nv)] if given == "accelerations" else [(), ()]
    reference.set_trajectory(1.0, list(ur5.joint_names), [0.5, 1.5], points, velocities,
                             accelerations)  # fmt: skip
    p, v, a = reference.sample_coordinates(1.5)
    np.testing.assert_allclose(p, points[0], atol=1e-12)
    if given != "positions":
        np.testing.assert_allclose(v, velocities[0], atol=1e-12)
    if given == "accelerations":
        np.testing.assert_allclose(a, accelerations[0], atol=1e-9)
    np.testing.assert_allclose(reference.sample_coordinates(0.5)[0], ur5.home_theta)
    np.testing.assert_allclose(reference.sample_coordinates(9.0)[0], points[1], atol=1e-12)
    h = 1e-6  # the velocity and acceleration are the derivatives of the path
    for t in (1.2, 1.8, 2.2):
        p1, v1, a1 = reference.sample_coordinates(t)
        p2, v2, _ = reference.sample_coordinates(t + h)
        np.testing.assert_allclose((p2 - p1) / h, v1, atol=1e-4)
        if given != "positions":
            np.testing.assert_allclose((v2 - v1) / h, a1, atol=1e-3)
    with pytest.raises(SettingsError, match="does not name the joints"):
        reference.set_trajectory(0.0, ["shoulder_pan_joint"], [1.0], [[0.0]])


def _run_loop(robot, settings, *, seconds, nan_from=None, nan_count=0):
    """The loop against the scenario's plant in simulated time; the samples it took."""
    plant = arm_tracking_scenario(robot, duration=1.0, tuned=False).plant
    loop = TrackingLoop(robot, settings)
    q = np.array(loop.reference.sample(0.0).q)
    v = np.zeros(robot.nv)
    tau = np.array(plant.saturate(np.full(robot.nv, 0.5)))  # what the previous controller held
    loop.arm()
    samples, stamp0, commands = [], 1_700_000_000_000_000_000, []
    rng = np.random.default_rng(0)
    t = 0.0
    for k in range(int(seconds / settings.Ts)):
        stamp = stamp0 + round(t * 1e9)
        y = q.copy()
        if nan_from is not None and nan_from <= k < nan_from + nan_count:
            y[:] = np.nan
        samples.append((stamp, y, v.copy(), tau.copy()))
        row = loop.step(stamp, y, v.copy(), tau.copy())
        if row is not None:
            tau = np.array(plant.saturate(row.command))
            commands.append(row.command)
        dt = settings.Ts * (1.0 + 0.3 * rng.random())  # jittery periods: the measured path
        q, v, _ = plant.step(t, q, v, tau, dt)
        t += dt
    return loop, samples, commands


def test_take_over_is_bumpless_and_a_long_nan_run_trips_without_a_bad_command():
    robot = load_robot("rr")
    settings = ControllerSettings(robot="rr", Ts=0.005, lam=100.0, omega_c=8.0)
    loop, samples, commands = _run_loop(robot, settings, seconds=1.0, nan_from=100, nan_count=30)
    first = loop.rows[0]
    assert first.kind == TAKEOVER
    np.testing.assert_allclose(first.command, samples[0][3], rtol=1e-9, atol=1e-9)
    assert loop.tripped is not None and "20 consecutive bad samples" in loop.tripped
    assert len(loop.rows) == 100 + 19  # the 20th bad sample in a row trips: no command
    assert all(np.all(np.isfinite(c)) for c in commands)
    assert loop.step(samples[-1][0] + 10**9, *samples[-1][1:]) is None  # tripped: silent


def test_a_bag_of_the_loop_replays_its_estimates_to_the_bit(tmp_path):
    pytest.importorskip("rosbags", reason="bag replay needs the 'ros' extra")

    from lumptrack.ros2.bag import replay_bag

    robot = load_robot("rr")
    values = {"robot": "rr", "Ts": 0.005, "lam": 100.0, "omega_c": 8.0}
    settings = settings_from(ControllerSettings, values)
    loop, samples, _ = _run_loop(robot, settings, seconds=1.5, nan_from=150, nan_count=5)
    assert loop.tripped is None and loop.rows[-1].bad_samples.sum() == 10
    _write_bag(tmp_path / "bag", robot, settings, samples, loop.rows)
    unpacked = unpack_row(loop.rows[3].pack(), robot.nq, robot.nv)
    np.testing.assert_array_equal(unpacked.eta_hat, loop.rows[3].eta_hat)
    online = loop.result(source="test")
    replayed = replay_bag(tmp_path / "bag", values)
    assert replayed.info["replay"] == "controller"
    for name in ("t", "v_hat", "eta_hat", "tau_command", "q_ref"):
        np.testing.assert_array_equal(getattr(replayed, name), getattr(online, name))
    # without the controller's state the estimator starts fresh and meets the same η̂
    fresh = replay_bag(tmp_path / "bag", {**values, "controller_name": "another"})
    assert fresh.info["replay"] == "estimator"
    np.testing.assert_allclose(fresh.eta_hat[-50:], online.eta_hat[-50:], rtol=1e-6, atol=1e-6)
    path = fresh.save(tmp_path / "fresh.npz")
    assert len(type(fresh).load(path)) == len(fresh)
    # the command line writes the same replay
    from lumptrack.cli import main

    out = tmp_path / "replayed.npz"
    argv = ["replay", str(tmp_path / "bag"), "--robot", "rr", "--out", str(out)]
    for name, value in values.items():
        argv += ["--set", f"{name}={value}"]
    assert main(argv) == 0
    written = type(replayed).load(out)
    np.testing.assert_array_equal(written.eta_hat, online.eta_hat)
    assert written.info["replay"] == "controller"


def _write_bag(path, robot, settings, samples, rows, *, left_out=()):
    """A bag of the joint states (but those stamped ``left_out``) and the state rows."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from lumptrack.ros2.bag import FLOAT64_ARRAY, JOINT_STATE

    store = get_typestore(Stores.LATEST)
    types = store.types
    Time, Header = types["builtin_interfaces/msg/Time"], types["std_msgs/msg/Header"]
    Layout, Array = types["std_msgs/msg/MultiArrayLayout"], types[FLOAT64_ARRAY]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        states = writer.add_connection("/joint_states", JOINT_STATE, typestore=store)
        connection = writer.add_connection(settings.state_topic, FLOAT64_ARRAY, typestore=store)
        for stamp, y, v, tau in samples:
            if stamp in left_out:
                continue
            sec, nsec = divmod(stamp, 10**9)
            message = types[JOINT_STATE](
                header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=""),
                name=list(robot.joint_names), position=y, velocity=v, effort=tau,
            )  # fmt: skip
            writer.write(states, stamp, store.serialize_cdr(message, JOINT_STATE))
        for row in rows:
            message = Array(layout=Layout(dim=[], data_offset=0), data=np.array(row.pack()))
            writer.write(connection, row.stamp_ns + 1, store.serialize_cdr(message, FLOAT64_ARRAY))


def test_a_monitor_trip_and_its_safe_commands_replay_to_the_bit(tmp_path):
    pytest.importorskip("rosbags", reason="bag replay needs the 'ros' extra")
    from lumptrack.ros2.bag import replay_bag

    robot = load_robot("rr")
    values = {"robot": "rr", "Ts": 0.005, "lam": 100.0, "omega_c": 8.0, "monitor": True}
    settings = settings_from(ControllerSettings, values)
    loop, samples, commands = _run_loop(robot, settings, seconds=0.8, nan_from=100, nan_count=30)
    assert loop.tripped is None and loop.trip.reason.name == "BAD_SAMPLE_RUN"
    assert len(loop.rows) == len(samples) and all(np.all(np.isfinite(c)) for c in commands)
    _write_bag(tmp_path / "bag", robot, settings, samples, loop.rows)
    online = loop.result(source="test")
    replayed = replay_bag(tmp_path / "bag", values)
    np.testing.assert_array_equal(replayed.tau_command, online.tau_command)
    assert replayed.info["trip"] == online.info["trip"]


def test_a_recording_cut_before_its_last_joint_states_replays_up_to_them(tmp_path):
    """The last state rows may arrive without their joint states; a hole is refused."""
    pytest.importorskip("rosbags", reason="bag replay needs the 'ros' extra")
    from lumptrack.ros2.bag import replay_bag

    robot = load_robot("rr")
    values = {"robot": "rr", "Ts": 0.005, "lam": 100.0, "omega_c": 8.0}
    settings = settings_from(ControllerSettings, values)
    loop, samples, _ = _run_loop(robot, settings, seconds=0.5)
    stamps = [row.stamp_ns for row in loop.rows]
    _write_bag(tmp_path / "cut", robot, settings, samples, loop.rows, left_out=stamps[-2:])
    replayed = replay_bag(tmp_path / "cut", values)
    online = loop.result(source="test")
    assert len(replayed) == len(online) - 2
    np.testing.assert_array_equal(replayed.eta_hat, online.eta_hat[:-2])
    _write_bag(tmp_path / "hole", robot, settings, samples, loop.rows, left_out=stamps[10:11])
    with pytest.raises(ResultFileError, match="lacks on /joint_states"):
        replay_bag(tmp_path / "hole", values)


def test_A_e_is_identified_from_a_bag_as_from_the_run_it_recorded(tmp_path):
    pytest.importorskip("rosbags", reason="bags need the 'ros' extra")
    from types import SimpleNamespace

    import pinocchio as pin
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    import lumptrack
    from lumptrack.ros2 import identify_A_e
    from lumptrack.ros2.bag import FLOAT64_ARRAY, JOINT_STATE
    from lumptrack.studies.scenarios import torque_scale

    robot = load_robot("rr")
    scenario = arm_tracking_scenario(robot, duration=1.0, tuned=False)
    dithered = lumptrack.DitheredController(scenario.robust(), 0.1 * torque_scale(robot), seed=1)
    run = lumptrack.simulate(scenario.plant, dithered, scenario.reference, duration=1.0)
    # a bag as ros2_control records it: each joint state reports the effort applied over
    # the period that just ended; every third one has none, and the command answering
    # each sample arrives 0.1 ms after it
    store = get_typestore(Stores.LATEST)
    types = store.types
    Time, Header = types["builtin_interfaces/msg/Time"], types["std_msgs/msg/Header"]
    Layout, Array = types["std_msgs/msg/MultiArrayLayout"], types[FLOAT64_ARRAY]
    stamp0 = 1_700_000_000 * 10**9
    with Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        states = writer.add_connection("/joint_states", JOINT_STATE, typestore=store)
        topic = ControllerSettings().command_topic
        commands = writer.add_connection(topic, FLOAT64_ARRAY, typestore=store)
        for k, t in enumerate(run.t):
            stamp = stamp0 + round(t * 1e9)
            effort = run.tau[k - 1] if k % 3 and k > 0 else np.zeros(0)
            message = types[JOINT_STATE](
                header=Header(stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id=""),
                name=list(robot.joint_names), position=run.q[k], velocity=run.v[k],
                effort=np.asarray(effort, dtype=float),
            )  # fmt: skip
            writer.write(states, stamp, store.serialize_cdr(message, JOINT_STATE))
            command = Array(layout=Layout(dim=[], data_offset=0), data=run.tau_command[k].copy())
            writer.write(commands, stamp + 100_000, store.serialize_cdr(command, FLOAT64_ARRAY))
    assert np.array_equal(run.tau_command, run.tau)  # the RR states no effort limits
    expected = lumptrack.identify_A_e(
        SimpleNamespace(t=run.t[:-1], q=run.q[:-1], v=run.v[:-1], tau=run.tau[:-1]), robot
    )
    from_bag = identify_A_e(tmp_path / "bag", "rr")
    assert from_bag.samples == expected.samples
    np.testing.assert_allclose(from_bag.A_e, expected.A_e, rtol=1e-6)
    np.testing.assert_allclose(from_bag.full, expected.full, rtol=1e-6)
    model = scenario.plant.model
    true = np.diag(np.linalg.inv(pin.crba(model, model.createData(), from_bag.mean_q)))
    assert np.all(np.abs(np.diag(from_bag.A_e) / true - 1) < 0.2)
    # the replay's result (each tau the effort a sample reported, the period before it)
    from lumptrack.ros2.bag import replay_bag

    replayed = replay_bag(tmp_path / "bag", {"robot": "rr", "Ts": 1e-3, "lam": 400.0,
                                             "omega_c": 10.0})  # fmt: skip
    assert replayed.info["tau_period"] == "previous" and len(replayed) == len(run) - 1
    # sample 0 reported no effort: the replay starts at sample 1, which reports run.tau[0]
    np.testing.assert_array_equal(replayed.tau, run.tau[:-1])
    shifted = lumptrack.identify_A_e(replayed, robot)
    direct = lumptrack.identify_A_e(
        SimpleNamespace(t=run.t[1:-1], q=run.q[1:-1], v=run.v[1:-1], tau=run.tau[1:-1]), robot
    )
    np.testing.assert_allclose(shifted.A_e, direct.A_e, rtol=1e-6)
    # a result file's path works too, to the bit
    from_file = identify_A_e(run.save(tmp_path / "run.npz"), robot)
    np.testing.assert_array_equal(from_file.A_e, lumptrack.identify_A_e(run, robot).A_e)
    with pytest.raises(SettingsError, match="takes a result file's path or a rosbag2 folder"):
        lumptrack.identify_A_e(str(tmp_path / "bag"), robot)


def test_the_simulated_robot_applies_commands_after_their_latency_and_drops_samples():
    from lumptrack.ros2.sim_node import SimulatedRobot

    sim = SimulatedRobot(SimSettings(robot="rr", latency=0.012, drop_rate=0.3, seed=3))
    held = sim.tau.copy()
    sim.advance(0.1)
    command = np.array([1.5, -0.25])
    sim.command(command, sim.t)  # received at 0.1 s: applies at 0.112 s
    sim.command([np.nan, 0.0], sim.t)  # a drive refuses a non-finite command
    sim.command([1.0], sim.t)  # and one of the wrong size
    sim.advance(0.111)
    assert not sim.commanded and not np.array_equal(sim.tau, command)  # still its PD hold
    assert np.abs(sim.tau - held).max() < 5.0
    sim.advance(0.1125)
    assert sim.commanded and sim.first_command == pytest.approx(0.112, abs=1e-12)
    np.testing.assert_array_equal(sim.tau, command)
    assert sim.counts["non_finite_commands"] == 1 and sim.counts["bad_commands"] == 1
    published = sum(sim.sample() is not None for _ in range(2000))
    assert sim.counts["dropped"] == 2000 - published
    assert abs(sim.counts["dropped"] / 2000 - 0.3) < 0.04  # 3 σ of a binomial draw


def test_A_e_settings_of_the_node_nominal_tuned_and_given():
    from lumptrack.control.controllers import TrackingGains, nominal_diagonal_A_e
    from lumptrack.control.estimator import EstimatorGains
    from lumptrack.control.tuning import propose_diagonal_A_e
    from lumptrack.ros2.loop import loop_gains

    robot = load_robot("rr")
    given = {"robot": "rr", "Ts": 0.005, "lam": 180.0, "omega_c": 12.0}
    tuned = loop_gains(robot, settings_from(ControllerSettings, {**given, "A_e": "tune"}))
    proposal, _ = propose_diagonal_A_e(robot, estimator_gains=EstimatorGains(180.0),
                                       tracking_gains=TrackingGains.from_bandwidth(12.0),
                                       Ts=0.005)  # fmt: skip
    np.testing.assert_array_equal(tuned.A_e, proposal)
    assert not np.allclose(tuned.A_e, nominal_diagonal_A_e(robot))
    diagonal = loop_gains(robot, settings_from(ControllerSettings, {**given, "A_e": [2.0, 9.0]}))
    np.testing.assert_array_equal(diagonal.A_e, np.diag([2.0, 9.0]))
    matrix = [[2.0, 0.5], [0.5, 9.0]]
    full = loop_gains(robot, settings_from(ControllerSettings, {**given, "A_e": matrix}))
    np.testing.assert_array_equal(full.A_e, matrix)
    with pytest.raises(SettingsError, match="A_e must be 'nominal', 'tune' or numbers"):
        loop_gains(robot, settings_from(ControllerSettings, {**given, "A_e": "guess"}))
