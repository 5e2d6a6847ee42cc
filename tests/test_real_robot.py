"""The robust controller as a robot integrator uses it: bad samples, measured periods, lifecycle.

References: a bad sample must act exactly as the estimator's own prediction fed as the
sample; a measured period must act exactly as a controller built for that period (its
coefficients from ``scipy.linalg.expm``); a take-over returns the applied torque.
"""

import warnings

import numpy as np
import pytest

from lumptrack import _kernels as kernels
from lumptrack.control.controllers import (
    ReferenceSample,
    RobustTrackingController,
    SampleGuard,
    TrackingGains,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains, estimator_coefficients
from lumptrack.errors import (
    BadReferenceError,
    ControllerStateError,
    ControlPeriodWarning,
    ControlTimingError,
    MeasurementError,
    SettingsError,
)
from lumptrack.studies.paper import paper_scenario

from conftest import robot

TS = 1e-3
ROBOTS = ["rr", "ur5", "kinova"]  # kinova has continuous joints


def _controller(r, Ts=TS, **kw):
    return RobustTrackingController(
        r,
        A_e=nominal_diagonal_A_e(r),
        estimator_gains=EstimatorGains(400.0),
        tracking_gains=TrackingGains.from_bandwidth(20.0),
        Ts=Ts,
        **kw,
    )


def _moving_samples(r, n, Ts=TS, seed=0):
    """A smooth motion from home: samples, references, and torques that look applied."""
    rng = np.random.default_rng(seed)
    v = rng.uniform(-0.3, 0.3, r.nv)
    ys, refs = [], []
    q = r.home()
    for k in range(n):
        dq = v * (k * Ts) + 0.01 * np.sin(3.0 * k * Ts)
        y = _integrate(r, q, dq)
        ys.append(y)
        refs.append(ReferenceSample(_integrate(r, q, dq * 0.99), v.copy(), np.zeros(r.nv)))
    A_e = np.diag(nominal_diagonal_A_e(r))
    taus = [0.5 * np.sin(0.05 * k + np.arange(r.nv)) / A_e for k in range(n)]  # ~0.5 rad/s²
    return ys, refs, taus


def _integrate(r, q, dq):
    import pinocchio as pin

    return pin.integrate(r.model, q, dq)


def _run(c, ys, refs, taus, t=None):
    out = []
    for k in range(len(ys)):
        time = k * TS if t is None else t[k]
        out.append(c.update(time, ys[k], refs[k], applied_torque=taus[k]))
    return np.array(out)


# -- bad samples -----------------------------------------------------------------------------


def test_one_nan_sample_gives_finite_torques_and_recovers():
    r = robot("rr")
    c = _controller(r)
    q = r.home()
    s = ReferenceSample(q, np.zeros(2), np.zeros(2))
    tau = c.update(0.0, q, s)
    bad = c.update(0.001, np.array([np.nan, q[1]]), s, applied_torque=tau)
    good = c.update(0.002, q, s, applied_torque=tau)
    assert np.all(np.isfinite(bad)) and np.all(np.isfinite(good))
    assert np.all(np.isfinite(c.state))
    assert c.bad_samples.tolist() == [1, 0]
    assert c.consecutive_bad_samples.tolist() == [0, 0]


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_a_bad_sample_is_the_estimators_prediction(name, value):
    """The replaced sample acts exactly like ŷ = ẑ1 ⊕ (ẑ2 dt + ½(η̂ + A_e τ) dt²) given as y."""
    r = robot(name)
    ys, refs, taus = _moving_samples(r, 30)
    a, b = _controller(r), _controller(r)
    _run(a, ys[:20], refs[:20], taus[:20])
    _run(b, ys[:20], refs[:20], taus[:20])
    E, Z = a.estimator.workspace, a.estimator.positions
    step = E[kernels.Z2] * TS + 0.5 * (E[kernels.ETA] + a.A_e @ taus[20]) * TS**2
    predicted = _integrate(r, Z[kernels.Z1], step)
    y = ys[20].copy()
    joint = r.nv - 1
    iq = int(a.estimator.layout[joint, 0])
    y[iq] = value
    expected = y.copy()
    width = 1 + int(a.estimator.layout[joint, 1])
    expected[iq : iq + width] = predicted[iq : iq + width]
    tau_a = a.update(20 * TS, y, refs[20], applied_torque=taus[20])
    tau_b = b.update(20 * TS, expected, refs[20], applied_torque=taus[20])
    np.testing.assert_allclose(tau_a, tau_b, rtol=1e-12, atol=1e-12)
    assert a.bad_samples[joint] == 1 and a.bad_samples.sum() == 1
    assert np.all(np.isfinite(a.state))


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_a_bad_applied_torque_is_the_last_command(name, value):
    r = robot(name)
    ys, refs, taus = _moving_samples(r, 12)
    a, b = _controller(r), _controller(r)
    last = _run(a, ys[:10], refs[:10], taus[:10])[-1]
    _run(b, ys[:10], refs[:10], taus[:10])
    tau = taus[10].copy()
    tau[0] = value
    fallback = tau.copy()
    fallback[0] = last[0]
    out_a = a.update(10 * TS, ys[10], refs[10], applied_torque=tau)
    out_b = b.update(10 * TS, ys[10], refs[10], applied_torque=fallback)
    np.testing.assert_array_equal(out_a, out_b)
    assert a.torque_fallbacks.tolist() == [1] + [0] * (r.nv - 1)
    assert a.bad_samples.sum() == 0


@pytest.mark.parametrize("name", ["rr", "kinova"])
@pytest.mark.parametrize("part", ["q", "v", "a"])
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_a_bad_reference_is_refused_by_joint_and_value_with_the_state_untouched(name, part, value):
    r = robot(name)
    ys, refs, taus = _moving_samples(r, 12)
    c = _controller(r)
    _run(c, ys[:10], refs[:10], taus[:10])
    before = c.state.copy()
    q, v, a = (x.copy() for x in refs[10])
    x = {"q": q, "v": v, "a": a}[part]
    x[-1] = value
    with pytest.raises(BadReferenceError, match=r"joint '.+' is (nan|inf)") as info:
        c.update(10 * TS, ys[10], ReferenceSample(q, v, a), applied_torque=taus[10])
    assert info.value.joint in r.joint_names
    assert info.value.joint == c.joint_names[-1]
    np.testing.assert_array_equal(c.state, before)


def test_an_absurd_jump_is_a_bad_sample_and_the_rule_scales_with_the_gap():
    r = robot("rr")
    guard = SampleGuard(jump_speed=10.0, max_consecutive=5)
    c = _controller(r, sample_guard=guard)
    ys, refs, taus = _moving_samples(r, 20)
    _run(c, ys[:10], refs[:10], taus[:10])
    y = ys[10].copy()
    y[0] += 0.02  # 20 rad/s for one period: beyond 10 rad/s
    c.update(10 * TS, y, refs[10], applied_torque=taus[10])
    assert c.bad_samples.tolist() == [1, 0]
    y = ys[11].copy()
    y[0] += 0.015  # 0.015 rad in the 2 ms since the last good sample: 7.5 rad/s, believed
    c.update(11 * TS, y, refs[11], applied_torque=taus[11])
    assert c.bad_samples.tolist() == [1, 0] and c.consecutive_bad_samples.tolist() == [0, 0]


def _closed_loop(burst=(), duration=1.0, guard=None):
    s = paper_scenario()
    c = RobustTrackingController(
        s.robot, A_e=s.A_e, estimator_gains=s.estimator_gains,
        tracking_gains=s.tracking_gains, Ts=s.Ts, sample_guard=guard,
    )  # fmt: skip
    n = int(round(duration / s.Ts))
    t = np.arange(n) * s.Ts
    q_r, v_r, a_r = s.reference.evaluate(t)
    q, v = s.q0.copy(), s.v0.copy()
    applied = np.zeros(2)
    Q, TAU = np.empty((n, 2)), np.empty((n, 2))
    for k in range(n):
        y = np.full(2, np.nan) if k in burst else q
        TAU[k] = c.update(t[k], y, ReferenceSample(q_r[k], v_r[k], a_r[k]), applied_torque=applied)
        Q[k] = q
        applied = s.plant.saturate(TAU[k])
        q, v, _ = s.plant.step(t[k], q, v, TAU[k], s.Ts)
    return Q, TAU, c


def test_a_ten_sample_burst_is_survived_and_the_loop_recovers():
    clean_q, clean_tau, _ = _closed_loop()
    q, tau, c = _closed_loop(burst=range(500, 510))
    assert np.all(np.isfinite(tau))
    assert c.bad_samples.tolist() == [10, 10]
    assert c.consecutive_bad_samples.tolist() == [0, 0]
    # within 0.3 s of the burst the motion is back on the clean run's
    assert np.abs(q[800:] - clean_q[800:]).max() < 1e-4
    assert np.abs(q[500:] - clean_q[500:]).max() < 1e-2


def test_a_permanent_dropout_ends_in_the_typed_error_naming_the_joint():
    guard = SampleGuard(jump_speed=np.inf, max_consecutive=15)
    with pytest.raises(MeasurementError, match=r"15 consecutive bad samples of joint") as info:
        _closed_loop(burst=range(300, 10_000), duration=0.5, guard=guard)
    assert info.value.count == 15
    assert info.value.joint in ("joint1", "joint2") or info.value.joint
    assert np.isnan(info.value.value)


def test_a_non_finite_first_sample_is_refused():
    r = robot("rr")
    c = _controller(r)
    y = r.home()
    y[1] = np.nan
    with pytest.raises(MeasurementError, match=r"first measurement of joint"):
        c.update(0.0, y, ReferenceSample(r.home(), np.zeros(2), np.zeros(2)))


def test_sample_guard_settings_are_checked():
    with pytest.raises(SettingsError, match="jump_speed"):
        SampleGuard(jump_speed=-1.0)
    with pytest.raises(SettingsError, match="max_consecutive"):
        SampleGuard(max_consecutive=0)
    r = robot("rr")
    guard = SampleGuard.from_robot(r, margin=2.0)
    limit = np.asarray(r.model.velocityLimit)
    expected = np.where(limit > 0, 2.0 * limit, np.inf)
    np.testing.assert_array_equal(guard.jump_speed, expected)


# -- measured periods ------------------------------------------------------------------------


@pytest.mark.parametrize("kappa", [(3.0, 3.0, 1.0), (2.0, 3.0, 1.5)])
@pytest.mark.parametrize("hold", ["linear", "zero"])
@pytest.mark.parametrize("dt", [2e-5, 0.8e-3, 1.2e-3, 4e-3])
def test_period_coefficients_are_scipys_exact_discretization(kappa, hold, dt):
    lam = np.array([1000.0, 1000.0, 250.0, 60.0])
    expected = estimator_coefficients(lam, np.array(kappa), dt, hold)
    C = np.empty_like(expected)
    kernels.period_coefficients(lam, np.array(kappa), dt, hold == "linear", C)
    scale = np.abs(expected).max(axis=(0, 1))
    assert np.all(np.abs(C - expected).max(axis=(0, 1)) <= 1e-12 * scale)


@pytest.mark.parametrize("name", ["rr", "kinova"])
def test_a_measured_period_is_the_exact_discretization_for_it(name):
    """One period of 1.37 Ts acts as a controller built with Ts' = 1.37 Ts."""
    r = robot(name)
    ys, refs, taus = _moving_samples(r, 3)
    a, b = _controller(r), _controller(r, Ts=1.37 * TS)
    a.update(0.0, ys[0], refs[0])
    b.update(0.0, ys[0], refs[0])
    out_a = a.update(1.37 * TS, ys[1], refs[1], applied_torque=taus[1])
    out_b = b.update(1.37 * TS, ys[1], refs[1], applied_torque=taus[1])
    np.testing.assert_allclose(out_a, out_b, rtol=1e-11, atol=1e-9)
    np.testing.assert_allclose(a.state, b.state, rtol=1e-11, atol=1e-9)


def test_a_period_within_the_tolerance_uses_the_nominal_coefficients_bit_for_bit():
    r = robot("rr")
    ys, refs, taus = _moving_samples(r, 20)
    a, b = _controller(r), _controller(r)
    t = np.arange(20) * TS * (1 + 1e-9)
    np.testing.assert_array_equal(_run(a, ys, refs, taus, t), _run(b, ys, refs, taus))


def test_a_period_that_does_not_move_forward_is_refused_untouched():
    r = robot("rr")
    ys, refs, taus = _moving_samples(r, 5)
    c = _controller(r)
    _run(c, ys[:3], refs[:3], taus[:3])
    before = c.state.copy()
    for t in (2 * TS, 1.5 * TS, np.nan, np.inf, "soon"):
        with pytest.raises(ControlTimingError, match="sample time t"):
            c.update(t, ys[3], refs[3], applied_torque=taus[3])
    np.testing.assert_array_equal(c.state, before)


def test_a_period_longer_than_the_window_warns_and_is_used():
    r = robot("rr")
    ys, refs, taus = _moving_samples(r, 5)
    a, b = _controller(r), _controller(r, max_period=20 * TS)
    for c in (a, b):
        c.update(0.0, ys[0], refs[0])
    with pytest.warns(ControlPeriodWarning, match=r"longer than max_period"):
        out_a = a.update(8 * TS, ys[1], refs[1], applied_torque=taus[1])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out_b = b.update(8 * TS, ys[1], refs[1], applied_torque=taus[1])
    np.testing.assert_array_equal(out_a, out_b)
    with pytest.raises(SettingsError, match="max_period"):
        _controller(r, max_period=0.5 * TS)


def test_measured_periods_cut_the_timing_penalty_on_a_short_paper_run():
    """Direction and bound of the guide's timing figures on 3 s (seeded, deterministic)."""
    from lumptrack.studies.timing import sample_times, timing_run

    fixed = timing_run(sample_times("fixed", 3.0, TS)).rms_workspace_error_mm
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ControlPeriodWarning)
        ratios = {}
        for schedule in ("jitter", "gap"):
            t = sample_times(schedule, 3.0, TS, seed=0)
            ratios[schedule] = [
                timing_run(t, measured_periods=m).rms_workspace_error_mm / fixed
                for m in (True, False)
            ]
    assert ratios["jitter"][0] <= 1.10 < ratios["jitter"][1]
    assert ratios["gap"][0] <= 1.20 < ratios["gap"][1]


# -- lifecycle -------------------------------------------------------------------------------


@pytest.mark.parametrize("give_velocity", [True, False])
def test_bumpless_take_over_of_a_moving_arm(give_velocity):
    from lumptrack.studies.timing import activation_run

    run = activation_run(duration=0.5, warmup=1.0, give_velocity=give_velocity)
    assert run.first_command_error <= 1e-9
    assert run.peak_torque <= run.steady_peak_torque * (1 + 1e-6)
    assert run.settling_time(1e-4) < 0.2
    # the take-over converges onto the steady run
    assert np.abs(run.tau[-50:] - run.tau_steady[-50:]).max() < 1e-3


@pytest.mark.parametrize("name", ROBOTS)
def test_activate_returns_the_applied_torque_and_deactivate_stops(name):
    r = robot(name)
    ys, refs, taus = _moving_samples(r, 30)
    c = _controller(r)
    applied = np.linspace(-3.0, 3.0, r.nv)
    tau = c.activate(0.0, ys[0], refs[0], applied_torque=applied)
    np.testing.assert_allclose(tau, applied, rtol=0, atol=1e-9)
    tau = c.update(TS, ys[1], refs[1], applied_torque=applied)  # the second take-over sample
    np.testing.assert_allclose(tau, applied, rtol=0, atol=1e-9)
    for k in range(2, 10):
        c.update(k * TS, ys[k], refs[k], applied_torque=taus[k])
    c.deactivate()
    assert not c.active
    with pytest.raises(ControllerStateError, match="activate"):
        c.update(10 * TS, ys[10], refs[10])
    tau = c.activate(20 * TS, ys[20], refs[20], applied_torque=applied, velocity=np.zeros(r.nv))
    np.testing.assert_allclose(tau, applied, rtol=0, atol=1e-9)
    assert np.all(np.isfinite(c.update(21 * TS, ys[21], refs[21], applied_torque=tau)))


def test_activate_refuses_bad_input_by_name():
    r = robot("rr")
    c = _controller(r)
    ref = ReferenceSample(r.home(), np.zeros(2), np.zeros(2))
    with pytest.raises(SettingsError, match=r"applied torque τ of joint '.+' is nan"):
        c.activate(0.0, r.home(), ref, applied_torque=np.array([1.0, np.nan]))
    with pytest.raises(SettingsError, match=r"applied torque τ must have shape \(2,\)"):
        c.activate(0.0, r.home(), ref, applied_torque=np.zeros(3))
    with pytest.raises(MeasurementError, match="first measurement"):
        c.activate(0.0, np.array([np.nan, 0.0]), ref, applied_torque=np.zeros(2))
    assert c.update(0.0, r.home(), ref) is not None  # nothing half-started


@pytest.mark.parametrize("name", ROBOTS)
def test_state_vector_round_trip_is_a_hot_restart(name):
    r = robot(name)
    ys, refs, taus = _moving_samples(r, 40)
    a, b = _controller(r), _controller(r)
    _run(a, ys[:20], refs[:20], taus[:20])
    state = a.state
    assert state.shape == (a.state_size,) == (2 * r.nq + 3 * r.nv + 1,)
    b.set_state(state)
    t = np.arange(40) * TS
    for k in range(20, 40):
        np.testing.assert_array_equal(
            a.update(t[k], ys[k], refs[k], applied_torque=taus[k]),
            b.update(t[k], ys[k], refs[k], applied_torque=taus[k]),
        )
    bad = state.copy()
    bad[r.nq] = np.nan
    with pytest.raises(SettingsError, match=r"state ẑ2 of joint"):
        b.set_state(bad)
    with pytest.raises(SettingsError, match="controller state must have shape"):
        b.set_state(state[:-1])
    with pytest.raises(ControllerStateError):
        _controller(r).state  # noqa: B018


def test_a_refused_take_over_leaves_the_controller_as_it_was():
    r = robot("rr")
    ys, refs, taus = _moving_samples(r, 12)
    c = _controller(r)
    _run(c, ys[:10], refs[:10], taus[:10])
    before = c.state.copy()
    bad = ReferenceSample(refs[10].q, refs[10].v, np.array([np.nan, 0.0]))
    with pytest.raises(BadReferenceError):
        c.activate(10 * TS, ys[10], bad, applied_torque=np.ones(2), velocity=np.ones(2))
    np.testing.assert_array_equal(c.state, before)
    # the second sample of a take-over without velocity, refused, keeps the first's state
    c.activate(10 * TS, ys[10], refs[10], applied_torque=np.ones(2))
    before = c.state.copy()
    with pytest.raises(BadReferenceError):
        c.update(11 * TS, ys[11], bad, applied_torque=np.ones(2))
    np.testing.assert_array_equal(c.state, before)
    tau = c.update(11 * TS, ys[11], refs[11], applied_torque=np.ones(2))
    np.testing.assert_allclose(tau, np.ones(2), rtol=0, atol=1e-9)
