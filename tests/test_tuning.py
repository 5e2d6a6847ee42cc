"""Gain design and the A_e certificate, against closed forms and the real controller."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import scipy.integrate
import scipy.linalg

from lumptrack import EstimatorGains, RobustLawSettings, RobustTrackingController, TrackingGains
from lumptrack.control.controllers import ReferenceSample, nominal_diagonal_A_e
from lumptrack.control.tuning import (
    SampledStabilityWarning,
    _plant_step,
    certify_A_e,
    closed_loop_matrix,
    design_gains,
    gain_window,
    joint_spectral_radius,
    lambda_limit,
    propose_diagonal_A_e,
    sample_configurations,
    spectral_radius,
)
from lumptrack.errors import SettingsError

from conftest import law, robot

TS = 1e-3
M_INV = np.array([[20.0, -41.7], [-41.7, 176.0]])  # M⁻¹ of the RR arm near home


@pytest.mark.parametrize("delay", [0, 2])
def test_frozen_loop_reproduces_the_real_controller_on_a_linear_plant(delay):
    """The transition matrix is the controller class itself, step for step."""
    rr = robot("rr")
    A_e = nominal_diagonal_A_e(rr)
    lam, K1 = np.array([900.0, 700.0]), np.array([400.0, 900.0])
    K2 = 2 * np.sqrt(K1)
    Phi = closed_loop_matrix(M_INV, law(A_e, lam, K1, K2, TS), delay=delay)
    controller = RobustTrackingController(
        rr,
        A_e=A_e,
        estimator_gains=EstimatorGains(lam),
        tracking_gains=TrackingGains(K1, K2),
        Ts=TS,
    )
    q, v = np.array([0.01, -0.02]), np.array([0.1, 0.3])
    z = np.concatenate([q, v, *[q] * delay, q, np.zeros(4)])
    history = [q.copy()] * (delay + 1)
    zero = ReferenceSample(np.zeros(2), np.zeros(2), np.zeros(2))
    for k in range(200):
        tau = controller.update(k * TS, history[-1 - delay], zero)
        est = controller.estimator
        state = np.concatenate(
            [q, v, *history[::-1][1 : delay + 1], est.position, est.velocity, est.eta]
        )
        np.testing.assert_allclose(state, z, rtol=1e-8, atol=1e-10 * max(1, np.abs(z).max()))
        a = M_INV @ tau  # exact zero-order hold of τ on q̈ = M⁻¹ τ
        q, v = q + TS * v + 0.5 * TS**2 * a, v + TS * a
        history.append(q.copy())
        z = Phi @ z


def test_plant_step_with_damping_matches_an_ode_solver():
    D = np.array([0.45, 0.9])
    P = _plant_step(M_INV, D, TS)
    q0, v0, tau = np.array([0.1, -0.2]), np.array([1.0, 2.0]), np.array([0.3, -0.1])

    def f(t, x):
        return np.concatenate([x[2:], M_INV @ (tau - D * x[2:])])

    sol = scipy.integrate.solve_ivp(f, (0, TS), np.concatenate([q0, v0]), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(P @ np.concatenate([q0, v0, tau]), sol.y[:, -1], rtol=1e-9)


def continuous_loop(g, lam, kappa, K1, K2):
    """One joint in continuous time, b̂ = 1: state (q, v, ẑ1, ẑ2, η̂)."""
    k1, k2, k3 = kappa
    tau = np.array([-K1, 0, 0, -K2, -1.0])  # τ = −(K1 y + K2 ẑ2 + η̂)
    A = np.zeros((5, 5))
    A[0, 1] = 1
    A[1] = g * tau
    A[2] = [lam * k1, 0, -lam * k1, 1, 0]
    A[3] = np.array([lam**2 * k2, 0, -(lam**2) * k2, 0, 1]) + tau
    A[4] = [lam**3 * k3, 0, -(lam**3) * k3, 0, 0]
    return A


def test_sampled_poles_tend_to_separated_continuous_poles():
    """At g = 1 the loop separates: poles −a, −b (tracking) and λ·roots(κ) (estimator)."""
    kappa, lam, a, b = (6.0, 11.0, 6.0), 200.0, 10.0, 30.0  # (s+1)(s+2)(s+3)
    K1, K2 = a * b, a + b
    A = continuous_loop(1.0, lam, kappa, K1, K2)
    np.testing.assert_allclose(
        np.sort(np.linalg.eigvals(A).real), [-3 * lam, -2 * lam, -lam, -b, -a], rtol=1e-6
    )
    Ts = 1e-5
    discrete = np.linalg.eigvals(
        closed_loop_matrix([[1.0]], law([[1.0]], lam, K1, K2, Ts, kappa=kappa))
    )
    np.testing.assert_allclose(
        np.sort(np.log(np.abs(discrete)) / Ts), [-3 * lam, -2 * lam, -lam, -b, -a], rtol=1e-3
    )
    # off g = 1 it is the continuous loop's poles that the sampled one approaches
    A = continuous_loop(2.5, lam, kappa, K1, K2)
    discrete = np.linalg.eigvals(
        closed_loop_matrix([[2.5]], law([[1.0]], lam, K1, K2, Ts, kappa=kappa))
    )
    expected = np.exp(np.linalg.eigvals(A) * Ts)
    for z in expected:
        assert np.min(np.abs(discrete - z)) < 1e-3 * Ts * np.abs(np.log(z)).max() / Ts


def test_joint_loop_depends_only_on_the_ratio_b_over_b_hat():
    args = (500.0, 1600.0, 80.0, TS)
    rho = joint_spectral_radius(2.0, *args)
    scaled = spectral_radius(closed_loop_matrix([[6.0]], law([[3.0]], *args[:1], 1600.0, 80.0, TS)))
    assert scaled == pytest.approx(rho, rel=1e-10)


def test_lambda_limit_is_the_spectral_radius_crossing():
    lam_max = lambda_limit(TS, K1=400.0, K2=40.0)
    assert joint_spectral_radius(1.0, 0.999 * lam_max, 400.0, 40.0, TS) < 1.0
    assert joint_spectral_radius(1.0, 1.01 * lam_max, 400.0, 40.0, TS) > 1.0
    # the linear measurement hold buys a wide range; the staircase ends near λ·Ts ≈ 1
    assert 5.0 < lam_max * TS < 20.0
    lam_zero = lambda_limit(TS, K1=400.0, K2=40.0, hold="zero")
    assert 0.5 < lam_zero * TS < 1.5
    # a delay costs range
    assert lambda_limit(TS, K1=400.0, K2=40.0, delay=1) < lam_max


def _continuous_window(lam, K1, K2, kappa=(3.0, 3.0, 1.0)):
    """Ends of the stable g of the continuous-time joint loop, by an eigenvalue scan.

    States (q, v, ẑ1, ẑ2, η̂), b̂ = 1: v' = g u, u = −η̂ − K1 q − K2 ẑ2, and the estimator of
    the theory page fed u.
    """
    k1, k2, k3 = kappa
    u = np.array([-K1, 0.0, 0.0, -K2, -1.0])

    def stable(g):
        A = np.zeros((5, 5))
        A[0, 1] = 1.0
        A[1] = g * u
        A[2] = [k1 * lam, 0.0, -k1 * lam, 1.0, 0.0]
        A[3] = u + np.array([k2 * lam**2, 0.0, -k2 * lam**2, 0.0, 1.0])
        A[4] = [k3 * lam**3, 0.0, -k3 * lam**3, 0.0, 0.0]
        return np.linalg.eigvals(A).real.max() < 0

    g = np.geomspace(0.01, 100.0, 4001)
    inside = g[[stable(x) for x in g]]
    return inside.min(), inside.max()


def test_gain_window_matches_the_theory_page_and_narrows_with_sampling():
    """ω_c = 40, λ = 500: 0.093 < b/b̂ < 6.6 continuous, 0.101 < b/b̂ < 4.41 at 1 ms."""
    lo_c, hi_c = gain_window(500.0, 1600.0, 80.0, 1e-6)
    lo_s, hi_s = gain_window(500.0, 1600.0, 80.0, TS)
    scan_lo, scan_hi = _continuous_window(500.0, 1600.0, 80.0)  # an independent reference
    assert lo_c == pytest.approx(scan_lo, rel=5e-3) and hi_c == pytest.approx(scan_hi, rel=5e-3)
    assert lo_c == pytest.approx(0.093, abs=1e-3) and hi_c == pytest.approx(6.63, abs=1e-2)
    assert lo_s == pytest.approx(0.101, abs=1e-3) and hi_s == pytest.approx(4.41, abs=1e-2)
    cases = ((0.9 * lo_s, False), (1.1 * lo_s, True), (0.98 * hi_s, True), (1.02 * hi_s, False))
    for g, inside in cases:
        assert (joint_spectral_radius(g, 500.0, 1600.0, 80.0, TS) < 1.0) is inside


def test_design_gains_gives_critically_damped_gains_and_refuses_beyond_the_limit():
    design = design_gains(TS, omega_c=20.0, lam_ratio=20.0, nv=2)
    np.testing.assert_allclose(design.tracking_gains.K1, [400.0])
    np.testing.assert_allclose(design.tracking_gains.K2, [40.0])
    np.testing.assert_allclose(design.estimator_gains.lam, [400.0])
    assert design.stable and design.lam_max.shape == (2,)
    assert "λ_max" in design.summary()
    lam_max = design.lam_max[0]
    with pytest.raises(SettingsError, match=f"{lam_max:.4g}"):
        design_gains(TS, omega_c=20.0, lam=1.2 * lam_max)
    with pytest.warns(SampledStabilityWarning, match="largest stable λ"):
        unstable = design_gains(TS, omega_c=20.0, lam=1.2 * lam_max, on_unstable="warn")
    assert not unstable.stable


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"omega_c": 20.0, "lam": 400.0, "lam_ratio": 5.0}, "either"),
        ({"omega_c": 20.0, "kappa": (1.0, 1.0, 2.0)}, "Hurwitz"),
        ({"omega_c": 20.0, "delay": -1}, "delay"),
        ({"omega_c": -1.0}, "ω_c"),
        ({"omega_c": 20.0, "lam": 0.0}, "λ"),
        ({"omega_c": 20.0, "on_unstable": "ignore"}, "on_unstable"),
    ],
)
def test_design_gains_refuses_bad_settings(kwargs, match):
    with pytest.raises(SettingsError, match=match):
        design_gains(TS, **kwargs)


def test_design_gains_refuses_a_bad_period():
    with pytest.raises(SettingsError, match="Ts"):
        design_gains(0.0, omega_c=20.0)


def test_certificate_of_the_nominal_diagonal_A_e_on_the_rr_arm():
    rr = robot("rr")
    A_e = nominal_diagonal_A_e(rr)
    gains, tracking = EstimatorGains(400.0), TrackingGains.from_bandwidth(40.0)
    cert = certify_A_e(
        rr,
        RobustLawSettings(A_e=A_e, estimator_gains=gains, tracking_gains=tracking, Ts=TS),
        samples=40,
    )
    assert cert.stable and cert.sign_consistent and cert.samples == 40
    # positive diagonal A_e: G is similar to a symmetric positive definite matrix
    assert cert.g_min > 0
    # the worst configuration found is the one whose frozen loop has that radius
    data = rr.model.createData()
    Minv = pin.computeMinverse(rr.model, data, cert.worst_q)
    Minv = np.triu(Minv) + np.triu(Minv, 1).T
    rho = spectral_radius(closed_loop_matrix(Minv, law(A_e, 400.0, 1600.0, 80.0, TS)))
    assert rho == pytest.approx(cert.spectral_radius)
    assert "STABLE" in cert.summary() and "worst spectral radius" in cert.summary()


def test_certificate_detects_a_sign_violation():
    rr = robot("rr")
    A_e = nominal_diagonal_A_e(rr)
    A_e[0, 1] = A_e[1, 0] = 5.0  # M⁻¹ has a negative off-diagonal near home
    gains, tracking = EstimatorGains(400.0), TrackingGains.from_bandwidth(40.0)
    cert = certify_A_e(
        rr,
        RobustLawSettings(A_e=A_e, estimator_gains=gains, tracking_gains=tracking, Ts=TS),
        samples=20,
    )
    assert not cert.sign_consistent and cert.sign_violations > 0
    assert cert.worst_sign_q is not None and "VIOLATED" in cert.summary()


def test_certificate_and_window_shrink_to_signs_only_at_both_ends():
    """Scaled far enough either way, the same-sign A_e is refused: signs are not enough."""
    rr = robot("rr")
    A_e = nominal_diagonal_A_e(rr)
    gains, tracking = EstimatorGains(400.0), TrackingGains.from_bandwidth(40.0)
    q = sample_configurations(rr, 10, seed=1)
    for factor, stable in ((1 / 20, False), (1.0, True), (20.0, False)):
        cert = certify_A_e(
            rr,
            RobustLawSettings(
                A_e=factor * A_e, estimator_gains=gains, tracking_gains=tracking, Ts=TS
            ),
            configurations=q,
        )
        assert cert.sign_consistent
        assert cert.stable is stable


def test_sample_configurations_stay_within_limits():
    so101 = robot("so101")
    q = sample_configurations(so101, 30, seed=4)
    theta = np.array([so101.joint_coordinates(qi) for qi in q])
    assert np.all(theta >= so101.lower_limits - 1e-12) and np.all(
        theta <= so101.upper_limits + 1e-12
    )
    np.testing.assert_allclose(theta[0], so101.home_theta)
    with pytest.raises(SettingsError, match="samples"):
        sample_configurations(so101, 0)


def test_proposed_diagonal_A_e_has_at_least_the_nominal_margin():
    rr = robot("rr")
    gains, tracking = EstimatorGains(400.0), TrackingGains.from_bandwidth(40.0)
    A_e, cert = propose_diagonal_A_e(
        rr, estimator_gains=gains, tracking_gains=tracking, Ts=TS, samples=15
    )
    assert np.all(np.diag(A_e) > 0) and np.count_nonzero(A_e - np.diag(np.diag(A_e))) == 0
    assert cert.stable
    q = sample_configurations(rr, 15, seed=0)
    nominal = certify_A_e(
        rr,
        RobustLawSettings(
            A_e=nominal_diagonal_A_e(rr), estimator_gains=gains, tracking_gains=tracking, Ts=TS
        ),
        configurations=q,
    )
    assert cert.margin >= nominal.margin - 1e-9
    scaled_away = certify_A_e(
        rr,
        RobustLawSettings(A_e=3.0 * A_e, estimator_gains=gains, tracking_gains=tracking, Ts=TS),
        configurations=q,
    )
    assert cert.margin > scaled_away.margin


def test_closed_loop_matrix_refuses_mismatched_shapes():
    with pytest.raises(SettingsError, match="square"):
        closed_loop_matrix(np.ones((2, 3)), law(np.eye(2), 400.0, 400.0, 40.0, TS))
    with pytest.raises(SettingsError, match="A_e"):
        closed_loop_matrix(M_INV, law(np.eye(3), 400.0, 400.0, 40.0, TS))
    with pytest.raises(SettingsError, match="entries"):
        closed_loop_matrix(M_INV, law(np.eye(2), [400.0, 300.0, 200.0], 400.0, 40.0, TS))
    with pytest.raises(SettingsError, match="delay"):
        closed_loop_matrix(M_INV, law(np.eye(2), 400.0, 400.0, 40.0, TS), delay=-1)


def test_the_damped_plant_step_in_closed_form_is_the_matrix_exponential():
    """q̈ = B (τ − D q̇) over one held period: the eigen closed form against scipy's expm."""
    from lumptrack.control.tuning import _plant_step

    rng = np.random.default_rng(1)
    for n in (1, 2, 7):
        for _ in range(5):
            A = rng.normal(size=(n, n))
            B = (A @ A.T + 0.1 * np.eye(n)) * 10 ** rng.uniform(-2, 4)
            D = np.abs(rng.normal(size=n)) * 10 ** rng.uniform(-6, 2)
            F = np.zeros((3 * n, 3 * n))
            F[:n, n : 2 * n] = np.eye(n)
            F[n : 2 * n, n : 2 * n] = -B @ np.diag(D)
            F[n : 2 * n, 2 * n :] = B
            exact = scipy.linalg.expm(F * 1e-3)[: 2 * n]
            step = _plant_step(B, D, 1e-3)
            assert np.abs(step - exact).max() <= 1e-12 * np.abs(exact).max()
    # a D that is not symmetric takes the exponential itself
    B, D = np.eye(2), np.array([[1.0, 0.5], [0.0, 1.0]])
    F = np.zeros((6, 6))
    F[:2, 2:4], F[2:4, 2:4], F[2:4, 4:] = np.eye(2), -B @ D, B
    np.testing.assert_allclose(_plant_step(B, D, 0.01), scipy.linalg.expm(F * 0.01)[:4])


@pytest.mark.parametrize("name", ["rr", "panda", "so101"])
def test_modal_radii_are_the_whole_loops_radii(name):
    """Same gains on every joint: the loop splits into one-joint loops of eig(M⁻¹ A_e⁻¹)."""
    from lumptrack.control.tuning import frozen_loops, modal_radii, sample_configurations
    from lumptrack.model.mimic import mass_matrix

    r = robot(name)
    data = r.model.createData()
    minv = np.array(
        [np.linalg.inv(mass_matrix(r.model, data, q)) for q in sample_configurations(r, 20)]
    )
    minv = 0.5 * (minv + np.swapaxes(minv, 1, 2))  # symmetric to round-off: exactly
    for A_e in (nominal_diagonal_A_e(r), 0.7 * minv.mean(axis=0)):
        for lam, w, delay, hold in [(400, 10, 0, "linear"), (900, 60, 1, "zero")]:
            modal = modal_radii(minv, A_e, lam, w * w, 2 * w, 1e-3, delay=delay, hold=hold)
            loops = frozen_loops(minv, law(A_e, lam, w * w, 2 * w, 1e-3, hold=hold), delay=delay)
            whole = np.max(np.abs(np.linalg.eigvals(loops)), axis=1)
            np.testing.assert_allclose(modal, whole, atol=1e-9)
    # gains that differ between joints, or an A_e that is not positive definite: no modes
    A_e = nominal_diagonal_A_e(r)
    lam = np.linspace(300, 500, r.nv)
    assert modal_radii(minv, A_e, lam, 100.0, 20.0, 1e-3) is None
    assert modal_radii(minv, -A_e, 400.0, 100.0, 20.0, 1e-3) is None
