"""MuJoCo as a second, independent plant: the two engines cross-checked.

On every arm below, MuJoCo's mass matrix and bias forces (read from the same URDF by
MuJoCo's own importer) agree with Pinocchio's to 1e-8 relative at random states, and a
replayed torque sequence integrated by both engines with RK4 at 1 ms stays within 1e-6
rad over 2 s. The differences by construction (URDF ``<dynamics>``, armature, fused fixed
bodies, continuous joints, the saved MJCF's precision) are tested one by one.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is optional: pip install 'lumptrack[mujoco]'")

from lumptrack import MujocoPlant  # noqa: E402
from lumptrack.errors import RobotModelError, SettingsError, UnsupportedJointError  # noqa: E402
from lumptrack.sim.batch import BatchCase, simulate_batch  # noqa: E402
from lumptrack.sim.disturbances import SinusoidalDisturbance  # noqa: E402
from lumptrack.sim.mujoco_plant import mujoco_urdf, robot_from_mjcf  # noqa: E402
from lumptrack.sim.plant import ModelChange, Payload, Plant, perturbed_model  # noqa: E402
from lumptrack.studies.mujoco_study import dynamics_agreement, trajectory_agreement  # noqa: E402

from conftest import robot  # noqa: E402

DATA = Path(__file__).parent / "data"
ARMS = ("rr", "ur5", "panda", "kinova", "xarm7", "z1", "so101")
"""The RR arm, the UR5, the Panda, the Kinova (3 continuous joints), two 7-DOF arms
(Panda, xArm7) and two more."""
DYNAMICS_TOLERANCE = 1e-8  # relative
TRAJECTORY_TOLERANCE = 1e-6  # [rad] over 2 s


@cache
def plant(name: str) -> MujocoPlant:
    return MujocoPlant(robot(name), joint_limits=False, substeps=1, torque_limits=np.inf)


def _full(M: np.ndarray) -> np.ndarray:
    return np.triu(M) + np.triu(M, 1).T


def _random_state(r, rng):
    theta = rng.uniform(-np.pi, np.pi, r.nv)
    return r.configuration(theta), rng.normal(scale=2.0, size=r.nv)


# -- cross-validation --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ARMS)
def test_mass_matrix_and_bias_forces_agree_with_pinocchio(name):
    worst_M, worst_b = dynamics_agreement(robot(name), plant(name))
    assert worst_M < DYNAMICS_TOLERANCE, worst_M
    assert worst_b < DYNAMICS_TOLERANCE, worst_b


@pytest.mark.parametrize("name", ARMS)
def test_both_engines_integrate_one_torque_sequence_alike(name):
    assert trajectory_agreement(robot(name), plant(name)) < TRAJECTORY_TOLERANCE


def test_the_acceleration_at_the_sample_is_the_forward_dynamics():
    r, p = robot("panda"), plant("panda")
    q, v = _random_state(r, np.random.default_rng(1))
    tau = np.linspace(-5, 5, r.nv)
    _, _, a0 = p.step(0.0, q, v, tau, 1e-3)
    expected = pin.aba(r.model, r.model.createData(), q, v, tau)
    assert np.allclose(a0, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())


# -- differences by construction ---------------------------------------------------------------


def test_urdf_dynamics_that_pinocchio_ignores_are_zeroed_unless_asked():
    # The xArm7 URDF has <dynamics damping="10" friction="1"/>: MuJoCo reads them.
    r = robot("xarm7")
    default = MujocoPlant(r).mujoco_model()
    kept = MujocoPlant(r, urdf_dynamics=True).mujoco_model()
    assert np.all(default.dof_damping == 0) and np.all(default.dof_frictionloss == 0)
    assert kept.dof_damping.max() == 10.0 and kept.dof_frictionloss.max() == 1.0


def test_armature_adds_exactly_to_the_diagonal():
    r = robot("ur5")
    armature = np.linspace(0.05, 0.3, r.nv)
    p = MujocoPlant(r, armature=armature)
    q, _ = _random_state(r, np.random.default_rng(2))
    M = _full(pin.crba(r.model, r.model.createData(), q))
    assert np.allclose(p.mass_matrix(q) - M, np.diag(armature), rtol=0, atol=1e-12)


def test_fixed_links_are_fused_into_their_moving_body_with_the_same_dynamics():
    # The Panda URDF has fixed links (hand, tcp, link8) and locked fingers: MuJoCo merges
    # them into link7, Pinocchio into joint 7's inertia; M agrees (tested above).
    m = plant("panda").mujoco_model()
    names = [m.body(b).name for b in range(m.nbody)]
    assert "panda_hand" not in names and "panda_leftfinger" not in names
    assert m.nv == 7


def test_continuous_joints_map_to_unbounded_hinge_angles():
    r, p = robot("kinova"), plant("kinova")
    assert r.nq == 9 and r.nv == 6  # three (cos, sin) pairs
    theta = np.array([3.5, 2.9, 1.3, -4.0, 1.4, 7.0])  # beyond ±π on the continuous ones
    q = r.configuration(theta)
    qpos = p.to_mujoco(q)
    continuous = np.array([j.kind == "continuous" for j in r.joints])
    wrapped = np.angle(np.exp(1j * theta))
    assert np.allclose(qpos[continuous], wrapped[continuous], atol=1e-12)
    assert np.allclose(p.from_mujoco(qpos), q, atol=1e-12)


def _disturbed_gap(substeps: int) -> float:
    r = robot("rr")
    disturbance = SinusoidalDisturbance(amplitude=np.array([8.0, 7.0]), frequency=20.0)
    mj = MujocoPlant(r, disturbance=disturbance, substeps=substeps, joint_limits=False)
    pn = Plant(r, disturbance=disturbance, substeps=substeps)
    q, v = r.home(), np.zeros(2)
    q_mj, v_mj = q.copy(), v.copy()
    tau = pin.computeGeneralizedGravity(r.model, r.model.createData(), q)
    for k in range(200):
        q, v, _ = pn.step(k * 1e-3, q, v, tau, 1e-3)
        q_mj, v_mj, _ = mj.step(k * 1e-3, q_mj, v_mj, tau, 1e-3)
    return float(np.abs(q - q_mj).max())


def test_a_time_varying_disturbance_enters_each_step_as_its_simpson_mean():
    # MuJoCo holds an applied force over a step, so τ_d enters as its Simpson mean
    # over the substep; Pinocchio's plant samples it at the RK4 stage times. The two
    # then differ at second order in the substep: halving it quarters the gap.
    coarse, fine = _disturbed_gap(1), _disturbed_gap(2)
    assert coarse < 1e-4 and 3.5 < coarse / fine < 4.5, (coarse, fine)


# -- options -----------------------------------------------------------------------------------


def test_damping_and_frictionloss_act_as_their_physics_says():
    r = robot("rr")
    q = r.home()
    gravity = pin.computeGeneralizedGravity(r.model, r.model.createData(), q)
    M = _full(pin.crba(r.model, r.model.createData(), q))
    v = np.array([0.5, -1.0])
    damped = MujocoPlant(r, damping=[0.3, 0.2], joint_limits=False)
    free = MujocoPlant(r, joint_limits=False)
    _, _, a_damped = damped.step(0.0, q, v, gravity, 1e-3)
    _, _, a_free = free.step(0.0, q, v, gravity, 1e-3)
    assert np.allclose(M @ (a_free - a_damped), [0.15, -0.2], atol=1e-9)
    # Dry friction: a torque below the frictionloss leaves the arm nearly at rest (MuJoCo's
    # friction is a soft constraint: it creeps, a few % of the free motion here).
    sticky = MujocoPlant(r, frictionloss=[2.0, 2.0], joint_limits=False)
    qs, vs = q.copy(), np.zeros(2)
    for k in range(100):
        qs, vs, _ = sticky.step(k * 1e-3, qs, vs, gravity + 1.0, 1e-3)
    qf, vf = q.copy(), np.zeros(2)
    for k in range(100):
        qf, vf, _ = free.step(k * 1e-3, qf, vf, gravity + 1.0, 1e-3)
    assert np.abs(qs - q).max() < 0.1 * np.abs(qf - q).max()


def test_joint_limits_are_constraints_that_can_be_switched_off():
    r = robot("ur5")
    upper = r.upper_limits[1]
    theta = r.home_theta.copy()
    theta[1] = upper - 0.01
    q = r.configuration(theta)
    v = np.zeros(r.nv)
    v[1] = 2.0
    gravity = pin.computeGeneralizedGravity(r.model, r.model.createData(), q)
    ends = {}
    for limits in (True, False):
        p = MujocoPlant(r, joint_limits=limits)
        qk, vk = q.copy(), v.copy()
        for k in range(200):
            qk, vk, _ = p.step(k * 1e-3, qk, vk, gravity, 1e-3)
        ends[limits] = qk[1]
    assert ends[False] > upper + 0.2  # free: sails through the limit
    assert ends[True] < upper + 0.02  # constrained: MuJoCo's soft limit stops it


def test_contacts_keep_collision_primitives_without_changing_the_inertia():
    r = robot("panda")
    off, on = MujocoPlant(r), MujocoPlant(r, contacts=True)
    flag = mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert off.mujoco_model().ngeom == 0 and off.mujoco_model().opt.disableflags & flag
    assert on.mujoco_model().ngeom > 0 and not on.mujoco_model().opt.disableflags & flag
    q, _ = _random_state(r, np.random.default_rng(4))
    assert np.array_equal(on.mass_matrix(q), off.mass_matrix(q))  # geoms carry no inertia


def test_torque_limits_saturate_the_command():
    r = robot("rr")
    p = MujocoPlant(r, torque_limits=[1.0, 0.5], joint_limits=False)
    q = r.home()
    _, _, a_sat = p.step(0.0, q, np.zeros(2), np.array([50.0, -50.0]), 1e-3)
    _, _, a_lim = p.step(0.0, q, np.zeros(2), np.array([1.0, -0.5]), 1e-3)
    assert np.array_equal(a_sat, a_lim)


def test_a_payload_change_switches_the_true_model():
    r = robot("ur5")
    loaded = perturbed_model(r, payloads=[Payload("tool0", 2.0, (0.0, 0.0, 0.05))])
    heavier = perturbed_model(r, mass_scale=1.2)
    p = MujocoPlant(r, model=heavier, changes=[ModelChange(1.0, loaded)])
    q, v = _random_state(r, np.random.default_rng(3))
    for t, model in ((0.5, heavier), (1.5, loaded)):
        M = _full(pin.crba(model, model.createData(), q))
        b = pin.rnea(model, model.createData(), q, v, np.zeros(r.nv))
        assert np.abs(p.mass_matrix(q, t) - M).max() < 1e-10 * np.abs(M).max()
        assert np.abs(p.bias_forces(q, v, t) - b).max() < 1e-10 * np.abs(b).max()
        assert p.model_at(t) is model


def test_the_plant_is_immutable():
    p = MujocoPlant(robot("rr"))
    with pytest.raises(SettingsError, match="immutable"):
        p.damping = np.ones(2)


def test_the_integrator_is_selectable_and_rk4_by_default():
    r = robot("rr")
    assert MujocoPlant(r).mujoco_model().opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    euler = MujocoPlant(r, integrator="euler")
    assert euler.mujoco_model().opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    with pytest.raises(SettingsError, match="integrator"):
        MujocoPlant(r, integrator="leapfrog")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"armature": -1.0}, "armature"),
        ({"damping": [1.0, 2.0, 3.0]}, "damping"),
        ({"frictionloss": {"elbow": 1.0}}, "unknown joints"),
        ({"substeps": 0}, "substeps"),
        ({"torque_limits": [1.0, -1.0]}, "torque_limits"),
    ],
)
def test_bad_options_are_refused_by_name(kwargs, match):
    with pytest.raises(SettingsError, match=match):
        MujocoPlant(robot("rr"), **kwargs)


def test_the_batch_mode_refuses_a_mujoco_plant_by_type():
    from lumptrack.control.controllers import (
        RobustTrackingController,
        TrackingGains,
        nominal_diagonal_A_e,
    )
    from lumptrack.control.estimator import EstimatorGains
    from lumptrack.references.trajectories import SinusoidalJointReference

    r = robot("rr")
    ctrl = RobustTrackingController(
        r, A_e=nominal_diagonal_A_e(r, r.home()), estimator_gains=EstimatorGains(400.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3,
    )  # fmt: skip
    ref = SinusoidalJointReference(r, [[0.1, 0.1]], [[1.0, 1.0]], center=r.home_theta)
    cases = [BatchCase(Plant(r), ctrl, ref), BatchCase(MujocoPlant(r), ctrl, ref)]
    with pytest.raises(SettingsError, match="MujocoPlant"):
        simulate_batch(cases, duration=0.01)


# -- refused or repaired by name ---------------------------------------------------------------


def test_an_inertia_mujoco_reads_differently_is_refused_by_link_or_repaired():
    r = robot("rr")
    xml = mujoco_urdf(r).replace('mass value="0.341"', 'mass value="0.5"')
    assert xml != mujoco_urdf(r)
    with pytest.raises(RobotModelError, match="link 'link2'.*joint 'joint2'"):
        MujocoPlant(r, mjcf=xml)
    repaired = MujocoPlant(r, mjcf=xml, repair_inertias=True, joint_limits=False)
    assert repaired.repaired_links == ["link2"]
    q = r.configuration([0.3, -0.7])
    M = _full(pin.crba(r.model, r.model.createData(), q))
    assert np.allclose(repaired.mass_matrix(q), M, rtol=1e-12, atol=1e-15)


def test_a_urdf_inertia_too_small_for_mujoco_is_refused_by_link_or_repaired(tmp_path):
    # Pinocchio accepts a link inertia of 1e-18 kg·m²; MuJoCo's compiler refuses it.
    import re

    from lumptrack.model.robots import load_robot

    xml = re.sub(
        r'(<link name="link2".*?<inertia )[^/]*',
        lambda m: m.group(1) + 'ixx="1e-18" iyy="1e-18" izz="1e-18" ixy="0" ixz="0" iyz="0"',
        robot("rr").urdf_xml, count=1, flags=re.S,
    )  # fmt: skip
    path = tmp_path / "tiny.urdf"
    path.write_text(xml)
    r = load_robot(path, end_effector="tip")
    with pytest.raises(RobotModelError, match="link2.*repair_inertias=True"):
        MujocoPlant(r)
    repaired = MujocoPlant(r, repair_inertias=True, joint_limits=False)
    assert repaired.repaired_links == ["link2"]
    q = r.configuration([0.3, -0.7])
    M = _full(pin.crba(r.model, r.model.createData(), q))
    assert np.allclose(repaired.mass_matrix(q), M, rtol=1e-12, atol=1e-15)
    assert np.all(np.isfinite(repaired.step(0.0, q, np.zeros(2), np.zeros(2), 1e-3)[0]))


def test_an_axis_mujoco_reads_differently_is_refused_by_joint():
    r = robot("rr")
    root = ET.fromstring(mujoco_urdf(r))
    for joint in root.iter("joint"):
        if joint.get("name") == "joint2":
            joint.find("axis").set("xyz", "0 1 0")  # flipped against the robot's
    with pytest.raises(RobotModelError, match="joint 'joint2' turns"):
        MujocoPlant(r, mjcf=ET.tostring(root, encoding="unicode"))


# -- MJCF --------------------------------------------------------------------------------------


def save_mjcf_from_urdf(name: str, folder: Path) -> Path:
    """MJCF written by MuJoCo's own compiler (mj_saveLastXML) from a registry URDF."""
    xml = mujoco_urdf(robot(name)).replace('fusestatic="true"', 'fusestatic="false"')
    model = mujoco.MjModel.from_xml_string(xml)
    path = folder / f"{name}.xml"
    mujoco.mj_saveLastXML(str(path), model)
    return path


@pytest.mark.filterwarnings("ignore::lumptrack.errors.EndEffectorWarning")  # chosen, said
@pytest.mark.parametrize("name", ["rr", "ur5", "kinova", "panda", "xarm7"])
def test_mjcf_saved_by_mujoco_loads_in_lumptrack_and_runs_on_both_engines(name, tmp_path):
    from lumptrack.control.controllers import (
        RobustTrackingController,
        TrackingGains,
        nominal_diagonal_A_e,
    )
    from lumptrack.control.estimator import EstimatorGains
    from lumptrack.references.trajectories import SinusoidalJointReference
    from lumptrack.sim.metrics import tracking_metrics
    from lumptrack.sim.simulate import simulate

    urdf_robot = robot(name)
    path = save_mjcf_from_urdf(name, tmp_path)
    r = robot_from_mjcf(path)
    assert r.joint_names == urdf_robot.joint_names
    theta = urdf_robot.home_theta + 0.2
    M_urdf = _full(pin.crba(urdf_robot.model, urdf_robot.model.createData(),
                            urdf_robot.configuration(theta)))  # fmt: skip
    q = r.configuration(theta)
    M_mjcf = _full(pin.crba(r.model, r.model.createData(), q))
    # mj_saveLastXML prints 6 significant digits: the saved model is the URDF's to ~1e-6.
    assert np.abs(M_mjcf - M_urdf).max() < 1e-5 * np.abs(M_urdf).max()
    p = MujocoPlant.from_mjcf(path, robot=r, damping=0.0, frictionloss=0.0)
    assert np.abs(p.mass_matrix(q) - M_mjcf).max() < DYNAMICS_TOLERANCE * np.abs(M_mjcf).max()
    # The robust controller tracks on both engines alike.
    home = urdf_robot.home_theta  # the registry's pose (the MJCF has none)
    ref = SinusoidalJointReference(r, [np.full(r.nv, 0.1)], [np.full(r.nv, 1.5)], center=home)
    A_e = nominal_diagonal_A_e(r, r.configuration(home))
    runs = []
    engines = (
        Plant(r, substeps=1),
        MujocoPlant.from_mjcf(
            path, robot=r, substeps=1, damping=0.0, frictionloss=0.0, joint_limits=False
        ),
    )
    for engine in engines:
        ctrl = RobustTrackingController(
            r, A_e=A_e, estimator_gains=EstimatorGains(400.0),
            tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3,
        )  # fmt: skip
        runs.append(simulate(engine, ctrl, ref, duration=1.5, q0=r.configuration(home)))
    errors = [tracking_metrics(run, r, transient=1.0).rms_joint_error.max() for run in runs]
    assert max(errors) < 0.05, errors
    assert np.abs(runs[0].q - runs[1].q).max() < 1e-6


@pytest.mark.filterwarnings("ignore::lumptrack.errors.EndEffectorWarning")  # chosen, said
def test_a_hand_written_mjcf_arm_with_geared_motors_and_armature():
    path = DATA / "geared_arm.xml"
    r = robot_from_mjcf(path)
    p = MujocoPlant.from_mjcf(path, robot=r)
    assert np.allclose(p.armature, [0.05, 0.08, 0.05]) and np.allclose(p.damping, 0.2)
    # Joint torque limits = gear × control range.
    assert np.allclose(p.torque_limits, [40.0, 60.0, 25.0])
    q, v = r.configuration([0.2, 0.3, -0.4]), np.array([0.5, -0.2, 0.1])
    # Pinocchio's MJCF reader keeps the armature too: M agrees, armature included.
    M = _full(pin.crba(r.model, r.model.createData(), q))
    assert np.allclose(np.diag(p.mass_matrix(q) - M), 0.0, atol=1e-12)
    assert np.diag(p.mass_matrix(q))[1] > 0.08
    # A joint torque τ is sent to the motors as ctrl = τ / gear: the dynamics see τ.
    tau = np.array([10.0, -20.0, 5.0])
    _, _, a0 = p.step(0.0, q, v, tau, 1e-3)
    b = pin.rnea(r.model, r.model.createData(), q, v, np.zeros(3)) + 0.2 * v
    assert np.allclose(M @ a0 + b, tau, atol=1e-9)
    # And on the Pinocchio plant the same step (armature in ABA, damping as friction).
    from lumptrack.sim.friction import JointFriction

    pn = Plant(r, friction=JointFriction(0.2, 0.0, 1.0, 0.0, 1.0), substeps=4)
    q_mj, v_mj, _ = p.step(0.0, q, v, tau, 1e-3)
    q_pn, v_pn, _ = pn.step(0.0, q, v, tau, 1e-3)
    assert np.abs(q_mj - q_pn).max() < 1e-12 and np.abs(v_mj - v_pn).max() < 1e-9


MJCF_BAD = {
    "floating base": (
        '<body name="b"><freejoint name="float"/><inertial pos="0 0 0" mass="1" '
        'diaginertia="0.1 0.1 0.1"/></body>',
        UnsupportedJointError,
        "joint 'float' of body 'b' is a free joint",
    ),
    "ball joint": (
        '<body name="b"><joint name="shoulder_ball" type="ball"/><inertial pos="0 0 0" '
        'mass="1" diaginertia="0.1 0.1 0.1"/></body>',
        UnsupportedJointError,
        "joint 'shoulder_ball' is of type Spherical.*lock it",
    ),
    "tendon": (
        '<body name="b"><joint name="j1" axis="0 1 0"/><inertial pos="0 0 0" mass="1" '
        'diaginertia="0.1 0.1 0.1"/><body name="c"><joint name="j2" axis="0 1 0"/>'
        '<inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/></body></body>'
        '</worldbody><tendon><fixed name="coupler"><joint joint="j1" coef="1"/>'
        '<joint joint="j2" coef="-1"/></fixed></tendon><worldbody>',
        RobotModelError,
        "tendon.*coupler",
    ),
    "equality": (
        '<body name="b"><joint name="j1" axis="0 1 0"/><inertial pos="0 0 0" mass="1" '
        'diaginertia="0.1 0.1 0.1"/><body name="c"><joint name="j2" axis="0 1 0"/>'
        '<inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/></body></body>'
        '</worldbody><equality><joint name="mimic" joint1="j1" joint2="j2"/></equality>'
        "<worldbody>",
        RobotModelError,
        "equality.*mimic",
    ),
}


@pytest.mark.parametrize("case", sorted(MJCF_BAD))
def test_mjcf_lumptrack_does_not_control_is_refused_by_name(case, tmp_path):
    body, error, match = MJCF_BAD[case]
    path = tmp_path / "bad.xml"
    path.write_text(f"<mujoco><worldbody>{body}</worldbody></mujoco>")
    with pytest.raises(error, match=match):
        MujocoPlant.from_mjcf(path)
    with pytest.raises(error, match=match):
        robot_from_mjcf(path)


def test_a_missing_or_broken_mjcf_is_refused(tmp_path):
    with pytest.raises(RobotModelError, match="does not exist"):
        MujocoPlant.from_mjcf(tmp_path / "none.xml")
    path = tmp_path / "broken.xml"
    path.write_text("<mujoco><worldbody><body><joint type='hinge'/></body></mujoco>")
    with pytest.raises(RobotModelError, match="MuJoCo cannot compile"):
        MujocoPlant.from_mjcf(path)


def test_a_run_diverging_on_mujoco_is_reported_like_on_pinocchio():
    import warnings

    from lumptrack.control.controllers import (
        RobustTrackingController,
        TrackingGains,
        nominal_diagonal_A_e,
    )
    from lumptrack.control.estimator import EstimatorGains
    from lumptrack.errors import SimulationDivergedError
    from lumptrack.references.trajectories import SinusoidalJointReference
    from lumptrack.sim.simulate import simulate

    r = robot("rr")
    with warnings.catch_warnings():  # the design is unstable on purpose (A_e 20× too small)
        warnings.simplefilter("ignore")
        ctrl = RobustTrackingController(
            r, A_e=0.05 * nominal_diagonal_A_e(r), estimator_gains=EstimatorGains(20000.0),
            tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3,
        )  # fmt: skip
    ref = SinusoidalJointReference(r, [[0.1, 0.1]], [[1.0, 1.0]], center=r.home_theta)
    plant = MujocoPlant(r, torque_limits=np.inf, joint_limits=False)
    # λ·Ts = 20 is beyond the sampled limit: λ is named first, and no gain-ratio window
    # exists to blame A_e against (the diagnosis orders its evidence, see sim.diagnosis)
    with pytest.raises(
        SimulationDivergedError, match="joint 'joint2'.*likely cause: λ limit"
    ) as info:
        simulate(plant, ctrl, ref, duration=1.0)
    assert 0 < info.value.time < 1.0
