import numpy as np
import pinocchio as pin
import pytest

from lumptrack.errors import RobotLoadWarning, UnsupportedJointError
from lumptrack.model.robots import ROBOTS, example_robot_data_share, load_robot, robot_names

from conftest import CORE_ROBOTS, robot


def test_registry_is_consistent():
    assert set(robot_names()) == set(ROBOTS)
    for name, spec in ROBOTS.items():
        assert spec.name == name
        if spec.urdf:
            assert (example_robot_data_share() / "example-robot-data/robots" / spec.urdf).is_file()


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_every_registered_robot_loads(name):
    r = robot(name) if name in CORE_ROBOTS else load_robot(name)
    assert r.nv == len(r.joints) >= 2
    assert r.model.existFrame(r.end_effector)
    assert r.home_theta.shape == (r.nv,)
    assert np.all(r.home_theta >= r.lower_limits) and np.all(r.home_theta <= r.upper_limits)
    assert np.all(r.effort_limits > 0)


def test_aba_and_rnea_round_trip(any_robot):
    model = any_robot.model
    data = model.createData()
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
        q = any_robot.configuration(any_robot.joint_coordinates(q))  # normalized
        v = rng.normal(size=model.nv)
        tau = rng.normal(size=model.nv)
        a = pin.aba(model, data, q, v, tau)
        assert np.allclose(pin.rnea(model, data, q, v, a), tau, atol=1e-9)


def test_panda_fingers_are_locked():
    r = robot("panda")
    assert r.nv == 7
    assert not any("finger" in name for name in r.joint_names)
    assert load_robot("panda", locked_joints=()).nv == 7  # the gripper rule locks them
    with pytest.raises(UnsupportedJointError, match="panda_finger_joint2.*mimic"):
        load_robot("panda", locked_joints=(), lock_grippers=False, mimic="lock")
    # fingers left free: the follower moves with its leader, one joint more
    fingers = load_robot("panda", locked_joints=(), lock_grippers=False)
    assert fingers.nv == 8 and fingers.joint_names[-1] == "panda_finger_joint1"
    # locking the follower locks its leader with it, and says so
    with pytest.warns(RobotLoadWarning, match="'panda_finger_joint1' is locked too"):
        pair = load_robot("panda", locked_joints=["panda_finger_joint2"], lock_grippers=False)
    assert pair.nv == 7 and "mimic" in pair.locked_reasons["panda_finger_joint1"]
    # the mimic tags ignored, the leader is a joint of its own
    one = load_robot(
        "panda", locked_joints=["panda_finger_joint2"], lock_grippers=False, mimic="independent"
    )
    assert one.nv == 8 and one.joint_names[-1] == "panda_finger_joint1"


def test_continuous_joints_move_on_the_circle():
    r = robot("kinova")
    kinds = [j.kind for j in r.joints]
    assert kinds.count("continuous") == 3 and r.nq == r.nv + 3
    theta = np.array([3.0, 2.9, 1.3, -3.0, 1.4, 2.5])
    q = r.configuration(theta)
    assert q.shape == (9,)
    assert np.allclose(r.joint_coordinates(q), theta)
    # a small step across ±π is a small difference, not 2π
    q2 = r.configuration(theta + np.array([0.3, 0, 0, -0.3, 0, 0]))
    assert np.allclose(pin.difference(r.model, q, q2), [0.3, 0, 0, -0.3, 0, 0])


def test_effort_limit_zero_means_none():
    r = robot("rr")
    assert np.all(np.isinf(r.effort_limits))
    assert np.all(np.isfinite(robot("ur5").effort_limits))


def test_urdf_path_loads_like_the_name(tmp_path):
    path = (
        example_robot_data_share() / "example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
    )
    by_path = load_robot(path, end_effector="tool0")
    assert by_path.nv == 6 and by_path.name == "ur5"  # <robot name="ur5">
    q = robot("ur5").home()
    assert np.allclose(by_path.frame_position(q), robot("ur5").frame_position(q))
