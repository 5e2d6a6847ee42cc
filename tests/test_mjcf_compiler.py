"""MJCF read through MuJoCo's compiler: the suite's Menagerie-style corpus.

Every model loads as given from any working directory; M(q), the bias forces and the
torque limits equal those of MuJoCo's own compiled model (``mj_fullM``, ``qfrc_bias``,
the actuators' ranges) to 1e-9 relative at random configurations; the plant builds from
the file and from the robot; a closed loop tracks on MuJoCo.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

mujoco = pytest.importorskip("mujoco")

from lumptrack.errors import RobotLoadWarning, UnsupportedModelError  # noqa: E402
from lumptrack.model.robots import load_robot  # noqa: E402
from lumptrack.sim.mujoco_plant import MujocoPlant  # noqa: E402
from support.mjcf_corpus import write_corpus  # noqa: E402

TOLERANCE = 1e-9
NAMES = ("servo_arm", "scene", "motor_arm", "two_arms")


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return write_corpus(tmp_path_factory.mktemp("menagerie"))


def _load(path, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RobotLoadWarning)
        return load_robot(path, **options)


def _qpos(m, robot, q):
    """MuJoCo qpos of the file's model: robot joints from q, locked joints at theirs."""
    qpos = m.qpos0.copy()
    full = robot._full_model or robot.model
    q_full = robot._locked_q.copy() if robot._locked_q is not None else q
    if robot._locked_q is not None:
        for joint in robot.joints:
            jf = full.joints[full.getJointId(joint.name)]
            n = 2 if joint.kind == "continuous" else 1
            q_full[jf.idx_q : jf.idx_q + n] = q[joint.idx_q : joint.idx_q + n]
    for jid in range(1, full.njoints):
        name, joint = full.names[jid], full.joints[jid]
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        value = q_full[joint.idx_q : joint.idx_q + joint.nq]
        angle = np.arctan2(value[1], value[0]) if joint.nq == 2 else value[0]
        qpos[m.jnt_qposadr[j]] = angle
    return qpos


def _dofs(m, robot):
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot.joint_names]
    return [m.jnt_dofadr[j] for j in ids]


@pytest.mark.parametrize("name", NAMES)
def test_corpus_loads_from_any_folder_with_mujocos_dynamics(name, corpus, tmp_path, monkeypatch):
    path, limits = corpus[name]
    monkeypatch.chdir(tmp_path)  # relative meshdir, include and assets: beside the file
    robot = _load(path)
    assert np.array_equal(robot.effort_limits, limits)
    m = mujoco.MjModel.from_xml_path(str(path))  # MuJoCo's own reading, independently
    d = mujoco.MjData(m)
    dofs = _dofs(m, robot)
    data = robot.model.createData()
    rng = np.random.default_rng(7)
    for _ in range(5):
        theta = rng.uniform(-1.2, 1.2, robot.nv) * np.where(
            [j.kind == "prismatic" for j in robot.joints], 0.05, 1.0
        )
        theta = np.clip(theta, robot.lower_limits, robot.upper_limits)
        q, v = robot.configuration(theta), rng.normal(size=robot.nv)
        d.qpos[:] = _qpos(m, robot, q)
        d.qvel[:] = 0.0
        d.qvel[dofs] = v
        mujoco.mj_forward(m, d)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        M_mj = full[np.ix_(dofs, dofs)]
        M = pin.crba(robot.model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        assert np.abs(M - M_mj).max() <= TOLERANCE * np.abs(M_mj).max()
        b = pin.rnea(robot.model, data, q, v, np.zeros(robot.nv))
        b_mj = d.qfrc_bias[dofs]
        assert np.abs(b - b_mj).max() <= TOLERANCE * max(np.abs(b_mj).max(), 1.0)


def test_every_body_of_the_compiled_model_is_read(corpus):
    path, _ = corpus["two_arms"]
    robot = _load(path)
    assert robot.joint_names == ["left_shoulder", "left_elbow", "right_shoulder", "right_elbow"]
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    q = robot.configuration(np.zeros(4))
    for site in ("left_tip", "right_tip"):  # the placed bases (pos + euler) are kept
        got = robot.frame_position(q, site)
        assert np.allclose(got, d.site(site).xpos, atol=1e-12, rtol=0)


def test_position_servos_say_which_limit_is_used(corpus):
    path, _ = corpus["servo_arm"]
    with pytest.warns(RobotLoadWarning, match="position servo 'actuator1': forcerange 87"):
        robot = load_robot(path, end_effector="tcp")
    assert "ctrlrange" not in robot.limit_sources["joint4"]
    assert "forcerange 12" in robot.describe()
    # the gripper's tendon and equality couple the locked fingers only: accepted
    assert robot.locked_joints == ("finger_joint1", "finger_joint2")


def test_couplings_of_moving_joints_are_refused_with_a_remedy_that_works(corpus):
    path, _ = corpus["servo_arm"]
    with pytest.raises(UnsupportedModelError) as info:
        _load(path, lock_grippers=False)
    message = str(info.value)
    assert "tendon 'split'" in message and "finger_joint2" in message
    assert "locked_joints=['finger_joint1', 'finger_joint2']" in message
    robot = _load(path, lock_grippers=False, locked_joints=["finger_joint1", "finger_joint2"])
    assert robot.nv == 4


@pytest.mark.parametrize("name", NAMES)
def test_mujoco_plant_from_the_file_and_from_the_robot(name, corpus, tmp_path, monkeypatch):
    path, limits = corpus[name]
    monkeypatch.chdir(tmp_path)
    robot = _load(path)
    from_file = MujocoPlant.from_mjcf(path, robot=robot)
    from_robot = MujocoPlant(robot)
    assert np.array_equal(from_file.torque_limits, limits)
    q = robot.configuration(np.clip(np.full(robot.nv, 0.3), robot.lower_limits, robot.upper_limits))
    v = np.linspace(-0.5, 0.5, robot.nv)
    M = pin.crba(robot.model, robot.model.createData(), q)
    M = np.triu(M) + np.triu(M, 1).T
    b = pin.rnea(robot.model, robot.model.createData(), q, v, np.zeros(robot.nv))
    assert np.abs(from_robot.mass_matrix(q) - M).max() <= TOLERANCE * np.abs(M).max()
    assert np.abs(from_file.mass_matrix(q) - M).max() <= TOLERANCE * np.abs(M).max()
    assert np.abs(from_file.bias_forces(q, v) - b).max() <= TOLERANCE * np.abs(b).max()
    # a servo is turned off, its joint driven by lumptrack's torque: M a + b + damping = τ
    tau = np.linspace(-3.0, 3.0, robot.nv)
    plant = MujocoPlant.from_mjcf(path, robot=robot, damping=0.0, joint_limits=False)
    _, _, a0 = plant.step(0.0, q, v, tau, 1e-3)
    assert np.allclose(M @ a0 + b, tau, atol=1e-8)


def test_a_closed_loop_tracks_on_the_scene_in_mujoco(corpus):
    from lumptrack.control.controllers import (
        RobustTrackingController,
        TrackingGains,
        nominal_diagonal_A_e,
    )
    from lumptrack.control.estimator import EstimatorGains
    from lumptrack.references.trajectories import SinusoidalJointReference
    from lumptrack.sim.metrics import tracking_metrics
    from lumptrack.sim.simulate import simulate

    path, _ = corpus["scene"]
    robot = _load(path)
    home = np.array([0.2, 0.4, 0.6, 0.0])
    plant = MujocoPlant.from_mjcf(path, robot=robot, substeps=2)
    ref = SinusoidalJointReference(robot, [np.full(4, 0.1)], [np.full(4, 1.5)], center=home)
    ctrl = RobustTrackingController(
        robot, A_e=nominal_diagonal_A_e(robot, robot.configuration(home)),
        estimator_gains=EstimatorGains(400.0), tracking_gains=TrackingGains.from_bandwidth(10.0),
        Ts=1e-3,
    )  # fmt: skip
    run = simulate(plant, ctrl, ref, duration=1.5, q0=robot.configuration(home))
    error = tracking_metrics(run, robot, transient=1.0).rms_joint_error.max()
    assert error < 0.02, error


def test_mjcf_without_the_mujoco_extra_names_it(corpus, monkeypatch):
    import sys

    from lumptrack.errors import MissingDependencyError

    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now fails
    with pytest.raises(MissingDependencyError, match=r"pip install lumptrack\[mujoco\]"):
        load_robot(corpus["motor_arm"][0])


def test_every_geom_mujoco_compiles_is_drawn_and_a_saved_run_renders(corpus, tmp_path):
    from lumptrack.errors import MissingMeshWarning
    from lumptrack.sim.plant import Plant
    from lumptrack.sim.simulate import SimulationResult, simulate
    from lumptrack.viz import write_snapshot

    path, _ = corpus["scene"]
    robot = _load(path, end_effector="tcp")
    m = mujoco.MjModel.from_xml_path(str(path))
    robot_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
    visual = robot.geometry("visual")
    assert visual.ngeoms == len(robot_geoms)  # the mesh, the fingers, both of the scene's
    assert any(type(o.geometry).__name__.startswith("BVH") for o in visual.geometryObjects)
    two = _load(corpus["two_arms"][0])
    assert {o.parentJoint for o in two.geometry("visual").geometryObjects} == {1, 2, 3, 4}
    from lumptrack.control.controllers import ComputedTorqueController, TrackingGains
    from lumptrack.references.trajectories import SinusoidalJointReference

    ref = SinusoidalJointReference(robot, [np.full(4, 0.1)], [np.full(4, 1.0)])
    run = simulate(
        Plant(robot),
        ComputedTorqueController(robot, tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3),
        ref,
        duration=0.2,
    )
    saved = run.save(tmp_path / "run.npz")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RobotLoadWarning)  # the servos' limits, said again
        warnings.simplefilter("error", MissingMeshWarning)  # nothing drawn as a stand-in
        out = write_snapshot(SimulationResult.load(saved), tmp_path / "scene.html")
    assert out.stat().st_size > 10_000
