"""Finite in, finite out: random finite input sequences through the C export and Python.

Seeded streams of calls on the RR arm, the UR5 and the Kinova arm (continuous joints) mix
ordinary samples with finite but absurd ones: entries of ±1e308, ±1e7, continuous joints'
``(cos, sin)`` pairs of norm 0, 3, 1e-300 or 1e5, applied torques of ±1e308, periods from
1e-300 s to 1e200 s, references of ±1e308 (refused), and re-takes-over. Python and C must
give the same statuses, commands and states, and every command and state must be finite.
"""

import warnings

import numpy as np
import pytest

from lumptrack import _kernels as kernels
from lumptrack.control.controllers import (
    ReferenceSample,
    RobustTrackingController,
    TrackingGains,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import (
    BadReferenceError,
    ControllerStateError,
    ControlPeriodWarning,
    ControlTimingError,
    MeasurementError,
    SettingsError,
)
from test_c_export import ACTIVATE, STATUS, UPDATE, Compiled, _close

from conftest import robot

CALLS = 2500


def _controller(r):
    return RobustTrackingController(
        r, A_e=nominal_diagonal_A_e(r), estimator_gains=EstimatorGains(400.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3,
    )  # fmt: skip


def _stream(r, seed):
    rng = np.random.default_rng(seed)
    c = _controller(r)
    layout, home, Ts = c.estimator.layout, r.home(), c.Ts
    huge = np.array([1e308, -1e308, 1e7, -1e7, 1e200, 5e5])
    t, calls = 0.0, []
    for k in range(CALLS):
        kind = rng.random()
        if kind < 0.6:
            dt = Ts * (1 + rng.uniform(-0.05, 0.05))
        elif kind < 0.8:
            dt = Ts * rng.uniform(0.5, 30.0)
        else:
            dt = rng.choice([1e-300, 5e-324, 1e-9, 1e154, 1e200, 0.0, 1e3])
        t = t + dt
        y = home + 0.3 * np.sin(1e-3 * k + np.arange(r.nq))
        for iq, continuous in layout:
            if continuous:
                y[iq : iq + 2] /= np.hypot(*y[iq : iq + 2])
        tau = rng.normal(0.0, 5.0, r.nv)
        q_r, v_r, a_r = home.copy(), rng.normal(0, 0.5, r.nv), rng.normal(0, 2.0, r.nv)
        if rng.random() < 0.15:
            y[rng.integers(r.nq)] = rng.choice(huge)
        if rng.random() < 0.15:
            j = rng.integers(r.nv)
            iq, continuous = layout[j]
            if continuous:
                angle = rng.uniform(-np.pi, np.pi)
                y[iq : iq + 2] = rng.choice([0.0, 3.0, 1e-300, 1e5]) * np.array(
                    [np.cos(angle), np.sin(angle)]
                )
        if rng.random() < 0.1:
            tau[rng.integers(r.nv)] = rng.choice(huge)
        if rng.random() < 0.1:
            tau[:] = 1e308  # every joint at once, repeatedly below
        if rng.random() < 0.03:
            [q_r, v_r, a_r][rng.integers(3)][0] = rng.choice(huge)
        op = ACTIVATE if k == 0 or rng.random() < 0.02 else UPDATE
        if op == ACTIVATE:
            tau = np.clip(tau, -50.0, 50.0)
        calls.append((t, op, y, q_r, v_r, a_r, tau))
    return calls


def _python(controller, calls):
    statuses, taus, states = [], [], []
    for t, op, y, q_r, v_r, a_r, applied in calls:
        tau, status = np.zeros(controller.nv), STATUS["ok"]
        ref = ReferenceSample(q_r, v_r, a_r)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ControlPeriodWarning)
            try:
                if op == UPDATE:
                    tau = controller.update(t, y, ref, applied_torque=applied)
                else:
                    tau = controller.activate(t, y, ref, applied_torque=applied)
            except BadReferenceError:
                status = STATUS["reference"]
            except MeasurementError as exc:
                status = STATUS["bad"] if exc.count > 1 else STATUS["first"]
                tau = controller._tau_prev if exc.count > 1 else tau
            except ControlTimingError:
                status = STATUS["time"]
            except ControllerStateError:
                status = STATUS["inactive"]
            except SettingsError:
                status = -6
        if status == STATUS["ok"] and any(w.category is ControlPeriodWarning for w in caught):
            status = STATUS["long"]
        statuses.append(status)
        taus.append(np.array(tau, dtype=float))
        try:
            states.append(controller.state)
        except ControllerStateError:
            states.append(None)
    return np.array(statuses), np.array(taus), states


@pytest.mark.parametrize("name", ["rr", "ur5", "kinova"])
def test_random_finite_inputs_give_finite_commands_and_states_in_c_and_python(name, tmp_path):
    r = robot(name)
    compiled = Compiled(name, _controller(r), tmp_path)
    for seed in (0, 1):
        calls = _stream(r, seed)
        p_status, p_tau, p_state = _python(_controller(r), calls)
        status, tau, state = compiled.run(calls)
        assert status.tolist() == p_status.tolist()
        assert {0, 1, -1, -3} <= set(status.tolist())
        assert np.all(np.isfinite(tau)) and np.all(np.isfinite(p_tau))
        assert _close(tau, p_tau), np.abs(tau - p_tau).max()
        for k in range(len(calls)):
            if p_state[k] is not None:
                assert np.all(np.isfinite(p_state[k])), k
                assert np.all(np.isfinite(state[k])), k
                assert _close(state[k][:-1], p_state[k][:-1]), k


def test_a_pair_off_the_unit_circle_is_rescaled_and_a_zero_pair_is_no_sample():
    r = robot("kinova")
    c = _controller(r)
    layout = c.estimator.layout
    iq = int(next(q for q, continuous in layout if continuous))
    y = r.home()
    ref = ReferenceSample(r.home(), np.zeros(r.nv), np.zeros(r.nv))
    bad = y.copy()
    bad[iq : iq + 2] = 0.0
    with pytest.raises(MeasurementError, match=r"\(cos, sin\) not \(0, 0\)"):
        c.update(0.0, bad, ref)
    scaled = y.copy()
    scaled[iq : iq + 2] *= 3.0
    c.update(0.0, scaled, ref)
    z1 = c.state[: r.nq]
    assert np.hypot(*z1[iq : iq + 2]) == pytest.approx(1.0, abs=1e-15)
    for k in range(1, 40):  # norm 3 every period: the estimate stays on the circle
        tau = c.update(k * 1e-3, scaled, ref)
    assert np.all(np.isfinite(tau)) and np.all(np.isfinite(c.state))
    assert np.hypot(*c.state[iq : iq + 2]) == pytest.approx(1.0, abs=1e-12)
    before = c.bad_samples.copy()
    c.update(0.04, bad, ref)  # advancing: a (0, 0) pair is a bad sample
    assert c.bad_samples.sum() == before.sum() + 1


def test_absurd_but_finite_inputs_are_refused_or_replaced():
    r = robot("rr")
    c = _controller(r)
    ref = ReferenceSample(r.home(), np.zeros(2), np.zeros(2))
    with pytest.raises(MeasurementError, match=r"within ±1e\+06"):
        c.update(0.0, np.array([1e308, 0.0]), ref)
    with pytest.raises(BadReferenceError, match=r"within ±1e\+06"):
        c.update(0.0, r.home(), ReferenceSample(np.array([1e7, 0.0]), np.zeros(2), np.zeros(2)))
    c.update(0.0, r.home(), ref)
    for k in range(1, 30):  # 1e308 applied torques, again and again: the last command instead
        tau = c.update(k * 1e-3, r.home(), ref, applied_torque=np.full(2, 1e308))
    assert np.all(np.isfinite(tau)) and c.torque_fallbacks.tolist() == [29.0, 29.0]
    with pytest.warns(ControlPeriodWarning):
        tau = c.update(1e155, r.home(), ref)  # a period above 1e154 s: cut to 1e6 Ts
    assert np.all(np.isfinite(tau)) and np.all(np.isfinite(c.state))
    assert kernels.LONGEST_PERIOD * c.Ts == 1e3
    with pytest.raises(SettingsError, match=r"within ±1e\+09"):
        c.activate(2e155, r.home(), ref, applied_torque=np.full(2, 1e10))
