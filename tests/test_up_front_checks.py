"""Checks made before any work: memory, numbers that are not real numbers, robots, limits.

Also the result-file reader: headers first, sizes checked before decompressing, meta
field by field, joint names against the robot's.
"""

import io
import json
import tracemalloc
import zipfile

import numpy as np
import pytest

from lumptrack.control.controllers import RobustTrackingController, TrackingGains
from lumptrack.control.estimator import EstimatorGains, check_period
from lumptrack.errors import ResultFileError, RobotModelError, SettingsError, UnknownRobotError
from lumptrack.model.robots import load_robot
from lumptrack.sim._memory import available_memory
from lumptrack.sim._preparation import bytes_per_sample
from lumptrack.sim.friction import JointFriction
from lumptrack.sim.plant import Plant, perturbed_model
from lumptrack.sim.simulate import SimulationResult, simulate
from lumptrack.studies.scenarios import arm_tracking_scenario

# their small URDFs give no end effector: the automatic choice is announced, and fine here
pytestmark = pytest.mark.filterwarnings("ignore::lumptrack.errors.EndEffectorWarning")


@pytest.fixture(scope="module")
def rr():
    return load_robot("rr")


@pytest.fixture(scope="module")
def scenario(rr):
    sc = arm_tracking_scenario(rr, duration=1.0)
    controller = RobustTrackingController(
        rr, A_e=sc.A_e, estimator_gains=sc.estimator_gains, tracking_gains=sc.tracking_gains,
        Ts=sc.Ts,
    )  # fmt: skip
    return sc, controller


@pytest.mark.parametrize("duration", [1e8, 2e5])
def test_a_run_that_cannot_fit_is_refused_with_the_figure(scenario, duration):
    sc, controller = scenario
    if available_memory() is None:
        pytest.skip("this system does not report its available memory")
    with pytest.raises(SettingsError, match=r"needs about [0-9.]+ [GTP]iB of memory; .* available"):
        simulate(sc.plant, controller, sc.reference, duration=duration)


def test_the_memory_estimate_covers_what_a_run_takes(scenario, rr):
    sc, controller = scenario
    simulate(sc.plant, controller, sc.reference, duration=0.01)  # compiled, warm
    peaks = []
    for duration in (0.5, 2.0):
        tracemalloc.start()
        result = simulate(sc.plant, controller, sc.reference, duration=duration)
        peaks.append((result.t.size, tracemalloc.get_traced_memory()[1]))
        tracemalloc.stop()
        del result
    (n1, p1), (n2, p2) = peaks
    per_sample = (p2 - p1) / (n2 - n1)
    estimate = bytes_per_sample(rr.nq, rr.nv)
    assert per_sample <= estimate, (per_sample, estimate)
    assert per_sample >= estimate / 4  # not a figure so large it refuses runs that fit


@pytest.mark.parametrize(
    ("make", "what"),
    [
        (lambda: check_period(True), "Ts .* boolean"),
        (lambda: check_period("0.001"), "Ts .* string"),
        (lambda: check_period(1e-3 + 1e-4j), "Ts .* complex"),
        (lambda: EstimatorGains(np.array([300.0 + 1j, 300.0])), "λ .* complex array"),
        (lambda: EstimatorGains(True), "λ .* boolean"),
        (lambda: TrackingGains(K1=np.array([100.0, 100.0 + 0j]), K2=20.0), "K1 .* complex"),
        (lambda: TrackingGains.from_bandwidth("10"), "ω_c .* string"),
        (lambda: JointFriction(np.array([0.1 + 0.1j]), 0.0, 1.0, 0.0, 1.0), "viscous .* complex"),
        (lambda: Plant(load_robot("rr"), torque_limits=[1 + 1j, 2.0]), "torque_limits .* complex"),
        (lambda: perturbed_model(load_robot("rr"), mass_scale=True), "mass_scale .* boolean"),
        (lambda: perturbed_model(load_robot("rr"), mass_scale="1.2"), "mass_scale .* string"),
    ],
)
def test_bool_string_and_complex_numbers_are_refused_by_name(make, what):
    with pytest.raises(SettingsError, match=what):
        make()


def test_complex_q0_and_boolean_duration_are_refused(scenario, rr):
    sc, controller = scenario
    with pytest.raises(SettingsError, match="q0 .* complex"):
        simulate(sc.plant, controller, sc.reference, duration=0.01,
                 q0=rr.home() + 0j)  # fmt: skip
    with pytest.raises(SettingsError, match="duration .* boolean"):
        simulate(sc.plant, controller, sc.reference, duration=True)
    with pytest.raises(SettingsError, match="A_e .* complex"):
        RobustTrackingController(
            rr, A_e=sc.A_e + 0j, estimator_gains=sc.estimator_gains,
            tracking_gains=sc.tracking_gains, Ts=sc.Ts,
        )  # fmt: skip


@pytest.mark.parametrize("robot", [None, 3, b"rr", 1.5])
def test_load_robot_of_a_non_name_is_a_typed_error(robot):
    with pytest.raises(UnknownRobotError, match="registry name, the path of a URDF"):
        load_robot(robot)


URDF = """<robot name="stuck">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1"/><origin xyz="0.1 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><mass value="1"/><origin xyz="0.1 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.2 0 0"/><axis xyz="0 0 1"/>
    <limit lower="{lo}" upper="{hi}" effort="10" velocity="1"/></joint>
</robot>"""


def test_equal_joint_limits_are_refused_unless_the_joint_is_locked(tmp_path):
    path = tmp_path / "stuck.urdf"
    path.write_text(URDF.format(lo=0.5, hi=0.5))
    with pytest.raises(RobotModelError, match=r"joint 'j2' has lower = upper = 0.5 .* Lock it"):
        load_robot(path)
    locked = load_robot(path, locked_joints=["j2"], locked_positions={"j2": 0.5})
    assert locked.joint_names == ["j1"]
    path.write_text(URDF.format(lo=0, hi=0))  # a URDF's way of giving no limits
    free = load_robot(path)
    assert free.joints[1].lower == -np.inf and free.joints[1].upper == np.inf


# -- result files -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def saved(tmp_path_factory, scenario):
    sc, controller = scenario
    result = simulate(sc.plant, controller, sc.reference, duration=0.05)
    return result, result.save(tmp_path_factory.mktemp("files") / "r.npz")


def _rewrite(path, out, *, meta=None, replace=None):
    """A copy of the npz with its meta (a dict) or some members (name -> bytes) replaced."""
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            name = info.filename.removesuffix(".npy")
            if meta is not None and name == "meta":
                buffer = io.BytesIO()
                np.lib.format.write_array(buffer, np.array(json.dumps(meta)))
                data = buffer.getvalue()
            if replace and name in replace:
                data = replace[name]
            dst.writestr(info.filename, data)
    return out


def test_a_bomb_is_refused_from_its_header_before_decompressing(saved, tmp_path):
    _, path = saved
    # q declares 1e9 × 2 floats (16 GB) but holds a few bytes: refused by the header check
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": (10**9, 2)}
    )
    bomb = _rewrite(path, tmp_path / "bomb.npz", replace={"q": header.getvalue() + b"\0" * 64})
    tracemalloc.start()
    with pytest.raises(ResultFileError, match="declares shape .* tampered with or truncated"):
        SimulationResult.load(bomb)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 50e6


def test_arrays_that_cannot_fit_in_memory_are_refused_before_reading(saved, monkeypatch):
    import lumptrack.sim._memory as memory

    _, path = saved
    monkeypatch.setattr(memory, "available_memory", lambda: 4096)  # a 4 KiB machine
    with pytest.raises(ResultFileError, match=r"needs about .* of memory; 4 KiB is available"):
        SimulationResult.load(path)


@pytest.mark.parametrize(
    ("field", "value"),
    [("joint_names", 3), ("robot", 3), ("Ts", True), ("Ts", "0.001"), ("info", []),
     ("joint_names", ["joint1", 2]), ("joint_names", ["joint1", "joint1"])],
)  # fmt: skip
def test_tampered_meta_is_a_typed_error_naming_the_field(saved, tmp_path, field, value):
    result, path = saved
    meta = {"format_version": 1, "Ts": result.Ts, "robot": result.robot,
            "controller": result.controller, "joint_names": result.joint_names,
            "info": result.info, field: value}  # fmt: skip
    bad = _rewrite(path, tmp_path / "bad.npz", meta=meta)
    with pytest.raises(ResultFileError, match=field):
        SimulationResult.load(bad)


def test_meta_that_is_not_a_dict_is_refused(saved, tmp_path):
    _, path = saved
    bad = _rewrite(path, tmp_path / "list.npz", meta=[1, 2])
    with pytest.raises(ResultFileError, match="meta is list"):
        SimulationResult.load(bad)


def test_a_result_drawn_on_a_robot_with_other_joint_names_is_refused(saved, tmp_path):
    from lumptrack.errors import VisualizationError
    from lumptrack.viz.meshcat import _check_result

    result, _ = saved
    path = tmp_path / "other.urdf"
    path.write_text(URDF.format(lo=-1, hi=1))
    other = load_robot(path)  # two revolute joints too, named j1 and j2
    assert other.nq == result.q.shape[1]
    with pytest.raises(VisualizationError, match="'joint1' ≠ 'j1', 'joint2' ≠ 'j2'"):
        _check_result(other, result)
