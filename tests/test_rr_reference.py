import numpy as np
import pytest

from lumptrack.errors import ReferenceTrackingError, SettingsError
from lumptrack.model import rr_arm
from lumptrack.references.duffing import DuffingSignal
from lumptrack.references.rr_reference import RRDuffingReference

from conftest import robot

SIGNAL = DuffingSignal(duration=25.0)


def test_forward_kinematics_of_the_joint_reference_reproduces_the_path():
    ref = RRDuffingReference(SIGNAL)
    t = np.linspace(0.0, 25.0, 25001)
    q, _, _ = ref.evaluate(t)
    Y, _, _ = ref.cartesian(t)
    assert np.max(np.abs(rr_arm.forward_kinematics(q) - Y)) < 1e-9
    y, _, _ = SIGNAL.evaluate(t)
    assert np.allclose(Y, np.array([0.30, 0.25]) + 0.08 * y, atol=1e-15)
    # the same through Pinocchio's tip frame of the generated URDF (x–z plane)
    r = robot("rr")
    for k in range(0, t.size, 2500):
        p = r.frame_position(q[k])
        assert np.allclose(p[[0, 2]], Y[k], atol=1e-9) and abs(p[1]) < 1e-12


def test_elbow_branch_is_kept_and_the_path_stays_inside_the_annulus():
    t = np.linspace(0.0, 25.0, 5001)
    up, _, _ = RRDuffingReference(SIGNAL).evaluate(t)
    down, _, _ = RRDuffingReference(SIGNAL, elbow=1).evaluate(t)
    assert np.all(up[:, 1] < 0) and np.all(down[:, 1] > 0)
    assert np.max(np.abs(np.diff(up, axis=0))) < 0.01  # continuous joint path
    radius = np.linalg.norm(RRDuffingReference(SIGNAL).cartesian(t)[0], axis=1)
    assert 0.05 + 0.1 < radius.min() and radius.max() < 0.65 - 0.1


@pytest.mark.parametrize("elbow", [-1, 1])
def test_joint_rates_agree_with_finite_differences(elbow):
    ref = RRDuffingReference(SIGNAL, elbow=elbow)
    t = np.linspace(0.5, 24.5, 97)
    h = 1e-5
    q, v, a = ref.evaluate(t)
    qp, vp, _ = ref.evaluate(t + h)
    qm, vm, _ = ref.evaluate(t - h)
    assert np.max(np.abs((qp - qm) / (2 * h) - v)) < 1e-7
    assert np.max(np.abs((vp - vm) / (2 * h) - a)) < 1e-6
    # and the Cartesian identities the rates come from
    _, dY, ddY = ref.cartesian(t)
    J = rr_arm.jacobian(q)
    assert np.allclose(np.einsum("nij,nj->ni", J, v), dY, atol=1e-12)
    Jdot = rr_arm.jacobian_derivative(q, v)
    lhs = np.einsum("nij,nj->ni", J, a) + np.einsum("nij,nj->ni", Jdot, v)
    assert np.allclose(lhs, ddY, atol=1e-12)


def test_a_path_leaving_the_annulus_is_refused_naming_the_time():
    ref = RRDuffingReference(SIGNAL, center=(0.55, 0.0), scale=0.08)
    t = np.arange(0.0, 25.0, 1e-3)
    Y, _, _ = ref.cartesian(t)
    first = t[np.flatnonzero(np.linalg.norm(Y, axis=1) >= 0.65)[0]]
    with pytest.raises(ReferenceTrackingError, match=rf"t = {first:.4f} s"):
        ref.evaluate(t)


def test_bad_settings_are_refused():
    with pytest.raises(SettingsError, match="center"):
        RRDuffingReference(SIGNAL, center=(0.3, np.nan))
    with pytest.raises(SettingsError, match="scale"):
        RRDuffingReference(SIGNAL, scale=np.ones(3))
    with pytest.raises(SettingsError, match="elbow"):
        RRDuffingReference(SIGNAL, elbow=0)
    with pytest.raises(ReferenceTrackingError, match="duration"):
        RRDuffingReference(SIGNAL).evaluate(np.array([30.0]))


def test_matrix_scale_maps_each_axis():
    S = np.array([[0.05, 0.01], [0.0, 0.07]])
    ref = RRDuffingReference(SIGNAL, scale=S)
    t = np.linspace(0, 5, 11)
    y, dy, _ = SIGNAL.evaluate(t)
    Y, dY, _ = ref.cartesian(t)
    assert np.allclose(Y - ref.center, y @ S.T) and np.allclose(dY, dy @ S.T)
