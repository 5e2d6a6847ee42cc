"""The compiled kernels against Pinocchio and numpy references."""

import numpy as np
import pinocchio as pin
import pytest

from lumptrack import _kernels as kernels
from lumptrack.errors import SettingsError

from conftest import robot


@pytest.mark.parametrize("name", ["kinova", "ur5", "rr"])  # kinova: continuous joints
def test_configuration_arithmetic_is_pinocchios(name):
    r = robot(name)
    model, layout = r.model, kernels.joint_layout(r.model)
    rng = np.random.default_rng(1)
    B = 4  # several arms in one call, as a batch does
    for _ in range(50):
        theta = rng.uniform(-np.pi, np.pi, (B, r.nv))
        theta[0, 0] = np.pi - 1e-12  # across the ±π seam of a continuous joint
        q0 = np.stack([pin.neutral(model) for _ in range(B)])
        q0 = np.stack([pin.integrate(model, q0[b], theta[b]) for b in range(B)])
        dq = rng.normal(size=(B, r.nv))
        dq[0, 0] = 2e-12 - 2 * np.pi
        q1 = np.empty_like(q0).ravel()
        kernels.integrate(q0.ravel(), dq.ravel(), q1, layout)
        want = np.stack([pin.integrate(model, q0[b], dq[b]) for b in range(B)])
        assert np.abs(q1 - want.ravel()).max() <= 1e-15
        d = np.empty(B * r.nv)
        kernels.difference(q0.ravel(), q1, d, layout)
        want = np.stack([pin.difference(model, q0[b], q1.reshape(B, -1)[b]) for b in range(B)])
        assert np.abs(d - want.ravel()).max() <= 1e-12


def test_layout_marks_the_continuous_joints():
    r = robot("kinova")
    layout = kernels.joint_layout(r.model)
    continuous = [j.kind == "continuous" for j in r.joints]
    assert layout[:, 1].tolist() == [int(c) for c in continuous]
    assert layout[:, 0].tolist() == [j.idx_q for j in r.joints]


def test_matvec_is_the_matrix_product():
    rng = np.random.default_rng(2)
    A, x = rng.normal(size=(3, 5, 5)), rng.normal(size=(3, 5))
    out = np.empty(15)
    kernels.matvec(A, x.ravel(), out)
    assert np.allclose(out.reshape(3, 5), np.einsum("bij,bj->bi", A, x), rtol=1e-14, atol=0)


def test_checks_see_nan_and_speed():
    q, v = np.zeros(3), np.array([0.0, 1.0, -2.0])
    assert kernels.state_is_sane(q, v, 3.0)
    assert not kernels.state_is_sane(q, v, 2.0)
    assert not kernels.state_is_sane(q, np.array([0.0, np.nan, 0.0]), 3.0)
    assert not kernels.state_is_sane(np.array([0.0, np.inf, 0.0]), v, 3.0)
    assert kernels.all_finite(v) and not kernels.all_finite(np.array([1.0, -np.inf]))


def test_vector_refuses_a_wrong_size_and_converts_the_rest():
    assert kernels.vector([1, 2], 2, "x").dtype == float
    strided = np.arange(6.0)[::2]
    assert kernels.vector(strided, 3, "x").flags.c_contiguous
    with pytest.raises(SettingsError, match=r"x must have shape \(3,\), got \(2,\)"):
        kernels.vector([1.0, 2.0], 3, "x")


@pytest.mark.parametrize(
    "coefficients",
    [(0.45, 0.1, 0.27), (0.45, 0.0, 0.27), (0.45, 0.1, 0.0), (0.45, 0.0, 0.0), (0.0, 0.0, 0.0)],
)
def test_friction_kernel_is_joint_friction_to_the_bit(coefficients):
    """Terms with a zero coefficient are skipped in the kernel; not a bit (nor a zero's
    sign) of B(q̇) changes against JointFriction.torque."""
    from lumptrack.sim.friction import JointFriction

    v = np.array([0.0, -0.0, 1e-310, -1e-310, 1e-3, -2.5, 40.0, np.inf, -np.inf, np.nan])
    friction = JointFriction(
        viscous=coefficients[0], coulomb=coefficients[1], stribeck=coefficients[2],
        coulomb_sharpness=200.0, stribeck_sharpness=400.0,
    ).for_joints(v.size)  # fmt: skip
    S = kernels.plant_workspace(
        np.stack([friction.viscous, friction.coulomb, friction.stribeck]),
        np.stack([friction.coulomb_sharpness, friction.stribeck_sharpness]),
        1,
    )
    got = np.array([kernels._friction(S, i, x) for i, x in enumerate(v)])
    with np.errstate(invalid="ignore"):  # 0 · inf: NaN in both
        expected = friction.torque(v)
    assert np.array_equal(got, expected, equal_nan=True)
    assert np.array_equal(np.signbit(got), np.signbit(expected))
