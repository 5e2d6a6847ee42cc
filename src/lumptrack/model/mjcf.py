"""MJCF robots read through MuJoCo's own compiler.

An MJCF file (or a ``scene.xml`` that includes the robot) is compiled by MuJoCo
from its path, so includes, ``<default>`` classes, assets, ``meshdir`` relative to the
file and the inertias of mesh geoms (``mass`` or ``density``) are resolved exactly as
MuJoCo resolves them. The Pinocchio model is then built from the compiled ``mjModel``:
every body (several trees under the world included), its placement, every hinge and
slide joint with its axis, anchor, reference and range, every body's inertia, the
armature, damping and dry friction of each degree of freedom, and gravity.

Torque limits are what limits a joint's torque in MuJoCo (:func:`joint_torque_limits`):
an actuator's force range (``forcerange``, from a ``<default>`` class too) or a motor's
control range times its gain, times the gear; and the joint's ``actuatorfrcrange``. A
position or velocity servo's ``ctrlrange`` is a position or speed, never a torque: a
servo without ``forcerange`` gives no limit (said by a warning).

This needs the ``mujoco`` extra; without it :func:`compile_mjcf` says so.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from lumptrack.errors import (
    MissingDependencyError,
    RobotModelError,
    UnsupportedJointError,
    UnsupportedModelError,
)

# MuJoCo's enumerations by value (mujoco is imported lazily: it is an optional extra)
_FREE, _BALL, _SLIDE, _HINGE = 0, 1, 2, 3
_TRN_JOINT = 0
_GAIN_FIXED = 0
_BIAS_NONE, _BIAS_AFFINE = 0, 1
_DYN_NONE = 0
_EQ_CONNECT, _EQ_WELD, _EQ_JOINT, _EQ_TENDON = 0, 1, 2, 3
_WRAP_JOINT = 1


def _mujoco():
    try:
        import mujoco
    except ImportError as exc:
        raise MissingDependencyError(
            "reading an MJCF file needs MuJoCo's compiler: install the extra with "
            "'pip install lumptrack[mujoco]' (or convert the robot to URDF)"
        ) from exc
    return mujoco


def compile_mjcf(path: str | Path):
    """Compile an MJCF file from its path, as MuJoCo does (includes and assets resolved).

    Args:
        path: The MJCF file (its folder is the base of relative ``meshdir``, assets and
            includes, whatever the working directory).

    Returns:
        The compiled ``mujoco.MjModel``.

    Raises:
        MissingDependencyError: The ``mujoco`` extra is not installed.
        RobotModelError: MuJoCo cannot compile the file (its reason quoted).
    """
    mujoco = _mujoco()
    path = Path(path).expanduser()
    if not path.is_file():
        raise RobotModelError(f"MJCF file '{path}' does not exist")
    try:
        return mujoco.MjModel.from_xml_path(str(path.resolve()))
    except ValueError as exc:
        message = " ".join(str(exc).split())
        raise RobotModelError(
            f"MuJoCo cannot compile '{path}': {message}; fix the model (MuJoCo's own "
            "simulate viewer shows the same error)"
        ) from exc


def _name(m, kind: str, index: int) -> str:
    return getattr(m, kind)(index).name or f"#{index}"


def _se3(pos: np.ndarray, quat: np.ndarray) -> pin.SE3:
    w, x, y, z = (float(v) for v in quat)
    return pin.SE3(pin.Quaternion(w, x, y, z).normalized().matrix(), np.array(pos, dtype=float))


def _body_inertia(m, body: int) -> pin.Inertia:
    """The body's inertia in its own frame (MuJoCo stores it in principal axes)."""
    rot = _se3(np.zeros(3), m.body_iquat[body]).rotation
    inertia = rot @ np.diag(m.body_inertia[body]) @ rot.T
    return pin.Inertia(float(m.body_mass[body]), m.body_ipos[body].copy(), inertia)


def _joint_model(kind: int, axis: np.ndarray, limited: bool):
    """Pinocchio's joint for a MuJoCo hinge or slide, and the rotation of its frame.

    Pinocchio has no unbounded joint about an arbitrary axis: such a hinge becomes an
    unbounded joint about z in a frame turned to put z on the axis.
    """
    unit = {(1.0, 0.0, 0.0): "X", (0.0, 1.0, 0.0): "Y", (0.0, 0.0, 1.0): "Z"}
    key = unit.get(tuple(float(a) for a in axis))
    if kind == _SLIDE:
        if key is not None:
            return getattr(pin, f"JointModelP{key}")(), np.eye(3)
        return pin.JointModelPrismaticUnaligned(axis), np.eye(3)
    if not limited:  # an unlimited hinge: continuous, as a URDF would say
        if key is not None:
            return getattr(pin, f"JointModelRUB{key}")(), np.eye(3)
        align = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), axis).matrix()
        return pin.JointModelRUBZ(), align
    if key is not None:
        return getattr(pin, f"JointModelR{key}")(), np.eye(3)
    return pin.JointModelRevoluteUnaligned(axis), np.eye(3)


@dataclass(frozen=True)
class MjcfReading:
    """What :func:`model_from_mujoco` read besides the model.

    Attributes:
        model: The Pinocchio model, one joint per hinge, slide or ball joint.
        child_links: Joint name → name of the body it moves.
        limit_sources: Joint name → how its torque limit was found (a sentence).
        couplings: Tendons and equality constraints: a label → the joints they couple.
    """

    model: pin.Model
    child_links: Mapping[str, str]
    limit_sources: Mapping[str, str]
    couplings: Mapping[str, tuple[str, ...]]


def model_from_mujoco(m, source: str) -> MjcfReading:
    """The Pinocchio model of a compiled MuJoCo model (see the module docstring).

    Args:
        m: A compiled ``mujoco.MjModel``.
        source: File name used in messages.

    Raises:
        UnsupportedJointError: A free joint (a floating base), or a body with several
            joints (named).
    """
    model = pin.Model()
    model.name = m.names[: m.names.index(b"\x00")].decode() if m.names else ""
    body_joint = np.zeros(m.nbody, dtype=int)  # Pinocchio joint carrying each body
    body_frame = [pin.SE3.Identity()] * m.nbody  # body frame in that joint's frame
    frame_of_body = [0] * m.nbody
    child_links: dict[str, str] = {}
    for b in range(1, m.nbody):
        parent = int(m.body_parentid[b])
        placed = body_frame[parent] * _se3(m.body_pos[b], m.body_quat[b])
        parent_joint = int(body_joint[parent])
        first, count = int(m.body_jntadr[b]), int(m.body_jntnum[b])
        body = _name(m, "body", b)
        if count > 1:
            names = [_name(m, "joint", j) for j in range(first, first + count)]
            raise UnsupportedJointError(
                f"MJCF '{source}': body '{body}' has {count} joints {names}; lumptrack reads "
                "one joint per body: give each joint a body of its own (a massless body "
                "between them)"
            )
        if count == 0:
            jid, in_joint = parent_joint, placed
        else:
            j = first
            kind = int(m.jnt_type[j])
            name = _name(m, "joint", j)
            if kind == _FREE:
                raise UnsupportedJointError(
                    f"MJCF '{source}': joint '{name}' of body '{body}' is a free joint: a "
                    "floating base; lumptrack controls fixed-base arms, remove the <freejoint>"
                )
            anchor = m.jnt_pos[j].astype(float)
            axis = m.jnt_axis[j].astype(float)
            ref = float(m.qpos0[m.jnt_qposadr[j]]) if kind in (_HINGE, _SLIDE) else 0.0
            if kind == _HINGE:
                offset = pin.SE3(pin.exp3(-axis * ref), np.zeros(3))
            elif kind == _SLIDE:
                offset = pin.SE3(np.eye(3), -axis * ref)
            else:
                offset = pin.SE3.Identity()
            limited = bool(m.jnt_limited[j])
            if kind == _BALL:
                jmodel, align = pin.JointModelSpherical(), np.eye(3)
            else:
                jmodel, align = _joint_model(kind, axis / np.linalg.norm(axis), limited)
            turn = pin.SE3(align, np.zeros(3))
            placement = placed * pin.SE3(np.eye(3), anchor) * offset * turn
            jid = model.addJoint(parent_joint, jmodel, placement, name)
            model.addJointFrame(jid, int(frame_of_body[parent]))
            in_joint = turn.inverse() * pin.SE3(np.eye(3), -anchor)
            child_links[name] = body
            if kind in (_HINGE, _SLIDE):
                iq, iv = model.joints[jid].idx_q, model.joints[jid].idx_v
                dof = int(m.jnt_dofadr[j])
                if limited and jmodel.nq == 1:
                    lo, hi = (float(v) for v in m.jnt_range[j])
                    model.lowerPositionLimit[iq], model.upperPositionLimit[iq] = lo, hi
                elif jmodel.nq == 1:
                    model.lowerPositionLimit[iq], model.upperPositionLimit[iq] = -np.inf, np.inf
                model.velocityLimit[iv] = np.inf
                model.effortLimit[iv] = np.inf
                model.armature[iv] = float(m.dof_armature[dof])
                model.damping[iv] = float(m.dof_damping[dof])
                model.friction[iv] = float(m.dof_frictionloss[dof])
        body_joint[b] = jid
        body_frame[b] = in_joint
        model.appendBodyToJoint(int(jid), _body_inertia(m, b), in_joint)
        frame_of_body[b] = model.addBodyFrame(body, int(jid), in_joint, int(frame_of_body[parent]))
    for s in range(m.nsite):
        b = int(m.site_bodyid[s])
        if b == 0:
            continue
        placement = body_frame[b] * _se3(m.site_pos[s], m.site_quat[s])
        model.addFrame(
            pin.Frame(
                _name(m, "site", s), int(body_joint[b]), int(frame_of_body[b]), placement,
                pin.FrameType.OP_FRAME,
            )
        )  # fmt: skip
    model.gravity.linear = np.array(m.opt.gravity, dtype=float)
    limits, sources = joint_torque_limits(m)
    for j, limit in limits.items():
        name = _name(m, "joint", j)
        if model.existJointName(name) and np.isfinite(limit):
            model.effortLimit[model.joints[model.getJointId(name)].idx_v] = limit
    named_sources = {_name(m, "joint", j): why for j, why in sources.items()}
    return MjcfReading(model, child_links, named_sources, couplings(m))


def _symmetric(lo: float, hi: float) -> float:
    """The largest magnitude reachable in both directions of a range."""
    return min(abs(lo), abs(hi))


def joint_torque_limits(m) -> tuple[dict[int, float], dict[int, str]]:
    """What limits each joint's torque in MuJoCo [N·m or N], and how it was found.

    A joint actuator's force is limited by its ``forcerange``; a motor's (fixed gain, no
    bias) also by ``ctrlrange`` × gain. The joint torque is the force × ``gear``; the
    joint's ``actuatorfrcrange`` limits the sum. A servo's ``ctrlrange`` is a position
    (or speed), not a force, and is never used. Symmetric limits: the smaller side.

    Returns:
        ``{joint id: limit}`` (``inf`` where nothing limits it) and
        ``{joint id: sentence}`` for every actuated or range-limited joint.
    """
    limits: dict[int, float] = {}
    sources: dict[int, list[str]] = {}
    for a in range(m.nu):
        if int(m.actuator_trntype[a]) != _TRN_JOINT:
            continue
        j = int(m.actuator_trnid[a, 0])
        gear = abs(float(m.actuator_gear[a, 0]))
        name = _name(m, "actuator", a)
        motor = (
            int(m.actuator_gaintype[a]) == _GAIN_FIXED
            and int(m.actuator_biastype[a]) == _BIAS_NONE
            and int(m.actuator_dyntype[a]) == _DYN_NONE
        )
        force = np.inf
        why = []
        if m.actuator_forcelimited[a]:
            force = _symmetric(*m.actuator_forcerange[a])
            why.append(f"forcerange {force:g}")
        if motor and m.actuator_ctrllimited[a]:
            by_ctrl = _symmetric(*m.actuator_ctrlrange[a]) * abs(float(m.actuator_gainprm[a, 0]))
            if by_ctrl < force:
                force = by_ctrl
                why = [f"ctrlrange {_symmetric(*m.actuator_ctrlrange[a]):g} × gain "
                       f"{abs(float(m.actuator_gainprm[a, 0])):g}"]  # fmt: skip
        kind = "motor" if motor else _servo_kind(m, a)
        if np.isfinite(force):
            torque = force * gear
            sources.setdefault(j, []).append(
                f"{kind} '{name}': {' '.join(why)} × gear {gear:g} = {torque:.6g}"
            )
        else:
            torque = np.inf
            sources.setdefault(j, []).append(
                f"{kind} '{name}' has no forcerange"
                + (" (its ctrlrange is a position or speed, not a torque)" if not motor else "")
                + ": no limit from it"
            )
        limits[j] = limits.get(j, 0.0) + torque
    for j in range(m.njnt):
        if m.jnt_actfrclimited[j]:
            bound = _symmetric(*m.jnt_actfrcrange[j])
            if bound < limits.get(j, np.inf):
                limits[j] = bound
            sources.setdefault(j, []).append(f"joint actuatorfrcrange {bound:g}")
    return limits, {j: "; ".join(s) for j, s in sources.items()}


def _servo_kind(m, a: int) -> str:
    if int(m.actuator_biastype[a]) == _BIAS_AFFINE:
        kp, kv = -float(m.actuator_biasprm[a, 1]), -float(m.actuator_biasprm[a, 2])
        if kp and float(m.actuator_gainprm[a, 0]) == kp:
            return "position servo"
        if kv and not kp:
            return "velocity servo"
    return "actuator"


def _tree_joints(m, body: int, stop: int) -> list[int]:
    """Joints moving ``body`` relative to its ancestor ``stop``."""
    out = []
    while body not in (stop, 0):
        first, count = int(m.body_jntadr[body]), int(m.body_jntnum[body])
        out.extend(range(first, first + count))
        body = int(m.body_parentid[body])
    return out


def _ancestors(m, body: int) -> list[int]:
    chain = [body]
    while body:
        body = int(m.body_parentid[body])
        chain.append(body)
    return chain


def couplings(m) -> dict[str, tuple[str, ...]]:
    """Every tendon and equality constraint, with the joints it couples (by name).

    A tendon couples the joints it wraps (fixed tendons) or the joints moving the sites
    and geoms it passes; a joint or tendon equality couples those joints; a connect or
    weld equality couples the joints between its two bodies.
    """
    out: dict[str, tuple[str, ...]] = {}
    tendon_joints: dict[int, list[int]] = {}
    for t in range(m.ntendon):
        joints: list[int] = []
        bodies: list[int] = []
        for w in range(int(m.tendon_adr[t]), int(m.tendon_adr[t] + m.tendon_num[t])):
            kind, obj = int(m.wrap_type[w]), int(m.wrap_objid[w])
            if kind == _WRAP_JOINT:
                joints.append(obj)
            elif kind == 3:  # a site
                bodies.append(int(m.site_bodyid[obj]))
            elif kind in (4, 5):  # a sphere or cylinder geom
                bodies.append(int(m.geom_bodyid[obj]))
        for b in bodies:
            joints.extend(_tree_joints(m, b, 0))
        tendon_joints[t] = joints
        out[f"tendon '{_name(m, 'tendon', t)}'"] = _joint_names(m, joints)
    for e in range(m.neq):
        kind = int(m.eq_type[e])
        a, b = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
        if kind == _EQ_JOINT:
            joints = [a] + ([b] if b >= 0 else [])
        elif kind == _EQ_TENDON:
            joints = tendon_joints.get(a, []) + (tendon_joints.get(b, []) if b >= 0 else [])
        elif kind in (_EQ_CONNECT, _EQ_WELD):
            if int(m.eq_objtype[e]) == 6:  # sites: their bodies
                a, b = int(m.site_bodyid[a]), int(m.site_bodyid[b]) if b >= 0 else 0
            b = max(b, 0)
            common = next(x for x in _ancestors(m, a) if x in _ancestors(m, b))
            joints = _tree_joints(m, a, common) + _tree_joints(m, b, common)
        else:
            joints = list(range(m.njnt))  # flex and others: everything, to be safe
        out[f"equality '{_name(m, 'eq', e)}'"] = _joint_names(m, joints)
    return out


def _joint_names(m, joints: Iterable[int]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(_name(m, "joint", j) for j in joints))


def refuse_free_couplings(
    found: Mapping[str, Sequence[str]], locked: Iterable[str], source: str
) -> None:
    """Accept the tendons and equalities that couple locked joints only; refuse the rest.

    Raises:
        UnsupportedModelError: Names each coupling of moving joints and the remedy.
    """
    locked = set(locked)
    free = {label: [j for j in joints if j not in locked] for label, joints in found.items()}
    free = {label: joints for label, joints in free.items() if joints}
    if not free:
        return
    moving = sorted({j for joints in free.values() for j in joints})
    raise UnsupportedModelError(
        f"MJCF '{source}' couples moving joints: "
        + "; ".join(f"{label} couples {joints}" for label, joints in free.items())
        + "; lumptrack controls independent joints: lock them with locked_joints="
        f"{moving!r} (a gripper's are locked by default), or remove the coupling"
    )


_GEOM_PLANE, _GEOM_SPHERE, _GEOM_CAPSULE, _GEOM_ELLIPSOID = 0, 2, 3, 4
_GEOM_CYLINDER, _GEOM_BOX, _GEOM_MESH = 5, 6, 7


def _shape(m, g: int):
    """The coal shape of geom ``g`` [m], or ``None`` for a plane or height field."""
    import coal

    kind, size = int(m.geom_type[g]), m.geom_size[g].astype(float)
    if kind == _GEOM_SPHERE:
        return coal.Sphere(size[0])
    if kind == _GEOM_CAPSULE:
        return coal.Capsule(size[0], 2.0 * size[1])
    if kind == _GEOM_ELLIPSOID:
        return coal.Ellipsoid(*size)
    if kind == _GEOM_CYLINDER:
        return coal.Cylinder(size[0], 2.0 * size[1])
    if kind == _GEOM_BOX:
        return coal.Box(*(2.0 * size))
    if kind == _GEOM_MESH:
        mesh = int(m.geom_dataid[g])
        v0, nv = int(m.mesh_vertadr[mesh]), int(m.mesh_vertnum[mesh])
        f0, nf = int(m.mesh_faceadr[mesh]), int(m.mesh_facenum[mesh])
        if nf == 0:
            return None
        bvh = coal.BVHModelOBBRSS()
        bvh.beginModel(nf, nv)
        bvh.addVertices(m.mesh_vert[v0 : v0 + nv].astype(float))
        bvh.addTriangles(m.mesh_face[f0 : f0 + nf].astype(np.int64))
        bvh.endModel()
        return bvh
    return None


def geometry_from_mujoco(m, model: pin.Model, visual: bool) -> pin.GeometryModel:
    """The robot's geometry as MuJoCo compiled it: every geom of every body but the world.

    Args:
        m: The compiled ``mujoco.MjModel`` the model was built from.
        model: The full Pinocchio model (:func:`model_from_mujoco`): its body frames.
        visual: Every geom (drawn); else only those that collide (``contype`` or
            ``conaffinity`` set).
    """
    geom = pin.GeometryModel()
    for g in range(m.ngeom):
        b = int(m.geom_bodyid[g])
        if b == 0:
            continue
        if not visual and not (m.geom_contype[g] or m.geom_conaffinity[g]):
            continue
        shape = _shape(m, g)
        body = _name(m, "body", b)
        if shape is None or not model.existFrame(body, pin.FrameType.BODY):
            continue
        frame_id = model.getFrameId(body, pin.FrameType.BODY)
        frame = model.frames[frame_id]
        placement = frame.placement * _se3(m.geom_pos[g], m.geom_quat[g])
        obj = pin.GeometryObject(
            m.geom(g).name or f"{body}_geom{g}", frame.parentJoint, frame_id, placement, shape
        )
        obj.meshColor = np.array(m.geom_rgba[g], dtype=float)
        geom.addGeometryObject(obj)
    return geom
