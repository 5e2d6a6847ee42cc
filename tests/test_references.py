"""References for any arm, against finite differences and forward kinematics."""

import re
from functools import cache

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.errors import ReferenceTrackingError, SettingsError
from lumptrack.references.duffing import DuffingSignal
from lumptrack.references.trajectories import (
    CartesianDuffingReference,
    DuffingJointReference,
    QuinticReference,
    SinusoidalJointReference,
)
from lumptrack.sim.metrics import frame_positions

from conftest import robot

H = 1e-4  # [s] finite-difference step


def _assert_consistent(ref, r, t, *, rtol=1e-5):
    """q̇_r ≈ (q_r(t+h) ⊖ q_r(t−h)) / 2h and q̈_r ≈ (q̇_r(t+h) − q̇_r(t−h)) / 2h."""
    q, v, a = ref.evaluate(t)
    qp, vp, _ = ref.evaluate(t + H)
    qm, vm, _ = ref.evaluate(t - H)
    dq = np.array([pin.difference(r.model, m, p) for m, p in zip(qm, qp, strict=True)]) / (2 * H)
    dv = (vp - vm) / (2 * H)
    assert np.abs(v).max() > 1e-3 and np.abs(a).max() > 1e-3  # the reference moves
    assert np.abs(dq - v).max() <= rtol * (1 + np.abs(v).max())
    assert np.abs(dv - a).max() <= rtol * (1 + np.abs(a).max()) * 10
    assert q.shape == (t.size, r.nq) and v.shape == a.shape == (t.size, r.nv)


@pytest.mark.parametrize("name", ["rr", "kinova", "so101", "panda"])
def test_joint_duffing_is_consistent_and_inside_the_limits(name):
    r = robot(name)
    ref = DuffingJointReference(r, amplitude=0.3, duration=20.0, time_scale=2.0)
    _assert_consistent(ref, r, np.linspace(0.5, 19.5, 40))
    theta, _, _ = ref.joint_coordinates(np.linspace(0, 20, 20001))
    assert np.all(theta >= r.lower_limits) and np.all(theta <= r.upper_limits)
    excursion = np.abs(theta - r.home_theta).max(axis=0)
    room = np.minimum(r.home_theta - r.lower_limits, r.upper_limits - r.home_theta)
    assert np.allclose(excursion, np.minimum(0.3, 0.9 * room), rtol=2e-3)


def test_joint_duffing_is_a_scaled_shifted_copy_of_the_signal():
    r = robot("ur5")
    signal = DuffingSignal(duration=40.0)
    ref = DuffingJointReference(
        r, amplitude=0.2, duration=10.0, time_shift=np.arange(6.0), time_scale=1.5, signal=signal
    )
    t = np.linspace(0, 10, 101)
    theta, dtheta, ddtheta = ref.joint_coordinates(t)
    y, dy, ddy = signal.evaluate(1.5 * t + 3.0)
    assert np.allclose(theta[:, 3], r.home_theta[3] + ref.gain[3] * y[:, 0], atol=1e-12)
    assert np.allclose(dtheta[:, 3], ref.gain[3] * 1.5 * dy[:, 0], atol=1e-12)
    assert np.allclose(ddtheta[:, 3], ref.gain[3] * 2.25 * ddy[:, 0], atol=1e-12)


def test_joint_duffing_refuses_bad_input():
    r = robot("ur5")
    with pytest.raises(SettingsError, match="amplitude"):
        DuffingJointReference(r, amplitude=-0.1)
    with pytest.raises(SettingsError, match="time_shift"):
        DuffingJointReference(r, amplitude=0.1, time_shift=np.ones(3))
    with pytest.raises(ReferenceTrackingError, match="needs"):
        DuffingJointReference(r, amplitude=0.1, duration=10.0, signal=DuffingSignal(duration=5.0))
    ref = DuffingJointReference(r, amplitude=0.1, duration=2.0)
    with pytest.raises(ReferenceTrackingError, match="longer duration"):
        ref.evaluate(np.array([3.0]))


def test_sinusoids_are_consistent_on_continuous_joints():
    r = robot("kinova")
    ref = SinusoidalJointReference(
        r,
        np.stack([np.full(r.nv, 0.2), np.full(r.nv, 0.1)]),
        np.stack([np.ones(r.nv), np.full(r.nv, 3.0)]),
    )
    _assert_consistent(ref, r, np.linspace(0.1, 5.0, 30))


def test_quintic_moves_rest_to_rest_through_the_waypoints():
    r = robot("panda")
    home = r.home_theta
    waypoints = np.stack([home, home + 0.3, home - 0.2])
    times = np.array([0.5, 1.5, 3.0])
    ref = QuinticReference(r, waypoints, times)
    _assert_consistent(ref, r, np.concatenate([np.linspace(0.6, 1.4, 9), np.linspace(1.6, 2.9, 9)]))
    theta, dtheta, ddtheta = ref.joint_coordinates(np.array([0.0, 0.5, 1.5, 3.0, 4.0]))
    assert np.allclose(theta, waypoints[[0, 0, 1, 2, 2]], atol=1e-12)
    assert np.allclose(dtheta, 0, atol=1e-12) and np.allclose(ddtheta, 0, atol=1e-12)
    # Closed form at mid-move: s(½) = ½, ṡ(½) = 15/8 / T, s̈(½) = 0.
    theta, dtheta, ddtheta = ref.joint_coordinates(np.array([1.0]))
    assert np.allclose(theta[0], home + 0.15) and np.allclose(dtheta[0], 0.3 * 15 / 8)
    assert np.allclose(ddtheta[0], 0, atol=1e-12)


def test_quintic_refuses_bad_waypoints():
    r = robot("panda")
    home = r.home_theta
    with pytest.raises(SettingsError, match="increasing"):
        QuinticReference(r, np.stack([home, home]), np.array([1.0, 1.0]))
    with pytest.raises(SettingsError, match="outside its limits"):
        QuinticReference(r, np.stack([home, home + 10.0]), np.array([0.0, 1.0]))
    with pytest.raises(SettingsError, match="shape"):
        QuinticReference(r, home[None], np.array([0.0]))


RR_PATH = {"center": (0.30, 0.0, 0.25), "scale": [[0.08, 0.0], [0.0, 0.0], [0.0, 0.08]]}


@cache
def _cartesian(name: str) -> CartesianDuffingReference:
    kwargs = RR_PATH if name == "rr" else {}
    return CartesianDuffingReference(robot(name), duration=4.0, time_scale=1.5, **kwargs)


@pytest.mark.parametrize("name", ["rr", "ur5", "kinova"])
def test_cartesian_duffing_follows_the_path(name):
    r = robot(name)
    ref = _cartesian(name)
    t = np.linspace(0.0, 4.0, 201)
    q, v, _ = ref.evaluate(t)
    Y, dY, _ = ref.path(t)
    assert np.abs(frame_positions(r, q) - Y).max() < 1e-5  # [m], forward kinematics
    data = r.model.createData()
    frame = r.frame_id(r.end_effector)
    for qk, vk, dYk in zip(q[::20], v[::20], dY[::20], strict=True):
        J = pin.computeFrameJacobian(r.model, data, qk, frame, pin.LOCAL_WORLD_ALIGNED)[:3]
        assert np.allclose(J @ vk, dYk, atol=1e-4)
    assert np.ptp(Y, axis=0).max() > 0.05  # a real path, not a point


@pytest.mark.parametrize("name", ["rr", "ur5", "kinova"])
def test_cartesian_duffing_is_consistent(name):
    _assert_consistent(_cartesian(name), robot(name), np.linspace(0.2, 3.8, 25), rtol=1e-4)


def test_out_of_reach_path_is_reported_with_its_time():
    r = robot("rr")
    reach = 0.65  # [m] l1 + l2
    kwargs = {"center": (0.50, 0.0, 0.30), "scale": [[0.10, 0.0], [0.0, 0.0], [0.0, 0.10]]}
    with pytest.raises(ReferenceTrackingError, match="cannot follow") as info:
        CartesianDuffingReference(r, duration=10.0, **kwargs)
    reported = float(re.search(r"t = ([0-9.]+) s", str(info.value)).group(1))
    # The path leaves the disc of radius l1 + l2 about the shoulder near that time.
    t = np.linspace(0, 10, 10001)
    y, _, _ = DuffingSignal(duration=10.0).evaluate(t)
    Y = np.array(kwargs["center"]) + y @ np.array(kwargs["scale"]).T
    outside = t[np.linalg.norm(Y[:, [0, 2]], axis=1) > reach]
    assert outside.size and reported <= outside[0] + 0.05
    assert reported > 0.1


def test_cartesian_refuses_bad_settings():
    r = robot("ur5")
    with pytest.raises(SettingsError, match="scale"):
        CartesianDuffingReference(r, duration=1.0, scale=np.ones((2, 2)))
    with pytest.raises(SettingsError, match="damping"):
        CartesianDuffingReference(r, duration=1.0, damping=0.0)
    with pytest.raises(ReferenceTrackingError, match="cannot reach"):
        CartesianDuffingReference(r, duration=1.0, center=(5.0, 0.0, 0.0))


def test_singular_jacobian_is_reported_as_such():
    # The RR's position Jacobian has singular values below l1 + l2 = 0.65 m everywhere.
    with pytest.raises(ReferenceTrackingError, match=r"t = 0\.000 s \(J is singular there\)"):
        CartesianDuffingReference(robot("rr"), duration=1.0, min_singular_value=0.7, **RR_PATH)


@pytest.mark.parametrize("components", [1, 2, 5])
def test_sinusoids_are_the_textbook_sums_to_the_bit(components):
    """The sum over components skips numpy's strided reduction; not a bit changes, nor
    the sign of a zero (zero amplitudes make ``-0`` terms, whose numpy sum is ``+0``)."""
    r = robot("ur5")
    rng = np.random.default_rng(components)
    amplitudes = rng.uniform(-1.0, 1.0, (components, r.nv))
    amplitudes[:, 1] = 0.0  # a joint held still: every term ±0
    amplitudes[0, 2] = -0.0
    ref = SinusoidalJointReference(
        r, amplitudes, rng.uniform(0.1, 3.0, amplitudes.shape), rng.uniform(-3, 3, amplitudes.shape)
    )
    t = np.arange(5000) * 1e-3
    arg = ref.frequencies * t[:, None, None] + ref.phases
    A, w = ref.amplitudes, ref.frequencies
    expected = (
        ref.center + np.sum(A * np.sin(arg), axis=1),
        np.sum(A * w * np.cos(arg), axis=1),
        -np.sum(A * w**2 * np.sin(arg), axis=1),
    )
    for got, want in zip(ref.joint_coordinates(t), expected, strict=True):
        assert np.array_equal(got, want)
        assert np.array_equal(np.signbit(got), np.signbit(want))
