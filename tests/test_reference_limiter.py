"""The limiter of a streamed reference: closed forms, bounds, and the C export's copy."""

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.control.c_export import c_source, export_c
from lumptrack.control.controllers import (
    RobustTrackingController,
    TrackingGains,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import SettingsError
from lumptrack.references.limiter import ReferenceLimiter
from support.c_build import build_program

from conftest import robot

TS = 1e-3


def _trapezoid(t, distance, v_max, a_max):
    """Time-optimal rest-to-rest motion over ``distance`` ≥ 0: position at ``t``, duration."""
    ramp = v_max / a_max
    if distance < v_max * ramp:  # a triangle: v_max is never reached
        ramp = np.sqrt(distance / a_max)
        v_max = a_max * ramp
    cruise = (distance - v_max * ramp) / v_max
    T = 2 * ramp + cruise
    q = np.where(
        t < ramp, 0.5 * a_max * t**2,
        np.where(t < ramp + cruise, 0.5 * a_max * ramp**2 + v_max * (t - ramp),
                 distance - 0.5 * a_max * np.clip(T - t, 0.0, None) ** 2),
    )  # fmt: skip
    return np.where(t >= T, distance, q), T


def _run(limiter, targets):
    out = [limiter(target) for target in targets]
    return (np.array([s[i] for s in out]) for i in range(3))


@pytest.mark.parametrize(
    "step, v_max, a_max",
    [(np.array([1.0, -0.3]), 2.0, 10.0), (np.array([0.0123, -3.3]), 1.5, 40.0),
     (np.array([2.0, 1e-7]), np.array([0.5, 3.0]), np.array([100.0, 5.0]))],
)  # fmt: skip
def test_a_step_becomes_the_velocity_and_acceleration_limited_ramp(step, v_max, a_max):
    r = robot("rr")
    limiter = ReferenceLimiter(r, TS, velocity=v_max, acceleration=a_max)
    limiter.reset(np.zeros(2))
    n = 5000
    q, v, a = _run(limiter, [step] * n)
    t = TS * np.arange(1, n + 1)
    v_max, a_max = np.broadcast_to(v_max, (2,)), np.broadcast_to(a_max, (2,))
    for j in range(2):
        sign = np.sign(step[j])
        closed, T = _trapezoid(t, abs(step[j]), v_max[j], a_max[j])
        assert np.all(np.abs(sign * q[:, j] - closed) <= v_max[j] * TS)  # one period behind
        assert np.all(np.abs(v[:, j]) <= v_max[j] * (1 + 1e-15))
        assert np.all(np.abs(a[:, j]) <= a_max[j] * (1 + 1e-12))
        ulp = 2.3e-16 * abs(step[j])
        assert np.all(sign * q[:, j] <= abs(step[j]) + ulp)  # never past the target
        there = np.abs(q[:, j] - step[j]) <= ulp
        arrived = int(np.argmax(there))
        assert there[arrived] and abs(t[arrived] - T) <= 2 * TS
        assert np.all(there[arrived:]) and np.all(np.abs(v[arrived + 1 :, j]) <= ulp / TS)
    np.testing.assert_allclose(np.diff(q, axis=0), v[1:] * TS, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(np.diff(v, axis=0), a[1:] * TS, rtol=1e-9, atol=1e-15)


def test_a_reachable_stream_passes_unchanged_and_the_defaults_come_from_the_description():
    r = robot("ur5")
    limiter = ReferenceLimiter(r, TS)
    assert np.array_equal(limiter.velocity, r.model.velocityLimit)
    assert np.all(np.isinf(limiter.acceleration))  # no URDF states one
    limiter.reset(r.home())
    targets = [r.home() + 1e-4 * k for k in range(1, 50)]  # 0.1 rad/s, far below the limits
    q, _, _ = _run(limiter, targets)
    np.testing.assert_allclose(q, targets, rtol=0, atol=1e-15)
    no_limits = ReferenceLimiter(robot("rr"), TS)
    assert np.all(np.isinf(no_limits.velocity))


def test_a_continuous_joint_takes_the_short_way_round():
    r = robot("kinova")
    limiter = ReferenceLimiter(r, TS, velocity=1.0, acceleration=10.0)
    q0 = r.home()
    limiter.reset(q0)
    j = next(k for k, (_, continuous) in enumerate(pin_layout(r)) if continuous)
    dq = np.zeros(r.nv)
    dq[j] = 3.0  # 3 rad away one way is 3.28 rad the other
    target = pin.integrate(r.model, q0, dq)
    q, v, _ = _run(limiter, [target] * 4000)
    assert np.all(v[:, j] >= -1e-9)  # the short way (rounding on the circle at the end)
    np.testing.assert_allclose(pin.difference(r.model, q[-1], target), 0.0, atol=1e-12)


def pin_layout(r):
    from lumptrack import _kernels as kernels

    return kernels.joint_layout(r.model)


def test_bad_settings_and_targets_are_refused():
    r = robot("rr")
    with pytest.raises(SettingsError, match="velocity bound"):
        ReferenceLimiter(r, TS, velocity=-1.0)
    with pytest.raises(SettingsError, match="acceleration bound"):
        ReferenceLimiter(r, TS, acceleration=[1.0, 2.0, 3.0])
    limiter = ReferenceLimiter(r, TS, velocity=1.0, acceleration=1.0)
    with pytest.raises(SettingsError, match="reset"):
        limiter(np.zeros(2))
    limiter.reset(np.zeros(2))
    with pytest.raises(SettingsError, match="finite"):
        limiter(np.array([np.nan, 0.0]))


DRIVER = r"""
#include <stdio.h>
#include "ctl.h"
int main(int argc, char **argv) {
    FILE *in = fopen(argv[1], "rb"), *out = fopen(argv[2], "wb");
    double n, q0[CTL_NQ], target[CTL_NQ], q[CTL_NQ], v[CTL_NV], a[CTL_NV];
    if (!in || !out || fread(&n, sizeof n, 1, in) != 1) return 1;
    if (fread(q0, sizeof q0, 1, in) != 1) return 1;
    ctl_limiter l;
    ctl_limiter_reset(&l, q0, NULL);
    for (long k = 0; k < (long)n; ++k) {
        if (fread(target, sizeof target, 1, in) != 1) return 2;
        double status = ctl_limit_reference(&l, target, q, v, a);
        fwrite(&status, sizeof status, 1, out);
        fwrite(q, sizeof q, 1, out); fwrite(v, sizeof v, 1, out); fwrite(a, sizeof a, 1, out);
    }
    fclose(out);
    return 0;
}
"""


@pytest.mark.parametrize("name", ["ur5", "kinova"])
def test_the_exported_limiter_gives_pythons_bits(name, tmp_path):
    import subprocess

    r = robot(name)
    c = RobustTrackingController(
        r, A_e=nominal_diagonal_A_e(r), estimator_gains=EstimatorGains(400.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=TS,
    )  # fmt: skip
    a_max = np.linspace(5.0, 30.0, r.nv)
    limiter = ReferenceLimiter(r, TS, acceleration=a_max)
    header, _ = export_c(c, tmp_path, prefix="ctl", limiter=limiter)
    assert "ctl_limit_reference" in header.read_text()
    rng = np.random.default_rng(4)
    q0 = r.home()
    targets = []
    for k in range(3000):  # jumps every 300 periods, noise between
        if k % 300 == 0:
            base = pin.integrate(r.model, q0, rng.uniform(-2.0, 2.0, r.nv))
        targets.append(pin.integrate(r.model, base, rng.normal(0, 1e-3, r.nv)))
    targets[1500] = np.full(r.nq, np.nan)  # refused: nothing changes
    exe = build_program(tmp_path, DRIVER, "d", extra=("-Wall", "-Werror"))
    np.concatenate([[len(targets)], q0, np.ravel(targets)]).tofile(tmp_path / "in.bin")
    subprocess.run([str(exe), str(tmp_path / "in.bin"), str(tmp_path / "out.bin")], check=True)
    out = np.fromfile(tmp_path / "out.bin").reshape(len(targets), -1)
    limiter.reset(q0)
    for k, target in enumerate(targets):
        if k == 1500:
            assert out[k, 0] == -1
            with pytest.raises(SettingsError):
                limiter(target)
            continue
        q, v, a = limiter(target)
        assert out[k, 0] == 0
        np.testing.assert_allclose(out[k, 1 : 1 + r.nq], q, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(out[k, 1 + r.nq : 1 + r.nq + r.nv], v, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(out[k, 1 + r.nq + r.nv :], a, rtol=1e-9, atol=1e-9)


def test_a_limiter_of_another_robot_is_refused():
    r = robot("ur5")
    c = RobustTrackingController(
        r, A_e=nominal_diagonal_A_e(r), estimator_gains=EstimatorGains(400.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=TS,
    )  # fmt: skip
    with pytest.raises(SettingsError, match="same robot and Ts"):
        c_source(c, limiter=ReferenceLimiter(robot("rr"), TS))
    with pytest.raises(SettingsError, match="ReferenceLimiter"):
        c_source(c, limiter=object())
    header, _ = c_source(c)
    assert "a limiter of the reference" in header and "limit_reference" not in header
