"""Mimic joints that move with their leader: a Robotiq-like gripper, a parallelogram arm.

The dynamics of the constrained mechanism are checked against the full tree (every
follower a joint of its own, built by Pinocchio without mimic joints) projected on the
independent joints, ``Gᵀ M G`` and ``Gᵀ b(q, G q̇)``, to 1e-9.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.errors import RobotLoadWarning, UnsupportedJointError
from lumptrack.model.robots import load_robot

TOLERANCE = 1e-9


def _link(name, mass, length, axis="z"):
    c = {"x": (length / 2, 0, 0), "z": (0, 0, length / 2)}[axis]
    return (
        f'<link name="{name}"><inertial><origin xyz="{c[0]} {c[1]} {c[2]}"/>'
        f'<mass value="{mass}"/><inertia ixx="{mass * length**2 / 12 + 1e-4}" '
        f'iyy="{mass * length**2 / 12 + 1e-4}" izz="{2e-4}" ixy="0" ixz="0" iyz="0"/>'
        "</inertial></link>\n"
    )


def _joint(name, parent, child, xyz, axis="0 1 0", mimic=None, lower=-2.5, upper=2.5):
    tag = ""
    if mimic is not None:
        tag = f'<mimic joint="{mimic[0]}" multiplier="{mimic[1]}" offset="{mimic[2]}"/>'
    return (
        f'<joint name="{name}" type="revolute"><parent link="{parent}"/>'
        f'<child link="{child}"/><origin xyz="{xyz}"/><axis xyz="{axis}"/>'
        f'<limit lower="{lower}" upper="{upper}" effort="200" velocity="3"/>{tag}</joint>\n'
    )


def parallelogram_arm() -> str:
    """An IRB-6600-like arm: joint_2 drives a parallelogram rod that mimics it (× −1)."""
    links = (
        _link("base_link", 50, 0.3) + _link("link_1", 20, 0.4) + _link("link_2", 15, 0.9)
        + _link("link_3", 10, 0.8) + _link("link_4", 3, 0.2) + _link("rod", 4, 0.9)
        + _link("tool0", 0.01, 0.01)
    )  # fmt: skip
    joints = (
        _joint("joint_1", "base_link", "link_1", "0 0 0.3", axis="0 0 1")
        + _joint("joint_2", "link_1", "link_2", "0.2 0 0.4")
        + _joint("joint_3", "link_2", "link_3", "0 0 0.9")
        + _joint("joint_4", "link_3", "link_4", "0 0 0.8", axis="0 0 1")
        + _joint("joint_rod", "link_1", "rod", "0.05 0 0.4", mimic=("joint_2", -1.0, 0.0))
        + '<joint name="tool" type="fixed"><parent link="link_4"/><child link="tool0"/>'
        '<origin xyz="0 0 0.2"/></joint>\n'
    )
    return f'<?xml version="1.0"?>\n<robot name="irb_like">\n{links}{joints}</robot>\n'


def robotiq_like() -> str:
    """A 2F-85-like gripper: one knuckle drives five followers (multipliers ±1)."""
    links = _link("robotiq_base", 0.6, 0.1)
    joints = ""
    for side, sign in (("left", 1.0), ("right", -1.0)):
        links += _link(f"{side}_outer_knuckle", 0.03, 0.05)
        links += _link(f"{side}_inner_knuckle", 0.02, 0.05)
        links += _link(f"{side}_finger_tip", 0.02, 0.04)
        y = 0.03 * sign
        if side == "left":
            joints += _joint("finger_joint", "robotiq_base", "left_outer_knuckle", f"0 {y} 0.06",
                             axis="1 0 0", lower=0.0, upper=0.8)  # fmt: skip
        else:
            joints += _joint("right_outer_knuckle_joint", "robotiq_base", "right_outer_knuckle",
                             f"0 {y} 0.06", axis="1 0 0", mimic=("finger_joint", -1.0, 0.0),
                             lower=-0.8, upper=0.0)  # fmt: skip
        joints += _joint(f"{side}_inner_knuckle_joint", "robotiq_base", f"{side}_inner_knuckle",
                         f"0 {y / 2} 0.07", axis="1 0 0",
                         mimic=("finger_joint", sign, 0.0), lower=-0.8, upper=0.8)  # fmt: skip
        joints += _joint(f"{side}_finger_tip_joint", f"{side}_outer_knuckle", f"{side}_finger_tip",
                         "0 0 0.05", axis="1 0 0", mimic=("finger_joint", -sign, 0.05),
                         lower=-0.9, upper=0.9)  # fmt: skip
    return f'<?xml version="1.0"?>\n<robot name="robotiq_like">\n{links}{joints}</robot>\n'


def _projection(robot, text):
    """Full tree M, b projected on the independent joints (an implementation of its own)."""
    full = pin.buildModelFromXML(text)  # every follower a joint
    names = [full.names[j] for j in range(1, full.njoints)]
    G = np.zeros((full.nv, robot.nv))
    offset = np.zeros(full.nv)
    for i, name in enumerate(names):
        if name in robot.joint_names:
            G[i, robot.joint_names.index(name)] = 1.0
        else:
            leader, multiplier, off = robot.mimic[name]
            G[i, robot.joint_names.index(leader)] = multiplier
            offset[i] = off

    def dynamics(theta, v):
        q = G @ theta + offset
        data = full.createData()
        M = pin.crba(full, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        b = pin.rnea(full, data, q, G @ v, np.zeros(full.nv))
        return G.T @ M @ G, G.T @ b

    return dynamics


def _load(path, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RobotLoadWarning)
        return load_robot(path, **options)


@pytest.mark.parametrize("which", ["parallelogram", "gripper"])
def test_followers_move_with_their_leader_with_exact_dynamics(which, tmp_path):
    from lumptrack.sim.plant import Plant

    text = parallelogram_arm() if which == "parallelogram" else robotiq_like()
    path = tmp_path / f"{which}.urdf"
    path.write_text(text)
    with pytest.raises(UnsupportedJointError, match="mimic='follow'"):
        _load(path, mimic="lock")  # refuses a free pair, naming the remedy
    robot = _load(path, end_effector="tool0" if which == "parallelogram" else None)  # follows
    expected = (
        ["joint_1", "joint_2", "joint_3", "joint_4"]
        if which == "parallelogram"
        else ["finger_joint"]
    )
    assert robot.joint_names == expected  # the controller sees the independent joints only
    reference = _projection(robot, text)
    plant = Plant(robot)
    assert not plant.runs_compiled
    rng = np.random.default_rng(3)
    data = robot.model.createData()
    for _ in range(5):
        theta = rng.uniform(-0.7, 0.7, robot.nv)
        if which == "gripper":
            theta = np.abs(theta)
        q, v = robot.configuration(theta), rng.normal(size=robot.nv)
        M_ref, b_ref = reference(theta, v)
        M = pin.crba(robot.model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        b = pin.rnea(robot.model, data, q, v, np.zeros(robot.nv))
        assert np.abs(M - M_ref).max() <= TOLERANCE * np.abs(M_ref).max()
        assert np.abs(b - b_ref).max() <= TOLERANCE * np.abs(b_ref).max()
        tau = rng.normal(size=robot.nv)
        a = plant.acceleration(0.0, q, v, tau)  # the plant's forward dynamics
        assert np.abs(M_ref @ a + b_ref - tau).max() <= TOLERANCE * max(np.abs(tau).max(), 1.0)


def test_the_controller_tracks_on_the_parallelogram_arm(tmp_path):
    from lumptrack.control.controllers import (
        RobustTrackingController,
        TrackingGains,
        nominal_diagonal_A_e,
    )
    from lumptrack.control.estimator import EstimatorGains
    from lumptrack.references.trajectories import SinusoidalJointReference
    from lumptrack.sim.metrics import tracking_metrics
    from lumptrack.sim.plant import Plant
    from lumptrack.sim.simulate import simulate

    path = tmp_path / "irb.urdf"
    path.write_text(parallelogram_arm())
    robot = _load(path, mimic="follow", end_effector="tool0")
    home = np.array([0.0, 0.3, 0.5, 0.0])
    ref = SinusoidalJointReference(robot, [np.full(4, 0.1)], [np.full(4, 1.5)], center=home)
    ctrl = RobustTrackingController(
        robot, A_e=nominal_diagonal_A_e(robot, robot.configuration(home)),
        estimator_gains=EstimatorGains(400.0), tracking_gains=TrackingGains.from_bandwidth(10.0),
        Ts=1e-3,
    )  # fmt: skip
    run = simulate(Plant(robot), ctrl, ref, duration=1.5, q0=robot.configuration(home))
    error = tracking_metrics(run, robot, transient=1.0).rms_joint_error.max()
    assert error < 0.01, error
    assert "mimic joints" in run.info["loop"]
    assert robot.geometry("visual").ngeoms == 0  # the description draws nothing: no crash
