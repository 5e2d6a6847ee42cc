import numpy as np
import pytest

from lumptrack.errors import ReferenceTrackingError, SettingsError
from lumptrack.references.duffing import DuffingSignal


def test_derivatives_agree_with_finite_differences():
    sig = DuffingSignal(duration=30.0)
    t = np.linspace(1.0, 29.0, 57)
    h = 1e-4
    y, dy, ddy = sig.evaluate(t)
    yp, dyp, _ = sig.evaluate(t + h)
    ym, dym, _ = sig.evaluate(t - h)
    assert np.allclose((yp - ym) / (2 * h), dy, atol=1e-7)
    assert np.allclose((dyp - dym) / (2 * h), ddy, atol=1e-6)


def test_matches_an_independent_integration():
    import scipy.integrate

    sig = DuffingSignal(duration=20.0)
    sol = scipy.integrate.solve_ivp(
        lambda t, y: [y[1], y[0] - 0.25 * y[1] - y[0] ** 3 + 0.3 * np.cos(t)],
        (0, 20), [0.0, 0.0], method="Radau", rtol=1e-11, atol=1e-12, t_eval=[5.0, 10.0, 20.0],
    )  # fmt: skip
    assert np.allclose(sig.evaluate(np.array([5.0, 10.0, 20.0]))[0], sol.y.T, atol=1e-6)


def test_chaotic_signal_stays_bounded_and_visits_both_wells():
    y, _, _ = DuffingSignal(duration=200.0).evaluate(np.linspace(0, 200, 20001))
    assert np.abs(y).max() < 2.0
    assert (y[:, 0] > 0.5).any() and (y[:, 0] < -0.5).any()


def test_outside_the_duration_is_refused():
    with pytest.raises(ReferenceTrackingError, match="duration"):
        DuffingSignal(duration=5.0).evaluate(np.array([6.0]))
    with pytest.raises(SettingsError, match="duration"):
        DuffingSignal(duration=-1.0)
