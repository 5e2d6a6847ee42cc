import numpy as np
import pinocchio as pin
import pytest

from lumptrack.model import rr_arm, rr_urdf

from conftest import robot


def test_committed_urdf_equals_a_fresh_generation():
    assert rr_urdf.REPO_URDF.read_text() == rr_urdf.rr_arm_urdf()


def test_generation_is_deterministic_and_parametrized():
    other = rr_arm.RRArmParameters(m2=1.0)
    assert rr_urdf.rr_arm_urdf() == rr_urdf.rr_arm_urdf()
    assert rr_urdf.rr_arm_urdf(other) != rr_urdf.rr_arm_urdf()


def test_pinocchio_matches_the_closed_form():
    r = robot("rr")
    model, data = r.model, r.model.createData()
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 2)
        v = rng.uniform(-5, 5, 2)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        G = pin.computeGeneralizedGravity(model, data, q)
        Cv = pin.nonLinearEffects(model, data, q, v) - G
        assert np.max(np.abs(M - rr_arm.mass_matrix(q))) < 1e-10
        assert np.max(np.abs(G - rr_arm.gravity_vector(q))) < 1e-10
        assert np.max(np.abs(Cv - rr_arm.coriolis_vector(q, v))) < 1e-10


def test_kinematics_match_pinocchio_and_inverse():
    r = robot("rr")
    rng = np.random.default_rng(2)
    q = np.column_stack([rng.uniform(-np.pi, np.pi, 50), rng.uniform(0.1, 3.0, 50)])
    Y = rr_arm.forward_kinematics(q)
    for qi, Yi in zip(q, Y, strict=True):
        p = r.frame_position(qi)
        assert np.allclose(p[[0, 2]], Yi, atol=1e-12) and abs(p[1]) < 1e-12
    back = rr_arm.inverse_kinematics(Y, elbow=1)
    assert np.allclose(rr_arm.forward_kinematics(back), Y, atol=1e-12)
    assert np.allclose(np.angle(np.exp(1j * (back - q))), 0, atol=1e-9)


def test_jacobians_match_finite_differences():
    q, v = np.array([0.4, 1.1]), np.array([0.7, -1.3])
    h = 1e-6
    J = rr_arm.jacobian(q)
    Jfd = np.column_stack(
        [
            (rr_arm.forward_kinematics(q + h * e) - rr_arm.forward_kinematics(q - h * e)) / (2 * h)
            for e in np.eye(2)
        ]
    )
    assert np.allclose(J, Jfd, atol=1e-8)
    Jdot_fd = (rr_arm.jacobian(q + h * v) - rr_arm.jacobian(q - h * v)) / (2 * h)
    assert np.allclose(rr_arm.jacobian_derivative(q, v), Jdot_fd, atol=1e-8)


def test_unreachable_point_is_refused_with_its_time():
    with pytest.raises(rr_arm.ReferenceTrackingError, match=r"t = 0\.2000 s"):
        rr_arm.inverse_kinematics(np.array([[0.3, 0.2], [0.9, 0.0]]), times=np.array([0.1, 0.2]))
