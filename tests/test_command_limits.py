"""Command limits inside the law: torque and torque rate, and the anti-windup.

References: the limits' definition applied by hand to an unlimited twin's command (rate
first, then size), the glitches a control engineer measured (a 0.1 rad sample on the RR
paper arm commands 1432 N·m without limits), the general loop against the compiled one,
and a saturating run with the anti-windup on and off.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import lumptrack as lt
from lumptrack.control.controllers import CommandLimits
from lumptrack.errors import SettingsError
from lumptrack.sim.sensors import Glitch, GlitchSensor
from lumptrack.studies.paper import paper_scenario, workspace_error
from lumptrack.studies.scenarios import arm_tracking_scenario

from conftest import robot


class GeneralGlitchSensor(GlitchSensor):
    """The same samples through ``measure``: the general loop runs."""

    def measure(self, t, q):
        return super().measure(t, q)


def test_rate_then_size_on_every_update():
    r = robot("rr")
    s = arm_tracking_scenario(r)
    settings = s.robust().settings
    limits = CommandLimits(torque=[1.5, 0.3], rate=[40.0, 10.0])
    free = lt.RobustTrackingController(r, settings=settings)
    limited = lt.RobustTrackingController(r, settings=settings.replace(command_limits=limits))
    t = np.arange(300) * s.Ts
    Q, V, A = s.reference.evaluate(t)
    rng = np.random.default_rng(3)
    last, limited_samples = None, 0
    for k in range(t.size):
        y = Q[k] + rng.normal(0.0, 1e-3, r.nq)
        applied = rng.normal(0.0, 0.5, r.nv)
        ref = lt.ReferenceSample(Q[k], V[k], A[k])
        raw = free.update(t[k], y, ref, applied_torque=applied)
        out = limited.update(t[k], y, ref, applied_torque=applied)
        expected = raw.copy()
        if last is not None:  # the first command after a start is clipped by size only
            step = limits.rate * (t[k] - t[k - 1])  # the measured period
            expected = np.minimum(np.maximum(expected, last - step), last + step)
        expected = np.minimum(np.maximum(expected, -limits.torque), limits.torque)
        np.testing.assert_array_equal(out, expected)
        limited_samples += int(np.any(out != raw))
        last = out
    assert limited_samples > 100  # the limits were at work, not idle


def test_command_limits_are_checked():
    with pytest.raises(SettingsError, match="torque must be > 0"):
        CommandLimits(torque=0.0)
    with pytest.raises(SettingsError, match="rate must be > 0"):
        CommandLimits(rate=[1.0, np.nan])
    r = robot("rr")
    assert np.all(np.isinf(CommandLimits.from_robot(r).torque))  # the RR URDF states none
    ur5 = robot("ur5")
    np.testing.assert_array_equal(CommandLimits.from_robot(ur5).torque, ur5.model.effortLimit)


@pytest.mark.filterwarnings("ignore::lumptrack.errors.SaturationWarning")
def test_the_rr_paper_glitch_stays_within_the_limits_and_recovers():
    """0.1 rad on joint 1 at t = 3 s: 1432 N·m without limits; within them with."""
    s = paper_scenario()
    r = s.plant.robot
    glitch = [Glitch(0, 3.0, 3.0005, 0.1)]
    base = s.robust()
    limits = CommandLimits(torque=[20.0, 10.0], rate=[2000.0, 1000.0])
    ctrl = lt.RobustTrackingController(r, settings=base.settings.replace(command_limits=limits))
    free = lt.simulate(s.plant, base, s.reference, duration=4.0, sensor=GlitchSensor(r, glitch))
    res = lt.simulate(s.plant, ctrl, s.reference, duration=4.0, sensor=GlitchSensor(r, glitch))
    t, cmd = res.t, res.tau_command
    assert np.abs(free.tau_command[t >= 3.0, 0]).max() > 1000.0  # the harm without limits
    assert np.all(np.abs(cmd) <= limits.torque)
    rate = np.abs(np.diff(cmd[1:], axis=0)) / s.Ts
    assert np.all(rate <= limits.rate * (1 + 1e-9))
    error = workspace_error(res)
    steady = np.abs(error[(t > 2.0) & (t < 3.0)]).max()
    assert np.abs(error[(t >= 3.5) & (t < 4.0)]).max() <= 2.0 * steady
    # the limits are the law's: the general loop gives the same bits
    general = lt.simulate(s.plant, ctrl, s.reference, duration=4.0,
                          sensor=GeneralGlitchSensor(r, glitch))  # fmt: skip
    assert np.array_equal(general.tau_command, cmd) and np.array_equal(general.q, res.q)


@pytest.mark.filterwarnings("ignore::lumptrack.errors.SaturationWarning")
def test_the_ur5_glitch_keeps_the_shoulder_torque_near_its_steady_peak():
    """5 mrad on the shoulder passes the guard; a rate limit keeps the torque near steady."""
    r = robot("ur5")
    s = arm_tracking_scenario(r, tuned=False)  # 400/10: the guard lets 5 mrad through
    base = s.robust()
    glitch = GlitchSensor(r, [Glitch(1, 1.0, 1.0005, 0.005)])
    limits = CommandLimits.from_robot(r, rate=2000.0)
    ctrl = lt.RobustTrackingController(r, settings=base.settings.replace(command_limits=limits))
    free = lt.simulate(s.plant, base, s.reference, duration=1.5, sensor=glitch)
    res = lt.simulate(s.plant, ctrl, s.reference, duration=1.5, sensor=glitch)
    t = res.t
    assert ctrl.bad_samples.sum() == 0  # the guard lets it through
    steady = np.abs(res.tau_command[(t > 0.5) & (t < 1.0), 1]).max()
    assert np.abs(free.tau_command[t >= 1.0, 1]).max() > 2.0 * steady
    assert np.abs(res.tau_command[t >= 1.0, 1]).max() <= 1.2 * steady


def _saturating_run(anti_windup):
    """RR: half the torque the task needs for 1.5 s, then the limit lifted."""
    r = robot("rr")
    s = arm_tracking_scenario(r, tuned=False)
    base = s.robust().settings
    n, lift = 3000, 1500
    t = np.arange(n) * s.Ts
    Q, V, A = s.reference.evaluate(t)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        free = lt.simulate(s.plant, s.robust(), s.reference, duration=n * s.Ts)
    need = np.abs(free.tau_command[200:]).max(axis=0)
    limits = CommandLimits(torque=0.5 * need, anti_windup=anti_windup)
    ctrl = lt.RobustTrackingController(r, settings=base.replace(command_limits=limits))
    lifted = lt.RobustTrackingController(r, settings=base)
    q, v, applied = Q[0].copy(), np.zeros(r.nv), None
    errors, etas = [], []
    for k in range(n):
        if k == lift:
            lifted.set_state(ctrl.state)
            ctrl = lifted
        tau = ctrl.update(t[k], q, lt.ReferenceSample(Q[k], V[k], A[k]), applied_torque=applied)
        applied = tau
        etas.append(ctrl.eta_estimate.copy())
        errors.append(q - Q[k])
        q, v, _ = s.plant.step(t[k], q, v, tau, s.Ts)
    free_error = np.abs(free.q[-500:] - free.q_ref[-500:]).max()
    free_eta = np.abs(free.eta_hat[200:]).max()
    return np.array(errors), np.array(etas), free_error, free_eta, lift


def test_the_anti_windup_keeps_eta_bounded_and_the_error_recovers():
    errors, etas, free_error, free_eta, lift = _saturating_run(True)
    assert np.abs(etas[200:lift]).max() <= 1.5 * free_eta  # measured 77 against 86
    assert np.abs(errors[-500:]).max() <= 2.0 * free_error  # 3.9 mrad against 3.1
    errors, etas, _, _, _ = _saturating_run(False)
    assert np.abs(etas[200:lift]).max() > 50.0 * free_eta  # measured 21 000: wound up
    assert np.abs(errors[-500:]).max() > 3.0 * free_error  # 11 mrad: not recovered yet
