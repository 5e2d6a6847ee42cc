"""Mimic joints that move with their leader: ``follower = multiplier · leader + offset``.

With ``mimic="follow"`` (see :func:`lumptrack.load_robot`) a URDF's mimic followers are
not degrees of freedom: Pinocchio builds the model with its mimic joints, whose
configuration and velocity are those of the independent joints only. The dynamics are
those of the constrained mechanism: with ``G`` the map from independent to all joint
velocities (the multipliers), the mass matrix is ``Gᵀ M G`` and the bias forces
``Gᵀ b(q, G q̇)`` of the full tree, exactly; Pinocchio's ``crba`` and ``rnea`` give them
directly, its ``aba`` does not take mimic joints, so the forward dynamics solve
``M q̈ = τ − b`` (:class:`lumptrack.sim.plant.MimicDynamics`). The controller sees the
independent joints only.

A closed kinematic loop (a parallelogram linkage) that a URDF approximates by mimic
tags is simulated as the tree the tags describe: the linkage's links move as the tags
say, and their inertia is felt by the leaders, but the loop's closing link and the
forces that hold the loop together are not there (what the URDF leaves out).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

_MIMIC = "JointModelMimic"


def has_mimic(model: pin.Model) -> bool:
    """True when the model holds mimic joints (not every algorithm takes them)."""
    return any(joint.shortname() == _MIMIC for joint in model.joints)


def is_mimic(joint) -> bool:
    """True for a mimic joint of a model."""
    return joint.shortname() == _MIMIC


def mass_matrix(model: pin.Model, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """M(q) [kg·m²], symmetric ``(nv, nv)`` (mimic joints included)."""
    M = pin.crba(model, data, q)
    return np.triu(M) + np.triu(M, 1).T


def inverse_mass_matrix(model: pin.Model, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """M(q)⁻¹, symmetric ``(nv, nv)``: Pinocchio's, or M's inverse for a mimic model."""
    if has_mimic(model):
        return np.linalg.inv(mass_matrix(model, data, q))
    Minv = pin.computeMinverse(model, data, q)
    return np.triu(Minv) + np.triu(Minv, 1).T


def fix_joint(joint: ET.Element, position: float) -> None:
    """Turn a 1-DOF URDF joint into a fixed one at ``position`` [rad or m]."""
    kind = joint.get("type")
    if position != 0.0:
        origin = joint.find("origin")
        xyz = np.zeros(3) if origin is None else _floats(origin.get("xyz"), 3)
        rpy = np.zeros(3) if origin is None else _floats(origin.get("rpy"), 3)
        axis_el = joint.find("axis")
        axis = np.array([1.0, 0.0, 0.0]) if axis_el is None else _floats(axis_el.get("xyz"), 3)
        axis = axis / np.linalg.norm(axis)
        placement = pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz)
        if kind == "prismatic":
            motion = pin.SE3(np.eye(3), axis * position)
        else:
            motion = pin.SE3(pin.exp3(axis * position), np.zeros(3))
        moved = placement * motion
        if origin is None:
            origin = ET.SubElement(joint, "origin")
        origin.set("xyz", " ".join(repr(float(x)) for x in moved.translation))
        origin.set("rpy", " ".join(repr(float(x)) for x in pin.rpy.matrixToRpy(moved.rotation)))
    joint.set("type", "fixed")
    for tag in ("axis", "limit", "dynamics", "mimic", "safety_controller", "calibration"):
        for child in joint.findall(tag):
            joint.remove(child)


def _floats(text: str | None, n: int) -> np.ndarray:
    if text is None:
        return np.zeros(n)
    return np.array([float(x) for x in text.split()])
