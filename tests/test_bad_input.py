"""Every wrong model, setting or run ends in a clear lumptrack error or a survived fault.

Each bad input asserts the exception type from :mod:`lumptrack.errors` and that the
message names the culprit (link, joint or parameter) and the offending value.
"""

from __future__ import annotations

import dataclasses
import importlib
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.control import tuning
from lumptrack.control.controllers import (
    RobustTrackingController,
    TrackingGains,
    check_A_e,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import (
    EndEffectorWarning,
    LumptrackWarning,
    ReferenceJumpWarning,
    ReferenceTrackingError,
    ResultFileError,
    RobotModelError,
    SensorError,
    SettingsError,
    SimulationDivergedError,
    UnknownRobotError,
    UnsupportedJointError,
)
from lumptrack.model.robots import load_robot
from lumptrack.model.rr_urdf import rr_arm_urdf
from lumptrack.model.validation import check_inertia, pseudo_inertia
from lumptrack.references.duffing import DuffingSignal
from lumptrack.references.trajectories import Reference, SinusoidalJointReference
from lumptrack.sim.diagnosis import GAIN_RATIO_WINDOW, gain_ratio_eigenvalues
from lumptrack.sim.disturbances import SinusoidalDisturbance
from lumptrack.sim.friction import JointFriction
from lumptrack.sim.io import read_json, write_json
from lumptrack.sim.metrics import tracking_metrics
from lumptrack.sim.plant import ModelChange, Payload, Plant, perturbed_model
from lumptrack.sim.sensors import Sensor
from lumptrack.sim.simulate import SimulationResult, simulate

from conftest import robot

RR_XML = rr_arm_urdf()
TS = 1e-3


def _edit(old: str, new: str, count: int = 1) -> str:
    """The RR arm's URDF with the ``count``-th occurrence of ``old`` replaced by ``new``."""
    parts = RR_XML.split(old)
    assert len(parts) > count, f"{old!r} occurs fewer than {count} times"
    return old.join(parts[:count]) + new + old.join(parts[count:])


def _joint2_origin(value: str) -> str:
    return RR_XML.replace('<origin xyz="0.35 0.0 0.0"', f'<origin xyz="{value}"')


def _without_link2_inertial() -> str:
    start = RR_XML.index("<inertial>", RR_XML.index('<link name="link2">'))
    end = RR_XML.index("</inertial>", start) + len("</inertial>")
    return RR_XML[:start] + RR_XML[end:]


def _without_link1_inertial(xml: str = RR_XML) -> str:
    start = xml.index("<inertial>", xml.index('<link name="link1">'))
    end = xml.index("</inertial>", start) + len("</inertial>")
    return xml[:start] + xml[end:]


def _point_mass_on_joint1_axis() -> str:
    """Link 1 massless, link 2 a point mass sitting on joint 1's axis at q = 0."""
    xml = _without_link1_inertial()
    xml = xml.replace(
        '<origin xyz="0.145 0.0 0.0" rpy="0.0 -0.0 0.0"/>', '<origin xyz="-0.35 0 0"/>'
    )
    return xml.replace(
        'ixx="1e-05" ixy="0.0" ixz="0.0" iyy="0.004" iyz="0.0" izz="0.004"',
        'ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"',
    )


def _assert_names(exc: BaseException, *fragments: str) -> None:
    message = str(exc)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in message: {message}"


# -- bad robot descriptions ------------------------------------------------------------------

BAD_URDFS = {
    "mass NaN": (
        _edit('<mass value="0.479"/>', '<mass value="nan"/>'),
        RobotModelError,
        ("link 'link1'", 'value="nan"', "finite"),
    ),
    "mass not a number": (
        _edit('<mass value="0.479"/>', '<mass value="abc"/>'),
        RobotModelError,
        ("link 'link1'", 'value="abc"', "not a number"),
    ),
    "negative mass": (
        _edit('<mass value="0.341"/>', '<mass value="-0.341"/>'),
        RobotModelError,
        ("link 'link2'", "negative mass -0.341"),
    ),
    "inertial without mass": (
        _edit('<mass value="0.479"/>', ""),
        RobotModelError,
        ("link 'link1'", "without <mass"),
    ),
    "mass without inertia": (
        re.sub(r"<inertia [^>]*/>", "", RR_XML, count=1),
        RobotModelError,
        ("link 'link1'", "mass 0.479 kg but no <inertia>"),
    ),
    "negative moment of inertia": (
        _edit('iyy="0.004"', 'iyy="-0.004"'),
        RobotModelError,
        ("link 'link2'", "negative principal moment", "-0.004"),
    ),
    "triangle inequality broken": (
        _edit('ixx="1e-05"', 'ixx="0.02"'),
        RobotModelError,
        ("link 'link1'", "triangle inequality", "0.02"),
    ),
    "zero joint axis": (
        _edit('<axis xyz="0.0 -1.0 0.0"/>', '<axis xyz="0 0 0"/>', 2),
        RobotModelError,
        ("joint 'joint2'", 'xyz="0 0 0"', "zero length"),
    ),
    "NaN joint axis": (
        _edit('<axis xyz="0.0 -1.0 0.0"/>', '<axis xyz="0 nan 0"/>'),
        RobotModelError,
        ("joint 'joint1'", 'xyz="0 nan 0"'),
    ),
    "NaN joint origin": (
        _joint2_origin("0.35 nan 0"),
        RobotModelError,
        ("joint 'joint2'", 'xyz="0.35 nan 0"'),
    ),
    "limits swapped": (
        _edit('lower="-3.141592653589793" upper="3.141592653589793"', 'lower="1.5" upper="-1.5"'),
        RobotModelError,
        ("joint 'joint1'", "lower limit 1.5 above upper limit -1.5"),
    ),
    "negative effort": (
        _edit('effort="0.0"', 'effort="-5"', 2),
        RobotModelError,
        ("joint 'joint2'", "effort limit -5.0"),
    ),
    "negative velocity limit": (
        _edit('velocity="0.0"', 'velocity="-2"'),
        RobotModelError,
        ("joint 'joint1'", "velocity limit -2.0"),
    ),
    "joint moving no mass": (
        _without_link2_inertial(),
        RobotModelError,
        ("joint 'joint2'", "moves nothing with mass", "0 kg"),
    ),
    "singular mass matrix": (
        _point_mass_on_joint1_axis(),
        RobotModelError,
        ("mass matrix is singular", "joint 'joint1'", "smallest eigenvalue"),
    ),
    "parent link missing (parser reason)": (
        _edit('<parent link="link1"/>', '<parent link="forearm"/>'),
        RobotModelError,
        ("parent link [forearm] of joint [joint2] not found",),
    ),
    "unknown joint type (parser reason)": (
        _edit('type="revolute"', 'type="hinge"'),
        RobotModelError,
        ("Joint [joint1] has no known type [hinge]",),
    ),
    "duplicate link (parser reason)": (
        _edit('<link name="link2">', '<link name="link1">'),
        RobotModelError,
        ("link 'link1' is not unique",),
    ),
    "not well-formed XML": (
        RR_XML.replace("</robot>", ""),
        RobotModelError,
        ("not well-formed XML", "line"),
    ),
    "not a URDF": (
        "<sdf version='1.6'><model name='arm'/></sdf>",
        RobotModelError,
        ("not a URDF", "<sdf>"),
    ),
    "floating joint": (
        _edit('type="revolute"', 'type="floating"'),
        UnsupportedJointError,
        ("joint 'joint1'", "FreeFlyer", "floating base"),
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_URDFS))
def test_bad_urdf_is_refused_naming_the_culprit(case, tmp_path):
    xml, error, fragments = BAD_URDFS[case]
    path = tmp_path / "arm.urdf"
    path.write_text(xml)
    with pytest.raises(error) as info:
        load_robot(path)
    _assert_names(info.value, *fragments)


def test_the_unbroken_text_loads(tmp_path):
    """The edits above break a URDF that is otherwise valid."""
    path = tmp_path / "arm.urdf"
    path.write_text(RR_XML)
    with pytest.warns(EndEffectorWarning, match="frame 'tip' on the body of joint 'joint2'"):
        assert load_robot(path).nv == 2


def test_a_massless_link_between_joints_is_legitimate(tmp_path):
    """Link 1 without inertial: joint 1 still moves link 2, M stays positive definite."""
    path = tmp_path / "arm.urdf"
    path.write_text(_without_link1_inertial())
    r = load_robot(path, end_effector="tip")
    data = r.model.createData()
    for q2 in (0.0, 1.0, 2.5):
        M = pin.crba(r.model, data, np.array([0.3, q2]))
        assert np.linalg.eigvalsh(np.triu(M) + np.triu(M, 1).T)[0] > 0
        assert np.all(
            np.isfinite(pin.aba(r.model, data, np.array([0.3, q2]), np.ones(2), np.ones(2)))
        )


def test_pseudo_inertia_is_psd_exactly_when_the_triangle_inequality_holds():
    rng = np.random.default_rng(3)
    agree = {True: 0, False: 0}
    for _ in range(400):
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        moments = rng.uniform(0.0, 1.0, 3)
        inertia = R @ np.diag(moments) @ R.T
        mass, com = rng.uniform(0.1, 2.0), rng.normal(size=3)
        physical = np.linalg.eigvalsh(pseudo_inertia(mass, com, inertia))[0] >= -1e-12
        s = np.sort(moments)
        assert physical == (s[0] + s[1] >= s[2] - 1e-12)
        agree[physical] += 1
        if physical:
            check_inertia(mass, com, inertia, "body")
        else:
            with pytest.raises(RobotModelError, match="triangle inequality"):
                check_inertia(mass, com, inertia, "body")
    assert min(agree.values()) > 50  # both sides were exercised


@pytest.mark.parametrize(
    "kwargs, error, fragments",
    [
        ({"end_effector": "hand"}, SettingsError, ("no frame 'hand'", "tip")),
        ({"locked_joints": ["elbow"]}, SettingsError, ("elbow", "joint1, joint2")),
    ],
)
def test_bad_load_options_are_refused(kwargs, error, fragments):
    with pytest.raises(error) as info:
        load_robot("rr", **kwargs)
    _assert_names(info.value, *fragments)


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(UnknownRobotError) as info:
        load_robot(tmp_path / "nowhere.urdf")
    _assert_names(info.value, "nowhere.urdf", "does not exist")
    with pytest.raises(UnknownRobotError) as info:
        load_robot("ur6")
    _assert_names(info.value, "'ur6'", "ur5")


# -- bad settings --------------------------------------------------------------------------


def _controller(r, *, lam=300.0, A_scale=1.0, omega_c=10.0, Ts=TS):
    A_e = A_scale * nominal_diagonal_A_e(r)
    return RobustTrackingController(
        r,
        A_e=A_e,
        estimator_gains=EstimatorGains(lam),
        tracking_gains=TrackingGains.from_bandwidth(omega_c),
        Ts=Ts,
    )


def _reference(r, amplitudes=(0.2, 0.1)):
    return SinusoidalJointReference(r, list(amplitudes), [1.0, 2.0])


def _run(**overrides):
    r = robot("rr")
    args = {
        "plant": Plant(r),
        "controller": _controller(r),
        "reference": _reference(r),
        "duration": 0.05,
    } | overrides
    return simulate(**args)


def _negative_inertia_model():
    model = pin.Model(robot("rr").model)
    old = model.inertias[1]
    model.inertias[1] = pin.Inertia(-1.0, old.lever, old.inertia)
    return model


BAD_SETTINGS = {
    "Ts zero": (lambda: _run(Ts=0.0), SettingsError, ("Ts", "0.0")),
    "Ts not a number": (lambda: _run(Ts="1ms"), SettingsError, ("Ts", "'1ms'")),
    "duration NaN": (lambda: _run(duration=float("nan")), SettingsError, ("duration", "nan")),
    "duration shorter than a period": (
        lambda: _run(duration=1e-4),
        SettingsError,
        ("duration 0.0001 s", "Ts = 0.001 s"),
    ),
    "duration negative": (lambda: _run(duration=-1.0), SettingsError, ("duration", "-1.0")),
    "controller period differs from the run": (
        lambda: _run(Ts=2e-3),
        SettingsError,
        ("Ts = 0.001", "Ts = 0.002", "'robust'"),
    ),
    "controller for another robot": (
        lambda: _run(controller=_controller(robot("ur5"))),
        SettingsError,
        ("6 joints", "robot 'rr' has 2"),
    ),
    "q0 not finite": (
        lambda: _run(q0=np.array([0.4, np.nan])),
        SettingsError,
        ("q0 must be finite", "nan"),
    ),
    "v0 wrong shape": (
        lambda: _run(v0=np.zeros(3)),
        SettingsError,
        ("v0 must have shape (2,)", "(3,)"),
    ),
    "A_e with a negative diagonal": (
        lambda: check_A_e(np.diag([1.0, -2.0]), 2),
        SettingsError,
        ("A_e[1, 1] = -2", "sign-consistent"),
    ),
    "estimator gain zero": (lambda: EstimatorGains(0.0), SettingsError, ("λ", "[0.]")),
    "estimator gain per joint of the wrong size": (
        lambda: EstimatorGains([100.0, 200.0, 300.0]).for_joints(2),
        SettingsError,
        ("3 entries", "2 joints"),
    ),
    "kappa not Hurwitz": (
        lambda: EstimatorGains(100.0, kappa=(1.0, 1.0, 2.0)),
        SettingsError,
        ("kappa = (1, 1, 2)", "κ1·κ2 = 1"),
    ),
    "tracking gain negative": (
        lambda: TrackingGains(K1=-1.0, K2=2.0),
        SettingsError,
        ("K1", "-1."),
    ),
    "substeps zero": (lambda: Plant(robot("rr"), substeps=0), SettingsError, ("substeps", "0")),
    "substeps NaN": (
        lambda: Plant(robot("rr"), substeps=float("nan")),
        SettingsError,
        ("substeps", "nan"),
    ),
    "torque limit negative": (
        lambda: Plant(robot("rr"), torque_limits=np.array([5.0, -1.0])),
        SettingsError,
        ("torque_limits", "-1."),
    ),
    "friction negative": (
        lambda: JointFriction(-0.45, 0.1, 0.005, 0.27, 0.0025),
        SettingsError,
        ("friction viscous", "-0.45"),
    ),
    "disturbance for another robot": (
        lambda: Plant(robot("rr"), disturbance=SinusoidalDisturbance(np.ones(3))),
        SettingsError,
        ("disturbance gives shape (3,)", "(2,)"),
    ),
    "payload mass negative": (
        lambda: Payload("tip", -1.0),
        SettingsError,
        ("payload mass", "-1.0"),
    ),
    "payload inertia impossible": (
        lambda: Payload("tip", 0.5, inertia=((1.0, 0, 0), (0, 0.1, 0), (0, 0, 0.1))),
        SettingsError,
        ("payload at frame 'tip'", "triangle inequality", "1"),
    ),
    "payload at an unknown frame": (
        lambda: perturbed_model(robot("rr"), payloads=[Payload("hand", 0.5)]),
        SettingsError,
        ("no frame 'hand'", "tip"),
    ),
    "mass scale negative": (
        lambda: perturbed_model(robot("rr"), mass_scale={"joint2": -1.0}),
        SettingsError,
        ("mass_scale", "-1.0", "joint 'joint2'"),
    ),
    "mass scale of an unknown joint": (
        lambda: perturbed_model(robot("rr"), mass_scale={"elbow": 1.2}),
        SettingsError,
        ("unknown joints ['elbow']",),
    ),
    "true model with negative mass": (
        lambda: Plant(robot("rr"), model=_negative_inertia_model()),
        RobotModelError,
        ("true model", "joint 'joint1'", "negative mass -1.0"),
    ),
    "model change at negative time": (
        lambda: ModelChange(-0.5, robot("rr").model),
        SettingsError,
        ("model change time", "-0.5"),
    ),
    "Duffing duration negative": (
        lambda: DuffingSignal(duration=-3.0),
        SettingsError,
        ("duration", "-3.0"),
    ),
    "transient longer than the run": (
        lambda: tracking_metrics(_run(), robot("rr"), transient=5.0),
        SettingsError,
        ("transient", "5.0", "0.05"),
    ),
    "reference centre of the wrong size": (
        lambda: SinusoidalJointReference(robot("rr"), [0.1, 0.1], 1.0, center=np.zeros(3)),
        SettingsError,
        ("center must have shape (2,)", "joint1, joint2"),
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_SETTINGS))
def test_bad_setting_is_refused_naming_the_culprit(case):
    call, error, fragments = BAD_SETTINGS[case]
    with pytest.raises(error) as info:
        call()
    _assert_names(info.value, *fragments)


def test_there_are_at_least_25_distinct_bad_inputs():
    assert len(BAD_URDFS) + len(BAD_SETTINGS) >= 25


# -- references ----------------------------------------------------------------------------


class _BrokenReference(Reference):
    """The RR home pose, with a NaN acceleration from 30 ms on."""

    nq = nv = 2

    def evaluate(self, t):
        q = np.tile(robot("rr").home(), (t.size, 1))
        a = np.zeros((t.size, 2))
        a[t >= 0.03, 1] = np.nan
        return q, np.zeros((t.size, 2)), a


def test_non_finite_reference_is_refused_with_its_time():
    with pytest.raises(ReferenceTrackingError) as info:
        _run(reference=_BrokenReference())
    _assert_names(info.value, "not finite", "t = 0.0300 s", "nan")


def test_reference_leaving_the_workspace_stops_with_the_time():
    r = robot("rr")
    reference = SinusoidalJointReference(r, [3.0, 0.1], [1.0, 1.0])  # θ1 = 0.4 + 3 sin t
    first = np.ceil(np.arcsin((np.pi - 0.4) / 3.0) / TS) * TS  # first sample beyond +π
    with pytest.raises(ReferenceTrackingError) as info:
        _run(reference=reference, duration=2.0)
    _assert_names(info.value, f"t = {first:.4f} s", "joint 'joint1'", "3.142", "workspace")


def test_reference_starting_away_from_the_robot_warns_with_the_jump():
    r = robot("rr")
    q0 = r.home() + np.array([0.0, 0.3])
    with pytest.warns(ReferenceJumpWarning, match=r"0\.3 rad .* joint 'joint2'"):
        _run(q0=q0)
    assert issubclass(ReferenceJumpWarning, LumptrackWarning)
    assert issubclass(LumptrackWarning, UserWarning)
    _run(q0=r.home() + 0.01)  # a small offset is not worth a warning (warnings are errors)


# -- sensor faults ---------------------------------------------------------------------------


class _Sensor(Sensor):
    """Exact positions, with NaN in chosen coordinates over chosen sample indices."""

    def __init__(self, samples: range, coordinates: list[int]):
        self.samples, self.coordinates = samples, coordinates

    def measure(self, t, q):
        y = q.copy()
        if round(t / TS) in self.samples:
            y[self.coordinates] = np.nan
        return y


def test_nan_in_one_joint_holds_that_joint_only():
    res = _run(sensor=_Sensor(range(20, 25), [1]))
    assert res.info["dropouts"] == 5 and res.info["dropouts_per_joint"] == [0, 5]
    assert np.array_equal(res.y[20:25, 1], np.full(5, res.y[19, 1]))  # held
    assert np.array_equal(res.y[20:25, 0], res.q[20:25, 0])  # the good joint stays live
    assert np.all(np.isfinite(res.tau)) and np.all(np.isfinite(res.eta_hat))


def test_dropout_of_a_continuous_joint_holds_both_of_its_coordinates():
    r = robot("kinova")
    ctrl = RobustTrackingController(
        r,
        A_e=nominal_diagonal_A_e(r),
        estimator_gains=EstimatorGains(200.0),
        tracking_gains=TrackingGains.from_bandwidth(5.0),
        Ts=TS,
    )
    ref = SinusoidalJointReference(r, np.full(r.nv, 0.05), 1.0)
    res = simulate(
        Plant(r), ctrl, ref, duration=0.03, sensor=_Sensor(range(10, 13), [0])
    )  # only the cosine of the continuous first joint is lost
    assert res.info["dropouts_per_joint"] == [3, 0, 0, 0, 0, 0]
    assert np.array_equal(res.y[10:13, :2], np.tile(res.y[9, :2], (3, 1)))
    assert np.allclose(np.hypot(res.y[:, 0], res.y[:, 1]), 1.0)  # still on the circle


def test_dropouts_before_the_first_sample_keep_the_drives_off_then_start_bumplessly():
    r = robot("rr")
    res = _run(sensor=_Sensor(range(0, 20), [0, 1]), duration=0.6)
    assert res.info["startup_samples"] == 20 and res.info["dropouts"] == 20
    assert np.all(res.tau[:20] == 0.0) and np.all(np.isnan(res.eta_hat[:20]))
    assert np.all(np.isnan(res.y[:20]))  # recorded honestly: there was no measurement
    assert np.all(np.isfinite(res.eta_hat[20:])) and np.any(res.tau[20] != 0.0)
    # the arm sagged under gravity for 20 ms, then the controller recovers the reference
    clean = _run(duration=0.6)
    sag = np.max(np.abs(res.q[20] - res.q_ref[20]))
    final = np.max(np.abs(res.q[-100:] - res.q_ref[-100:]))
    final_clean = np.max(np.abs(clean.q[-100:] - clean.q_ref[-100:]))
    print(f"sag {sag:.4g} rad, final {final:.4g} rad, clean run {final_clean:.4g} rad")
    assert sag > 3 * final_clean and final < 1.5 * final_clean, (sag, final, final_clean)
    assert r.nv == res.tau.shape[1]


def test_a_sensor_that_never_delivers_is_reported():
    with pytest.raises(SensorError) as info:
        _run(sensor=_Sensor(range(0, 10**6), [0]))
    _assert_names(info.value, "no complete", "50 samples")


def test_a_sensor_of_the_wrong_shape_is_reported():
    class Short(Sensor):
        def measure(self, t, q):
            return q[:1]

    with pytest.raises(SensorError) as info:
        _run(sensor=Short())
    _assert_names(info.value, "Short", "shape (1,)", "(2,)", "t = 0.0000 s")


# -- divergence and its likely cause -----------------------------------------------------


def test_gain_ratio_is_one_for_the_exact_inverse_and_scales_inversely_with_A_e():
    r = robot("rr")
    q = r.home()
    Minv = pin.computeMinverse(r.model, r.model.createData(), q)
    Minv = np.triu(Minv) + np.triu(Minv, 1).T
    assert np.allclose(gain_ratio_eigenvalues(r.model, q, Minv), 1.0)
    g = gain_ratio_eigenvalues(r.model, q, nominal_diagonal_A_e(r.model, q))
    assert np.all(np.isreal(g)) and np.all(g > 0)  # positive diagonal A_e: real, positive
    assert np.allclose(gain_ratio_eigenvalues(r.model, q, 0.25 * Minv), 4.0)


def test_divergence_from_a_too_small_A_e_names_the_certificate():
    r = robot("rr")
    with pytest.raises(SimulationDivergedError) as info:
        _run(controller=_controller(r, A_scale=1 / 50), duration=1.0)
    err = info.value
    assert 0 < err.time < 1.0 and err.joint in r.joint_names
    assert "A_e certificate violated" in err.causes[0] and "too small" in err.causes[0]
    assert not any("λ·Ts" in c for c in err.causes)  # λ·Ts = 0.3 is not blamed
    numbers = re.search(r"are \[([^\]]*)\]", err.causes[0]).group(1)
    assert max(float(x) for x in numbers.split(",")) > GAIN_RATIO_WINDOW[1]
    _assert_names(err, f"t = {err.time:.4f} s", f"joint '{err.joint}'", "likely cause")


def test_the_window_of_the_controllers_own_gains_is_used():
    r = robot("rr")
    # A_e five times too small (largest g ≈ 8.5 at home): survives at λ = 1000 rad/s, whose
    # sampled window reaches above it, and diverges at λ = 2000 rad/s, whose window does not
    res = _run(controller=_controller(r, lam=1000.0, A_scale=0.2), duration=0.3)
    assert np.all(np.isfinite(res.q))
    with pytest.raises(SimulationDivergedError) as info:
        _run(controller=_controller(r, lam=2000.0, A_scale=0.2), duration=0.3)
    cause = info.value.causes[0]
    assert "A_e certificate" in cause and "sampled per-joint loop with these gains" in cause
    hi = float(re.search(r"< g < ([0-9.]+)", cause).group(1))
    K1, K2 = 100.0, 20.0  # ω_c = 10 rad/s
    assert hi == pytest.approx(tuning.gain_window(2000.0, K1, K2, 1e-3)[1], rel=1e-2)


def test_lambda_beyond_the_sampled_limit_is_named():
    r = robot("rr")
    limit = tuning.lambda_limit(1e-3, K1=100.0, K2=20.0)
    with pytest.raises(SimulationDivergedError) as info:
        _run(controller=_controller(r, lam=3.0 * limit), duration=1.0)
    assert any(f"largest stable λ of its sampled loop, {limit:.4g} rad/s" in c
               for c in info.value.causes), info.value.causes  # fmt: skip


def test_tracking_gains_too_high_for_the_period_are_named():
    r = robot("rr")
    with pytest.raises(SimulationDivergedError) as info:  # ω_c·Ts = 3: the PD loop itself
        _run(controller=_controller(r, omega_c=3000.0), duration=0.3)
    assert info.value.causes[0].startswith("tracking gains K1 = 9e+06, K2 = 6000")
    assert "unstable for every λ" in str(info.value)


def test_divergence_without_a_cheap_cause_says_so():
    from lumptrack.sim.diagnosis import divergence_causes

    r = robot("rr")  # the exact inverse inertia and safe gains: nothing to blame
    Minv = pin.computeMinverse(r.model, r.model.createData(), r.home())
    Minv = np.triu(Minv) + np.triu(Minv, 1).T
    causes = divergence_causes(
        r.model, r.home(), r.joint_names, A_e=Minv, lam=np.full(2, 400.0), Ts=1e-3,
        K1=np.full(2, 100.0), K2=np.full(2, 20.0), kappa=(3.0, 3.0, 1.0),
    )  # fmt: skip
    assert len(causes) == 1 and causes[0].startswith(
        "no check found a cause (ran: λ limit, A_e signs and definiteness, gain ratio M⁻¹A_e⁻¹;"
    )
    assert "not run: disturbance (no disturbance given)" in causes[0] and "K1, K2" in causes[0]


# -- results on disk -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def saved_result(tmp_path_factory) -> tuple[SimulationResult, Path]:
    res = _run()
    return res, res.save(tmp_path_factory.mktemp("results") / "run.npz")


def test_truncated_result_file_is_refused(saved_result, tmp_path):
    _, path = saved_result
    data = path.read_bytes()
    for cut in (10, len(data) // 2, len(data) - 4):
        bad = tmp_path / f"cut{cut}.npz"
        bad.write_bytes(data[:cut])
        with pytest.raises(ResultFileError) as info:
            SimulationResult.load(bad)
        _assert_names(info.value, str(bad), "truncated")


def test_result_with_wrong_array_shapes_is_refused(saved_result, tmp_path):
    res = dataclasses.replace(saved_result[0], q_ref=saved_result[0].q_ref[:, :1])
    path = res.save(tmp_path / "bad_shape.npz")
    with pytest.raises(ResultFileError) as info:
        SimulationResult.load(path)
    _assert_names(info.value, "array 'q_ref'", f"({len(res)}, 1)", f"({len(res)}, 2)")


def test_result_of_another_version_is_refused(saved_result, tmp_path, monkeypatch):
    simulate_module = importlib.import_module("lumptrack.sim.simulate")
    res, _ = saved_result
    monkeypatch.setattr(simulate_module, "FORMAT_VERSION", 7)
    path = res.save(tmp_path / "future.npz")
    monkeypatch.undo()
    with pytest.raises(ResultFileError) as info:
        SimulationResult.load(path)
    _assert_names(info.value, "format version 7", "reads version 1")


def test_an_interrupted_write_leaves_the_old_file_intact(saved_result, tmp_path, monkeypatch):
    res, original = saved_result
    path = tmp_path / "run.npz"
    path.write_bytes(original.read_bytes())

    def dies_halfway(file, **arrays):
        file.write(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt  # the user pressed Ctrl-C mid-write

    monkeypatch.setattr(np, "savez_compressed", dies_halfway)
    with pytest.raises(KeyboardInterrupt):
        res.save(path)
    monkeypatch.undo()
    back = SimulationResult.load(path)
    assert np.array_equal(back.q, res.q)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]  # no temporary left


def test_truncated_metrics_json_is_refused(tmp_path):
    path = write_json(tmp_path / "metrics.json", {"rms": [1.0, 2.0]})
    path.write_text(path.read_text()[:-8])
    with pytest.raises(ResultFileError) as info:
        read_json(path)
    _assert_names(info.value, "metrics.json", "corrupt")


def test_the_command_line_reports_bad_input_without_a_traceback(capsys):
    from lumptrack.cli import main

    assert main(["demo", "--robot", "rr", "--Ts", "-0.001", "--duration", "0.01"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lumptrack: error: ") and "Ts" in err and "-0.001" in err
    assert "Traceback" not in err
