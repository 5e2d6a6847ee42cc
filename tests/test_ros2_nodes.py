"""The ROS 2 nodes end to end: a simulated arm and the controller in two processes over DDS.

Each run starts ``lumptrack ros2 sim`` and ``lumptrack ros2 controller`` as separate
processes on a DDS domain of their own, with discovery on this machine only, records
their topics from the test process into a rosbag2 file (rosbags' writer), runs 3 s of
control and ends both with SIGTERM. The settings are slow enough (100 Hz, λ = 60 rad/s)
for a shared two-core machine; the tracking is compared with ``simulate`` of the same
settings at the period the run achieved.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

pytest.importorskip(
    "rclpy", reason="the ROS 2 tests need the 'ros' extra: pip install 'lumptrack[ros]'"
)
pytest.importorskip(
    "rosbags", reason="bag replay needs the 'ros' extra: pip install 'lumptrack[ros]'"
)
with warnings.catch_warnings():  # rclpy's message generator imports lark, which imports sre_parse
    warnings.simplefilter("ignore", DeprecationWarning)
    import rosidl_generator_py  # noqa: F401

from lumptrack.model.robots import load_robot  # noqa: E402
from lumptrack.ros2.bag import read_bag, replay_bag  # noqa: E402
from lumptrack.ros2.loop import build_controller, builtin_reference  # noqa: E402
from lumptrack.ros2.settings import ControllerSettings, replace  # noqa: E402
from lumptrack.sim.simulate import SimulationResult, simulate  # noqa: E402
from lumptrack.studies.scenarios import arm_tracking_scenario  # noqa: E402
from support.ros2_runs import run_nodes  # noqa: E402

SETTINGS = {"Ts": 0.01, "lam": 60.0, "omega_c": 6.0}
RECORDED = {**SETTINGS, "state_subscribers": 1}  # the take-over waits for the test's recorder
RATE = 100.0
TRANSIENT = 1.0  # [s] after the take-over, left out of the RMS errors


def _options(settings: dict) -> list[str]:
    return [arg for name, value in settings.items() for arg in ("--set", f"{name}={value}")]


def _rms(result, start: float) -> float:
    keep = result.t >= start
    error = result.q[keep] - result.q_ref[keep]
    return float(np.sqrt(np.mean(np.sum(error**2, axis=1))))


def _simulated_rms(robot_name: str, online, start: float = TRANSIENT) -> float:
    """RMS error of ``simulate`` with the run's settings at the period it achieved."""
    period = float(np.mean(np.diff(online.t)))
    robot = load_robot(robot_name)
    settings = replace(ControllerSettings(robot=robot_name, **SETTINGS), Ts=period)
    # the simulated robot's plant
    plant = arm_tracking_scenario(robot, duration=1.0, tuned=False).plant
    controller, reference = build_controller(robot, settings), builtin_reference(robot, settings)
    return _rms(simulate(plant, controller, reference, duration=float(online.t[-1])), start)


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _check_clean_end(run) -> None:
    assert run.controller_code == 143, run.controller_log  # 128 + SIGTERM, after cleaning up
    assert run.sim_code == 143, run.sim_log
    assert "stopped by SIGTERM" in run.controller_log and "stopped by SIGTERM" in run.sim_log
    assert _gone(run.controller_pid) and _gone(run.sim_pid)
    assert run.nodes_left == [], f"DDS participants still in the graph: {run.nodes_left}"


def _recorded_commands(run) -> np.ndarray:
    topics = read_bag(run.bag)
    return np.array([m.data for _, m in topics["/effort_controller/commands"]], dtype=float)


@pytest.mark.parametrize("robot_name", ["rr", "ur5"])
def test_controller_tracks_the_simulated_arm_over_dds_and_both_end_on_sigterm(robot_name, tmp_path):
    run = run_nodes(tmp_path / robot_name, robot_name, seconds=3.0,
                    sim=["--set", f"rate={RATE}"], controller=_options(RECORDED))  # fmt: skip
    _check_clean_end(run)
    online = SimulationResult.load(run.result)
    assert online.t[-1] > 2.0, f"only {online.t[-1]:.2f} s of control: {online.info}"
    assert online.info["tripped"] is None
    # bumpless: the first command is the effort the arm held
    np.testing.assert_allclose(online.tau_command[0], online.tau[0], rtol=1e-9, atol=1e-9)
    assert np.all(np.isfinite(_recorded_commands(run)))
    assert run.sim_report["non_finite_commands"] == 0 and run.sim_report["commands"] > 100

    period = float(np.mean(np.diff(online.t)))
    rms_online, rms_offline = _rms(online, TRANSIENT), _simulated_rms(robot_name, online)
    print(f"{robot_name}: achieved period {period * 1e3:.2f} ms, RMS joint error over DDS "
          f"{rms_online * 1e3:.2f} mrad, simulate {rms_offline * 1e3:.2f} mrad")  # fmt: skip
    assert rms_online <= 2.0 * rms_offline, (rms_online, rms_offline, online.info)

    # the bag replays the controller's estimates exactly: same samples, same times (the
    # recorder may miss the last row or two, published as the controller was stopped)
    replayed = replay_bag(run.bag, {"robot": robot_name, **SETTINGS})
    assert replayed.info["replay"] == "controller"
    n = len(replayed)
    assert len(online) - 2 <= n <= len(online)
    np.testing.assert_array_equal(replayed.t, online.t[:n])
    np.testing.assert_allclose(replayed.eta_hat, online.eta_hat[:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose(replayed.v_hat, online.v_hat[:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose(replayed.tau_command, online.tau_command[:n], rtol=0, atol=1e-9)


def test_a_nan_burst_and_a_stall_never_give_a_non_finite_command(tmp_path):
    sim = ["--set", f"rate={RATE}", "--set", "nan_at=0.8", "--set", "nan_samples=10",
           "--set", "stall_at=1.6", "--set", "stall_duration=0.1"]  # fmt: skip
    run = run_nodes(tmp_path / "faults", "rr", seconds=3.0, sim=sim, controller=_options(SETTINGS))
    _check_clean_end(run)
    assert run.sim_report["nan_samples"] == 10 and run.sim_report["stalled"] >= 5
    online = SimulationResult.load(run.result)
    assert np.all(np.isfinite(online.tau_command))
    assert np.all(np.isfinite(_recorded_commands(run)))
    assert run.sim_report["non_finite_commands"] == 0
    # the samples that arrived as NaN were replaced by the estimator's prediction; 10 in
    # a row is fewer than the guard's 20, so the monitor says: recover, do not trip
    assert online.info["tripped"] is None
    assert min(online.info["bad_samples"]) >= 1
    assert online.info["gaps"] >= 1  # the 100 ms stall is longer than 5 Ts
    # the controller goes on commanding after both, and the arm does not run away: its
    # error stays within a few times the fault-free simulation's
    after, baseline = _rms(online, 2.2), _simulated_rms("rr", online, 2.2)
    print(f"faults: RMS error after them {after * 1e3:.1f} mrad, fault-free simulate "
          f"{baseline * 1e3:.1f} mrad")  # fmt: skip
    assert online.t[-1] > 2.0 and np.sum(online.t > 2.2) > 20
    assert after <= 4.0 * baseline


def test_a_joint_missing_from_the_joints_parameter_fails_configuration_with_exit_2(tmp_path):
    import subprocess
    import sys

    from support.ros2_runs import domain_id, ros_environment

    run = subprocess.run(
        [sys.executable, "-m", "lumptrack", "ros2", "controller", "--robot", "rr",
         "--set", "joints=[joint1]"],
        env=ros_environment(domain_id()), capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 2, run.stderr
    assert "lumptrack: error:" in run.stderr and "missing ['joint2']" in run.stderr
    replay = subprocess.run(
        [sys.executable, "-m", "lumptrack", "replay", str(tmp_path / "no_bag"), "--robot", "rr"],
        env=ros_environment(domain_id()), capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert replay.returncode == 2 and "not a readable rosbag2 folder" in replay.stderr
