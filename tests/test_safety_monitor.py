"""The safety monitor inside the one law: each trip, its safe command, the re-arm.

References: a twin controller without a monitor fed the same stream (the monitor changes
no bit before its trip, and the twin's own estimates say at which sample each bound is
first broken), the safe command's closed form (the applied torque times
``exp(−dt / decay)`` per update), and the general loop against the compiled one, the
batch and the MuJoCo loop on a run that trips.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import lumptrack as lt
from lumptrack import _kernels as kernels
from lumptrack.control.controllers import ReferenceSample, SafetyMonitor, TripReason
from lumptrack.errors import MeasurementError, SafetyTripError, SettingsError
from lumptrack.sim import _native
from lumptrack.sim.batch import BatchCase, simulate_batch
from lumptrack.sim.metrics import tracking_metrics
from lumptrack.sim.plant import ModelChange, Payload, perturbed_model
from lumptrack.sim.sensors import Glitch, GlitchSensor
from lumptrack.sim.simulate import simulate
from lumptrack.studies.scenarios import arm_tracking_scenario

from conftest import robot

N = 120  # samples of a stream
K0 = 40  # where a stream's fault begins
DECAY = 0.02  # [s]


def _controllers(name, monitor, guard=None):
    """(monitored controller, twin without a monitor, scenario)."""
    s = arm_tracking_scenario(robot(name))
    settings = s.robust().settings
    if guard is not None:
        settings = settings.replace(sample_guard=guard)
    return (
        lt.RobustTrackingController(s.robot, settings=settings.replace(monitor=monitor)),
        lt.RobustTrackingController(s.robot, settings=settings),
        s,
    )


def _fault_stream(s, reason):
    """Samples ``(t, y, reference)`` whose fault from ``K0`` on breaks ``reason``'s bound."""
    r = s.robot
    t = np.arange(N) * s.Ts
    Q, V, A = s.reference.evaluate(t)
    Y = Q.copy()
    iq = r.joints[0].idx_q
    later = np.arange(N) >= K0
    if reason is TripReason.REFERENCE_OUT_OF_LIMITS:
        Q = Q.copy()
        Q[K0, iq] = r.joints[0].upper + 0.5  # one reference sample beyond the limit
    elif reason in (TripReason.NO_GOOD_SAMPLE, TripReason.BAD_SAMPLE_RUN):
        Y[later, iq] += 0.5  # a jump the guard refuses, held
    elif reason is TripReason.POSITION_OUT_OF_BOUNDS:
        Y[K0:, iq] = r.joints[0].upper + 0.2
    elif reason is TripReason.FOLLOWING_ERROR:
        Y[later, iq] += 0.02
    else:  # a ramp away at 8 rad/s: ẑ2 and η̂ follow it
        Y[later, iq] += 8.0 * (t[later] - t[K0])
    return t, Y, [ReferenceSample(*x) for x in zip(Q, V, A, strict=True)]


def _monitor(reason):
    """A monitor with only ``reason``'s bound (and a guard for the sample reasons)."""
    bounds = {
        TripReason.REFERENCE_OUT_OF_LIMITS: {},
        TripReason.NO_GOOD_SAMPLE: {"no_good_sample": 5.5e-3},
        TripReason.BAD_SAMPLE_RUN: {},
        TripReason.POSITION_OUT_OF_BOUNDS: {},
        TripReason.FOLLOWING_ERROR: {"following_error": 0.01},
        TripReason.VELOCITY_OUT_OF_BOUNDS: {"velocity_estimate": 2.0},
        TripReason.ESTIMATE_OUT_OF_BOUNDS: {"eta_estimate": 3000.0},
    }[reason]
    r = robot("rr")
    limits = (np.array([j.lower for j in r.joints]), np.array([j.upper for j in r.joints]))
    return SafetyMonitor(
        reference_bounds=limits if reason is TripReason.REFERENCE_OUT_OF_LIMITS else None,
        position_bounds=limits if reason is TripReason.POSITION_OUT_OF_BOUNDS else None,
        decay=DECAY, **bounds,
    )  # fmt: skip


def _guard(reason):
    if reason is TripReason.NO_GOOD_SAMPLE:
        return lt.SampleGuard(jump_speed=5.0, max_consecutive=50)
    if reason is TripReason.BAD_SAMPLE_RUN:
        return lt.SampleGuard(jump_speed=5.0, max_consecutive=4)
    return None


def _expected_trip(reason, twin_rows):
    """The first sample at which the twin's state breaks the bound, and the value there."""
    z2, eta, since, run = twin_rows
    if reason is TripReason.REFERENCE_OUT_OF_LIMITS:
        return K0, robot("rr").joints[0].upper + 0.5
    if reason is TripReason.NO_GOOD_SAMPLE:
        k = K0 + int(np.argmax(since[K0:, 0] > 5.5e-3))
        return k, since[k, 0]
    if reason is TripReason.BAD_SAMPLE_RUN:
        return K0 + 3, 4.0
    if reason is TripReason.POSITION_OUT_OF_BOUNDS:
        return K0, robot("rr").joints[0].upper + 0.2
    if reason is TripReason.FOLLOWING_ERROR:
        return K0, 0.02  # y ⊖ q_r, up to rounding: checked with a tolerance
    x = z2 if reason is TripReason.VELOCITY_OUT_OF_BOUNDS else eta
    bound = 2.0 if reason is TripReason.VELOCITY_OUT_OF_BOUNDS else 3000.0
    k = int(np.argmax(np.abs(x[:, 0]) > bound))
    assert k > K0
    return k, x[k, 0]


@pytest.mark.parametrize(
    "reason", [r for r in TripReason if r is not TripReason.NONE], ids=lambda r: r.name
)
def test_each_trip_in_update_its_safe_command_and_the_rearm(reason):
    monitored, twin, s = _controllers("rr", _monitor(reason), _guard(reason))
    t, Y, refs = _fault_stream(s, reason)
    rows = []
    tau_m = tau_t = None
    trip_at = None
    for k in range(N):
        if trip_at is None:
            try:
                tau_t = twin.update(t[k], Y[k], refs[k], applied_torque=tau_t)
            except MeasurementError:  # without a monitor the run of bad samples raises
                assert reason is TripReason.BAD_SAMPLE_RUN
            rows.append((twin.velocity_estimate.copy(), twin.eta_estimate.copy(),
                         twin._guard[kernels.SINCE_GOOD].copy(),
                         twin._guard[kernels.CONSECUTIVE_BAD].copy()))  # fmt: skip
        previous = tau_m
        tau_m = monitored.update(t[k], Y[k], refs[k], applied_torque=tau_m)
        if trip_at is None and monitored.trip is None:
            assert np.array_equal(tau_m, tau_t)  # the monitor changes no bit before
        elif trip_at is None:
            trip_at, first_safe, held = k, tau_m, previous
        elif k < trip_at + 10:  # the safe command: the applied torque decaying
            dt = t[k] - t[k - 1]  # the measured period
            np.testing.assert_array_equal(tau_m, previous * math.exp(-dt / DECAY))
    assert trip_at is not None, "the stream did not trip the monitor"
    twin_rows = tuple(np.array(x) for x in zip(*rows, strict=True))
    k, value = _expected_trip(reason, twin_rows)
    trip = monitored.trip
    assert trip_at == k and trip.time == t[k]
    assert trip.reason is reason and trip.joint == s.robot.joint_names[0]
    assert trip.value == pytest.approx(value, rel=1e-9, abs=1e-12)
    np.testing.assert_array_equal(first_safe, held * math.exp(-(t[k] - t[k - 1]) / DECAY))
    assert np.all(np.abs(tau_m) < np.abs(held) * math.exp(-(N - 1 - k) * s.Ts / DECAY) * 1.0001)
    # activate re-arms: with clean samples it tracks again, as the twin taken over alike
    t2 = t[-1] + s.Ts * (1 + np.arange(60))
    Q2, V2, A2 = s.reference.evaluate(t2)
    fresh = lt.RobustTrackingController(s.robot, settings=twin.settings)
    out = [monitored.activate(t2[0], Q2[0], ReferenceSample(Q2[0], V2[0], A2[0]),
                              applied_torque=tau_m, velocity=V2[0])]  # fmt: skip
    ref = [fresh.activate(t2[0], Q2[0], ReferenceSample(Q2[0], V2[0], A2[0]),
                          applied_torque=tau_m, velocity=V2[0])]  # fmt: skip
    assert monitored.trip is None
    for j in range(1, t2.size):
        sample = ReferenceSample(Q2[j], V2[j], A2[j])
        out.append(monitored.update(t2[j], Q2[j], sample, applied_torque=out[-1]))
        ref.append(fresh.update(t2[j], Q2[j], sample, applied_torque=ref[-1]))
    assert monitored.trip is None
    np.testing.assert_array_equal(np.array(out), np.array(ref))


def test_without_a_monitor_the_bad_sample_run_still_raises():
    _, twin, s = _controllers("rr", None, _guard(TripReason.BAD_SAMPLE_RUN))
    t, Y, refs = _fault_stream(s, TripReason.BAD_SAMPLE_RUN)
    tau = None
    with pytest.raises(MeasurementError, match="4 consecutive bad samples"):
        for k in range(N):
            tau = twin.update(t[k], Y[k], refs[k], applied_torque=tau)
    assert k == K0 + 3


def test_on_trip_raise_gives_a_typed_error_carrying_the_safe_command():
    reason = TripReason.FOLLOWING_ERROR
    monitor = SafetyMonitor(following_error=0.01, decay=DECAY, on_trip="raise")
    monitored, _, s = _controllers("rr", monitor)
    t, Y, refs = _fault_stream(s, reason)
    tau = None
    for k in range(K0):
        tau = monitored.update(t[k], Y[k], refs[k], applied_torque=tau)
    with pytest.raises(SafetyTripError, match="FOLLOWING_ERROR on joint 'joint1'") as caught:
        monitored.update(t[K0], Y[K0], refs[K0], applied_torque=tau)
    error = caught.value
    assert error.reason is reason and error.joint == "joint1" and error.time == t[K0]
    assert error.bound == 0.01 and error.value == pytest.approx(0.02)
    np.testing.assert_array_equal(error.command, tau * math.exp(-(t[K0] - t[K0 - 1]) / DECAY))
    with pytest.raises(SafetyTripError):  # it keeps reporting the trip
        monitored.update(t[K0 + 1], Y[K0 + 1], refs[K0 + 1], applied_torque=error.command)


def test_zero_decay_is_zero_torque_at_once_and_limits_still_apply():
    monitor = SafetyMonitor(following_error=0.01, decay=0.0)
    monitored, _, s = _controllers("rr", monitor)
    t, Y, refs = _fault_stream(s, TripReason.FOLLOWING_ERROR)
    tau = None
    for k in range(K0 + 3):
        tau = monitored.update(t[k], Y[k], refs[k], applied_torque=tau)
    assert np.all(tau == 0.0) and monitored.trip.reason is TripReason.FOLLOWING_ERROR


def test_a_continuous_joint_following_error_is_the_shortest_angle():
    """Kinova: a continuous joint's error wraps (y ⊖ q_r on SO(2))."""
    r = robot("kinova")
    s = arm_tracking_scenario(r)
    monitor = SafetyMonitor(following_error=0.05)
    settings = s.robust().settings.replace(monitor=monitor, sample_guard=lt.SampleGuard())
    c = lt.RobustTrackingController(r, settings=settings)  # no jump check: y is used as is
    q, zero = r.home(), np.zeros(r.nv)
    c.update(0.0, q, ReferenceSample(q, zero, zero))
    turned = q.copy()
    iq = r.joints[0].idx_q
    angle = math.atan2(q[iq + 1], q[iq]) + 2 * math.pi + 0.03  # a full turn and 30 mrad
    turned[iq : iq + 2] = math.cos(angle), math.sin(angle)
    c.update(s.Ts, turned, ReferenceSample(q, zero, zero))
    assert c.trip is None  # 30 mrad, not 6.3 rad
    moved = q.copy()
    moved[iq : iq + 2] = math.cos(angle + 0.05), math.sin(angle + 0.05)
    c.update(2 * s.Ts, moved, ReferenceSample(q, zero, zero))
    assert c.trip.reason is TripReason.FOLLOWING_ERROR and c.trip.joint == r.joint_names[0]
    assert c.trip.value == pytest.approx(0.08, rel=1e-9)


def test_monitor_settings_are_checked_and_round_trip():
    with pytest.raises(SettingsError, match="following_error must be > 0"):
        SafetyMonitor(following_error=0.0)
    with pytest.raises(SettingsError, match="lower < upper"):
        SafetyMonitor(reference_bounds=([1.0], [0.0]))
    with pytest.raises(SettingsError, match="decay must be finite"):
        SafetyMonitor(decay=np.inf)
    with pytest.raises(SettingsError, match="on_trip must be one of"):
        SafetyMonitor(on_trip="stop")
    r = robot("ur5")
    monitor = SafetyMonitor.from_robot(r, following_error=0.1, no_good_sample=0.02,
                                       reference_margin=0.01)  # fmt: skip
    np.testing.assert_array_equal(monitor.velocity_estimate, 2.0 * r.model.velocityLimit)
    np.testing.assert_array_equal(monitor.reference_bounds[1],
                                  [j.upper + 0.01 for j in r.joints])  # fmt: skip
    settings = arm_tracking_scenario(r).robust().settings.replace(monitor=monitor)
    again = lt.RobustLawSettings.from_dict(settings.to_dict())
    assert again.to_dict() == settings.to_dict()
    c = lt.RobustTrackingController(r, settings=again)
    assert np.array_equal(c.law_parameters, lt.RobustTrackingController(
        r, settings=settings).law_parameters)  # fmt: skip
    with pytest.raises(SettingsError, match="3 entries for 6 joints"):
        lt.RobustTrackingController(r, settings=settings.replace(
            monitor=SafetyMonitor(following_error=[1.0, 1.0, 1.0])))  # fmt: skip
    kinova = robot("kinova")  # continuous joints: no position bounds from the description
    bounds = SafetyMonitor.from_robot(kinova).reference_bounds
    assert np.isinf(bounds[0][0]) and np.isfinite(bounds[0][1])


def _tripping_run_parts(reason=TripReason.NO_GOOD_SAMPLE):
    """A run whose sample of joint 2 jumps by 0.4 rad from 0.101 s on, held: the guard
    refuses it, and the monitor trips at 0.105 s (five bad samples: 5 ms > 4.5 ms, or the
    guard's run of five)."""
    r = robot("rr")
    s = arm_tracking_scenario(r)
    timeout = 4.5e-3 if reason is TripReason.NO_GOOD_SAMPLE else None
    monitor = SafetyMonitor(no_good_sample=timeout, decay=DECAY)
    run = 100 if reason is TripReason.NO_GOOD_SAMPLE else 5
    guard = lt.SampleGuard(jump_speed=5.0, max_consecutive=run)
    settings = s.robust().settings.replace(monitor=monitor, sample_guard=guard)
    glitch = [Glitch(r.joint_names[1], 0.1005, 0.2, 0.4)]  # held: no good sample
    return r, s, settings, glitch


class GeneralGlitchSensor(GlitchSensor):
    """The same samples through ``measure``: the general loop runs."""

    def measure(self, t, q):
        return super().measure(t, q)


@pytest.mark.parametrize(
    "reason", [TripReason.NO_GOOD_SAMPLE, TripReason.BAD_SAMPLE_RUN], ids=lambda r: r.name
)
def test_a_tripped_run_is_the_same_on_every_path_and_the_verdict_says_so(
    monkeypatch, reason, tmp_path
):
    r, s, settings, glitch = _tripping_run_parts(reason)
    runs = {}
    for path, native in (("general", "off"), ("compiled", "off"), ("native", "auto")):
        if path == "native" and _native.library() is None:
            continue
        with monkeypatch.context() as patch:
            patch.setenv("LUMPTRACK_NATIVE", native)
            sensor = (GeneralGlitchSensor if path == "general" else GlitchSensor)(r, glitch)
            c = lt.RobustTrackingController(r, settings=settings)
            runs[path] = simulate(s.plant, c, s.reference, duration=0.2, sensor=sensor), c
    batch = simulate_batch(
        [BatchCase(s.plant, lt.RobustTrackingController(r, settings=settings), s.reference,
                   sensor=GlitchSensor(r, glitch)),
         BatchCase(s.plant, s.robust(), s.reference)], duration=0.2,
    )  # fmt: skip
    general, c = runs["general"]
    trip = general.info["trip"]
    assert trip["reason"] == reason.name and trip["joint"] == r.joint_names[1]
    assert trip["time"] == pytest.approx(0.105)
    assert trip["bound"] == (4.5e-3 if reason is TripReason.NO_GOOD_SAMPLE else 5)
    k = int(round(trip["time"] / s.Ts))
    dt = general.t[k + 1] - general.t[k]
    np.testing.assert_array_equal(general.tau_command[k + 1],
                                  general.tau[k] * math.exp(-dt / DECAY))  # fmt: skip
    for result in [x for x, _ in runs.values()] + [batch[0]]:
        assert result.info["trip"] == trip
        for name in ("q", "v", "tau", "tau_command", "v_hat", "eta_hat"):
            assert np.array_equal(getattr(result, name), getattr(general, name)), name
    for _, controller in runs.values():
        assert controller.trip == c.trip
    assert "trip" not in batch[1].info
    saved = lt.SimulationResult.load(general.save(tmp_path / "tripped.npz"))
    assert saved.info["trip"] == trip
    verdict = tracking_metrics(general, r, transient=0.05).verdict
    assert not verdict.tracked and verdict.cause == "trip"
    assert reason.name in verdict.reason
    # the next run starts re-armed (simulate resets the controller) and tracks
    again = simulate(s.plant, c, s.reference, duration=0.2)
    assert "trip" not in again.info and c.trip is None


def test_simulate_with_on_trip_raise_raises_on_every_path():
    r, s, settings, glitch = _tripping_run_parts()
    settings = settings.replace(monitor=SafetyMonitor(no_good_sample=4.5e-3, on_trip="raise"))
    messages = []
    for kind in (GeneralGlitchSensor, GlitchSensor):
        c = lt.RobustTrackingController(r, settings=settings)
        with pytest.raises(SafetyTripError, match="NO_GOOD_SAMPLE") as caught:
            simulate(s.plant, c, s.reference, duration=0.3, sensor=kind(r, glitch))
        messages.append(str(caught.value))
    assert messages[0] == messages[1]
    case = BatchCase(s.plant, lt.RobustTrackingController(r, settings=settings), s.reference,
                     sensor=GlitchSensor(r, glitch))  # fmt: skip
    with pytest.raises(SafetyTripError, match="batch case 0: the safety monitor tripped"):
        simulate_batch([case], duration=0.3)


def test_the_compiled_mujoco_loop_trips_as_the_general_loop():
    pytest.importorskip("mujoco", reason="MuJoCo is optional: pip install 'lumptrack[mujoco]'")
    from lumptrack import MujocoPlant

    class SteppedInPython(MujocoPlant):
        def _advance(self, *args, **kwargs):
            return super()._advance(*args, **kwargs)

    r = robot("rr")
    s = arm_tracking_scenario(r, Ts=1e-3)
    settings = s.robust().settings.replace(monitor=SafetyMonitor(following_error=0.015))
    loaded = perturbed_model(r, payloads=[Payload(r.end_effector, 5.0, (0.0, 0.0, 0.05))])
    results = []
    for kind in (MujocoPlant, SteppedInPython):  # a 5 kg payload at 0.1 s: the error grows
        plant = kind(robot=r, joint_limits=False, substeps=1, changes=[ModelChange(0.1, loaded)])
        c = lt.RobustTrackingController(r, settings=settings)
        results.append(simulate(plant, c, s.reference, duration=0.2))
    compiled, general = results
    assert compiled.info["loop"].startswith("compiled")
    assert compiled.info["trip"] == general.info["trip"]
    assert compiled.info["trip"]["reason"] == "FOLLOWING_ERROR"
    assert compiled.info["trip"]["time"] > 0.1
    for name in ("q", "v", "tau", "tau_command", "v_hat", "eta_hat"):
        assert np.array_equal(getattr(compiled, name), getattr(general, name)), name
