import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from lumptrack.control.estimator import (
    EstimatorGains,
    HighGainEstimator,
    continuous_matrices,
    discretize,
)
from lumptrack.errors import SettingsError

from conftest import robot


def _integrate(A, B, x, y_of_s, u, Ts):
    sol = scipy.integrate.solve_ivp(
        lambda s, z: A @ z + B @ [y_of_s(s), u],
        (0.0, Ts),
        x,
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
    )
    return sol.y[:, -1]


def test_discretization_is_exact():
    kappa = np.array([3.0, 3.0, 1.0])
    A, B = continuous_matrices(300.0, kappa)
    Ts = 1e-3
    Phi, Gamma = discretize(300.0, kappa, Ts)
    Phi0, Gamma0 = discretize(300.0, kappa, Ts, "zero")
    assert np.allclose(Phi, scipy.linalg.expm(A * Ts)) and np.allclose(Phi0, Phi)
    x, y, dy, u = np.array([0.1, -0.2, 0.3]), 0.05, 0.01, 2.0
    held = _integrate(A, B, x, lambda s: y, u, Ts)
    assert np.allclose(Phi0 @ x + Gamma0 @ [y, dy, u], held, rtol=1e-9, atol=1e-9)
    ramp = _integrate(A, B, x, lambda s: y + dy * s / Ts, u, Ts)
    assert np.allclose(Phi @ x + Gamma @ [y, dy, u], ramp, rtol=1e-9, atol=1e-9)


def test_default_kappa_gives_a_triple_pole_at_minus_lambda():
    est = HighGainEstimator(robot("rr").model, EstimatorGains([100.0, 250.0]), 1e-3)
    assert np.allclose(est.poles, [[-100] * 3, [-250] * 3], atol=1e-2)


@pytest.mark.parametrize("lam", [50.0, 100.0, 200.0])
def test_estimation_error_decays_at_the_rate_of_its_poles(lam):
    """q̈ = η constant: the error decays like t² e^{−λt} (triple pole at −λ)."""
    r = robot("rr")
    Ts = 1e-4
    est = HighGainEstimator(r.model, EstimatorGains(lam), Ts)
    eta = np.array([3.0, -2.0])
    q = lambda t: 0.5 * eta * t**2 + np.array([0.1, 0.2])  # noqa: E731
    est.reset(q(0.0))
    times, errors = [], []
    for k in range(1, int(12 / lam / Ts)):
        est.advance(q((k - 1) * Ts), q(k * Ts), np.zeros(2))
        times.append(k * Ts)
        errors.append(np.abs(est.eta - eta).max())
    times, errors = np.array(times), np.array(errors)
    late = times > 6 / lam
    # the envelope t² e^{−λt}: the fitted exponential rate is λ within 15 %
    rate = -np.polyfit(times[late], np.log(errors[late] / times[late] ** 2), 1)[0]
    assert rate == pytest.approx(lam, rel=0.15)
    assert errors[-1] < 1e-3 * np.abs(eta).max()


def test_estimates_a_sinusoidal_eta_with_the_predicted_lag():
    """η̂ ≈ λ³/(s+λ)³ η: for η = A sin ωt the error amplitude is ≈ 3ωA/λ."""
    r = robot("rr")
    lam, omega, amp, Ts = 400.0, 2.0, 10.0, 1e-3
    est = HighGainEstimator(r.model, EstimatorGains(lam), Ts)
    q = lambda t: np.array([-amp / omega**2 * np.sin(omega * t) + 5 * t, 0.3])  # noqa: E731
    est.reset(q(0.0))
    err = []
    for k in range(1, 5000):
        est.advance(q((k - 1) * Ts), q(k * Ts), np.zeros(2))
        err.append(est.eta[0] - amp * np.sin(omega * k * Ts))
    assert np.max(np.abs(err[2000:])) == pytest.approx(3 * omega * amp / lam, rel=0.05)


def test_zero_hold_biases_eta_in_proportion_to_speed():
    """Why the default hold is linear: a held y reads a ramp's staircase as a bias."""
    r = robot("rr")
    lam, Ts, speed = 400.0, 1e-3, 5.0
    biases = {}
    for hold in ("linear", "zero"):
        est = HighGainEstimator(r.model, EstimatorGains(lam), Ts, hold)
        est.reset(np.zeros(2))
        for k in range(1, 2000):
            est.advance(np.full(2, speed * (k - 1) * Ts), np.full(2, speed * k * Ts), np.zeros(2))
        biases[hold] = abs(est.eta[0])
    assert biases["linear"] < 1e-6
    assert biases["zero"] > 1.0


def test_continuous_joints_estimate_across_the_wrap():
    r = robot("kinova")
    Ts = 1e-3
    est = HighGainEstimator(r.model, EstimatorGains(300.0), Ts)
    theta = lambda t: r.home_theta + np.array([4.0, 0, 0, -4.0, 0, 0]) * t  # noqa: E731
    est.reset(r.configuration(theta(0.0)))
    for k in range(1, 2000):  # 8 rad: the continuous joints wrap around
        est.advance(
            r.configuration(theta((k - 1) * Ts)), r.configuration(theta(k * Ts)), np.zeros(6)
        )
    assert np.allclose(est.velocity, [4.0, 0, 0, -4.0, 0, 0], atol=1e-6)
    assert np.allclose(
        r.joint_coordinates(est.position),
        r.joint_coordinates(r.configuration(theta(1.999))),
        atol=1e-6,
    )


@pytest.mark.parametrize(
    "kappa, match",
    [((3.0, 3.0, 10.0), "not Hurwitz"), ((3.0, -1.0, 1.0), "not Hurwitz"), ((1.0, 2.0), "three")],
)
def test_bad_kappa_is_refused(kappa, match):
    with pytest.raises(SettingsError, match=match):
        EstimatorGains(100.0, kappa)


@pytest.mark.parametrize("lam", [0.0, -5.0, np.nan])
def test_bad_lambda_is_refused(lam):
    with pytest.raises(SettingsError, match="λ"):
        EstimatorGains(lam)


@pytest.mark.parametrize("Ts", [0.0, -1e-3, np.inf])
def test_bad_period_is_refused(Ts):
    with pytest.raises(SettingsError, match="Ts"):
        HighGainEstimator(robot("rr").model, EstimatorGains(100.0), Ts)


def test_lambda_of_the_wrong_size_is_refused():
    with pytest.raises(SettingsError, match="3 entries"):
        HighGainEstimator(robot("rr").model, EstimatorGains([1.0, 2.0, 3.0]), 1e-3)
