r"""Physical validation of a robot description, on the URDF text and on the Pinocchio model.

Pinocchio (through urdfdom) accepts many broken descriptions silently and they later give
NaN or garbage: a mass of ``nan`` or ``abc`` loads as 0 kg, a missing or unparsable
``<inertia>`` as a zero inertia, a negative moment of inertia as given, a zero joint axis
is normalized into NaN, a NaN joint origin is kept. Two layers stop them at the door:

- :func:`validate_urdf_xml` reads the numbers of every ``<link>`` and ``<joint>`` in the
  URDF text *before* Pinocchio parses (and normalizes or drops) them, and names the link
  or joint and the value;
- :func:`validate_model` checks the Pinocchio model that results (after fixed links are
  merged into their parents and joints are locked): finite placements and inertias,
  physically consistent bodies, ordered limits, and a mass matrix that is positive
  definite, so that forward dynamics is finite.

A body is physically consistent when its *pseudo-inertia*

.. math::

    J = \begin{bmatrix} \tfrac12 \operatorname{tr}(\bar I)\,\mathbb 1 - \bar I & h \\
                        h^\top & m \end{bmatrix} \succeq 0,
    \qquad \bar I = I_c + m\,(\lVert c\rVert^2 \mathbb 1 - c c^\top),\ h = m c

(Wensing, Kim and Slotine, 2017), which holds iff ``m ≥ 0`` and the principal moments
about the centre of mass obey the triangle inequalities ``I_i + I_j ≥ I_k``. A massless
body is legitimate (a tool frame; Pinocchio merges a fixed one into its parent), but a
joint that moves no mass at all has an undefined acceleration and is refused.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from lumptrack.errors import RobotModelError

INERTIA_TOLERANCE = 1e-6
"""Relative slack of the triangle inequality, for moments printed with few digits."""

MOVABLE_JOINT_TYPES = ("revolute", "continuous", "prismatic", "planar", "floating")


# -- pseudo-inertia ------------------------------------------------------------------------


def pseudo_inertia(mass: float, com: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """The 4×4 pseudo-inertia ``J`` of a rigid body, in the body frame.

    Args:
        mass: m [kg].
        com: Centre of mass c in the body frame [m], shape ``(3,)``.
        inertia: Rotational inertia about the centre of mass [kg·m²], shape ``(3, 3)``.

    Returns:
        ``J`` [kg·m² in the upper block, kg·m and kg elsewhere], shape ``(4, 4)``.
    """
    com = np.asarray(com, dtype=float)
    inertia = np.asarray(inertia, dtype=float)
    about_origin = inertia + mass * (com @ com * np.eye(3) - np.outer(com, com))
    J = np.empty((4, 4))
    J[:3, :3] = 0.5 * np.trace(about_origin) * np.eye(3) - about_origin
    J[:3, 3] = J[3, :3] = mass * com
    J[3, 3] = mass
    return J


def check_inertia(mass: float, com: np.ndarray, inertia: np.ndarray, culprit: str) -> None:
    """Refuse a body that no distribution of non-negative mass can have.

    Args:
        mass: m [kg].
        com: Centre of mass [m], shape ``(3,)``.
        inertia: Rotational inertia about the centre of mass [kg·m²], shape ``(3, 3)``.
        culprit: Who the body is, for the message (``"link 'forearm'"``).

    Raises:
        RobotModelError: Non-finite values, negative mass, an asymmetric inertia, or a
            pseudo-inertia that is not positive semi-definite (a negative principal
            moment or a broken triangle inequality), naming the values.
    """
    com = np.asarray(com, dtype=float)
    inertia = np.asarray(inertia, dtype=float)
    if not (np.isfinite(mass) and np.all(np.isfinite(com)) and np.all(np.isfinite(inertia))):
        raise RobotModelError(
            f"{culprit} has a non-finite inertial (mass {mass}, centre of mass "
            f"{com.tolist()}, inertia {inertia.tolist()}): give finite numbers"
        )
    if mass < 0:
        raise RobotModelError(f"{culprit} has negative mass {mass} kg; a mass must be ≥ 0")
    scale = max(1e-300, float(np.max(np.abs(inertia))))
    if np.max(np.abs(inertia - inertia.T)) > 1e-9 * scale:
        raise RobotModelError(f"{culprit} has an asymmetric inertia {inertia.tolist()} kg·m²")
    moments = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    slack = INERTIA_TOLERANCE * max(float(moments[-1]), 0.0) + 1e-300
    if moments[0] < -slack:
        raise RobotModelError(
            f"{culprit} has a negative principal moment of inertia: moments "
            f"{_fmt(moments)} kg·m² (pseudo-inertia not positive semi-definite); every "
            "moment must be ≥ 0"
        )
    if moments[0] + moments[1] < moments[2] - slack:
        raise RobotModelError(
            f"{culprit} has an impossible inertia: principal moments {_fmt(moments)} kg·m² "
            f"break the triangle inequality I1 + I2 ≥ I3 ({moments[0] + moments[1]:.6g} < "
            f"{moments[2]:.6g}; pseudo-inertia not positive semi-definite)"
        )


def _fmt(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"


# -- URDF text -----------------------------------------------------------------------------


def validate_urdf_xml(root: ET.Element, source: str = "URDF") -> None:
    """Check the numbers of every link and joint of a URDF before Pinocchio parses them.

    Args:
        root: The parsed ``<robot>`` element.
        source: File or robot name used in messages.

    Raises:
        RobotModelError: A number that is not a number, not finite, or not physical,
            naming the link or joint, the attribute and the value.
    """
    if root.tag != "robot":
        raise RobotModelError(f"'{source}' is not a URDF: its root element is <{root.tag}>")
    for link in root.findall("link"):
        culprit = f"{source}: link '{link.get('name')}'"
        for shape in (*link.findall("visual"), *link.findall("collision")):
            _check_origin(shape, culprit)
        inertial = link.find("inertial")
        if inertial is not None:
            _check_inertial(inertial, culprit)
    for joint in root.findall("joint"):
        _check_joint(joint, f"{source}: joint '{joint.get('name')}'")


def _numbers(element: ET.Element, attribute: str, count: int, culprit: str) -> np.ndarray | None:
    text = element.get(attribute)
    if text is None:
        return None
    try:
        values = [float(word) for word in text.split()]
        good = len(values) == count and all(map(math.isfinite, values))
    except ValueError:
        values, good = None, False
    if not good:  # the message is built only for a bad value (loading stays fast)
        tag = f'<{element.tag} {attribute}="{text}">'
        wanted = "a finite number" if count == 1 else f"{count} finite numbers separated by spaces"
        if values is None:
            raise RobotModelError(f"{culprit}: {tag} is not a number; give {wanted}")
        raise RobotModelError(f"{culprit}: {tag} must be {wanted}")
    return np.array(values)


def _check_origin(element: ET.Element, culprit: str) -> None:
    origin = element.find("origin")
    if origin is not None:
        _numbers(origin, "xyz", 3, culprit)
        _numbers(origin, "rpy", 3, culprit)


def _check_inertial(inertial: ET.Element, culprit: str) -> None:
    _check_origin(inertial, culprit)
    mass_tag = inertial.find("mass")
    if mass_tag is None or mass_tag.get("value") is None:
        raise RobotModelError(
            f"{culprit} has an <inertial> without <mass value=...>; Pinocchio would take "
            "0 kg: give the mass [kg] or remove the <inertial> of a massless link"
        )
    mass = float(_numbers(mass_tag, "value", 1, culprit)[0])
    if mass < 0:
        raise RobotModelError(f"{culprit} has negative mass {mass} kg; a mass must be ≥ 0")
    tag = inertial.find("inertia")
    names = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    if tag is None:
        if mass == 0:
            return
        raise RobotModelError(
            f"{culprit} has mass {mass} kg but no <inertia>; Pinocchio would take a zero "
            "inertia: give ixx, ixy, ixz, iyy, iyz, izz [kg·m²] (all 0 for a point mass)"
        )
    missing = [n for n in names if tag.get(n) is None]
    if missing:
        raise RobotModelError(
            f"{culprit}: <inertia> lacks {', '.join(missing)}; Pinocchio would drop the whole "
            "inertia: give all six of ixx, ixy, ixz, iyy, iyz, izz [kg·m²]"
        )
    ixx, ixy, ixz, iyy, iyz, izz = (float(_numbers(tag, n, 1, culprit)[0]) for n in names)
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    check_inertia(mass, np.zeros(3), inertia, culprit)


def _check_joint(joint: ET.Element, culprit: str) -> None:
    kind = joint.get("type")
    _check_origin(joint, culprit)
    if kind not in MOVABLE_JOINT_TYPES:
        return
    axis_tag = joint.find("axis")
    if axis_tag is not None:
        axis = _numbers(axis_tag, "xyz", 3, culprit)
        if axis is not None and np.linalg.norm(axis) < 1e-9:
            raise RobotModelError(
                f'{culprit} ({kind}) has axis xyz="{axis_tag.get("xyz")}" of zero length; '
                'Pinocchio would normalize it into NaN: give a non-zero axis, e.g. "0 0 1"'
            )
    limit = joint.find("limit")
    if limit is None:
        return
    values = {}
    for attribute in ("lower", "upper", "effort", "velocity"):
        number = _numbers(limit, attribute, 1, culprit)
        if number is not None:
            values[attribute] = float(number[0])
    lower, upper = values.get("lower", 0.0), values.get("upper", 0.0)
    if kind in ("revolute", "prismatic") and lower > upper:
        raise RobotModelError(
            f"{culprit} has lower limit {lower} above upper limit {upper}; swap them"
        )
    for attribute in ("effort", "velocity"):
        if values.get(attribute, 0.0) < 0:
            raise RobotModelError(
                f"{culprit} has {attribute} limit {values[attribute]}; it must be ≥ 0 "
                "(0 means no limit given)"
            )


# -- Pinocchio model -----------------------------------------------------------------------


def validate_model(model: pin.Model, name: str = "robot") -> None:
    """Refuse a model whose inertias, placements, limits or mass matrix are not physical.

    Args:
        model: The (reduced) Pinocchio model to check.
        name: Robot name used in messages.

    Raises:
        RobotModelError: Naming the joint or body and the offending value.
    """
    if model.nv == 0:
        raise RobotModelError(
            f"robot '{name}' has no movable joint; nothing to control: give the joints to "
            "move a revolute, continuous or prismatic type, or lock fewer of them"
        )
    for jid in range(1, model.njoints):
        joint_name = model.names[jid]
        placement = model.jointPlacements[jid]
        if not (
            np.all(np.isfinite(placement.translation)) and np.all(np.isfinite(placement.rotation))
        ):
            raise RobotModelError(
                f"robot '{name}': joint '{joint_name}' has a non-finite placement "
                f"(translation {placement.translation.tolist()}): check its <origin>"
            )
        inertia = model.inertias[jid]
        mass = float(inertia.mass)
        check_inertia(
            mass,
            np.asarray(inertia.lever),
            np.asarray(inertia.inertia),
            f"robot '{name}': the body moved by joint '{joint_name}'",
        )
        if mass == 0 and not _has_massive_descendant(model, jid):
            raise RobotModelError(
                f"robot '{name}': joint '{joint_name}' moves nothing with mass (mass 0 kg); "
                "its acceleration is undefined: give the child link an <inertial>, load with "
                'inertia="geometry" to compute it from the link\'s geometry, or lock the '
                "joint (locked_joints=[...])"
            )
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        joint_name = model.names[jid]
        for i in range(joint.nq if joint.nq == joint.nv else 0):
            lo = model.lowerPositionLimit[joint.idx_q + i]
            hi = model.upperPositionLimit[joint.idx_q + i]
            if np.isnan(lo) or np.isnan(hi) or lo > hi:
                raise RobotModelError(
                    f"robot '{name}': joint '{joint_name}' has lower limit {lo} and upper "
                    f"limit {hi}; they must be ordered numbers"
                )
        for what, limits in (("effort", model.effortLimit), ("velocity", model.velocityLimit)):
            value = limits[joint.idx_v]
            if not value >= 0:
                raise RobotModelError(
                    f"robot '{name}': joint '{joint_name}' has {what} limit {value}; it must "
                    "be ≥ 0 (0 means no limit given)"
                )
    _check_mass_matrix(model, name)


def _check_mass_matrix(model: pin.Model, name: str) -> None:
    """M(q) must be finite and positive definite, at neutral and at a fixed random pose."""
    data = model.createData()
    rng = np.random.default_rng(0)
    q_random = pin.integrate(model, pin.neutral(model), rng.uniform(-1.0, 1.0, model.nv))
    for q in (pin.neutral(model), q_random):
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        if not np.all(np.isfinite(M)):
            raise RobotModelError(f"robot '{name}': the mass matrix is not finite at q = {q}")
        eig = np.linalg.eigvalsh(M)
        if eig[0] <= 1e-12 * max(1.0, float(eig[-1])):
            weakest = int(np.argmax(np.abs(np.linalg.eigh(M)[1][:, 0])))
            joint = _joint_of_velocity_index(model, weakest)
            raise RobotModelError(
                f"robot '{name}': the mass matrix is singular at q = {np.round(q, 4).tolist()} "
                f"(smallest eigenvalue {eig[0]:.3g}); joint '{joint}' moves (almost) no inertia "
                "about its axis: give its child bodies mass and inertia, or fix the joint"
            )


def _joint_of_velocity_index(model: pin.Model, index: int) -> str:
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        if joint.idx_v <= index < joint.idx_v + joint.nv:
            return model.names[jid]
    return "?"  # pragma: no cover - every velocity index belongs to a joint


def _has_massive_descendant(model: pin.Model, jid: int) -> bool:
    return any(
        model.inertias[k].mass > 0 and _is_descendant(model, k, jid)
        for k in range(jid + 1, model.njoints)
    )


def _is_descendant(model: pin.Model, k: int, ancestor: int) -> bool:
    while k > 0:
        if k == ancestor:
            return True
        k = model.parents[k]
    return False
