"""python-control views against the toolkit's own matrices and searches."""

import control  # the optional extra lumptrack[control]; CI installs it
import numpy as np
import pytest

from lumptrack.control.controllers import nominal_diagonal_A_e
from lumptrack.control.estimator import discretize
from lumptrack.control.statespace import (
    controller_statespace,
    estimator_statespace,
    frozen_loop_statespace,
    loop_transfer,
    plant_statespace,
)
from lumptrack.control.tuning import (
    closed_loop_matrix,
    gain_window,
    joint_spectral_radius,
    spectral_radius,
)
from lumptrack.errors import SettingsError

from conftest import law, robot

TS = 1e-3


def _radius(system) -> float:
    return float(np.abs(system.poles()).max())


@pytest.mark.parametrize("kappa", [(3.0, 3.0, 1.0), (2.0, 3.0, 1.5)])
@pytest.mark.parametrize("hold", ["linear", "zero"])
@pytest.mark.parametrize("lam", [50.0, 400.0, 2000.0])
def test_estimator_statespace_poles_are_the_estimators_spectral_radius(kappa, hold, lam):
    E = estimator_statespace(lam, TS, kappa=kappa, hold=hold)
    assert E.dt == TS and E.ninputs == 2 and E.noutputs == 3
    Phi, _ = discretize(lam, np.array(kappa), TS, hold)
    assert abs(_radius(E) - spectral_radius(Phi)) <= 1e-9


@pytest.mark.parametrize("hold", ["linear", "zero"])
def test_estimator_statespace_reproduces_the_update_sample_by_sample(hold):
    """Driving the StateSpace gives the estimator's own (ẑ1, ẑ2, η̂) after each sample."""
    lam, kappa = 300.0, np.array([3.0, 3.0, 1.0])
    Phi, Gamma = discretize(lam, kappa, TS, hold)
    rng = np.random.default_rng(0)
    n = 60
    y, u = np.cumsum(rng.normal(size=n)) * 1e-3, rng.normal(size=n)
    x = np.zeros(3)
    expected = [x.copy()]
    for k in range(n - 1):
        x = Phi @ x + Gamma @ np.array([y[k], y[k + 1] - y[k], u[k]])
        expected.append(x.copy())
    E = estimator_statespace(lam, TS, kappa=tuple(kappa), hold=hold)
    # state x̃ = x − Γ_Δ y: start it consistent with x_0 = 0
    x0 = -Gamma[:, 1] * y[0]
    response = control.forced_response(E, np.arange(n) * TS, np.vstack([y, u]), X0=x0)
    np.testing.assert_allclose(response.outputs.T, np.array(expected), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("g", [0.2, 1.0, 3.0, 6.0])
@pytest.mark.parametrize("lam", [100.0, 400.0, 1000.0])
@pytest.mark.parametrize("delay", [0, 1])
def test_closed_joint_loop_has_the_toolkits_spectral_radius(g, lam, delay):
    L = loop_transfer(g, lam, 1600.0, 80.0, TS, delay=delay)
    closed = control.feedback(L, 1)
    expected = joint_spectral_radius(g, lam, 1600.0, 80.0, TS, delay=delay)
    assert abs(_radius(closed) - expected) <= 1e-9


def test_gain_margin_is_the_upper_end_of_the_toolkits_gain_window():
    lam, K1, K2 = 400.0, 1600.0, 80.0
    gm, pm, *_ = control.stability_margins(loop_transfer(1.0, lam, K1, K2, TS), method="frd")
    _, g_hi = gain_window(lam, K1, K2, TS)
    assert gm == pytest.approx(g_hi, rel=3e-3)
    assert 0 < pm < 180


@pytest.mark.parametrize("name", ["rr", "ur5"])
def test_frozen_loop_statespace_has_the_closed_loop_matrix_spectral_radius(name):
    r = robot(name)
    data = r.model.createData()
    import pinocchio as pin

    M_inv = pin.computeMinverse(r.model, data, r.home())
    M_inv = np.triu(M_inv) + np.triu(M_inv, 1).T
    A_e = nominal_diagonal_A_e(r)
    n = r.nv
    settings = law(A_e, np.full(n, 400.0), np.full(n, 400.0), np.full(n, 40.0), TS)
    F = frozen_loop_statespace(M_inv, settings, damping=np.full(n, 0.5))
    assert F.dt == TS and F.ninputs == n and F.noutputs == n
    expected = spectral_radius(closed_loop_matrix(M_inv, settings, damping=np.full(n, 0.5)))
    assert abs(_radius(F) - expected) <= 1e-9


def test_plant_and_controller_views_refuse_bad_numbers():
    with pytest.raises(SettingsError, match="b must be finite and > 0"):
        plant_statespace(-1.0, TS)
    with pytest.raises(SettingsError, match="delay"):
        plant_statespace(1.0, TS, delay=-1)
    with pytest.raises(SettingsError, match="K1"):
        controller_statespace(1.0, 400.0, 0.0, 80.0, TS)
    with pytest.raises(SettingsError, match="period"):
        estimator_statespace(400.0, -1.0)


def test_control_is_imported_only_by_the_views(monkeypatch):
    import subprocess
    import sys

    code = (
        "import sys, lumptrack, lumptrack.control.statespace, lumptrack.control.c_export; "
        "print('control' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    from lumptrack.errors import MissingDependencyError

    monkeypatch.setitem(sys.modules, "control", None)  # as if the extra were not installed
    with pytest.raises(MissingDependencyError, match=r"lumptrack\[control\]"):
        estimator_statespace(400.0, TS)


def _frozen_rr_loop():
    """The RR arm frozen at home: M⁻¹, the controller's settings, the linear plant step."""
    import pinocchio as pin

    r = robot("rr")
    M_inv = pin.computeMinverse(r.model, r.model.createData(), r.home())
    M_inv = np.triu(M_inv) + np.triu(M_inv, 1).T
    lam, omega_c = 400.0, 20.0
    return r, M_inv, nominal_diagonal_A_e(r), lam, omega_c


def _run_controller_on_frozen_plant(disturbance, steps: int) -> np.ndarray:
    """The real controller on q̈ = M⁻¹(τ + w) (exact zero-order hold), zero reference.

    Returns the joint positions q_k [rad], ``(steps, n)``.
    """
    from lumptrack.control.controllers import (
        ReferenceSample,
        RobustTrackingController,
        TrackingGains,
    )
    from lumptrack.control.estimator import EstimatorGains

    r, M_inv, A_e, lam, omega_c = _frozen_rr_loop()
    n = r.nv
    controller = RobustTrackingController(
        r, A_e=A_e, estimator_gains=EstimatorGains(lam),
        tracking_gains=TrackingGains.from_bandwidth(omega_c), Ts=TS,
    )  # fmt: skip
    zero = ReferenceSample(np.zeros(n), np.zeros(n), np.zeros(n))
    q, v = np.zeros(n), np.zeros(n)
    out = np.empty((steps, n))
    for k in range(steps):
        out[k] = q
        tau = controller.update(k * TS, q, zero) + disturbance(k)
        q, v = (q + TS * v + 0.5 * TS**2 * M_inv @ tau, v + TS * M_inv @ tau)
    return out


def _rr_frozen_loop_statespace():
    r, M_inv, A_e, lam, omega_c = _frozen_rr_loop()
    n = r.nv
    return frozen_loop_statespace(
        M_inv, law(A_e, np.full(n, lam), np.full(n, omega_c**2), np.full(n, 2 * omega_c), TS)
    )


def _frequency_response(F, omega: float) -> np.ndarray:
    z = np.exp(1j * omega * TS)
    return F.C @ np.linalg.solve(z * np.eye(F.nstates) - F.A, F.B) + F.D


def test_frozen_loop_statespace_static_gain_to_a_disturbance_is_the_loops():
    """η̂ takes up a constant disturbance: the static gain is zero, as the controller's."""
    F = _rr_frozen_loop_statespace()
    static = _frequency_response(F, 0.0).real
    simulated = _run_controller_on_frozen_plant(lambda k: np.array([1.0, 0.0]), 3000)[-1]
    assert np.abs(simulated).max() < 1e-9  # [rad] per N·m
    assert np.abs(static).max() < 1e-9
    # the disturbance reaches the plant rows strongly: the zero is a cancellation
    assert np.abs(_frequency_response(F, 5.0)).max() > 1e-5


@pytest.mark.parametrize("omega", [1.0, 10.0, 60.0])
def test_frozen_loop_statespace_frequency_response_matches_the_controller(omega):
    """Steady sinusoidal response of the real controller = H(e^{jωTs}) of the model."""
    F = _rr_frozen_loop_statespace()
    period = int(round(2 * np.pi / omega / TS))
    steps = 2000 + 2 * period
    q = _run_controller_on_frozen_plant(lambda k: np.array([np.sin(omega * k * TS), 0.0]), steps)
    k = np.arange(steps - 2 * period, steps)
    basis = np.column_stack([np.sin(omega * k * TS), np.cos(omega * k * TS)])
    coefficients, *_ = np.linalg.lstsq(basis, q[k], rcond=None)
    simulated = coefficients[0] + 1j * coefficients[1]  # per joint
    expected = _frequency_response(F, omega)[:, 0]
    np.testing.assert_allclose(simulated, expected, rtol=1e-6, atol=1e-12 * np.abs(expected).max())
