"""The command limits in the exported C: the glitch, saturating and rate-limited streams.

Each stream is recorded from a Python closed-loop run with command limits (its samples,
times, references and the torques applied over each period) and replayed through the
compiled export of the same controller: the C must command the Python run's torques to
1e-12 (:func:`support.c_build.close`), and the limits must have been at work in the run
(not idle), so the comparison covers the clipping and the anti-windup.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import lumptrack as lt
from lumptrack.control.controllers import CommandLimits
from lumptrack.sim.sensors import Glitch, GlitchSensor
from lumptrack.studies.paper import paper_scenario
from lumptrack.studies.scenarios import arm_tracking_scenario
from support.c_build import Compiled, close, recorded_calls

from conftest import robot


def _limited(robot_, base, limits):
    return lt.RobustTrackingController(
        robot_, settings=base.settings.replace(command_limits=limits)
    )


def _replay(controller_factory, result, folder):
    """The recorded run through the compiled export of a fresh twin of its controller."""
    compiled = Compiled("c", controller_factory(), folder)
    status, tau, _ = compiled.run(recorded_calls(result))
    return status, tau


def _simulate(*args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # saturation on purpose
        return lt.simulate(*args, **kw)


def _rate_limited_samples(command, rate, Ts):
    step = np.abs(np.diff(command, axis=0))
    return int(np.sum(np.isclose(step, rate * Ts, rtol=1e-9, atol=0.0)))


def test_the_rr_paper_glitch_stream_gives_pythons_torques_in_c(tmp_path):
    """The paper's controller, limited: 0.1 rad on joint 1 at t = 3 s, replayed in C."""
    s = paper_scenario()
    r = s.plant.robot
    limits = CommandLimits(torque=[20.0, 10.0], rate=[2000.0, 1000.0])
    sensor = GlitchSensor(r, [Glitch(0, 3.0, 3.0005, 0.1)])
    res = _simulate(s.plant, _limited(r, s.robust(), limits), s.reference, duration=3.5,
                    sensor=sensor)  # fmt: skip
    glitch = np.flatnonzero(res.t >= 3.0)[0]
    assert res.y[glitch, 0] - res.q[glitch, 0] == pytest.approx(0.1)  # the stream has it
    after = res.tau_command[glitch:]
    assert np.all(np.abs(res.tau_command) <= limits.torque)
    assert _rate_limited_samples(after, limits.rate, s.Ts) > 5  # and by rate
    status, tau = _replay(lambda: _limited(r, s.robust(), limits), res, tmp_path)
    assert np.all(status == 0)
    assert close(tau, res.tau_command), np.abs(tau - res.tau_command).max()


def test_the_ur5_glitch_stream_gives_pythons_torques_in_c(tmp_path):
    """5 mrad on the shoulder at t = 1 s, the effort limits and 2000 N·m/s, replayed in C."""
    r = robot("ur5")
    s = arm_tracking_scenario(r, tuned=False)
    limits = CommandLimits.from_robot(r, rate=2000.0)
    sensor = GlitchSensor(r, [Glitch(1, 1.0, 1.0005, 0.005)])
    res = _simulate(s.plant, _limited(r, s.robust(), limits), s.reference, duration=1.5,
                    sensor=sensor)  # fmt: skip
    glitch = np.flatnonzero(res.t >= 1.0)[0]
    assert _rate_limited_samples(res.tau_command[glitch:, 1:2], 2000.0, s.Ts) > 0
    status, tau = _replay(lambda: _limited(r, s.robust(), limits), res, tmp_path)
    assert np.all(status == 0)
    assert close(tau, res.tau_command), np.abs(tau - res.tau_command).max()


def test_a_saturating_stream_gives_pythons_torques_and_states_in_c(tmp_path):
    """RR: a torque limit at half what the task needs; the anti-windup's η̂ in C too."""
    r = robot("rr")
    s = arm_tracking_scenario(r, tuned=False)
    free = _simulate(s.plant, s.robust(), s.reference, duration=1.0)
    need = np.abs(free.tau_command[200:]).max(axis=0)
    limits = CommandLimits(torque=0.5 * need)
    res = _simulate(s.plant, _limited(r, s.robust(), limits), s.reference, duration=1.0)
    saturated = np.isclose(np.abs(res.tau_command), limits.torque, rtol=0.0, atol=0.0)
    assert saturated.sum() > 100  # at the limit for a good part of the run
    compiled = Compiled("rr", _limited(r, s.robust(), limits), tmp_path)
    status, tau, state = compiled.run(recorded_calls(res))
    assert np.all(status == 0)
    assert close(tau, res.tau_command), np.abs(tau - res.tau_command).max()
    eta = state[:, r.nq + r.nv : r.nq + 2 * r.nv]  # the state vector's η̂
    assert close(eta, res.eta_hat), np.abs(eta - res.eta_hat).max()


def test_a_rate_limited_stream_gives_pythons_torques_in_c(tmp_path):
    """UR5 at 100 N·m/s with jittering periods: the rate steps use the measured period."""
    r = robot("ur5")
    s = arm_tracking_scenario(r, tuned=False)
    limits = CommandLimits(rate=100.0)
    res = _simulate(s.plant, _limited(r, s.robust(), limits), s.reference, duration=1.0)
    assert _rate_limited_samples(res.tau_command, 100.0, s.Ts) > 100
    calls = recorded_calls(res)
    rng = np.random.default_rng(5)
    calls = [(t + s.Ts * rng.uniform(-0.2, 0.2) if k else t, *rest)
             for k, (t, *rest) in enumerate(calls)]  # fmt: skip
    python = _limited(r, s.robust(), limits)
    expected = np.array([
        python.update(t, y, lt.ReferenceSample(q_r, v_r, a_r), applied_torque=applied)
        for t, _, y, q_r, v_r, a_r, applied in calls
    ])  # fmt: skip
    steps = np.abs(np.diff(expected, axis=0)) / np.diff([c[0] for c in calls])[:, None]
    assert np.all(steps <= 100.0 * (1 + 1e-9)) and np.isclose(steps, 100.0).sum() > 100
    compiled = Compiled("ur5", _limited(r, s.robust(), limits), tmp_path)
    status, tau, _ = compiled.run(calls)
    assert np.all(status == 0)
    assert close(tau, expected), np.abs(tau - expected).max()
