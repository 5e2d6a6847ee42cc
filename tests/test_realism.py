"""Sampled-data realism on the RR arm: saturation with anti-windup, anti-peaking, encoder
and noise, and the stability predictions checked against the full nonlinear simulation."""

from __future__ import annotations

import numpy as np
import pytest

from lumptrack import (
    EstimatorGains,
    JointFriction,
    Plant,
    RobustLawSettings,
    RobustTrackingController,
    SinusoidalDisturbance,
    SinusoidalJointReference,
    TrackingGains,
    nominal_diagonal_A_e,
    simulate,
    tracking_metrics,
)
from lumptrack.control.controllers import Controller, EstimateLimits
from lumptrack.control.tuning import certify_A_e, design_gains
from lumptrack.errors import SaturationWarning, SettingsError, SimulationDivergedError
from lumptrack.sim.sensors import NoisySensor, QuantizedSensor, SensorChain
from lumptrack.studies.lambda_bisection import run_growth

from conftest import robot

TS = 1e-3


def rr_plant(torque_limits=np.inf):
    return Plant(
        robot("rr"),
        friction=JointFriction.paper("literal"),
        disturbance=SinusoidalDisturbance.paper(),
        torque_limits=torque_limits,
    )


def rr_reference():
    return SinusoidalJointReference(robot("rr"), [0.3, 0.3], [1.3, 2.9])


def rr_A_e():
    rr = robot("rr")
    return nominal_diagonal_A_e(rr)


def robust(lam, omega_c, A_e=None, **kwargs):
    return RobustTrackingController(
        robot("rr"),
        A_e=rr_A_e() if A_e is None else A_e,
        estimator_gains=EstimatorGains(lam),
        tracking_gains=TrackingGains.from_bandwidth(omega_c),
        Ts=TS,
        **kwargs,
    )


class IgnoresAppliedTorque(Controller):
    """The robust controller fed its own command instead of the applied torque (windup)."""

    def __init__(self, inner):
        self.inner, self.nv, self.name, self.A_e = inner, inner.nv, "windup", inner.A_e

    def reset(self):
        self.inner.reset()

    def update(self, t, y, reference, *, applied_torque=None, true_state=None):
        return self.inner.update(t, y, reference)

    @property
    def velocity_estimate(self):
        return self.inner.velocity_estimate

    @property
    def eta_estimate(self):
        return self.inner.eta_estimate


LIMITS = np.array([7.5, 6.5])  # [N·m], below the 8 and 7 N·m disturbance amplitudes


@pytest.fixture(scope="module")
def saturated_run():
    with pytest.warns(SaturationWarning, match="clipped at the effort limits") as caught:
        result = simulate(rr_plant(LIMITS), robust(400.0, 20.0), rr_reference(), duration=3.3)
    # the warning and the info give the share of clipped samples, per joint
    clipped = np.abs(result.tau_command - result.tau) > 1e-9 * np.maximum(
        1.0, np.abs(result.tau_command)
    )
    assert np.allclose(result.info["saturated_fraction"], clipped.mean(axis=0))
    assert f"{max(result.info['saturated_fraction']):.0%}" in str(caught[0].message)
    return result


def window(result, start, stop):
    return slice(int(round(start / result.Ts)), int(round(stop / result.Ts)))


def test_saturated_run_saturates_recovers_and_never_nans(saturated_run):
    r = saturated_run
    assert np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.tau))
    assert np.all(np.abs(r.tau) <= LIMITS + 1e-12)  # the plant only ever felt the limits
    saturated = np.any(np.abs(r.tau_command) > LIMITS, axis=1)
    error = np.linalg.norm(r.q - r.q_ref, axis=1)
    # near the disturbance peak (t ≈ π/2) the motors cannot hold the arm: it is pushed off
    assert saturated[window(r, 1.2, 2.0)].mean() > 0.9
    assert error[window(r, 1.2, 2.0)].max() > 0.3
    # before saturation and once the disturbance allows (t ≈ π) it tracks again
    before = error[window(r, 0.3, 0.7)].max()
    after = error[window(r, 2.8, 3.3)].max()
    assert not saturated[window(r, 2.8, 3.3)].any()
    assert after < 1.5 * before < 0.1


def test_anti_windup_the_estimator_sees_the_applied_torque(saturated_run):
    """η̂ stays an estimate of η = q̈ − A_e τ_applied during saturation; fed the command
    instead, it winds up by orders of magnitude."""
    with pytest.warns(SaturationWarning):
        windup = simulate(
            rr_plant(LIMITS), IgnoresAppliedTorque(robust(400.0, 20.0)), rr_reference(),
            duration=1.5, Ts=TS,
        )  # fmt: skip
    w = window(windup, 1.05, 1.5)  # saturated in both runs
    good = np.abs(saturated_run.eta_hat[w] - saturated_run.eta[w]).max()
    bad = np.abs(windup.eta_hat[w] - windup.eta[w]).max()
    assert good < 30.0 and bad > 30 * good


def test_anti_peaking_lowers_the_first_50_ms_torque_peak():
    """Start far from the reference: at its position but moving at 4 rad/s (the estimator
    starts bumplessly at ẑ2 = 0, so its velocity error is the full 4 rad/s)."""
    rr = robot("rr")
    limits = EstimateLimits.from_limits(rr, rr_A_e(), torque_limits=20.0, velocity_limits=5.0)
    peaks = []
    for estimate_limits in (None, limits):
        r = simulate(
            rr_plant(), robust(1000.0, 20.0, estimate_limits=estimate_limits), rr_reference(),
            duration=0.06, v0=np.array([4.0, -4.0]),
        )  # fmt: skip
        peaks.append(np.abs(r.tau[window(r, 0.0, 0.05)]).max(axis=0))
    off, on = peaks
    assert np.all(on < off)
    assert on[0] < 0.6 * off[0]


def test_estimate_limits_defaults_and_errors():
    rr = robot("rr")
    A_e = rr_A_e()
    limits = EstimateLimits.from_limits(rr, A_e, torque_limits=[10.0, 5.0])
    np.testing.assert_allclose(limits.eta, np.abs(A_e) @ [10.0, 5.0])
    assert np.all(np.isinf(limits.velocity))  # the RR URDF gives no velocity limit
    none = EstimateLimits.from_limits(rr, A_e)  # no URDF limits at all: nothing clipped
    assert np.all(np.isinf(none.eta)) and np.all(np.isinf(none.velocity))
    with pytest.raises(SettingsError, match="estimate limit"):
        EstimateLimits(velocity=[1.0, -1.0], eta=[1.0, 1.0])
    with pytest.raises(SettingsError, match="margin"):
        EstimateLimits.from_limits(rr, A_e, velocity_margin=0.5)
    with pytest.raises(SettingsError, match="entries"):
        robust(400.0, 20.0, estimate_limits=EstimateLimits(velocity=[1.0, 2, 3], eta=[1.0]))
    # with infinite limits the law is exactly the unclipped one
    a, b = robust(400.0, 20.0), robust(400.0, 20.0, estimate_limits=none)
    ref = rr_reference().sample(0.0)
    for k in range(5):
        y = rr.home() + 0.01 * k
        np.testing.assert_array_equal(a.update(k * TS, y, ref), b.update(k * TS, y, ref))


@pytest.mark.parametrize("limits", [0.0, -1.0, [1.0, np.nan], [1.0, 2.0, 3.0]])
def test_non_positive_torque_limits_are_refused(limits):
    with pytest.raises(SettingsError, match="torque_limits"):
        rr_plant(limits)


def test_16_bit_encoder_and_noise_keep_tracking_within_twice_the_noise_free_error():
    rr = robot("rr")
    sensor = SensorChain(NoisySensor(rr, 1e-4, seed=1), QuantizedSensor.from_bits(rr, 16))
    errors = []
    for s in (None, sensor):
        r = simulate(rr_plant(), robust(400.0, 20.0), rr_reference(), duration=2.0, sensor=s)
        errors.append(tracking_metrics(r, rr, transient=0.5).rms_ee_error)
    clean, noisy = errors
    assert noisy < 2.0 * clean
    assert np.std(r.y - r.q) > 5e-5  # the noise really reached the controller


def stable_run(controller, duration=2.0):
    try:
        r = simulate(rr_plant(), controller, rr_reference(), duration=duration)
    except SimulationDivergedError:
        return False
    return run_growth(r) < 1.0


def test_design_lambda_limit_within_25_percent_of_the_nonlinear_one():
    """The simulated limit lies in [predicted, 1.25 predicted] (benchmarks/lambda_limit.py
    bisects it: 9580 predicted, ≈ 11331 simulated)."""
    predicted = design_gains(TS, omega_c=20.0, lam=1000.0, nv=2).lam_max.min()
    assert 5.0 < predicted * TS < 15.0
    assert stable_run(robust(predicted, 20.0))
    assert not stable_run(robust(1.25 * predicted, 20.0))


SCALED_A_E = [(1 / 3, False), (1 / 2, True), (10, True), (20, False)]  # (factor, stable)


@pytest.mark.parametrize(("factor", "expected"), SCALED_A_E)
def test_certificate_predicts_which_scaled_A_e_runs_go_unstable(factor, expected):
    """λ = 400, ω_c = 40, Ts = 1 ms, configurations along the reference, viscous friction."""
    rr = robot("rr")
    A_e = factor * rr_A_e()
    q = rr_reference().evaluate(np.linspace(0.0, 2.0, 30))[0]
    cert = certify_A_e(
        rr,
        RobustLawSettings(
            A_e=A_e,
            estimator_gains=EstimatorGains(400.0),
            tracking_gains=TrackingGains.from_bandwidth(40.0),
            Ts=TS,
        ),
        friction=rr_plant().friction,
        configurations=q,
    )
    assert cert.sign_consistent
    assert cert.stable is expected
    assert stable_run(robust(400.0, 40.0, A_e=A_e)) is expected


def test_design_lambda_limit_holds_on_the_paper_scenario():
    """The paper scenario itself (Duffing path, ω_c = 40): benchmarks/lambda_limit.py
    bisects 8547 rad/s predicted against ≈ 8974 rad/s simulated (−4.8 %)."""
    from lumptrack.studies.paper import paper_scenario

    scenario = paper_scenario()
    omega_c = float(np.sqrt(scenario.tracking_gains.K1[0]))
    predicted = design_gains(scenario.Ts, omega_c=omega_c, lam=1000.0, nv=2).lam_max.min()

    def stable(lam):
        try:
            result = simulate(
                scenario.plant, scenario.robust(lam=lam), scenario.reference,
                duration=2.0, q0=scenario.q0,
            )  # fmt: skip
        except SimulationDivergedError:
            return False
        return run_growth(result) < 1.0

    assert stable(predicted)
    assert not stable(1.25 * predicted)
