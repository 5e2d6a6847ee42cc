"""The robot matrix: nine arms track a joint-space Duffing reference knowing only A_e.

Each true plant is 20 % heavier than its URDF (masses and inertias), has friction and a
sinusoidal disturbance scaled to each joint (:mod:`lumptrack.studies.scenarios`). The controller
gets A_e = diag(M⁻¹(home)) of the *nominal* URDF — never the true model — and λ = 400
rad/s, ω_c = 10 rad/s, Ts = 1 ms. Bound, after a 1 s transient: RMS joint error below
25 mrad on every joint and RMS end-effector error below 15 mm.
"""

from functools import cache

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.control.controllers import RobustTrackingController, nominal_diagonal_A_e
from lumptrack.references.trajectories import DuffingJointReference
from lumptrack.sim.metrics import tracking_metrics
from lumptrack.sim.simulate import simulate
from lumptrack.studies.scenarios import ROBOT_MATRIX, arm_tracking_scenario

from conftest import robot

DURATION = 4.0  # [s]
JOINT_BOUND = 25e-3  # [rad]
EE_BOUND = 15e-3  # [m]


@cache
def _run(name: str):
    r = robot(name)
    sc = arm_tracking_scenario(r, reference="duffing", duration=DURATION, tuned=False)
    ctrl = RobustTrackingController(
        r,
        A_e=sc.A_e,
        estimator_gains=sc.estimator_gains,
        tracking_gains=sc.tracking_gains,
        Ts=sc.Ts,
    )
    result = simulate(sc.plant, ctrl, sc.reference, duration=DURATION)
    return sc, result, tracking_metrics(result, r, transient=1.0)


def test_the_matrix_names_distinct_registry_arms_of_several_families():
    from lumptrack.model.robots import ROBOTS

    assert len(set(ROBOT_MATRIX)) == len(ROBOT_MATRIX)
    unknown = [name for name in ROBOT_MATRIX if name not in ROBOTS]
    assert not unknown, f"not registry names: {unknown}"
    # the generated arm, and arms of different joint counts (6, 7, a continuous-joint arm)
    joints = {robot(name).nv for name in ROBOT_MATRIX}
    assert "rr" in ROBOT_MATRIX and {2, 6, 7} <= joints


@pytest.mark.parametrize("name", ROBOT_MATRIX)
def test_arm_tracks_duffing_under_the_bound(name):
    r = robot(name)
    sc, result, m = _run(name)
    # The experiment is the one documented: uncertain plant, nominal diagonal A_e.
    assert isinstance(sc.reference, DuffingJointReference)
    assert np.array_equal(sc.A_e, nominal_diagonal_A_e(r))
    assert np.all(np.diag(sc.A_e) > 0)
    true_minv = pin.computeMinverse(sc.plant.model, sc.plant.model.createData(), r.home())
    assert np.allclose(np.diag(true_minv), np.diag(sc.A_e) / 1.2, rtol=1e-6)  # 20 % heavier
    assert np.abs(result.friction).max() > 0 and np.abs(result.disturbance).max() > 0
    # The reference moves every joint, and the arm follows it.
    theta_ref, _, _ = sc.reference.joint_coordinates(result.t)
    assert np.all(np.ptp(theta_ref, axis=0) > 0.01)  # [rad or m], every joint moves
    assert m.rms_joint_error.max() < JOINT_BOUND, m.rms_joint_error
    assert m.rms_ee_error < EE_BOUND, m.rms_ee_error
