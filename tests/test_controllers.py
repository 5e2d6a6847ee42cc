import numpy as np
import pytest

from lumptrack.control.controllers import (
    PerfectController,
    ReferenceSample,
    RobustTrackingController,
    TrackingGains,
    check_A_e,
    nominal_diagonal_A_e,
    positive_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import SettingsError
from lumptrack.sim.plant import Plant

from conftest import robot


def _controller(r, **kw):
    return RobustTrackingController(
        r,
        A_e=nominal_diagonal_A_e(r),
        estimator_gains=EstimatorGains(300.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0),
        Ts=1e-3,
        **kw,
    )


def test_standalone_use_like_a_real_robot():
    """The controller needs only time, measured positions and the reference sample."""
    r = robot("rr")
    ctrl = _controller(r)
    ref = ReferenceSample(r.home(), np.zeros(2), np.zeros(2))
    tau0 = ctrl.update(0.0, r.home(), ref)
    # bumpless start: at the reference with zero estimates, the torque is zero
    assert np.allclose(tau0, 0.0)
    # a position error gives a restoring torque through K1 and A_e⁻¹
    y = r.home() + np.array([0.01, 0.0])
    ctrl.reset()
    tau = ctrl.update(0.0, y, ref)
    assert np.allclose(tau, ctrl.A_e_inv @ (-ctrl.K1 * [0.01, 0.0]))
    assert tau[0] < 0


def test_applied_torque_is_what_the_estimator_sees():
    r = robot("rr")
    a, b = _controller(r), _controller(r)
    ref = ReferenceSample(r.home(), np.zeros(2), np.zeros(2))
    y0 = r.home() + 0.01
    a.update(0.0, y0, ref)
    b.update(0.0, y0, ref)
    a.update(1e-3, y0, ref)
    b.update(1e-3, y0, ref, applied_torque=np.array([5.0, -5.0]))
    assert not np.allclose(a.eta_estimate, b.eta_estimate)


def test_eta_ablation_ignores_eta_hat():
    r = robot("rr")
    ctrl = _controller(r, use_eta=False)
    ref = ReferenceSample(r.home(), np.zeros(2), np.zeros(2))
    ctrl.update(0.0, r.home(), ref)
    ctrl.estimator.eta[:] = 100.0
    ctrl._tau_prev[:] = 0.0
    tau = ctrl.update(1e-3, r.home(), ref)
    demand = -ctrl.K2 * ctrl.estimator.velocity + 0 * ctrl.estimator.eta
    assert np.allclose(tau, ctrl.A_e_inv @ demand)


def test_perfect_controller_is_exact_inverse_dynamics():
    r = robot("rr")
    plant = Plant(r)
    ctrl = PerfectController(plant, tracking_gains=TrackingGains.from_bandwidth(10.0))
    q, v = np.array([0.3, 0.5]), np.array([0.2, -0.1])
    ref = ReferenceSample(q, v, np.array([1.0, 2.0]))
    tau = ctrl.update(0.0, q, ref, true_state=(q, v))
    assert np.allclose(plant.acceleration(0.0, q, v, tau), [1.0, 2.0])
    with pytest.raises(SettingsError, match="true state"):
        ctrl.update(0.0, q, ref)


@pytest.mark.parametrize(
    "A_e, match",
    [
        (np.eye(3), r"\(2, 2\)"),
        (np.array([[1.0, 1.0], [1.0, 1.0]]), "singular"),
        (np.array([[np.nan, 0], [0, 1.0]]), "finite"),
    ],
)
def test_bad_A_e_is_refused(A_e, match):
    with pytest.raises(SettingsError, match=match):
        check_A_e(A_e, 2)


def test_diagonal_helpers():
    assert np.allclose(check_A_e(np.array([2.0, 3.0]), 2), np.diag([2.0, 3.0]))
    assert np.allclose(positive_diagonal_A_e([1.0, 2.0]), np.diag([1.0, 2.0]))
    with pytest.raises(SettingsError, match="> 0"):
        positive_diagonal_A_e([1.0, -2.0])
    r = robot("ur5")
    A_e = nominal_diagonal_A_e(r)
    assert np.all(np.diag(A_e) > 0) and np.allclose(A_e, np.diag(np.diag(A_e)))


def test_reference_of_the_wrong_size_is_refused():
    r = robot("rr")
    ctrl = _controller(r)
    with pytest.raises(SettingsError, match="reference sample"):
        ctrl.update(0.0, r.home(), ReferenceSample(np.zeros(3), np.zeros(2), np.zeros(2)))


@pytest.mark.parametrize("K1, K2", [(0.0, 1.0), (1.0, -1.0), (np.inf, 1.0)])
def test_bad_tracking_gains_are_refused(K1, K2):
    with pytest.raises(SettingsError, match="tracking gain"):
        TrackingGains(K1, K2)


def test_settings_the_compiled_law_holds_cannot_be_changed_behind_its_back():
    ctrl = _controller(robot("rr"))
    with pytest.raises(AttributeError):
        ctrl.K1 = np.ones(2)
    for name in ("A_e", "A_e_inv", "K1", "K2", "law_parameters"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(ctrl, name)[0] = 1.0


def test_update_converts_lists_and_refuses_wrong_sizes_by_name():
    r = robot("rr")
    ctrl = _controller(r)
    ref = ReferenceSample(r.home(), np.zeros(2), np.zeros(2))
    as_arrays = ctrl.update(0.0, r.home(), ref)
    ctrl.reset()
    as_lists = ctrl.update(0.0, list(r.home()), ReferenceSample(*(list(x) for x in ref)))
    assert np.array_equal(as_arrays, as_lists)
    for bad, name in [
        ((np.zeros(3), ref, None), "measurement y"),
        ((r.home(), ReferenceSample(r.home(), np.zeros(3), np.zeros(2)), None), "q̇_r"),
        ((r.home(), ref, np.zeros(1)), "applied torque"),
    ]:
        y, sample, applied = bad
        with pytest.raises(SettingsError, match=name):
            ctrl.update(0.001, y, sample, applied_torque=applied)
