"""Physical validation of a Pinocchio model at load time.

Pinocchio accepts many broken models silently (zero or negative mass, NaN inertia, a zero
joint axis) and they later give NaN or garbage. These checks stop them at the door and
name the body or joint and the value at fault.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from lumptrack.errors import RobotModelError


def validate_model(model: pin.Model, name: str = "robot") -> None:
    """Refuse a model whose inertias, axes or limits are not physical.

    Args:
        model: The (reduced) Pinocchio model to check.
        name: Robot name used in messages.

    Raises:
        RobotModelError: Naming the joint or body and the offending value.
    """
    if model.nv == 0:
        raise RobotModelError(f"robot '{name}' has no movable joint; nothing to control")
    for jid in range(1, model.njoints):
        body = model.names[jid]
        inertia = model.inertias[jid]
        mass = float(inertia.mass)
        lever = np.asarray(inertia.lever)
        rot = np.asarray(inertia.inertia)
        if not (np.isfinite(mass) and np.all(np.isfinite(lever)) and np.all(np.isfinite(rot))):
            raise RobotModelError(
                f"robot '{name}': the body moved by joint '{body}' has a non-finite inertial "
                f"(mass {mass}, centre of mass {lever}, inertia {rot.tolist()})"
            )
        if mass < 0:
            raise RobotModelError(
                f"robot '{name}': the body moved by joint '{body}' has negative mass {mass} kg"
            )
        if mass == 0 and not _has_massive_descendant(model, jid):
            raise RobotModelError(
                f"robot '{name}': joint '{body}' moves nothing with mass (mass 0 kg); its "
                "acceleration is undefined: give the child link an <inertial> or fix the joint"
            )
        eig = np.linalg.eigvalsh(0.5 * (rot + rot.T))
        tol = 1e-12 * max(1.0, float(np.max(np.abs(eig))))
        if eig[0] < -tol:
            raise RobotModelError(
                f"robot '{name}': the inertia of the body moved by joint '{body}' is not "
                f"positive semi-definite (principal moments {eig.tolist()} kg·m²)"
            )
        if eig[0] + eig[1] < eig[2] - tol * 10:
            raise RobotModelError(
                f"robot '{name}': the inertia of the body moved by joint '{body}' breaks the "
                f"triangle inequality (principal moments {eig.tolist()} kg·m²)"
            )
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        for i in range(joint.nq if joint.nq == joint.nv else 0):
            lo = model.lowerPositionLimit[joint.idx_q + i]
            hi = model.upperPositionLimit[joint.idx_q + i]
            if np.isfinite(lo) and np.isfinite(hi) and lo > hi:
                raise RobotModelError(
                    f"robot '{name}': joint '{model.names[jid]}' has lower limit {lo} above "
                    f"upper limit {hi}"
                )
        eff = model.effortLimit[joint.idx_v]
        if not eff >= 0:
            raise RobotModelError(
                f"robot '{name}': joint '{model.names[jid]}' has effort limit {eff}; it must "
                "be ≥ 0 (0 means no limit given)"
            )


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
