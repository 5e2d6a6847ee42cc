"""Divergence diagnosis by evidence: each fault is named by the check that found it, first.

Every run here diverges on purpose in a fraction of a second; the checks that did not
run are named as not run, never as passed.
"""

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.control.controllers import (
    Controller,
    RobustTrackingController,
    TrackingGains,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import SimulationDivergedError
from lumptrack.model.robots import load_robot
from lumptrack.references.trajectories import SinusoidalJointReference
from lumptrack.sim.diagnosis import divergence_causes
from lumptrack.sim.disturbances import Disturbance
from lumptrack.sim.friction import JointFriction
from lumptrack.sim.plant import Plant
from lumptrack.sim.sensors import Sensor
from lumptrack.sim.simulate import simulate

TS = 1e-3


@pytest.fixture(scope="module")
def rr():
    return load_robot("rr")


def _robust(r, *, lam=300.0, A_e=None, omega_c=10.0):
    A_e = nominal_diagonal_A_e(r) if A_e is None else A_e
    return RobustTrackingController(
        r, A_e=A_e, estimator_gains=EstimatorGains(lam),
        tracking_gains=TrackingGains.from_bandwidth(omega_c), Ts=TS,
    )  # fmt: skip


def _diverge(r, controller, *, plant=None, sensor=None, duration=1.0):
    reference = SinusoidalJointReference(r, [0.2, 0.1], [1.0, 2.0])
    with pytest.raises(SimulationDivergedError) as info:
        own = getattr(controller, "Ts", None) is not None  # else it has no period of its own
        simulate(plant or Plant(r), controller, reference, duration=duration,
                 Ts=None if own else TS, sensor=sensor)  # fmt: skip
    return info.value.causes


def test_readme_lambda_16000_names_lambda_first():
    from lumptrack.studies.paper import paper_scenario

    scenario = paper_scenario()
    with pytest.raises(SimulationDivergedError) as info:
        scenario.run(scenario.robust(lam=16000.0), duration=1.0)
    causes = info.value.causes
    assert causes[0].startswith("λ limit: λ = 1.6e+04 rad/s (λ·Ts = 16)")
    assert not any("A_e certificate" in c for c in causes)  # no window to test against
    assert str(info.value).split("likely cause: ")[1].startswith("λ limit")


class NaNAfter(Disturbance):
    def __init__(self, nv, t0):
        self.nv, self.t0 = nv, t0

    def torque(self, t):
        t = np.asarray(t, dtype=float)
        out = np.zeros((*t.shape, self.nv))
        out[t >= self.t0, 1] = np.nan
        return out


def test_nan_disturbance_is_named_not_the_gains(rr):
    causes = _diverge(rr, _robust(rr), plant=Plant(rr, disturbance=NaNAfter(rr.nv, 0.1)))
    assert causes[0].startswith("the disturbance is not finite: τ_d = nan on joint 'joint2'")
    assert "t = 0.1000 s" in causes[0]


def test_indefinite_A_e_is_named_by_its_signs_not_as_too_small(rr):
    d = nominal_diagonal_A_e(rr)
    # positive diagonal, indefinite (off-diagonal larger than the diagonal)
    A_e = np.array([[d[0, 0], 3.0 * d[0, 0]], [3.0 * d[0, 0], d[1, 1] * 0.2]])
    causes = _diverge(rr, _robust(rr, A_e=A_e))
    signs = [c for c in causes if c.startswith("A_e signs: its symmetric part is indefinite")]
    assert signs, causes
    assert causes.index(signs[0]) == 0 or causes[0].startswith("λ limit")
    assert not any("too small" in c for c in causes)
    negative = divergence_causes(rr.model, rr.home(), rr.joint_names, A_e=d * [1.0, -1.0])
    assert negative[0].startswith("A_e signs: its diagonal is not positive on joints ['joint2']")


def test_too_few_rk4_substeps_for_stiff_friction_are_named(rr):
    stiff = JointFriction(40.0, 0.0, 1.0, 0.0, 1.0)  # h·k = 7.5 at one substep, 0.9 at 8
    causes = _diverge(rr, _robust(rr), plant=Plant(rr, friction=stiff, substeps=1), duration=0.5)
    rk4 = [c for c in causes if c.startswith("RK4 step too long")]
    assert rk4 and "lightest joint 'joint2'" in rk4[0], causes
    reference = SinusoidalJointReference(rr, [0.2, 0.1], [1.0, 2.0])
    fine = simulate(Plant(rr, friction=stiff, substeps=8), _robust(rr), reference,
                    duration=0.5)  # fmt: skip
    assert np.all(np.isfinite(fine.q))  # resolved by the substeps the message asks for
    slope = np.abs(stiff.for_joints(2).slope(np.zeros(2)))
    assert not any(
        c.startswith("RK4")
        for c in divergence_causes(rr.model, rr.home(), rr.joint_names,
                                   friction_slope=slope, substep=TS / 8)
    )  # fmt: skip


def test_light_link_makes_the_same_friction_too_stiff_for_rk4(rr):
    light = pin.Model(rr.model)
    old = light.inertias[2]
    light.inertias[2] = pin.Inertia(old.mass * 1e-3, old.lever, old.inertia * 1e-3)
    slope = np.full(2, 5.0)  # h·k = 0.93 on the real arm
    heavy_causes = divergence_causes(rr.model, rr.home(), rr.joint_names,
                                     friction_slope=slope, substep=TS)  # fmt: skip
    light_causes = divergence_causes(light, rr.home(), rr.joint_names,
                                     friction_slope=slope, substep=TS)  # fmt: skip
    assert not any(c.startswith("RK4") for c in heavy_causes)
    assert light_causes[0].startswith("RK4 step too long")
    assert "lightest joint 'joint2'" in light_causes[0]


class DropsAfter(Sensor):
    def measure(self, t, q):
        y = q.copy()
        if t >= 0.05:
            y[0] = np.nan
        return y


def test_permanent_dropout_is_counted_and_named(rr):
    causes = divergence_causes(
        rr.model, rr.home(), rr.joint_names, dropouts=(np.array([300, 0]), 400)
    )
    assert causes[0].startswith("sensor dropouts: the measurement was held on joints "
                                "'joint1' 300 of 400 (75%)")  # fmt: skip
    # a real run with joint 1's encoder lost for good after 50 ms: the held position
    # lets the true joint drift until the run diverges; the dropouts are named, first
    causes = _diverge(rr, _robust(rr), sensor=DropsAfter(), duration=3.0)
    assert causes[0].startswith("sensor dropouts: the measurement was held on joints 'joint1'")
    assert not any("tracking gains" in c for c in causes)


class Bang(Controller):
    """A custom controller with no A_e, no estimator, no period: a huge PD."""

    name = "bang"

    def __init__(self, nv):
        self.nv = nv

    def update(self, t, y, reference, *, applied_torque=None, true_state=None):
        return 1e9 * (reference.q - y)


def test_custom_controller_message_claims_no_check_it_did_not_run(rr):
    causes = _diverge(rr, Bang(rr.nv), duration=0.5)
    (cause,) = causes
    assert cause.startswith("no check found a cause (ran: disturbance, dropouts")
    assert "not run: λ limit (the controller has no estimator λ or period)" in cause
    assert "A_e signs and definiteness (the controller has no A_e)" in cause
    assert "gain ratio M⁻¹A_e⁻¹ (the controller has no A_e)" in cause
    assert "within the sampled limit" not in cause and "inside" not in cause


@pytest.mark.parametrize(("lam", "Ts"), [(1e200, 1e-3), (300.0, 1e300), (1e200, 1e300)])
def test_diagnosis_survives_overflowing_settings(rr, lam, Ts):
    A_e = nominal_diagonal_A_e(rr)
    causes = divergence_causes(
        rr.model, rr.home(), rr.joint_names, A_e=A_e, lam=np.full(2, lam), Ts=Ts,
        K1=np.full(2, 100.0), K2=np.full(2, 20.0), kappa=(3.0, 3.0, 1.0),
        friction_slope=np.ones(2), substep=Ts,
    )  # fmt: skip
    assert causes and all(isinstance(c, str) and c for c in causes)
    assert all(len(c) < 600 for c in causes)  # no 300-digit integers
    if Ts < 1:  # the sampled loop's own limit
        assert causes[0].startswith("λ limit: λ = 1e+200 rad/s (λ·Ts = 1e+197)")
    else:  # the sampled loop overflows: the generic λ·Ts test stands in, and says so
        assert causes[0].startswith("λ limit: λ·Ts = ")
