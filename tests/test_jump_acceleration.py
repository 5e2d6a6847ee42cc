"""The jump check's acceleration allowance: true fast motion is no encoder fault.

References: the rule by hand (a deviation just inside ``S T + ½ A T²`` is believed, just
outside is not, ``T`` the time since the last good sample); the torque range's
acceleration against Pinocchio's M⁻¹; TIAGo's untuned start, whose torso truly falls
faster than twice its velocity limit (the default guard without the allowance stops it
after 20 samples); the glitches the default guard caught before it still caught.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

import lumptrack as lt
from lumptrack import _kernels as kernels
from lumptrack.control.controllers import (
    ReferenceSample,
    RobustTrackingController,
    SampleGuard,
    TrackingGains,
    nominal_diagonal_A_e,
    torque_range_acceleration,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import MeasurementError, SettingsError
from lumptrack.sim.sensors import Glitch, GlitchSensor
from lumptrack.studies.paper import paper_scenario
from lumptrack.studies.scenarios import arm_tracking_scenario
from support.corpus import erd_robots

from conftest import robot

TS = 1e-3


def _controller(r, guard, Ts=TS):
    return RobustTrackingController(
        r, A_e=nominal_diagonal_A_e(r), estimator_gains=EstimatorGains(400.0),
        tracking_gains=TrackingGains.from_bandwidth(20.0), Ts=Ts, sample_guard=guard,
    )  # fmt: skip


def _predicted(c, applied, dt):
    """ŷ of the next sample (the estimator's prediction, RR: no continuous joint)."""
    E, Z = c.estimator.workspace, c.estimator.positions
    return Z[kernels.Z1] + E[kernels.Z2] * dt + 0.5 * (E[kernels.ETA] + c.A_e @ applied) * dt**2


@pytest.mark.parametrize("gap", [1, 3])  # believed at once, or after two bad samples
def test_the_rule_is_speed_times_the_gap_plus_half_the_acceleration_times_its_square(gap):
    r = robot("rr")
    S, A = 2.0, 3000.0
    ref = ReferenceSample(r.home(), np.zeros(2), np.zeros(2))
    applied = np.array([0.3, -0.2])
    outcomes = []
    for inside in (True, False):
        c = _controller(r, SampleGuard(jump_speed=S, max_consecutive=10, jump_acceleration=A))
        for k in range(20):
            c.update(k * TS, r.home() + 1e-4 * np.sin(k), ref, applied_torque=applied)
        for k in range(20, 20 + gap - 1):  # bad samples: far beyond any allowance
            c.update(k * TS, r.home() + 1.0, ref, applied_torque=applied)
        T = gap * TS
        allowed = S * T + 0.5 * A * T**2
        y = _predicted(c, applied, TS)
        y[0] += allowed * (1 - 1e-9 if inside else 1 + 1e-9)
        y[1] += 0.1 * S * TS  # well within
        c.update((20 + gap - 1) * TS, y, ref, applied_torque=applied)
        outcomes.append(c.consecutive_bad_samples.tolist())
    assert outcomes == [[0, 0], [gap, 0]]
    # the speed alone would have refused what the allowance believes
    assert 0.5 * A * (gap * TS) ** 2 > 1e-9 * S * gap * TS


def test_the_default_allowance_is_twice_the_torque_ranges_acceleration():
    r = robot("ur5")
    model = r.model
    M_inv = pin.computeMinverse(model, model.createData(), pin.neutral(model))
    M_inv = np.triu(M_inv) + np.triu(M_inv, 1).T
    expected = np.abs(M_inv) @ model.effortLimit
    np.testing.assert_allclose(torque_range_acceleration(model), expected, rtol=1e-14)
    guard = SampleGuard.from_robot(r)
    np.testing.assert_allclose(guard.jump_acceleration, 2.0 * expected, rtol=1e-14)
    assert np.all(SampleGuard.from_robot(r, acceleration_margin=0.0).jump_acceleration == 0)
    # no effort limit (the RR URDF): no allowance, the speed alone (none either there)
    rr = SampleGuard.from_robot(robot("rr"))
    assert rr.jump_acceleration.tolist() == [0.0, 0.0] and np.all(np.isinf(rr.jump_speed))
    c = lt.RobustTrackingController(r, settings=arm_tracking_scenario(r).robust().settings)
    assert np.array_equal(c.law_parameters[kernels.JUMP_ACCELERATION], guard.jump_acceleration)
    for bad in (-1.0, np.inf, np.nan, "fast"):
        with pytest.raises(SettingsError, match="jump_acceleration"):
            SampleGuard(jump_acceleration=bad)
    with pytest.raises(SettingsError, match="acceleration_margin"):
        SampleGuard.from_robot(r, acceleration_margin=-1.0)


def test_the_paper_controller_has_no_jump_check_so_its_runs_keep_their_bits():
    P = paper_scenario().robust().law_parameters
    assert np.all(np.isinf(P[kernels.JUMP_SPEED])) and np.all(P[kernels.JUMP_ACCELERATION] == 0)


def _tiago_run(guard):
    """The corpus test's untuned closed loop on TIAGo (λ = 100 rad/s, ω_c = 10 rad/s)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = lt.load_robot(erd_robots() / "tiago_description/robots/tiago.urdf")
    M_inv = pin.computeMinverse(r.model, r.model.createData(), r.home())
    kw = {} if guard is None else {"sample_guard": guard}
    c = RobustTrackingController(
        r, A_e=np.triu(M_inv) + np.triu(M_inv, 1).T, estimator_gains=EstimatorGains(100.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=2e-3, **kw,
    )  # fmt: skip
    prismatic = np.array([j.kind == "prismatic" for j in r.joints])
    room = np.minimum(r.home_theta - r.lower_limits, r.upper_limits - r.home_theta)
    amplitude = np.minimum(np.where(prismatic, 0.01, 0.15), 0.5 * room)
    reference = lt.SinusoidalJointReference(r, amplitude, 0.5, center=r.home_theta)
    plant = lt.Plant(r, torque_limits=np.full(r.nv, np.inf))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return r, c, lt.simulate(plant, c, reference, duration=0.3)


def test_tiagos_falling_torso_is_no_encoder_fault_for_the_default_guard():
    r, c, res = _tiago_run(None)  # the default guard, from the description
    torso = r.joint_names.index("torso_lift_joint")
    speed = np.abs(res.v[:, torso]).max()
    assert speed > 2.0 * r.model.velocityLimit[torso]  # truly faster than the jump speed
    assert c.bad_samples.sum() == 0
    without = SampleGuard.from_robot(r, acceleration_margin=0.0)  # the speed alone
    with pytest.raises(MeasurementError, match="20 consecutive bad samples of joint 'torso"):
        _tiago_run(without)


@pytest.mark.filterwarnings("ignore::lumptrack.errors.SaturationWarning")
def test_the_default_guard_still_catches_the_ur5_glitch_at_the_tuned_defaults():
    r = robot("ur5")
    s = arm_tracking_scenario(r)  # tuned
    c = s.robust()
    assert np.all(c.law_parameters[kernels.JUMP_ACCELERATION] > 0)
    sensor = GlitchSensor(r, [Glitch(1, 1.0, 1.0005, 0.005)])
    lt.simulate(s.plant, c, s.reference, duration=1.1, sensor=sensor)
    assert c.bad_samples.tolist() == [0, 1, 0, 0, 0, 0]  # the 5 mrad sample, replaced
