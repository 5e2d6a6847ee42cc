r"""The true plant on MuJoCo: a physics engine lumptrack did not write.

:class:`MujocoPlant` steps the same robot with MuJoCo instead of Pinocchio's ABA. It has
what lumptrack's :class:`~lumptrack.sim.plant.Plant` has (a true model that may differ
from the nominal one, payload changes, disturbances, torque limits) and the drive effects
MuJoCo models natively: rotor inertia reflected through the gear (``armature``, added to
the diagonal of M), viscous joint ``damping``, dry friction as a constraint
(``frictionloss``), joint-limit constraints and contacts.

It is built from a lumptrack :class:`~lumptrack.model.robots.Robot` (the same URDF,
through MuJoCo's own URDF importer) or from an MJCF file (:meth:`MujocoPlant.from_mjcf`),
and honours the plant contract of :func:`~lumptrack.sim.simulate.simulate`:
``step(t, q, v, tau, dt)`` with lumptrack's configuration convention.

What MuJoCo reads differently from Pinocchio, and what this module does about it:

- *Meshes*: visual elements and mesh collision geometry are removed before the import
  (the dynamics come from the ``<inertial>`` elements; MuJoCo would otherwise need the
  mesh files). Collision primitives (box, cylinder, sphere) are kept for ``contacts``.
- *Fixed joints*: MuJoCo merges bodies joined by fixed joints (``fusestatic``), as
  Pinocchio merges their inertias into the parent joint; locked joints become fixed
  joints at their locked position first.
- *URDF ``<dynamics damping friction>``*: MuJoCo imports them as damping and
  frictionloss, Pinocchio ignores them. They are zeroed unless ``urdf_dynamics=True``, so
  that only the options given here act.
- *Continuous joints*: Pinocchio's configuration holds ``(cos θ, sin θ)``, MuJoCo's an
  unbounded hinge angle θ; the plant converts both ways (exactly: SO(2) is abelian).
- *Inertias and axes*: after the import every moving body's mass, centre of mass and
  rotational inertia, and every joint axis in the world at the neutral pose, are compared
  with Pinocchio's. A mismatch is refused with the link or joint named (or, for
  inertias, ``repair_inertias=True`` writes Pinocchio's values into MuJoCo).
- *Time-varying disturbances*: MuJoCo holds an applied force over an integrator step, so
  τ_d enters each substep as its Simpson mean over the substep (the RK4 quadrature of a
  force that depends on time only); Pinocchio's plant samples it at the stage times.
- *The recorded friction* (``result.friction``) is the viscous damping torque; the
  frictionloss and limit forces are constraint forces MuJoCo solves for and are not in it.

Joint order is mapped by name; the M(q) and bias-force agreement with Pinocchio is
tested in ``tests/test_mujoco_plant.py`` and reported in the user guide (docs/guide/mujoco.md).
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from lumptrack import _kernels as kernels
from lumptrack.errors import RobotModelError, SettingsError, UnsupportedJointError
from lumptrack.model.configuration import ConfigurationSpace
from lumptrack.model.mimic import fix_joint as _fix_joint
from lumptrack.model.mimic import has_mimic
from lumptrack.model.mjcf import compile_mjcf, couplings, joint_torque_limits
from lumptrack.model.robots import Robot
from lumptrack.sim._mujoco_loop import simpson_forcing
from lumptrack.sim.disturbances import Disturbance, NoDisturbance
from lumptrack.sim.friction import JointFriction
from lumptrack.sim.plant import ModelChange, SampledPlant

INTEGRATORS = {
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
"""Integrators accepted by :class:`MujocoPlant` (RK4 compares like with like)."""

INERTIA_TOLERANCE = 1e-9
"""Relative mismatch of a body's mass, centre of mass or inertia between MuJoCo's import
and Pinocchio's model above which the body is refused (or repaired)."""

AXIS_TOLERANCE = 1e-9
"""Mismatch of a joint axis in the world at the neutral pose [unit vector] above which
the joint is refused."""

_KIND_OF_MJ_JOINT = {
    mujoco.mjtJoint.mjJNT_HINGE: "hinge",
    mujoco.mjtJoint.mjJNT_SLIDE: "slide",
    mujoco.mjtJoint.mjJNT_BALL: "ball",
    mujoco.mjtJoint.mjJNT_FREE: "free",
}


# -- MuJoCo model from a lumptrack robot -------------------------------------------------------


def mujoco_urdf(robot: Robot, *, keep_collision: bool = False) -> str:
    """The robot's URDF prepared for MuJoCo's importer (see the module docstring).

    Args:
        robot: A robot loaded from a URDF.
        keep_collision: Keep collision primitives (box, cylinder, sphere) for contacts.

    Returns:
        URDF text: visuals and meshes removed, locked joints fixed at their position, and
        a ``<mujoco><compiler .../></mujoco>`` element.
    """
    root = ET.fromstring(robot.urdf_xml)
    for old in root.findall("mujoco"):
        root.remove(old)
    for link in root.iter("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
        for collision in link.findall("collision"):
            geometry = collision.find("geometry")
            mesh = geometry is None or geometry.find("mesh") is not None
            if mesh or not keep_collision:
                link.remove(collision)
    locked = robot.locked_positions()
    unlimited = {j.name for j in robot.joints if j.kind == "revolute" and j.lower == -np.inf}
    for joint in root.iter("joint"):
        name = joint.get("name")
        if name in locked:
            _fix_joint(joint, locked[name])
        elif name in unlimited:  # limits lumptrack ignores (lower = upper): none for MuJoCo
            joint.set("type", "continuous")
    extension = ET.SubElement(root, "mujoco")
    ET.SubElement(
        extension,
        "compiler",
        discardvisual="true",
        fusestatic="true",
        balanceinertia="false",
        inertiafromgeom="false",
        strippath="true",
    )
    return ET.tostring(root, encoding="unicode")


def _floats(text: str | None, n: int) -> np.ndarray:
    if text is None:
        return np.zeros(n)
    return np.array([float(x) for x in text.split()])


INERTIA_BOUND = 1e-12
"""Lower bound [kg, kg·m²] MuJoCo's compiler gets with ``repair_inertias=True``: it
refuses a body whose inertia has an eigenvalue below 1e-15 that Pinocchio accepts; the
bound lets it compile, and Pinocchio's value is then written into the model."""


def _with_inertia_bounds(xml: str) -> str:
    root = ET.fromstring(xml)
    for compiler in root.iter("compiler"):
        compiler.set("boundmass", repr(INERTIA_BOUND))
        compiler.set("boundinertia", repr(INERTIA_BOUND))
    return ET.tostring(root, encoding="unicode")


def _compile(xml: str, source: str, *, urdf: bool = False) -> mujoco.MjModel:
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        hint = "fix the model or load it with a Pinocchio plant (lumptrack.Plant)"
        if urdf and "inertia" in str(exc):
            hint = (
                "MuJoCo refuses inertias Pinocchio accepts (an eigenvalue below 1e-15): fix "
                "the link's <inertial>, or pass repair_inertias=True to use Pinocchio's values"
            )
        message = " ".join(str(exc).split())
        raise RobotModelError(f"MuJoCo cannot compile '{source}': {message}; {hint}") from exc


# -- checks of what MuJoCo read ---------------------------------------------------------------


def _refuse_unsupported(m: mujoco.MjModel, source: str) -> None:
    """Refuse, by name, what lumptrack does not control.

    Floating bases, ball joints, tendons, equality constraints (those of locked joints
    are removed before, see :func:`mjcf_plant_model`) and actuators on anything but a
    joint. Servos (position, velocity, general) on a joint are accepted: lumptrack turns
    them off and applies its torque itself (see :class:`MujocoPlant`).
    """
    for j in range(m.njnt):
        kind = _KIND_OF_MJ_JOINT.get(int(m.jnt_type[j]), str(m.jnt_type[j]))
        if kind not in ("hinge", "slide"):
            name = m.joint(j).name or f"#{j}"
            hint = (
                "a floating base: lumptrack controls fixed-base arms, remove the free joint"
                if kind == "free"
                else "lumptrack controls 1-DOF hinge and slide joints only"
            )
            raise UnsupportedJointError(f"'{source}': joint '{name}' is a {kind} joint; {hint}")
    if m.ntendon:
        names = [m.tendon(i).name or f"#{i}" for i in range(m.ntendon)]
        raise RobotModelError(
            f"'{source}' has tendon(s) {names}; lumptrack controls independent joints: remove "
            "the <tendon> elements (and actuators or constraints that use them)"
        )
    if m.neq:
        names = [m.eq(i).name or f"#{i}" for i in range(m.neq)]
        raise RobotModelError(
            f"'{source}' has equality constraint(s) {names} (closed chains or coupled joints); "
            "lumptrack controls independent joints: remove the <equality> elements"
        )
    for a in range(m.nu):
        name = m.actuator(a).name or f"#{a}"
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            raise RobotModelError(
                f"'{source}': actuator '{name}' drives a tendon, site or body, not a joint; "
                "lumptrack commands joint torques: make it act on a joint or remove it"
            )


def _is_motor(m: mujoco.MjModel, a: int) -> bool:
    """A joint motor MuJoCo can be commanded through: ``ctrl = τ / gear``."""
    return bool(
        m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        and m.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE
        and m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
        and m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE
        and m.actuator_gainprm[a, 0] == 1.0
    )


def _joint_map(m: mujoco.MjModel, robot: Robot, source: str) -> list[int]:
    """MuJoCo joint id of each robot joint, in the robot's velocity order."""
    ids = []
    for joint in robot.joints:
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint.name)
        if j < 0:
            raise RobotModelError(
                f"'{source}': MuJoCo's model has no joint '{joint.name}' (it has "
                f"{[m.joint(i).name for i in range(m.njnt)]}); the two models must name "
                "the same joints"
            )
        want = "slide" if joint.kind == "prismatic" else "hinge"
        got = _KIND_OF_MJ_JOINT.get(int(m.jnt_type[j]))
        if got != want:
            raise UnsupportedJointError(
                f"'{source}': joint '{joint.name}' is {joint.kind} for Pinocchio but a {got} "
                "joint for MuJoCo"
            )
        ids.append(j)
    extra = sorted(set(range(m.njnt)) - set(ids))
    if extra:
        raise RobotModelError(
            f"'{source}': MuJoCo's model has joint(s) {[m.joint(i).name for i in extra]} that "
            f"robot '{robot.name}' does not control; lock or remove them"
        )
    return ids


def _body_inertia_in_mujoco(m: mujoco.MjModel, body: int) -> pin.Inertia:
    """The body's inertia in its own frame, as a Pinocchio ``Inertia``."""
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, m.body_iquat[body])
    rot = rot.reshape(3, 3)
    inertia = rot @ np.diag(m.body_inertia[body]) @ rot.T
    return pin.Inertia(float(m.body_mass[body]), m.body_ipos[body].copy(), inertia)


def _static_descendants(m: mujoco.MjModel, body: int) -> list[tuple[int, pin.SE3]]:
    """Bodies welded to ``body`` (no joint on the way), with their placement in it."""
    out = []
    children = {b: [] for b in range(m.nbody)}
    for b in range(1, m.nbody):
        children[int(m.body_parentid[b])].append(b)
    stack = [(c, pin.SE3.Identity()) for c in children[body]]
    while stack:
        b, parent = stack.pop()
        if m.body_jntnum[b]:
            continue
        quat = m.body_quat[b]
        local = pin.SE3(pin.Quaternion(quat[0], *quat[1:]).normalized().matrix(), m.body_pos[b])
        placement = parent * local
        out.append((b, placement))
        stack.extend((c, placement) for c in children[b])
    return out


def _composite_inertia(m: mujoco.MjModel, body: int) -> pin.Inertia:
    """The inertia of ``body`` and every body welded to it, in its frame."""
    total = _body_inertia_in_mujoco(m, body)
    for b, placement in _static_descendants(m, body):
        total = total + placement.act(_body_inertia_in_mujoco(m, b))
    return total


def _write_composite_inertia(m: mujoco.MjModel, body: int, inertia: pin.Inertia) -> None:
    """Give ``body`` the whole rigid inertia, and the bodies welded to it none."""
    for b, _ in _static_descendants(m, body):
        m.body_mass[b] = 0.0
        m.body_inertia[b] = 0.0
    _write_body_inertia(m, body, inertia)


def _write_body_inertia(m: mujoco.MjModel, body: int, inertia: pin.Inertia) -> None:
    m.body_mass[body] = inertia.mass
    m.body_ipos[body] = inertia.lever
    values, vectors = np.linalg.eigh(0.5 * (inertia.inertia + inertia.inertia.T))
    if np.linalg.det(vectors) < 0:
        vectors[:, 0] *= -1
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(vectors).reshape(-1))
    m.body_iquat[body] = quat
    m.body_inertia[body] = np.maximum(values, 0.0)


def _joint_frames_in_bodies(m: mujoco.MjModel, robot: Robot, ids: Sequence[int]) -> list[pin.SE3]:
    """Pinocchio's frame of each robot joint seen from its MuJoCo body frame.

    Both at every joint coordinate 0 (for a URDF it is the joint's position in its body:
    MuJoCo joints have no orientation; an MJCF reading may turn a joint frame).
    """
    d = mujoco.MjData(m)
    d.qpos[:] = 0.0
    mujoco.mj_kinematics(m, d)
    model = robot.model
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    frames = []
    for joint, j in zip(robot.joints, ids, strict=True):
        b = int(m.jnt_bodyid[j])
        body = pin.SE3(d.xmat[b].reshape(3, 3).copy(), d.xpos[b].copy())
        frames.append(body.actInv(data.oMi[model.getJointId(joint.name)]))
    return frames


def _close(a: np.ndarray, b: np.ndarray, scale: float, tol: float) -> bool:
    return bool(np.all(np.abs(np.asarray(a) - np.asarray(b)) <= tol * max(scale, 1e-12)))


def _check_inertias(
    m: mujoco.MjModel, robot: Robot, ids: Sequence[int], source: str, repair: bool
) -> list[str]:
    """Compare every moving body with Pinocchio's joint inertia; refuse or repair."""
    repaired = []
    model = robot.model
    frames = _joint_frames_in_bodies(m, robot, ids)
    for joint, j, frame in zip(robot.joints, ids, frames, strict=True):
        body = int(m.jnt_bodyid[j])
        want = frame.act(model.inertias[model.getJointId(joint.name)])
        got = _composite_inertia(m, body)
        mass_ok = _close(got.mass, want.mass, want.mass, INERTIA_TOLERANCE)
        com_ok = _close(got.lever, want.lever, max(np.linalg.norm(want.lever), 1e-3), 1e-9)
        rot_ok = _close(got.inertia, want.inertia, np.abs(want.inertia).max(), INERTIA_TOLERANCE)
        if mass_ok and com_ok and rot_ok:
            continue
        link = m.body(body).name
        if not repair:
            raise RobotModelError(
                f"'{source}': MuJoCo reads the inertia of link '{link}' (moved by joint "
                f"'{joint.name}') differently from Pinocchio: mass {got.mass:.6g} vs "
                f"{want.mass:.6g} kg, com {np.round(got.lever, 6).tolist()} vs "
                f"{np.round(want.lever, 6).tolist()} m, inertia diagonal "
                f"{np.round(np.diag(got.inertia), 9).tolist()} vs "
                f"{np.round(np.diag(want.inertia), 9).tolist()} kg·m² (MuJoCo clamps or "
                "balances tiny or non-physical inertias); fix the URDF's <inertial>, or pass "
                "repair_inertias=True to write Pinocchio's values into MuJoCo"
            )
        _write_composite_inertia(m, body, want)
        repaired.append(link)
    return repaired


def _check_axes(m: mujoco.MjModel, robot: Robot, ids: Sequence[int], source: str) -> None:
    """Joint axes in the world at the neutral pose must be the same for both engines."""
    d = mujoco.MjData(m)
    d.qpos[:] = 0.0  # Pinocchio's neutral: every joint coordinate 0 (not MuJoCo's ref)
    mujoco.mj_kinematics(m, d)
    model = robot.model
    data = model.createData()
    J = pin.computeJointJacobians(model, data, pin.neutral(model))
    for joint, j in zip(robot.joints, ids, strict=True):
        column = J[:, joint.idx_v]
        want = column[:3] if joint.kind == "prismatic" else column[3:]
        got = d.xaxis[j]
        if not np.allclose(got, want, atol=AXIS_TOLERANCE, rtol=0.0):
            raise RobotModelError(
                f"'{source}': joint '{joint.name}' turns (or slides) about "
                f"{np.round(got, 6).tolist()} in the world for MuJoCo but "
                f"{np.round(want, 6).tolist()} for Pinocchio at the neutral pose; the URDF's "
                "<axis> or <origin> is read differently: give a unit axis and a proper origin"
            )


# -- the plant ---------------------------------------------------------------------------------


def _per_joint(value, nv: int, what: str, names: Sequence[str]) -> np.ndarray:
    if isinstance(value, Mapping):
        unknown = set(value) - set(names)
        if unknown:
            raise SettingsError(
                f"{what} names unknown joints {sorted(unknown)}; joints are {names}"
            )
        out = np.array([float(value.get(n, 0.0)) for n in names])
    else:
        out = np.asarray(value, dtype=float)
        if out.ndim == 0:
            out = np.full(nv, float(out))
    if out.shape != (nv,) or not np.all(np.isfinite(out)) or np.any(out < 0):
        raise SettingsError(
            f"{what} must be finite and ≥ 0, one value per joint ({', '.join(names)}) or a "
            f"mapping joint → value, got {value!r}"
        )
    return out


class MujocoPlant(SampledPlant):
    """The true robot stepped by MuJoCo (see the module docstring).

    With the robust law and exact measurements :func:`~lumptrack.sim.simulate.simulate`
    runs it in a compiled loop of its own that calls MuJoCo's C API
    (:mod:`lumptrack.sim._mujoco_loop`, the same bits as the general loop); otherwise, or
    where that loop cannot run (``result.info["loop"]`` says why), in the general loop.
    It is refused by :func:`~lumptrack.sim.batch.simulate_batch`.

    Args:
        robot: Nominal robot (joint names, limits, configuration convention).
        model: True rigid body as a Pinocchio model (as :class:`~lumptrack.sim.plant.Plant`,
            e.g. from :func:`~lumptrack.sim.plant.perturbed_model`); its masses and
            inertias are written into MuJoCo. Default: the robot's nominal model.
        armature: Reflected rotor inertia per joint [kg·m² or kg], added to M's diagonal;
            a number, ``(nv,)`` or a mapping joint → value. Default (``None``): an MJCF's
            own, else 0.
        damping: Viscous joint damping [N·m·s/rad], same forms and default.
        frictionloss: Dry friction as a constraint [N·m], same forms and default.
        joint_limits: Joint-limit constraints on (MuJoCo's soft limits) or off.
        contacts: Contacts between collision primitives on or off (meshes are dropped).
        integrator: One of :data:`INTEGRATORS`; RK4 by default.
        substeps: MuJoCo steps per control period, ≥ 1.
        disturbance: External torques τ_d(t) [N·m]; default none.
        torque_limits: Symmetric actuator limits [N·m] (inf for none); default the URDF
            effort limits, or the MJCF motors' ranges.
        changes: Later switches of the true model (a payload picked up).
        urdf_dynamics: Keep the damping and friction MuJoCo reads from the URDF's
            ``<dynamics>`` (Pinocchio ignores them) instead of zeroing them.
        repair_inertias: Write Pinocchio's inertia into a body MuJoCo reads differently
            instead of refusing it (the repaired links are in :attr:`repaired_links`).
        mjcf: MJCF text to compile instead of the robot's URDF (see :meth:`from_mjcf`).

    Raises:
        RobotModelError: MuJoCo cannot compile the model, reads an inertia or axis
            differently (named), or the model has tendons, equality constraints or
            non-motor actuators.
        UnsupportedJointError: A free, ball or mismatched joint (named).
        SettingsError: A bad option value.
    """

    runs_compiled = False
    """The compiled loop steps Pinocchio's ABA only."""

    def __init__(
        self,
        robot: Robot,
        *,
        model: pin.Model | None = None,
        armature=None,
        damping=None,
        frictionloss=None,
        joint_limits: bool = True,
        contacts: bool = False,
        integrator: str = "rk4",
        substeps: int = 4,
        disturbance: Disturbance | None = None,
        torque_limits: np.ndarray | float | None = None,
        changes: Sequence[ModelChange] = (),
        urdf_dynamics: bool = False,
        repair_inertias: bool = False,
        mjcf: str | None = None,
        mjcf_path: str | Path | None = None,
    ):
        self.robot = robot
        if has_mimic(robot.model):
            raise SettingsError(
                f"robot '{robot.name}' has mimic joints that follow their leader: the MuJoCo "
                "twin does not build them yet; simulate it on lumptrack.Plant"
            )
        nv, names = robot.nv, robot.joint_names
        self.model = robot.model if model is None else model
        if self.model.nq != robot.nq or self.model.nv != nv:
            raise SettingsError(
                f"true model has nq = {self.model.nq}, nv = {self.model.nv}; robot "
                f"'{robot.name}' has nq = {robot.nq}, nv = {nv}"
            )
        if integrator not in INTEGRATORS:
            raise SettingsError(
                f"integrator must be one of {sorted(INTEGRATORS)}, got {integrator!r}"
            )
        self.integrator = integrator
        if not (np.isfinite(substeps) and int(substeps) == substeps and substeps >= 1):
            raise SettingsError(f"substeps must be an integer ≥ 1, got {substeps}")
        self.substeps = int(substeps)
        self.joint_limits = bool(joint_limits)
        self.contacts = bool(contacts)
        self.urdf_dynamics = bool(urdf_dynamics)
        self.disturbance = NoDisturbance(nv) if disturbance is None else disturbance
        probe = np.asarray(self.disturbance.torque(0.0))
        if probe.shape != (nv,):
            raise SettingsError(f"disturbance gives shape {probe.shape} at t = 0, expected ({nv},)")
        self.changes = tuple(sorted(changes, key=lambda c: c.time))
        for change in self.changes:
            if change.model.nv != nv or change.model.nq != robot.nq:
                raise SettingsError("a model change must keep the robot's joints")

        source = robot.name
        if mjcf is None and mjcf_path is None and robot.source is not None:
            if robot.source.kind == "mjcf":
                mjcf_path = robot.source.location
        if mjcf_path is not None:
            xml = ""
            base = mjcf_plant_model(mjcf_path, robot)
            source = str(mjcf_path)
        else:
            xml = mjcf if mjcf is not None else mujoco_urdf(robot, keep_collision=self.contacts)
            if repair_inertias and mjcf is None:  # let MuJoCo compile inertias it would refuse
                xml = _with_inertia_bounds(xml)
            base = _compile(xml, source, urdf=mjcf is None)
        _refuse_unsupported(base, source)
        self._jids = _joint_map(base, robot, source)
        own = mjcf is not None or mjcf_path is not None
        for key, value, field in (("armature", armature, "dof_armature"),
                                  ("damping", damping, "dof_damping"),
                                  ("frictionloss", frictionloss, "dof_frictionloss")):  # fmt: skip
            if value is None:
                value = [float(getattr(base, field)[base.jnt_dofadr[j]]) for j in self._jids]
                value = value if own else 0.0
            object.__setattr__(self, key, _per_joint(value, nv, key, names))
        self.repaired_links = _check_inertias(base, robot, self._jids, source, repair_inertias)
        _check_axes(base, robot, self._jids, source)
        self.mj_source = xml
        self._frames = _joint_frames_in_bodies(base, robot, self._jids)
        self._template = copy.deepcopy(base)
        self._qadr = np.array([base.jnt_qposadr[j] for j in self._jids])
        self._dadr = np.array([base.jnt_dofadr[j] for j in self._jids])
        self._continuous = np.array([j.kind == "continuous" for j in robot.joints])
        self._pin_q = np.array([j.idx_q for j in robot.joints])
        self._actuators, self._servos = self._actuator_map(base)
        self._gear = np.ones(nv)
        by_actuators, _ = joint_torque_limits(base)
        motor_limits = np.array([by_actuators.get(j, np.inf) for j in self._jids])
        for i, a in enumerate(self._actuators):
            if a >= 0:
                self._gear[i] = base.actuator_gear[a, 0]
        if torque_limits is None:
            torque_limits = np.minimum(robot.effort_limits, motor_limits)
        limits = np.asarray(torque_limits, dtype=float)
        if limits.ndim == 0:
            limits = np.full(nv, float(limits))
        if limits.shape != (nv,) or np.any(np.isnan(limits)) or np.any(limits <= 0):
            raise SettingsError(
                f"torque_limits must be {nv} values > 0 [N·m] (inf for none), got {limits}"
            )
        self.torque_limits = np.minimum(limits, motor_limits)  # MuJoCo clamps ctrl to its range
        motors = [i for i, a in enumerate(self._actuators) if a >= 0]
        self._motor_joints = np.array(motors, dtype=int)
        self._motor_ids = np.array([self._actuators[i] for i in motors], dtype=int)
        self._motor_gears = self._gear[self._motor_joints]
        self._direct = bool(
            base.nq == nv
            and base.nv == nv
            and not np.any(self._continuous)
            and np.array_equal(self._qadr, np.arange(nv))
            and np.array_equal(self._dadr, np.arange(nv))
        )
        self._mj = {id(mdl): self._configured(base, mdl) for mdl in self._models()}
        self._data = mujoco.MjData(base)
        self._space = ConfigurationSpace(robot.model)
        self.friction = JointFriction(
            viscous=self.damping,
            coulomb=np.zeros(nv),
            coulomb_sharpness=1.0,
            stribeck=np.zeros(nv),
            stribeck_sharpness=1.0,
        )
        self._frozen = True

    def __setattr__(self, name, value):
        if getattr(self, "_frozen", False) and not name.startswith("_"):
            raise SettingsError(
                f"MujocoPlant is immutable (its MuJoCo models are configured when it is "
                f"built): build a new MujocoPlant instead of setting {name!r}"
            )
        object.__setattr__(self, name, value)

    # -- construction helpers

    @classmethod
    def from_mjcf(cls, path, *, robot: Robot | None = None, **options) -> MujocoPlant:
        """A plant compiled from an MJCF file; the controller's robot from the same file.

        Args:
            path: The MJCF file.
            robot: The nominal robot; default Pinocchio's reading of the same MJCF
                (:func:`robot_from_mjcf`).
            **options: As :class:`MujocoPlant`. Armature, damping and frictionloss given
                here replace the MJCF's; ``None`` (the default here) keeps them.
        """
        path = Path(path).expanduser()
        if not path.is_file():
            raise RobotModelError(f"MJCF file '{path}' does not exist")
        if robot is None:
            robot = robot_from_mjcf(path)
        base = mjcf_plant_model(path, robot)
        _refuse_unsupported(base, str(path))
        ids = _joint_map(base, robot, str(path))
        for key, field in (("armature", "dof_armature"), ("damping", "dof_damping"),
                           ("frictionloss", "dof_frictionloss")):  # fmt: skip
            if options.get(key) is None:
                options[key] = np.array([getattr(base, field)[base.jnt_dofadr[j]] for j in ids])
        return cls(robot, mjcf_path=path, **options)

    def _actuator_map(self, m: mujoco.MjModel) -> tuple[list[int], list[int]]:
        """The motor commanding each joint, and the servos lumptrack turns off.

        A joint without a motor (−1), or with a servo, gets its torque in ``qfrc_applied``.
        """
        out = [-1] * self.nv
        servos = []
        driven = set()
        for a in range(m.nu):
            j = int(m.actuator_trnid[a, 0])
            i = self._jids.index(j) if j in self._jids else -1
            if i < 0:
                raise RobotModelError(
                    f"actuator '{m.actuator(a).name}' drives a joint that is not one of the "
                    f"robot's; lock the robot's joints in the same file (or remove it)"
                )
            if m.actuator_gear[a, 0] == 0:
                raise RobotModelError(f"actuator '{m.actuator(a).name}' has gear 0")
            if _is_motor(m, a) and i not in driven:
                out[i] = a
            else:
                servos.append(a)
            driven.add(i)
        for i, a in enumerate(out):  # a joint with a servo too: everything goes to qfrc
            if a >= 0 and any(int(m.actuator_trnid[s, 0]) == self._jids[i] for s in servos):
                servos.append(a)
                out[i] = -1
        return out, servos

    def _configured(self, base: mujoco.MjModel, true_model: pin.Model) -> mujoco.MjModel:
        m = copy.deepcopy(self._template)
        for a in self._servos:  # lumptrack applies the joint torque itself
            m.actuator_gainprm[a] = 0.0
            m.actuator_biasprm[a] = 0.0
        m.opt.integrator = INTEGRATORS[self.integrator]
        m.opt.gravity[:] = self.robot.model.gravity.linear
        for i, (joint, j) in enumerate(zip(self.robot.joints, self._jids, strict=True)):
            dof = m.jnt_dofadr[j]
            m.dof_armature[dof] = self.armature[i]
            if not self.urdf_dynamics or self.damping[i] or self.frictionloss[i]:
                m.dof_damping[dof] = self.damping[i]
                m.dof_frictionloss[dof] = self.frictionloss[i]
            body = int(m.jnt_bodyid[j])
            jid = true_model.getJointId(joint.name)
            _write_composite_inertia(m, body, self._frames[i].act(true_model.inertias[jid]))
        if not self.joint_limits:
            m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_LIMIT
        if not self.contacts:
            m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        mujoco.mj_setConst(m, mujoco.MjData(m))
        return m

    def _models(self) -> list[pin.Model]:
        return [self.model, *(c.model for c in self.changes)]

    # -- the plant contract: nv, space, model_at, saturate, step (SampledPlant) and
    # _advance below

    def mujoco_model(self, t: float = 0.0) -> mujoco.MjModel:
        """The configured MuJoCo model in force at ``t`` [s] (do not modify it)."""
        return self._mj[id(self.model_at(t))]

    def to_mujoco(self, q: np.ndarray) -> np.ndarray:
        """MuJoCo ``qpos`` of the robot's joints from a lumptrack configuration ``(nq,)``."""
        qpos = q[self._pin_q].copy()
        if np.any(self._continuous):
            idx = self._pin_q[self._continuous]
            qpos[self._continuous] = np.arctan2(q[idx + 1], q[idx])
        return qpos

    def from_mujoco(self, qpos: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Lumptrack configuration ``(nq,)`` from the robot joints' MuJoCo angles ``(nv,)``."""
        out = np.empty(self.robot.nq) if out is None else out
        out[self._pin_q] = qpos
        if np.any(self._continuous):
            idx = self._pin_q[self._continuous]
            angle = qpos[self._continuous]
            out[idx], out[idx + 1] = np.cos(angle), np.sin(angle)
        return out

    def mass_matrix(self, q: np.ndarray, t: float = 0.0) -> np.ndarray:
        """MuJoCo's M(q) [kg·m²] in the robot's joint order (armature included), ``(nv, nv)``."""
        m, d = self.mujoco_model(t), self._data
        self._set_state(d, q, np.zeros(self.nv))
        mujoco.mj_forward(m, d)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        return full[np.ix_(self._dadr, self._dadr)]

    def bias_forces(self, q: np.ndarray, v: np.ndarray, t: float = 0.0) -> np.ndarray:
        """MuJoCo's C(q, q̇) q̇ + G(q) [N·m] in the robot's joint order, ``(nv,)``."""
        m, d = self.mujoco_model(t), self._data
        self._set_state(d, q, v)
        mujoco.mj_forward(m, d)
        return d.qfrc_bias[self._dadr].copy()

    def _set_state(self, d: mujoco.MjData, q: np.ndarray, v: np.ndarray) -> None:
        d.qpos[self._qadr] = self.to_mujoco(q)
        d.qvel[self._dadr] = v
        d.qacc_warmstart[:] = 0.0

    def _advance(self, t, q, v, command, dt, disturbance, out, applied, speed=np.inf) -> bool:
        """:meth:`step` on checked arguments (the closed loop's own arrays).

        Writes ``out`` and the saturated torque into ``applied``; returns whether the
        command and the end state are finite with every ``|v| < speed`` (the contract of
        :meth:`RK4Stepper.period`).
        """
        finite = kernels.all_finite(command)
        if not finite:
            command = np.where(np.isfinite(command), command, 0.0)
        limits = self.torque_limits
        np.minimum(np.maximum(command, -limits, out=applied), limits, out=applied)
        m, d = self.mujoco_model(t), self._data
        m.opt.timestep = dt / self.substeps
        d.time = t
        direct = self._direct
        if direct:
            d.qpos[:] = q
            d.qvel[:] = v
        else:
            self._set_state(d, q, v)
        d.qacc_warmstart[:] = 0.0
        q1, v1, a0 = out
        forcing = np.empty((self.substeps, self.nv))
        simpson_forcing(disturbance, applied, self._motor_joints, forcing)
        motors = self._motor_joints
        if motors.size:
            d.ctrl[self._motor_ids] = applied[motors] / self._motor_gears
        dadr = self._dadr
        for i in range(self.substeps):
            if direct:
                d.qfrc_applied[:] = forcing[i]
            else:
                d.qfrc_applied[dadr] = forcing[i]
            if i == 0:
                mujoco.mj_forward(m, d)
                a0[:] = d.qacc if direct else d.qacc[dadr]
                self._integrate(m, d)
            else:
                mujoco.mj_step(m, d)
        warning = d.warning[mujoco.mjtWarning.mjWARN_BADQACC]
        if warning.number:  # MuJoCo reset the state: the run diverged
            warning.number = 0
            q1[:] = np.nan
            v1[:] = np.nan
            return False
        if direct:
            q1[:] = d.qpos
            v1[:] = d.qvel
        else:
            self.from_mujoco(d.qpos[self._qadr], q1)
            v1[:] = d.qvel[dadr]
        if not (kernels.all_finite(v1) and kernels.all_finite(q1)):
            return False
        return finite and (speed == np.inf or bool(np.abs(v1).max() < speed))

    def _compiled_loop(self, controller, sensor) -> str | None:
        """Why :func:`~lumptrack.sim.simulate.simulate` cannot run this plant compiled.

        ``None`` where it can (:mod:`lumptrack.sim._mujoco_loop`, run by
        :meth:`_compiled_run`); otherwise the reason, which the result's ``info["loop"]``
        gives.
        """
        from lumptrack.sim import _mujoco_loop as mujoco_loop

        return mujoco_loop.refusal(self, controller, sensor, MujocoPlant)

    def _compiled_run(self, controller, t, Ts, references, q0, v0, progress):
        """The periods of ``simulate`` in :mod:`lumptrack.sim._mujoco_loop` (see there)."""
        from lumptrack.sim import _mujoco_loop as mujoco_loop

        return mujoco_loop.run(self, controller, t, Ts, references, q0, v0, progress)

    def _integrate(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """The integrator's step after ``mj_forward`` (what ``mj_step`` does next)."""
        if self.integrator == "rk4":
            mujoco.mj_RungeKutta(m, d, 4)
        elif self.integrator == "euler":
            mujoco.mj_Euler(m, d)
        else:
            mujoco.mj_implicit(m, d)


# -- MJCF: the plant's model, the controller's robot --------------------------------------------


def mjcf_plant_model(path: str | Path, robot: Robot) -> mujoco.MjModel:
    """MuJoCo's model of an MJCF file with the robot's locked joints welded in place.

    The file is compiled from its path (includes, assets and ``meshdir`` resolved beside
    it, whatever the working directory). Each joint the robot locks becomes part of its
    body, placed at the locked position; tendons and equality constraints that couple
    locked joints only, actuators on them, sensors and keyframes are removed.

    Raises:
        RobotModelError: MuJoCo cannot compile the file, or a locked joint shares its body
            with another joint.
    """
    path = Path(path).expanduser()
    compiled = compile_mjcf(path)
    locked = robot.locked_positions()
    if not locked:
        return compiled
    names = {compiled.joint(j).name: j for j in range(compiled.njnt)}
    unknown = [n for n in locked if n not in names]
    if unknown:
        raise RobotModelError(
            f"'{path}' has no joint(s) {unknown} that robot '{robot.name}' locks; give the "
            "file the robot was loaded from"
        )
    spec = mujoco.MjSpec.from_file(str(path.resolve()))
    gone_tendons = set()
    for label, joints in couplings(compiled).items():
        if all(j in locked for j in joints):
            kind, name = label.split(" ", 1)
            index = {"tendon": mujoco.mjtObj.mjOBJ_TENDON, "equality": mujoco.mjtObj.mjOBJ_EQUALITY}
            element = _spec_element(spec, compiled, index[kind], name.strip("'"))
            if element is not None:
                spec.delete(element)
            if kind == "tendon":
                gone_tendons.add(mujoco.mj_name2id(compiled, index[kind], name.strip("'")))
    for a in range(compiled.nu):
        trn, target = int(compiled.actuator_trntype[a]), int(compiled.actuator_trnid[a, 0])
        on_locked = trn == mujoco.mjtTrn.mjTRN_JOINT and compiled.joint(target).name in locked
        on_gone = trn == mujoco.mjtTrn.mjTRN_TENDON and target in gone_tendons
        if on_locked or on_gone:
            spec.delete(spec.actuators[a])
    for sensor in list(spec.sensors):
        spec.delete(sensor)
    for key in list(spec.keys):
        spec.delete(key)
    for name, position in locked.items():
        j = names[name]
        b = int(compiled.jnt_bodyid[j])
        if compiled.body_jntnum[b] != 1:
            raise RobotModelError(
                f"'{path}': locked joint '{name}' shares body '{compiled.body(b).name}' with "
                "other joints; give it a body of its own"
            )
        anchor, axis = compiled.jnt_pos[j].copy(), compiled.jnt_axis[j].copy()
        move = float(position) - float(compiled.qpos0[compiled.jnt_qposadr[j]])
        if compiled.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:  # locked at neutral only
            motion = pin.SE3.Identity()
        elif compiled.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
            motion = pin.SE3(np.eye(3), axis * move)
        else:
            motion = pin.SE3(pin.exp3(axis * move), np.zeros(3))
        quat = compiled.body_quat[b]
        local = pin.SE3(pin.Quaternion(*quat).normalized().matrix(), compiled.body_pos[b])
        shift = pin.SE3(np.eye(3), anchor)
        placed = local * shift * motion * shift.inverse()
        body = spec.body(compiled.body(b).name)
        body.pos = placed.translation
        q = pin.Quaternion(placed.rotation)
        body.quat = [q.w, q.x, q.y, q.z]
        body.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
        spec.delete(spec.joint(name))
    try:
        model = spec.compile()
    except ValueError as exc:
        raise RobotModelError(
            f"MuJoCo cannot compile '{path}' with joints {sorted(locked)} locked: "
            + " ".join(str(exc).split())
        ) from exc
    return model


def _spec_element(spec, compiled: mujoco.MjModel, kind, name: str):
    if kind == mujoco.mjtObj.mjOBJ_TENDON:
        items = spec.tendons
        index = mujoco.mj_name2id(compiled, kind, name) if not name.startswith("#") else -1
        index = int(name[1:]) if name.startswith("#") else index
    else:
        items = spec.equalities
        index = int(name[1:]) if name.startswith("#") else mujoco.mj_name2id(compiled, kind, name)
    return items[index] if 0 <= index < len(items) else None


def robot_from_mjcf(path, *, end_effector: str | None = None, **options) -> Robot:
    """The controller's robot from an MJCF file: :func:`lumptrack.load_robot` on it.

    The robot is read from MuJoCo's compiled model (:mod:`lumptrack.model.mjcf`).

    Raises:
        RobotModelError, UnsupportedJointError: As :func:`lumptrack.load_robot`.
    """
    from lumptrack.model import robots

    return robots.load_robot(Path(path).expanduser(), end_effector=end_effector, **options)
