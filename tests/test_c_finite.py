"""Finite in, finite out: random finite input sequences through the C export and Python.

Seeded streams of calls on the RR arm, the UR5 and the Kinova arm (continuous joints) mix
ordinary samples with finite but absurd ones: entries of ±1e308, ±1e7, continuous joints'
``(cos, sin)`` pairs of norm 0, 3, 1e-300 or 1e5, applied torques of ±1e308, periods from
1e-300 s to 1e200 s, references of ±1e308 (refused), and re-takes-over. Python and C must
give the same statuses, commands and states, and every command and state must be finite.
"""

import numpy as np
import pytest

from lumptrack import _kernels as kernels
from lumptrack.control.controllers import ReferenceSample
from lumptrack.errors import (
    BadReferenceError,
    ControlPeriodWarning,
    MeasurementError,
    SettingsError,
)
from support.benchmarks import load_benchmark
from support.c_build import Compiled, close, python_replay

from conftest import robot

CALLS = 2500
BENCH = load_benchmark("finite_inputs")  # the one generator of random finite inputs


def _controller(r):
    return BENCH.controller(r)


def _stream(r, seed):
    layout = _controller(r).estimator.layout
    rng = np.random.default_rng(seed)
    return BENCH.sequence(r, layout, rng, CALLS, take_over=0.02, reset=False)


@pytest.mark.parametrize("name", ["rr", "ur5", "kinova"])
def test_random_finite_inputs_give_finite_commands_and_states_in_c_and_python(name, tmp_path):
    r = robot(name)
    compiled = Compiled(name, _controller(r), tmp_path)
    for seed in (0, 1):
        calls = _stream(r, seed)
        p_status, p_tau, p_state = python_replay(_controller(r), calls)
        status, tau, state = compiled.run(calls)
        assert status.tolist() == p_status.tolist()
        assert {0, 1, -1, -3} <= set(status.tolist())
        assert np.all(np.isfinite(tau)) and np.all(np.isfinite(p_tau))
        assert close(tau, p_tau), np.abs(tau - p_tau).max()
        for k in range(len(calls)):
            if p_state[k] is not None:
                assert np.all(np.isfinite(p_state[k])), k
                assert np.all(np.isfinite(state[k])), k
                assert close(state[k][:-1], p_state[k][:-1]), k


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
