"""The ROS 2 nodes end to end: a simulated arm and the controller in two processes over DDS.

Each arm's run starts ``lumptrack ros2 sim`` and ``lumptrack ros2 controller`` as
separate processes on a DDS domain of their own, with discovery on this machine only,
records their topics from the test process into a rosbag2 file (rosbags' writer), runs
600 updates (3 s at 200 Hz) and ends both with SIGTERM; one run per arm serves the
module. The controller runs its defaults: the tuner's gains for 200 Hz. The simulated
robot runs in lockstep (each sample waits for its command), so the run is the same
experiment however loaded the machine is; its tracking is compared with ``simulate`` of
the same gains at the period the run achieved, and with an absolute bound.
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
from lumptrack.ros2.loop import LoopGains, build_controller, builtin_reference  # noqa: E402
from lumptrack.ros2.settings import ControllerSettings  # noqa: E402
from lumptrack.sim.simulate import SimulationResult, simulate  # noqa: E402
from lumptrack.studies.scenarios import arm_tracking_scenario  # noqa: E402
from support.ros2_runs import run_arms  # noqa: E402

ARMS = ("rr", "ur5")
RATE = 200.0
UPDATES = 600  # 3 s at 200 Hz
TRANSIENT = 1.0  # [s] after the take-over, left out of the RMS errors
GOOD_TRACKING = 0.02  # [rad] RMS joint error the tuned defaults must reach (λ = 60, ω_c = 6
# at 100 Hz gave 0.19 on the RR)


def _rms(result, start: float) -> float:
    keep = result.t >= start
    error = result.q[keep] - result.q_ref[keep]
    return float(np.sqrt(np.mean(np.sum(error**2, axis=1))))


def _simulated_rms(robot_name: str, online, start: float = TRANSIENT) -> float:
    """RMS error of ``simulate`` with the run's gains at the period it achieved."""
    period = float(np.mean(np.diff(online.t)))
    robot = load_robot(robot_name)
    used = online.info["gains"]
    gains = LoopGains(A_e=np.array(used["A_e"]), lam=used["lam"], omega_c=used["omega_c"],
                      source=used["source"], description="the run's")  # fmt: skip
    settings = ControllerSettings(robot=robot_name, Ts=period)
    plant = arm_tracking_scenario(robot, duration=1.0, tuned=False).plant  # the simulated robot
    controller = build_controller(robot, settings, gains)
    reference = builtin_reference(robot, settings)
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


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One run of the two processes per arm, both at once: the module's tests read them."""
    return run_arms(tmp_path_factory.mktemp("ros2"), ARMS, updates=UPDATES,
                    sim=["--set", f"rate={RATE}", "--set", "lockstep=true"],
                    controller=["--set", "state_subscribers=1"])  # fmt: skip


@pytest.fixture(params=ARMS)
def run(request, runs):
    return runs[request.param]


def test_both_processes_end_on_sigterm_and_leave_the_dds_graph(run):
    _check_clean_end(run)


def test_the_tuned_defaults_track_the_simulated_arm_over_dds_from_a_bumpless_take_over(run):
    assert os.path.exists(run.result), run.controller_log
    online = SimulationResult.load(run.result)
    assert len(online) >= UPDATES - 5, f"only {len(online)} updates: {online.info}"
    assert online.info["tripped"] is None and online.info["gains"]["source"] == "tuned"
    assert run.sim_report["answer_timeouts"] == 0, run.sim_report
    # bumpless: the first command is the effort the arm held
    np.testing.assert_allclose(online.tau_command[0], online.tau[0], rtol=1e-9, atol=1e-9)
    assert np.all(np.isfinite(_recorded_commands(run)))
    assert run.sim_report["non_finite_commands"] == 0 and run.sim_report["commands"] > 100

    period = float(np.mean(np.diff(online.t)))
    rms_online, rms_offline = _rms(online, TRANSIENT), _simulated_rms(run.robot_name, online)
    gains = online.info["gains"]
    pace = run.sim_report["plant_time_s"] / run.sim_report["wall_time_s"]
    print(
        f"{run.robot_name}: λ = {gains['lam']:g}, ω_c = {gains['omega_c']:g} (tuned), "
        f"period {period * 1e3:.2f} ms, RMS joint error over DDS {rms_online * 1e3:.2f} "
        f"mrad, simulate {rms_offline * 1e3:.2f} mrad; plant at {pace:.2f}× wall clock"
    )
    assert rms_online <= 2.0 * rms_offline, (rms_online, rms_offline, online.info)
    assert rms_online <= GOOD_TRACKING, (rms_online, online.info)


def test_the_bag_replays_the_controllers_estimates(run):
    # the same samples and times give the same estimates (the recorder may miss the
    # last row or two, published as the controller was stopped)
    online = SimulationResult.load(run.result)
    replayed = replay_bag(run.bag, {"robot": run.robot_name})
    assert replayed.info["replay"] == "controller"
    n = len(replayed)
    assert len(online) - 2 <= n <= len(online)
    np.testing.assert_array_equal(replayed.t, online.t[:n])
    np.testing.assert_allclose(replayed.eta_hat, online.eta_hat[:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose(replayed.v_hat, online.v_hat[:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose(replayed.tau_command, online.tau_command[:n], rtol=0, atol=1e-9)
