"""``sensor_msgs/JointState`` entries matched by name to a robot's joints.

A ``JointState`` names its joints in any order and may carry more joints than the arm
(a gripper, a second arm); the controller takes the entries of its robot's joints by
name. Continuous joints come as an angle and become ``(cos, sin)`` in the configuration.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lumptrack.errors import SettingsError
from lumptrack.model.robots import Robot


def check_joints(robot: Robot, joints: Sequence[str] | None) -> list[str]:
    """The ``joints`` parameter checked against the robot description.

    Args:
        robot: The robot.
        joints: Joint names in the order of the command vector; ``None`` or empty: the
            robot's own order.

    Returns:
        The names, in command order.

    Raises:
        SettingsError: A joint missing from the list, one the robot does not have, or a
            repeated name; the message names them.
    """
    own = list(robot.joint_names)
    if not joints:
        return own
    joints = [str(name) for name in joints]
    repeated = sorted({name for name in joints if joints.count(name) > 1})
    extra = [name for name in joints if name not in own]
    missing = [name for name in own if name not in joints]
    if repeated or extra or missing:
        parts = []
        if missing:
            parts.append(f"missing {missing}")
        if extra:
            parts.append(f"not joints of the robot {extra}")
        if repeated:
            parts.append(f"repeated {repeated}")
        raise SettingsError(
            f"the joints parameter does not match robot '{robot.name}' ({'; '.join(parts)}): "
            f"it must list each of its joints {own} once, in the order of the effort "
            "controller's joints"
        )
    return joints


class JointMap:
    """Converts ``JointState`` arrays to the robot's vectors, and commands to message order.

    Args:
        robot: The robot.
        joints: Command order (see :func:`check_joints`).
    """

    def __init__(self, robot: Robot, joints: Sequence[str] | None = None):
        self.robot = robot
        self.joints = check_joints(robot, joints)
        index = {name: k for k, name in enumerate(robot.joint_names)}
        self._command_order = np.array([index[name] for name in self.joints])
        self._continuous = [j for j in robot.joints if j.kind == "continuous"]
        self._cache: dict[tuple[str, ...], np.ndarray | None] = {}

    def _positions_of(self, names: Sequence[str]) -> np.ndarray:
        """Index into the message arrays of each robot joint (``-1``: absent)."""
        key = tuple(names)
        found = self._cache.get(key)
        if found is None:
            where = {name: i for i, name in enumerate(key)}
            found = np.array([where.get(name, -1) for name in self.robot.joint_names])
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = found
        return found

    def _pick(self, names: Sequence[str], values: Sequence[float]) -> np.ndarray:
        index = self._positions_of(names)
        values = np.asarray(values, dtype=float)
        out = np.full(self.robot.nv, np.nan)
        ok = (index >= 0) & (index < values.size)
        out[ok] = values[index[ok]]
        return out

    def read(
        self,
        names: Sequence[str],
        position: Sequence[float],
        velocity: Sequence[float] = (),
        effort: Sequence[float] = (),
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(y (nq,), v (nv,), τ (nv,))`` from a message's arrays; NaN where absent.

        A joint the message does not name, or an array shorter than the names (ROS
        allows empty ``velocity`` and ``effort``), gives NaN entries: the controller's
        sample guard treats a NaN position as a bad sample.
        """
        theta = self._pick(names, position)
        v = self._pick(names, velocity)
        tau = self._pick(names, effort)
        return self.configuration(theta), v, tau

    def configuration(self, theta: np.ndarray) -> np.ndarray:
        """Configuration ``(nq,)`` from joint coordinates; NaN stays NaN."""
        if not self._continuous:
            return theta
        q = np.empty(self.robot.nq)
        for joint in self.robot.joints:
            angle = theta[joint.idx_v]
            if joint.kind == "continuous":
                q[joint.idx_q : joint.idx_q + 2] = np.cos(angle), np.sin(angle)
            else:
                q[joint.idx_q] = angle
        return q

    def coordinates(self, q: np.ndarray) -> np.ndarray:
        """Joint coordinates ``(nv,)`` of a configuration (the message's positions)."""
        if not self._continuous:
            return np.asarray(q, dtype=float)
        return self.robot.joint_coordinates(q)

    def to_message(self, vector: np.ndarray) -> list[float]:
        """A velocity-sized vector ``(nv,)`` in command order, as a list of floats."""
        return [float(x) for x in np.asarray(vector, dtype=float)[self._command_order]]

    def from_message(self, values: Sequence[float]) -> np.ndarray:
        """A command-ordered vector back in the robot's order, ``(nv,)``.

        Raises:
            SettingsError: Not one value per joint.
        """
        values = np.asarray(values, dtype=float)
        if values.shape != (self.robot.nv,):
            raise SettingsError(
                f"a command has {values.size} values, expected one per joint {self.joints}"
            )
        out = np.empty(self.robot.nv)
        out[self._command_order] = values
        return out
