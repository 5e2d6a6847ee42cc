"""Measured periods near Ts: the Taylor path against the exact discretization.

A real clock never gives exactly ``Ts``; within a band around it the estimator's
coefficients are a degree-``NEAR_ORDER`` polynomial in ``λ (dt − Ts)`` instead of a 6 × 6
matrix exponential. Its truncation error is bounded by ``near_nominal_bound`` (at most
``NEAR_ERROR`` inside the band) relative to each column of the exact discretization in
λ-scaled coordinates; what is measured here adds the rounding of both paths.
"""

import numpy as np
import pinocchio as pin
import pytest

from lumptrack import _kernels as kernels
from lumptrack.control.controllers import (
    ReferenceSample,
    RobustTrackingController,
    TrackingGains,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains, estimator_coefficients

from conftest import robot


def _rounding(lam_Ts):
    """Both paths' rounding, relative to a column: the exponential's grows with λ Ts.

    Measured: 1.2e-15 at λTs = 0.6, 3.9e-15 at 1.5, 2.5e-13 at 4.5.
    """
    return 1e-14 * (1.0 + lam_Ts) ** 2


def _columns(C, k, lam, dt, linear):
    """The λ-scaled columns (ẑ2, η̂, y, ẏ, u) of exp(F dt) for joint k, rows ẑ1, ẑ2, η̂ first."""
    D = np.array([1.0, lam, lam**2, 1.0, lam, lam**2])
    columns = np.zeros((6, 5))
    columns[:3] = C[:, :, k].T
    columns[:3, 3] *= dt
    columns[3, 2], columns[5, 4] = 1.0, 1.0
    if linear:
        columns[3, 3], columns[4, 3] = dt, 1.0
    return columns * D[1:][None, :] / D[:, None]


CASES = [  # λ per joint [rad/s], κ, Ts [s], hold
    (np.array([400.0, 400.0, 600.0]), (3.0, 3.0, 1.0), 1e-3, "linear"),
    (np.array([1000.0, 1000.0]), (3.0, 3.0, 1.0), 1e-3, "linear"),
    (np.array([400.0, 700.0]), (3.0, 3.0, 1.0), 1e-3, "zero"),
    (np.array([50.0, 75.0]), (3.0, 3.0, 1.0), 2e-3, "linear"),
    (np.array([3000.0, 4500.0]), (2.0, 2.5, 0.8), 1e-3, "linear"),
    (np.array([400.0]), (6.0, 12.0, 8.0), 1e-3, "linear"),
]


@pytest.mark.parametrize("case", range(len(CASES)))
def test_the_near_nominal_coefficients_are_the_exact_ones_within_the_bound(case):
    lam, kappa, Ts, hold = CASES[case]
    kappa, linear = np.array(kappa), hold == "linear"
    C0 = estimator_coefficients(lam, kappa, Ts, hold)
    T = kernels.near_nominal_table(lam, kappa, Ts, C0, linear)
    band = T[kernels.NEAR_BAND, 0]
    assert kernels.near_nominal_bound(kappa, band * lam.max()) <= kernels.NEAR_ERROR
    assert band <= kernels.NEAR_LARGEST * Ts
    near, exact = np.empty_like(C0), np.empty_like(C0)
    for delta in np.linspace(-1.0, 1.0, 33) * band * (1 - 1e-12):
        dt = Ts + delta
        assert kernels.near_nominal_coefficients(T, lam, dt, near)
        kernels.period_coefficients(lam, kappa, dt, linear, exact)
        scipy_exact = estimator_coefficients(lam, kappa, dt, hold)
        for k, lam_k in enumerate(lam):
            bound = kernels.near_nominal_bound(kappa, lam_k * abs(delta))
            reference = _columns(exact, k, lam_k, dt, linear)
            norm = np.abs(reference).sum(axis=0)
            for other in (exact, scipy_exact):
                error = np.abs(
                    _columns(near, k, lam_k, dt, linear) - _columns(other, k, lam_k, dt, linear)
                )
                assert np.all(error[:3] <= (bound + _rounding(lam_k * Ts)) * norm), (delta, k)
    if not linear:
        assert np.all(near[3] == 0.0)


def test_at_ts_the_near_path_gives_the_nominal_coefficients_and_outside_the_band_nothing():
    lam, kappa, Ts = np.array([400.0, 400.0]), np.array([3.0, 3.0, 1.0]), 1e-3
    C0 = estimator_coefficients(lam, kappa, Ts, "linear")
    T = kernels.near_nominal_table(lam, kappa, Ts, C0, True)
    near = np.empty_like(C0)
    assert kernels.near_nominal_coefficients(T, lam, Ts, near)
    np.testing.assert_allclose(near, C0, rtol=4e-16, atol=0)
    band = T[kernels.NEAR_BAND, 0]
    untouched = np.full_like(C0, 7.0)
    for dt in (Ts + 1.001 * band, Ts - 1.001 * band, 1e300, np.inf, np.nan):
        assert not kernels.near_nominal_coefficients(T, lam, dt, untouched)
    assert np.all(untouched == 7.0)


def test_the_band_follows_the_largest_gain():
    """x = λ_max |dt − Ts| sets the error, so the band is x_max / λ_max (capped at Ts / 2)."""
    kappa, Ts = np.array([3.0, 3.0, 1.0]), 1e-3
    bands = []
    for lam in (100.0, 400.0, 1600.0):
        lams = np.array([lam, lam / 2])
        T = kernels.near_nominal_table(
            lams, kappa, Ts, estimator_coefficients(lams, kappa, Ts, "linear"), True
        )
        bands.append(T[kernels.NEAR_BAND, 0] * lam)
    np.testing.assert_allclose(bands, bands[0], rtol=1e-12)
    assert 0.04 < bands[0] < 0.06  # x_max for κ = (3, 3, 1)
    tiny = np.array([1.0])
    T = kernels.near_nominal_table(
        tiny, kappa, Ts, estimator_coefficients(tiny, kappa, Ts, "linear"), True
    )
    assert T[kernels.NEAR_BAND, 0] == kernels.NEAR_LARGEST * Ts


@pytest.mark.parametrize("name", ["rr", "kinova"])
def test_a_jittering_clock_gives_the_torques_of_the_exact_discretization(name):
    """The same stream through the controller and through one whose band is empty."""
    r = robot(name)

    def build():
        return RobustTrackingController(
            r, A_e=nominal_diagonal_A_e(r), estimator_gains=EstimatorGains(400.0),
            tracking_gains=TrackingGains.from_bandwidth(20.0), Ts=1e-3,
        )  # fmt: skip

    near, exact = build(), build()
    exact._near.flags.writeable = True
    exact._near[kernels.NEAR_BAND] = -1.0  # every off-nominal period takes the exponential
    assert near.near_nominal_band > 0.05e-3
    rng = np.random.default_rng(3)
    t, q0 = 0.0, r.home()
    taus = []
    for _ in range(600):
        t += 1e-3 * (1 + rng.uniform(-0.05, 0.05))
        y = pin.integrate(r.model, q0, 0.3 * np.sin(2.0 * t + np.arange(r.nv)))
        q_r = pin.integrate(r.model, q0, 0.3 * np.sin(2.0 * t + 0.01 + np.arange(r.nv)))
        ref = ReferenceSample(q_r, np.zeros(r.nv), np.zeros(r.nv))
        tau = near.update(t, y, ref)
        taus.append((tau, exact.update(t, y, ref)))
    a, b = (np.array(x) for x in zip(*taus, strict=True))
    assert np.all(np.abs(a - b) <= 1e-11 * (np.abs(b) + np.abs(b).max()))
    assert not np.array_equal(a, b)  # the paths differ, within rounding
