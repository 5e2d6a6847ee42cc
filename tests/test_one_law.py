"""One law on every path: the sample guard, the estimator and the law run the same kernel.

``RobustTrackingController.update``, the compiled closed loop (with the native dynamics or
``pin.aba`` from Python) and the batch all call :func:`lumptrack._kernels.law_update`. A
bad sample injected through a sensor must therefore give the same guarded run, to the
bit, on every path: the general loop (a sensor subclass that the compiled loop cannot
take), the compiled loop with the native dynamics on and off, and a batch.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import lumptrack as lt
from lumptrack import _kernels as kernels
from lumptrack.errors import MeasurementError, SettingsError
from lumptrack.sim.batch import BatchCase, simulate_batch
from lumptrack.sim.sensors import Glitch, GlitchSensor, NoisySensor
from lumptrack.sim.simulate import compiled_loop_runs, simulate
from lumptrack.studies.scenarios import arm_tracking_scenario

from conftest import robot

FIELDS = ("q", "v", "tau", "tau_command", "v_hat", "eta_hat", "qdd", "y")
TS = 1e-3


class GeneralGlitchSensor(GlitchSensor):
    """The same samples, through ``measure``: the compiled loop does not take it."""

    def measure(self, t, q):
        return super().measure(t, q)


def _controller(s, guard):
    return lt.RobustTrackingController(
        s.robot, A_e=s.A_e, estimator_gains=s.estimator_gains,
        tracking_gains=s.tracking_gains, Ts=s.Ts, sample_guard=guard,
    )  # fmt: skip


def _scenario(name):
    s = arm_tracking_scenario(robot(name))
    return s, _controller(s, lt.SampleGuard(jump_speed=5.0, max_consecutive=4))


def _glitches(r):
    """A dropout on the first joint, then a 0.5 rad jump (500 rad/s in a period) on the last."""
    first, last = r.joint_names[0], r.joint_names[-1]
    return [
        Glitch(first, 0.1005, 0.1035, np.nan),  # three samples dropped
        Glitch(last, 0.2005, 0.2015, 0.5),  # one sample the guard replaces
        Glitch(last, 0.3005, 0.3025, -0.5),  # two in a row
    ]


def _same(a, b):
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert np.array_equal(x, y, equal_nan=True), name
    for key in ("dropouts", "dropouts_per_joint", "startup_samples"):
        assert a.info[key] == b.info[key], key


def _run(sensor_type, s, ctrl, monkeypatch, native):
    with monkeypatch.context() as patch:
        patch.setenv("LUMPTRACK_NATIVE", native)
        sensor = sensor_type(s.plant.robot, _glitches(s.plant.robot))
        result = simulate(s.plant, ctrl, s.reference, duration=0.45, sensor=sensor)
        return result, ctrl.bad_samples.copy()


@pytest.mark.filterwarnings("ignore::lumptrack.errors.SaturationWarning")
@pytest.mark.parametrize("name", ["rr", "kinova"])
def test_a_bad_sample_gives_the_same_guarded_run_on_every_path(monkeypatch, name, native_library):
    s, ctrl = _scenario(name)
    r = s.plant.robot
    general_sensor = GeneralGlitchSensor(r, _glitches(r))
    assert not compiled_loop_runs(s.plant, ctrl, general_sensor)
    assert compiled_loop_runs(s.plant, ctrl, GlitchSensor(r, _glitches(r)))
    general, bad_general = _run(GeneralGlitchSensor, s, ctrl, monkeypatch, "off")
    # the guard fired: the jumps are replaced by the prediction, counted on the last joint
    assert bad_general[-1] == 3 and bad_general.sum() == 3
    assert general.info["dropouts"] == 3 and general.info["dropouts_per_joint"][0] == 3
    k = int(round(0.201 / TS))
    assert general.y[k, -1] != general.q[k, -1]  # the sample was the glitch
    compiled_off, bad_off = _run(GlitchSensor, s, ctrl, monkeypatch, "off")
    _same(general, compiled_off)
    assert np.array_equal(bad_general, bad_off)
    if native_library is not None:  # where it builds (CI requires it: tests/test_native.py)
        compiled_on, bad_on = _run(GlitchSensor, s, ctrl, monkeypatch, "auto")
        _same(general, compiled_on)
        assert np.array_equal(bad_general, bad_on)
    # a batch: the glitched case beside a clean one gets the same bits
    sensor = GlitchSensor(r, _glitches(r))
    cases = [BatchCase(s.plant, ctrl, s.reference),
             BatchCase(s.plant, ctrl, s.reference, sensor=sensor)]  # fmt: skip
    clean, glitched = simulate_batch(cases, duration=0.45)
    _same(general, glitched)
    _same(simulate(s.plant, ctrl, s.reference, duration=0.45), clean)


def test_without_a_guard_the_jump_reaches_the_law_on_every_path(monkeypatch):
    """The guard is what changes the run: with no jump check the glitch is used as measured."""
    s = arm_tracking_scenario(robot("rr"))
    ctrl = _controller(s, lt.SampleGuard())  # inf: checks finiteness only
    guarded = _controller(s, lt.SampleGuard(jump_speed=5.0, max_consecutive=4))
    r = s.plant.robot
    plain, _ = _run(GlitchSensor, s, ctrl, monkeypatch, "off")
    general, _ = _run(GeneralGlitchSensor, s, ctrl, monkeypatch, "off")
    _same(plain, general)
    with_guard = simulate(s.plant, guarded, s.reference, duration=0.45,
                          sensor=GlitchSensor(r, _glitches(r)))  # fmt: skip
    k = int(round(0.201 / TS))
    jump = np.max(np.abs(plain.tau_command[k : k + 5]))
    kept = np.max(np.abs(with_guard.tau_command[k : k + 5]))
    assert jump > 5.0 * kept


@pytest.mark.parametrize("path", ["general", "compiled", "batch"])
def test_too_many_bad_samples_raise_the_same_error_on_every_path(path):
    s, ctrl = _scenario("rr")
    r = s.plant.robot
    glitch = [Glitch(r.joint_names[1], 0.1005, 0.2, 0.5)]  # a step the guard never believes
    sensor = (GeneralGlitchSensor if path == "general" else GlitchSensor)(r, glitch)
    with pytest.raises(MeasurementError, match="4 consecutive bad samples of joint") as error:
        if path == "batch":
            simulate_batch([BatchCase(s.plant, ctrl, s.reference),
                            BatchCase(s.plant, ctrl, s.reference, sensor=sensor)],
                           duration=0.3)  # fmt: skip
        else:
            simulate(s.plant, ctrl, s.reference, duration=0.3, sensor=sensor)
    assert error.value.count == 4 and error.value.joint == r.joint_names[1]
    if path == "batch":
        assert str(error.value).startswith("batch case 1:")


def test_the_batch_refuses_a_sensor_it_cannot_take():
    s, ctrl = _scenario("rr")
    r = s.plant.robot
    noisy = NoisySensor(r, 1e-4)
    with pytest.raises(SettingsError, match="case 0: the batch mode takes exact samples"):
        simulate_batch([BatchCase(s.plant, ctrl, s.reference, sensor=noisy)], duration=0.1)
    first = GlitchSensor(r, [Glitch(0, 0.0, 0.0005, np.nan)])  # a dropout at t = 0
    with pytest.raises(SettingsError, match="none dropped at t = 0"):
        simulate_batch([BatchCase(s.plant, ctrl, s.reference, sensor=first)], duration=0.1)
    # simulate runs it in the general loop, which starts the controller later
    result = simulate(s.plant, ctrl, s.reference, duration=0.1, sensor=first)
    assert result.info["startup_samples"] == 1


def test_a_glitch_sample_is_the_joint_moved_along_itself():
    r = robot("kinova")
    q = r.home()
    k = next(i for i, j in enumerate(r.joints) if j.kind == "continuous")
    sensor = GlitchSensor(r, [Glitch(k, 0.0, 1.0, 0.25)])
    y = sensor.measure(0.5, q)
    step = np.zeros(r.nv)
    step[k] = 0.25
    np.testing.assert_allclose(y, pin.integrate(r.model, q, step), atol=1e-15)
    assert np.array_equal(sensor.measure(1.0, q), q)  # end is excluded
    with pytest.raises(SettingsError, match="finite and non-zero"):
        GlitchSensor(r, [Glitch(0, 0.0, 1.0, np.inf)])
    with pytest.raises(SettingsError, match="unknown joint"):
        GlitchSensor(r, [Glitch("nope", 0.0, 1.0, 0.1)])


def test_the_loop_and_update_share_one_law_kernel():
    """No second copy of the law: the loop's period begins with law_update."""
    assert not hasattr(kernels, "robust_update")
    assert not hasattr(kernels, "guarded_update")


def test_a_continuous_joint_pair_off_the_unit_circle_is_renormalized():
    """A (cos, sin) pair of norm 3 in every sample: finite, and the run of the unit pair."""
    r = robot("kinova")
    s = arm_tracking_scenario(r)
    k = next(i for i, j in enumerate(r.joints) if j.kind == "continuous")
    iq = r.joints[k].idx_q
    scaled, unit = _controller(s, lt.SampleGuard()), _controller(s, lt.SampleGuard())
    t = np.arange(40) * s.Ts
    Q, V, A = s.reference.evaluate(t)
    for i in range(t.size):
        ref = lt.ReferenceSample(Q[i], V[i], A[i])
        y = Q[i].copy()
        y[iq : iq + 2] *= 3.0
        out = scaled.update(t[i], y, ref)
        assert np.all(np.isfinite(out)) and np.all(np.isfinite(scaled.state))
        np.testing.assert_allclose(out, unit.update(t[i], Q[i], ref), rtol=1e-9, atol=1e-9)
