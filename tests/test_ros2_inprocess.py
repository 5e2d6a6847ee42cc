"""The controller node over DDS in the test process: its life cycle, trajectories, faults.

One rig (a context, an executor, a node playing the robot) serves the module; each test
adds a controller node and a simulated RR arm behind its own topics, advanced in
lockstep (each sample waits for its command), so the assertions hold on a loaded
machine. The gains are given (the tuner's for 200 Hz: λ = 180 rad/s, ω_c = 12 rad/s),
which saves the tuning at each configuration; the processes' end-to-end test runs the
tuned defaults.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip(
    "rclpy", reason="the ROS 2 tests need the 'ros' extra: pip install 'lumptrack[ros]'"
)
with warnings.catch_warnings():  # rclpy's message generator imports lark, which imports sre_parse
    warnings.simplefilter("ignore", DeprecationWarning)
    import rosidl_generator_py  # noqa: F401

from support.ros2_inprocess import Rig  # noqa: E402

GAINS = {"Ts": 0.005, "lam": 180.0, "omega_c": 12.0}


@pytest.fixture(scope="module")
def rig():
    rig = Rig()
    yield rig
    rig.close()


@pytest.fixture
def arm(rig, request):
    made = []

    def make(settings=None, **sim):
        arm = rig.arm("rr", {**GAINS, **(settings or {})}, **sim)
        made.append(arm)
        return arm

    yield make
    for arm in made:
        arm.close()


def _publishers(arm) -> int:
    return arm.rig.node.count_publishers(arm.config.command_topic)


def _events(arm) -> list[str]:
    return [s["event"] for s in arm.status]


def _rms(error) -> float:
    return float(np.sqrt(np.mean(np.sum(np.asarray(error) ** 2, axis=1))))


def test_life_cycle_through_its_services_and_what_each_state_publishes(arm):
    from rclpy.parameter import Parameter

    a = arm()
    rig, node = a.rig, a.controller
    assert a.state() == "unconfigured" and _publishers(a) == 0
    assert a.step(5, answered=False) == 0

    # a bad setting fails the configuration with its message, and the node stays put
    node.set_parameters([Parameter("joints", value=["joint1"])])
    assert not a.transition("configure")
    assert a.state() == "unconfigured" and "missing ['joint2']" in str(node.error)
    node.set_parameters([Parameter("joints", value=["joint2", "joint1"])])  # command order
    assert a.transition("configure") and a.state() == "inactive"
    assert rig.spin_until(lambda: _publishers(a) == 1)
    assert a.step(10, answered=False) == 0 and a.rows == []  # inactive: silent

    assert a.transition("activate") and a.state() == "active"
    a.take_over()
    # bumpless: the first command is the effort the arm held, in the joints' order
    first = a.rows[0]
    assert first.kind == 1
    np.testing.assert_allclose(a.commands[0][1], first.effort[::-1], rtol=1e-12, atol=1e-12)
    assert a.step(40) == 40
    assert rig.spin_until(lambda: "took over" in _events(a))

    assert a.transition("deactivate") and a.state() == "inactive"
    assert rig.spin_until(lambda: "deactivated" in _events(a))
    held = a.commands[-1][1]
    assert a.step(20, answered=False) == 0  # inactive: no command; the arm holds the last
    np.testing.assert_array_equal(a.sim.tau, held[::-1])

    rows_before = len(a.rows)
    assert a.transition("activate") and a.state() == "active"
    a.step(1)  # taken over again at the next sample, from the effort held
    again = a.rows[rows_before]
    assert again.kind == 1
    np.testing.assert_allclose(a.commands[-1][1], held, rtol=1e-12, atol=1e-12)
    assert a.step(20) == 20
    assert rig.spin_until(lambda: _events(a).count("took over") == 2)

    assert a.transition("deactivate") and a.transition("cleanup")
    assert a.state() == "unconfigured" and node.loop is None
    assert rig.spin_until(lambda: _publishers(a) == 0)  # cleanup drops the topics
    assert a.transition("shutdown") and a.state() == "finalized"
    assert a.step(5, answered=False) == 0
    assert all(np.all(np.isfinite(c)) for _, c in a.commands)
    name = a.node_name
    a.close()
    assert rig.spin_until(lambda: name not in rig.node.get_node_names())  # destroyed: gone


def test_the_managed_command_waits_for_a_life_cycle_manager(rig, monkeypatch, tmp_path):
    import threading

    from lumptrack.cli import main
    from lumptrack.sim.simulate import SimulationResult

    settings = {**GAINS, "controller_name": "managed", "joint_states_topic": "/managed/js"}
    a = rig.arm("rr", settings, external="lumptrack_controller")
    out = tmp_path / "managed.npz"
    argv = ["ros2", "controller", "--managed", "--robot", "rr", "--duration", "0.3",
            "--out", str(out)]  # fmt: skip
    for name, value in settings.items():
        argv += ["--set", f"{name}={value}"]
    monkeypatch.setenv("ROS_DOMAIN_ID", str(rig.domain))  # the command's own context
    codes = []
    command = threading.Thread(target=lambda: codes.append(main(argv)))
    command.start()
    try:
        assert a.state() == "unconfigured"  # --managed: nothing until a manager says so
        assert a.step(5, answered=False) == 0
        assert a.transition("configure") and a.state() == "inactive"
        assert a.step(5, answered=False) == 0
        assert a.transition("activate") and a.state() == "active"
        a.take_over()
        a.step(55)  # the command stops 0.3 s after its take-over (61 updates)
        while command.is_alive() and a.sim.t < 5.0:
            a.step(answered=False)
    finally:
        command.join(timeout=60)
        a.close()
    assert codes == [0]
    run = SimulationResult.load(out)
    assert 0.3 <= run.t[-1] < 0.32 and run.info["gains"]["source"] == "given"
    np.testing.assert_allclose(run.tau_command[0], run.tau[0], rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(run.tau_command, np.array([c for _, c in a.commands]))
    # the command's node left the graph (rclpy's destroy_node alone would leave it there)
    gone = rig.spin_until(lambda: "lumptrack_controller" not in rig.node.get_node_names(), 15)
    assert gone, rig.node.get_node_names()


def test_a_trajectory_on_the_topic_is_tracked_preempted_and_refused_when_misnamed(arm):
    a = arm({"reference": "topic"})
    node = a.controller
    node.trigger_configure()
    assert node.error is None
    node.trigger_activate()
    names = list(a.sim.robot.joint_names)
    a.send_trajectory(names, [1.0], [[0.0, 0.0]])  # no sample taken yet: nothing to start from
    assert a.status[-1]["event"] == "trajectory refused"
    assert "has not taken over" in a.status[-1]["message"]
    a.take_over()
    a.step(20)
    start = a.sim.robot.joint_coordinates(a.rows[0].y)
    np.testing.assert_allclose(a.rows[-1].reference.q, start, atol=1e-12)  # holds at take-over

    # a move of 0.8 s with zero end velocity (a cubic), tracked to its end
    goal = start + np.array([0.3, -0.2])
    n0 = len(a.rows)
    a.send_trajectory(names, [0.8], [goal], velocities=[np.zeros(2)])
    assert a.status[-1]["event"] == "trajectory accepted"
    a.step(220)
    move = a.rows[n0:]
    error = [r.y - r.reference.q for r in move]
    np.testing.assert_allclose(move[-1].reference.q, goal, atol=1e-12)
    print(f"trajectory: RMS error over the move {_rms(error) * 1e3:.2f} mrad, final "
          f"{np.abs(move[-1].y - goal).max() * 1e3:.2f} mrad")  # fmt: skip
    assert _rms(error) < 0.02 and np.abs(move[-1].y - goal).max() < 0.01  # of a 0.36 rad move

    # a new trajectory preempts the old from its start, without a jump of the reference
    far, near = goal + np.array([-0.5, 0.4]), goal + np.array([0.1, 0.1])
    n1 = len(a.rows)
    a.send_trajectory(list(reversed(names)), [2.0], [far[::-1]])  # any order of names
    a.step(60)
    a.send_trajectory(names, [0.3, 0.6], [near - 0.05, near], velocities=[[0.1, 0.1], [0, 0]])
    assert a.status[-1]["event"] == "trajectory accepted"
    a.step(180)
    q_ref = np.array([r.reference.q for r in a.rows[n1:]])
    steps = np.abs(np.diff(q_ref, axis=0)).max()
    assert steps < 0.01, f"the reference jumped by {steps:.4f} rad"  # 2 rad/s at most
    np.testing.assert_allclose(q_ref[-1], near, atol=1e-12)
    assert np.abs(a.rows[-1].y - near).max() < 0.01

    # a trajectory that does not name the arm's joints is refused with the reason
    before = len(a.rows)
    a.send_trajectory(["joint1", "wrist"], [1.0], [[0.0, 0.0]])
    refusal = a.status[-1]
    assert refusal["event"] == "trajectory refused" and "['joint2']" in refusal["message"]
    assert a.step(20) == 20  # the controller goes on with the reference it had
    np.testing.assert_allclose(a.rows[-1].reference.q, near, atol=1e-12)
    assert len(a.rows) == before + 20 and a.controller.loop.tripped is None


def test_a_nan_burst_and_a_stall_are_ridden_out_without_a_non_finite_command(arm):
    from lumptrack.model.robots import load_robot
    from lumptrack.ros2.loop import LoopGains, build_controller, builtin_reference
    from lumptrack.sim.simulate import simulate
    from lumptrack.studies.scenarios import arm_tracking_scenario

    faults = {"nan_at": 0.3, "nan_samples": 10, "stall_at": 0.6, "stall_duration": 0.1}
    a = arm(**faults)
    a.controller.trigger_configure()
    a.controller.trigger_activate()
    a.take_over()
    a.step(300)  # 1.5 s
    loop = a.controller.loop
    info = loop.info()
    assert a.sim.counts["nan_samples"] == 10 and a.sim.counts["stalled"] in (20, 21)
    assert a.sim.counts["non_finite_commands"] == 0
    assert all(np.all(np.isfinite(c)) for _, c in a.commands)
    # 10 NaN samples in a row are fewer than the guard's 20: replaced by the estimator's
    # prediction, no trip; the 100 ms stall is a gap (longer than 5 Ts), advanced through
    assert info["tripped"] is None and min(info["bad_samples"]) == 10 and info["gaps"] == 1
    result = loop.result(source="test")
    after = result.t >= 1.0
    error = _rms((result.q - result.q_ref)[after])
    robot = load_robot("rr")
    gains = loop.gains
    assert isinstance(gains, LoopGains)
    plant = arm_tracking_scenario(robot, duration=1.0).plant
    clean = simulate(plant, build_controller(robot, loop.settings, gains),
                     builtin_reference(robot, loop.settings), duration=1.5)  # fmt: skip
    baseline = _rms((clean.q - clean.q_ref)[clean.t >= 1.0])
    print(f"faults: RMS error after them {error * 1e3:.2f} mrad, fault-free simulate "
          f"{baseline * 1e3:.2f} mrad")  # fmt: skip
    assert error <= 4.0 * baseline and error < 0.03


def test_command_limits_from_a_yaml_file_bound_the_published_commands(arm, tmp_path):
    from lumptrack.ros2.settings import read_yaml

    # unlimited, this run commands up to 3.0 and 0.17 N·m, at up to 42 N·m/s on joint1
    path = tmp_path / "limits.yaml"
    path.write_text("lumptrack_controller:\n  ros__parameters:\n    torque_limits: [2.8, 0.15]\n"
                    "    rate_limits: [20.0, .inf]\n")  # fmt: skip
    a = arm(read_yaml(path))
    a.controller.trigger_configure()
    assert a.controller.error is None
    a.controller.trigger_activate()
    a.take_over()
    a.step(200)
    commands = np.array([c for _, c in a.commands])
    assert np.all(np.isfinite(commands))
    np.testing.assert_allclose(commands[0], a.rows[0].effort, rtol=1e-12, atol=1e-12)  # bumpless
    limit = np.array([2.8, 0.15])
    assert np.all(np.abs(commands) <= limit * (1 + 1e-12)), np.abs(commands).max(axis=0)
    np.testing.assert_allclose(np.abs(commands).max(axis=0), limit, rtol=1e-12)  # they bind
    periods = np.diff([r.t for r in a.rows])
    rate = np.abs(np.diff(commands[:, 0])) / periods
    assert rate.max() <= 20.0 * (1 + 1e-6) and rate.max() >= 20.0 * (1 - 1e-6), rate.max()
    assert a.controller.loop.tripped is None


def test_the_mujoco_twin_behind_the_topics_with_a_nan_burst_and_a_stall(rig):
    pytest.importorskip("mujoco", reason="plant: mujoco needs the 'mujoco' extra")
    from lumptrack.ros2.loop import build_controller, builtin_reference
    from lumptrack.sim.mujoco_plant import MujocoPlant
    from lumptrack.sim.simulate import simulate

    faults = {"nan_at": 0.2, "nan_samples": 5, "stall_at": 0.4, "stall_duration": 0.1}
    a = rig.arm("ur5", GAINS, plant="mujoco", **faults)
    try:
        assert isinstance(a.sim.plant, MujocoPlant) and np.all(a.sim.plant.armature > 0)
        a.controller.trigger_configure()
        a.controller.trigger_activate()
        a.take_over()
        a.step(200)  # 1 s
        loop = a.controller.loop
        info = loop.info()
    finally:
        a.close()
    assert a.sim.counts["nan_samples"] == 5 and a.sim.counts["stalled"] in (20, 21)
    assert a.sim.counts["non_finite_commands"] == 0
    assert all(np.all(np.isfinite(c)) for _, c in a.commands)
    assert info["tripped"] is None and min(info["bad_samples"]) == 5 and info["gaps"] == 1
    result = loop.result(source="test")
    error = _rms((result.q - result.q_ref)[result.t >= 0.7])
    clean = simulate(a.sim.plant, build_controller(a.sim.robot, loop.settings, loop.gains),
                     builtin_reference(a.sim.robot, loop.settings), duration=1.0)  # fmt: skip
    baseline = _rms((clean.q - clean.q_ref)[clean.t >= 0.7])
    print(f"MuJoCo UR5 over DDS with faults: RMS error {error * 1e3:.2f} mrad after 0.7 s, "
          f"fault-free simulate on the twin {baseline * 1e3:.2f} mrad")  # fmt: skip
    assert error <= 4.0 * baseline and error < 0.03


def test_the_safety_monitor_from_yaml_rides_out_or_trips_on_a_nan_burst_and_re_arms(arm, tmp_path):
    from lumptrack.ros2.settings import read_yaml

    # a burst of 10 NaN samples (50 ms) at 0.1 s and a stall of 100 ms at 0.25 s
    faults = {"nan_at": 0.1, "nan_samples": 10, "stall_at": 0.25, "stall_duration": 0.1}
    runs = {}
    for bound in (0.2, 0.03):  # the longest time without a good sample [s]
        path = tmp_path / f"monitor_{bound}.yaml"
        path.write_text(f"monitor: true\nmonitor_no_good_sample: {bound}\nmonitor_decay: 0.05\n")
        a = arm(read_yaml(path), **faults)
        a.controller.trigger_configure()
        assert a.controller.error is None and a.controller.loop.controller.monitor is not None
        a.controller.trigger_activate()
        a.take_over()
        a.step(90)  # 0.45 s
        runs[bound] = a
        assert a.sim.counts["nan_samples"] == 10 and a.sim.counts["stalled"] in (20, 21)
        assert a.controller.loop.info()["gaps"] == 1  # the stall: advanced through
        assert all(np.all(np.isfinite(c)) for _, c in a.commands)
        assert a.sim.counts["non_finite_commands"] == 0

    # 50 ms of NaN samples are within 0.2 s: replaced by the prediction, no trip
    calm = runs[0.2]
    loop = calm.controller.loop
    assert loop.trip is None and "tripped" not in _events(calm)
    assert loop.info()["bad_samples"] == [10, 10]

    # beyond 30 ms the monitor trips, says why on the status topic, and from that sample on
    # the command is the safe one: the applied torque decaying with a 50 ms time constant
    # (through the stall's long period too)
    a = runs[0.03]
    loop = a.controller.loop
    assert a.rig.spin_until(lambda: "tripped" in _events(a))
    event = next(s for s in a.status if s["event"] == "tripped")
    assert event["reason"] == "NO_GOOD_SAMPLE" and "NO_GOOD_SAMPLE" in event["message"]
    assert event["trip"]["value"] == pytest.approx(0.035) and event["trip"]["bound"] == 0.03
    k = next(i for i, r in enumerate(loop.rows) if r.t == loop.trip.time)
    assert 0 < k < len(loop.rows) - 40
    rows = loop.rows[k:]
    for before, row in zip(loop.rows[k - 1 :], rows, strict=False):
        np.testing.assert_allclose(row.command, row.effort * np.exp(-(row.t - before.t) / 0.05),
                                   rtol=1e-9, atol=1e-12)  # fmt: skip
    np.testing.assert_array_equal(rows[0].effort, loop.rows[k - 1].command)  # the applied one
    assert np.abs(rows[-1].command).max() < 2e-3 * np.abs(rows[0].effort).max()  # e^-6.4

    # the life cycle's activate re-arms it: a bumpless take-over, and the law tracks again
    assert a.transition("deactivate") and a.transition("activate")
    n = len(loop.rows)
    a.step(1)
    again = loop.rows[n]
    assert again.kind == 1 and loop.trip is None and loop.controller.trip is None
    a.step(60)
    assert loop.trip is None and _events(a).count("took over") == 2
    error = [np.abs(r.y - r.reference.q).max() for r in loop.rows[n:]]
    assert error[-1] < 0.2 * error[0], (error[0], error[-1])  # the sagged arm comes back
    assert all(np.all(np.isfinite(c)) for _, c in a.commands)


def test_the_sim_command_ends_on_ctrl_c_and_leaves_the_graph(rig, monkeypatch, tmp_path, capsys):
    import os
    import signal
    import threading
    import time

    from lumptrack.cli import main

    monkeypatch.setenv("ROS_DOMAIN_ID", str(rig.domain))  # the command's own context
    report = tmp_path / "sim.json"
    seen = []

    def interrupt() -> None:  # once the node is up (its signal handling is then in place)
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            if "lumptrack_sim" in rig.node.get_node_names():
                seen.append(True)
                time.sleep(0.3)
                break
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGINT if seen else signal.SIGTERM)

    thread = threading.Thread(target=interrupt)
    thread.start()
    try:
        code = main(["ros2", "sim", "--robot", "rr", "--report", str(report)])
    finally:
        thread.join()
    assert seen and code == 130, (seen, code)
    assert "stopped by SIGINT" in capsys.readouterr().err
    import json

    assert json.loads(report.read_text())["published"] > 0  # it ran, and reported on its way out
    gone = rig.spin_until(lambda: "lumptrack_sim" not in rig.node.get_node_names(), 15)
    assert gone, rig.node.get_node_names()


def test_bad_settings_and_a_missing_bag_are_one_line_errors_with_exit_2(capsys, tmp_path):
    from lumptrack.cli import main

    cases = [
        (["ros2", "controller", "--robot", "rr", "--set", "joints=[joint1]"], "missing ['joint2']"),
        (["ros2", "controller", "--robot", "rr", "--set", "lam=80"], "omega_c is not"),
        (["ros2", "sim", "--robot", "rr", "--set", "lockstep=maybe"], "lockstep must be"),
        (["replay", str(tmp_path / "no_bag"), "--robot", "rr"], "not a readable rosbag2 folder"),
    ]
    for argv, message in cases:
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 2 and "Traceback" not in err, (argv, err)
        assert "lumptrack: error:" in err and message in err, (argv, err)


def test_a_nan_run_longer_than_the_guard_allows_trips_the_node_and_it_says_so(arm):
    a = arm(nan_at=0.1, nan_samples=30)
    a.controller.trigger_configure()
    a.controller.trigger_activate()
    a.take_over()
    while a.sim.counts["nan_samples"] < 19:  # 19 bad samples in a row are replaced
        assert a.step(1) == 1
    before = len(a.commands)
    assert a.step(1, answered=False) == 0  # the 20th trips: no command for it
    assert a.rig.spin_until(lambda: "tripped" in _events(a))
    trip = next(s for s in a.status if s["event"] == "tripped")
    assert "20 consecutive bad samples" in trip["message"] and trip["tripped"]
    assert a.step(20, answered=False) == 0 and len(a.commands) == before  # silent after
    assert all(np.all(np.isfinite(c)) for _, c in a.commands)
    assert a.sim.counts["non_finite_commands"] == 0
