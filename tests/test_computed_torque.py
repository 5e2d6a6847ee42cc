import numpy as np
import pinocchio as pin
import pytest

from lumptrack.control.controllers import ComputedTorqueController, ReferenceSample, TrackingGains
from lumptrack.errors import SettingsError
from lumptrack.references.trajectories import SinusoidalJointReference
from lumptrack.sim.plant import Plant, perturbed_model
from lumptrack.sim.simulate import simulate

from conftest import robot


def test_torque_is_rnea_of_the_nominal_model_at_the_finite_difference_velocity():
    r = robot("rr")
    model = perturbed_model(r, mass_scale=1.3)
    gains = TrackingGains(K1=np.array([100.0, 200.0]), K2=np.array([20.0, 30.0]))
    ct = ComputedTorqueController(model, tracking_gains=gains, Ts=1e-3)
    ref = ReferenceSample(np.array([0.3, 0.5]), np.array([0.2, -0.1]), np.array([1.0, 2.0]))
    y0, y1 = np.array([0.31, 0.49]), np.array([0.3102, 0.4899])
    tau0 = ct.update(0.0, y0, ref)
    data = model.createData()
    expected0 = pin.rnea(
        model, data, y0, np.zeros(2), ref.a - gains.K1 * (y0 - ref.q) + gains.K2 * ref.v
    )
    assert np.allclose(tau0, expected0, atol=1e-12)
    tau1 = ct.update(1e-3, y1, ref)
    v_hat = (y1 - y0) / 1e-3
    assert np.allclose(ct.velocity_estimate, v_hat, atol=1e-12)
    a_des = ref.a - gains.K1 * (y1 - ref.q) - gains.K2 * (v_hat - ref.v)
    assert np.allclose(tau1, pin.rnea(model, data, y1, v_hat, a_des), atol=1e-12)
    ct.reset()
    assert np.allclose(ct.update(0.0, y0, ref), expected0, atol=1e-12)


def test_with_an_exact_model_and_no_uncertainty_it_tracks_like_computed_torque_should():
    r = robot("rr")
    plant = Plant(r, substeps=1)
    ref = SinusoidalJointReference(r, np.array([0.3, 0.3]), 1.5, center=np.array([0.5, 1.0]))
    exact = ComputedTorqueController(
        r.model, tracking_gains=TrackingGains.from_bandwidth(20.0), Ts=1e-3
    )
    res = simulate(plant, exact, ref, duration=2.0)
    err = np.abs(res.q - res.q_ref)[500:]
    assert err.max() < 2e-4  # only the one-sample lag of the finite-difference velocity
    wrong = ComputedTorqueController(
        perturbed_model(r, mass_scale=1.3),
        tracking_gains=TrackingGains.from_bandwidth(20.0),
        Ts=1e-3,
    )
    res_wrong = simulate(plant, wrong, ref, duration=2.0)
    assert np.abs(res_wrong.q - res_wrong.q_ref)[500:].max() > 100 * err.max()


def test_bad_measurement_is_refused():
    r = robot("rr")
    ct = ComputedTorqueController(
        r.model, tracking_gains=TrackingGains.from_bandwidth(20.0), Ts=1e-3
    )
    ref = ReferenceSample(np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(SettingsError, match="shape"):
        ct.update(0.0, np.zeros(3), ref)
    with pytest.raises(SettingsError, match="period"):
        ComputedTorqueController(r.model, tracking_gains=TrackingGains.from_bandwidth(20.0), Ts=0.0)
