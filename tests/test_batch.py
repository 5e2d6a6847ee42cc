"""Batched runs against single runs: each case must get, bit for bit, what simulate gives.

And the compiled loop that both use for the robust law against the general loop of
:func:`simulate` (taken for any other sensor), which calls ``controller.update`` and
``plant.step``'s kernels one by one.
"""

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.control.controllers import (
    EstimateLimits,
    PerfectController,
    RobustTrackingController,
    TrackingGains,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import SaturationWarning, SettingsError, SimulationDivergedError
from lumptrack.references.trajectories import SinusoidalJointReference
from lumptrack.sim import batch
from lumptrack.sim.batch import BatchCase, forest_model, simulate_batch
from lumptrack.sim.disturbances import SinusoidalDisturbance
from lumptrack.sim.friction import JointFriction
from lumptrack.sim.plant import ModelChange, Payload, Plant, perturbed_model
from lumptrack.sim.sensors import IdealSensor
from lumptrack.sim.simulate import simulate
from lumptrack.studies.scenarios import arm_tracking_scenario

from conftest import robot

FIELDS = ("q", "v", "q_ref", "v_ref", "a_ref", "tau", "tau_command", "v_hat", "eta_hat", "eta",
          "qdd", "friction", "disturbance", "y")  # fmt: skip


def _rr_cases():
    """RR cases differing in every way a sweep varies them."""
    r = robot("rr")
    sc = arm_tracking_scenario(r)
    cases = []
    settings = [
        # mass scale, λ, ω_c, reference amplitude, disturbance, A_e factor, use_eta, limit
        (1.2, 400.0, 10.0, 0.3, 1.0, 1.0, True, np.inf),
        (0.8, 300.0, 15.0, 0.2, 0.5, 1.5, True, np.inf),
        (1.5, 500.0, 8.0, 0.4, 2.0, 0.7, False, np.inf),
        (1.0, 400.0, 12.0, 0.3, 1.0, 1.0, True, 3.0),  # saturates
    ]
    for i, (mass, lam, wc, amp, dist, a_scale, use_eta, limit) in enumerate(settings):
        plant = Plant(
            r,
            model=perturbed_model(r, mass_scale=mass),
            friction=JointFriction.paper("literal").scaled(1.0 + 0.1 * i),
            disturbance=SinusoidalDisturbance(
                amplitude=dist * np.array([8.0, 7.0]), frequency=1.0 + 0.2 * i, phase=0.3 * i
            ),
            torque_limits=limit,
            substeps=2,
        )
        ctrl = RobustTrackingController(
            r,
            A_e=a_scale * sc.A_e,
            estimator_gains=EstimatorGains(lam),
            tracking_gains=TrackingGains.from_bandwidth(wc),
            Ts=sc.Ts,
            use_eta=use_eta,
        )
        ref = SinusoidalJointReference(r, [amp, 0.5 * amp], [1.3, 2.1 + 0.1 * i], center=[0.2, 0.3])
        v0 = None if i % 2 == 0 else np.array([0.1, -0.2])
        cases.append(BatchCase(plant, ctrl, ref, v0=v0))
    # a full (not diagonal) A_e: M⁻¹ of the nominal model at home
    M = pin.crba(r.model, r.model.createData(), r.home())
    full = np.linalg.inv(np.triu(M) + np.triu(M, 1).T)
    assert full[0, 1] != 0.0
    ctrl = RobustTrackingController(
        r,
        A_e=full,
        estimator_gains=EstimatorGains(400.0),
        tracking_gains=sc.tracking_gains,
        Ts=sc.Ts,
    )
    cases.append(BatchCase(cases[0].plant, ctrl, cases[0].reference))
    # anti-peaking: bounds tight enough to clip the estimates the law uses
    clipped = RobustTrackingController(
        r,
        A_e=sc.A_e,
        estimator_gains=EstimatorGains(400.0),
        tracking_gains=sc.tracking_gains,
        Ts=sc.Ts,
        estimate_limits=EstimateLimits(velocity=[0.2, 0.2], eta=[20.0, 60.0]),
    )
    cases.append(BatchCase(cases[1].plant, clipped, cases[1].reference, v0=np.array([0.5, -0.5])))
    return cases


def _assert_identical(cases, batch, duration, Ts):
    for case, got in zip(cases, batch, strict=True):
        want = simulate(
            case.plant, case.controller, case.reference, duration=duration,
            q0=case.q0, v0=case.v0, A_e=case.A_e,
        )  # fmt: skip
        for name in FIELDS:
            a, b = getattr(got, name), getattr(want, name)
            assert a.shape == b.shape, name
            assert np.array_equal(a, b), (name, np.abs(a - b).max())
        assert got.controller == want.controller and got.robot == want.robot


def test_forest_aba_is_the_aba_of_each_tree_to_the_bit():
    r = robot("kinova")  # continuous joints: nq != nv
    models = [perturbed_model(r, mass_scale=s) for s in (0.8, 1.0, 1.3)]
    forest = forest_model(models)
    assert (forest.nq, forest.nv) == (3 * r.nq, 3 * r.nv)
    rng = np.random.default_rng(0)
    q = np.stack([r.configuration(rng.uniform(-1, 1, r.nv)) for _ in models])
    v, tau = rng.normal(size=(3, r.nv)), rng.normal(size=(3, r.nv))
    for convention in (pin.Convention.LOCAL, pin.Convention.WORLD):
        a = pin.aba(forest, forest.createData(), q.ravel(), v.ravel(), tau.ravel(), convention)
        for i, m in enumerate(models):
            single = pin.aba(m, m.createData(), q[i], v[i], tau[i], convention)
            assert np.array_equal(a.reshape(3, -1)[i], single)


@pytest.mark.filterwarnings("ignore::lumptrack.errors.JointLimitWarning")  # case 3 falls
def test_rr_batch_matches_single_runs():
    cases = _rr_cases()
    with pytest.warns(SaturationWarning, match="'joint"):
        batch = simulate_batch(cases, duration=1.0)
    assert max(batch[3].info["saturated_fraction"]) > 0.05
    assert np.any(np.abs(batch[3].tau) == 3.0)  # the saturating case saturates
    assert np.any(np.abs(batch[5].v_hat) > 0.2) or np.any(np.abs(batch[5].eta_hat) > 20.0)
    with pytest.warns(SaturationWarning):
        _assert_identical(cases, batch, 1.0, 1e-3)


@pytest.mark.filterwarnings("ignore::lumptrack.errors.JointLimitWarning")  # case 3 falls
@pytest.mark.filterwarnings("ignore::lumptrack.errors.SaturationWarning")  # case 3 saturates
def test_batch_split_over_several_forests_matches_too(monkeypatch):
    monkeypatch.setattr(batch, "FOREST_JOINTS", 4)  # two RR arms per forest
    cases = _rr_cases()
    _assert_identical(cases, simulate_batch(cases, duration=0.3), 0.3, 1e-3)


def _kinova_cases():
    """Continuous joints (nq != nv); case 1 picks up a payload at 0.1 s."""
    r = robot("kinova")
    sc = arm_tracking_scenario(r)
    cases = []
    for i, mass in enumerate((1.0, 1.2, 1.4)):
        model = perturbed_model(r, mass_scale=mass)
        changes = ()
        if i == 1:
            grab = perturbed_model(r, mass_scale=mass, payloads=[Payload(r.end_effector, 0.3)])
            changes = (ModelChange(0.1, grab),)
        plant = Plant(r, model=model, friction=sc.plant.friction,
                      disturbance=sc.plant.disturbance, substeps=2, changes=changes)  # fmt: skip
        ctrl = RobustTrackingController(
            r,
            A_e=sc.A_e,
            estimator_gains=EstimatorGains(300.0 + 50 * i),
            tracking_gains=sc.tracking_gains,
            Ts=sc.Ts,
        )
        cases.append(BatchCase(plant, ctrl, sc.reference))
    return cases, sc.Ts


def test_batch_on_continuous_joints_with_a_payload_change(monkeypatch):
    monkeypatch.setattr(batch, "FOREST_JOINTS", 12)  # the kinova has 6: two forests
    cases, Ts = _kinova_cases()
    _assert_identical(cases, simulate_batch(cases, duration=0.2), 0.2, Ts)


class ExactSensor(IdealSensor):
    """The ideal sensor under another type, so that simulate takes its general loop."""


@pytest.mark.filterwarnings("ignore::lumptrack.errors.JointLimitWarning")  # rr case 3 falls
@pytest.mark.filterwarnings("ignore::lumptrack.errors.SaturationWarning")
@pytest.mark.parametrize("arm", ["rr", "kinova"])
def test_compiled_robust_loop_gives_the_bits_of_the_general_loop(arm):
    cases, Ts, duration = (_rr_cases(), 1e-3, 0.5) if arm == "rr" else (*_kinova_cases(), 0.2)
    for case in cases:
        runs, states = [], []
        for sensor in (None, ExactSensor()):  # compiled loop, then the general one
            runs.append(
                simulate(
                    case.plant,
                    case.controller,
                    case.reference,
                    duration=duration,
                    v0=case.v0,
                    sensor=sensor,
                )  # fmt: skip
            )
            est = case.controller.estimator
            states.append((est.position.copy(), est.velocity.copy(), est.eta.copy()))
        for name in FIELDS:
            a, b = getattr(runs[0], name), getattr(runs[1], name)
            assert np.array_equal(a, b), (name, np.abs(a - b).max())
        # the controller is left as update would leave it
        for a, b in zip(*states, strict=True):
            assert np.array_equal(a, b)


def test_batch_refuses_what_it_cannot_vectorize():
    cases = _rr_cases()
    with pytest.raises(SettingsError, match="at least one case"):
        simulate_batch([], duration=1.0)
    perfect = BatchCase(
        cases[0].plant,
        PerfectController(cases[0].plant, tracking_gains=TrackingGains(1, 1)),
        cases[0].reference,
    )
    with pytest.raises(SettingsError, match="RobustTrackingController only"):
        simulate_batch([cases[0], perfect], duration=1.0)
    other = Plant(cases[0].plant.robot, substeps=3)
    with pytest.raises(SettingsError, match="substeps"):
        simulate_batch([cases[0], BatchCase(other, cases[0].controller, cases[0].reference)],
                       duration=1.0)  # fmt: skip
    ur5 = arm_tracking_scenario(robot("ur5"))
    ur5_case = BatchCase(
        ur5.plant,
        RobustTrackingController(
            ur5.robot,
            A_e=ur5.A_e,
            estimator_gains=ur5.estimator_gains,
            tracking_gains=ur5.tracking_gains,
            Ts=ur5.Ts,
        ),
        ur5.reference,
    )
    with pytest.raises(SettingsError, match="one robot"):
        simulate_batch([cases[0], ur5_case], duration=1.0)


def test_a_diverging_case_is_named():
    cases = _rr_cases()
    r = robot("rr")
    wild = RobustTrackingController(
        r,
        A_e=0.02 * cases[1].controller.A_e,
        estimator_gains=EstimatorGains(400.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0),
        Ts=1e-3,
    )
    cases[1] = BatchCase(cases[1].plant, wild, cases[1].reference)
    with pytest.raises(SimulationDivergedError, match="batch case 1"):
        simulate_batch(cases, duration=2.0)


def test_compiled_loop_bits_do_not_depend_on_where_python_steps_in():
    """Chunk boundaries (every 1000 periods), progress reports and a switch of the true
    model are where the compiled loop returns to Python; none of them changes a bit, and
    over 2.5 s (three chunks) it still gives the general loop's bits."""
    case = _rr_cases()[0]
    r = case.plant.robot
    payload = ModelChange(1.2345, perturbed_model(r, mass_scale=1.3))
    plant = dataclasses.replace(case.plant, changes=(payload,))
    runs = []
    for sensor, progress in ((None, None), (None, lambda f: None), (ExactSensor(), None)):
        runs.append(
            simulate(
                plant,
                case.controller,
                case.reference,
                duration=2.5,
                v0=case.v0,
                sensor=sensor,
                progress=progress,
            )  # fmt: skip
        )
    for other in runs[1:]:
        for name in FIELDS:
            assert np.array_equal(getattr(runs[0], name), getattr(other, name)), name


def test_compiled_and_general_loops_report_the_same_divergence():
    case = _rr_cases()[1]
    wild = RobustTrackingController(
        case.plant.robot,
        A_e=0.02 * case.controller.A_e,
        estimator_gains=EstimatorGains(400.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0),
        Ts=1e-3,
    )
    errors = []
    for sensor in (None, ExactSensor()):
        with pytest.raises(SimulationDivergedError) as caught:
            simulate(case.plant, wild, case.reference, duration=2.0, sensor=sensor)
        errors.append(caught.value)
    assert errors[0].time == errors[1].time
    assert errors[0].joint == errors[1].joint
    assert str(errors[0]) == str(errors[1])


def test_cases_sharing_a_disturbance_sine_get_their_own_bits():
    # Only the amplitude (and offset) drawn: the batch evaluates the sine once for them.
    r = robot("rr")
    sc = arm_tracking_scenario(r)
    shapes = [([8.0, 7.0], 0.0), ([4.0, 9.0], 0.5), ([2.0, 1.0], 0.0)]
    cases = []
    for i, (amplitude, offset) in enumerate(shapes):
        phase = 0.3 if i < 2 else 0.4  # the third its own sine
        disturbance = SinusoidalDisturbance(amplitude, frequency=1.7, phase=phase, offset=offset)
        plant = Plant(r, model=perturbed_model(r, mass_scale=0.9 + 0.2 * i),
                      disturbance=disturbance, substeps=2)  # fmt: skip
        cases.append(BatchCase(plant, sc.robust(), sc.reference))
    _assert_identical(cases, simulate_batch(cases, duration=0.3), 0.3, None)
