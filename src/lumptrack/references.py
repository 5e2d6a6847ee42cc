"""Reference trajectories: each gives q_r, q̇_r and q̈_r consistently at any time.

A :class:`Reference` is evaluated on a whole time grid at once (the simulator asks for
every sample instant before the run), which keeps the closed loop free of reference code.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from lumptrack.controllers import ReferenceSample
from lumptrack.errors import SettingsError
from lumptrack.robots import Robot


class Reference(ABC):
    """A joint-space reference for a robot with ``nq`` configuration and ``nv`` velocity entries."""

    nq: int
    nv: int

    @abstractmethod
    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference on a time grid.

        Args:
            t: Times [s], shape ``(N,)``, non-decreasing.

        Returns:
            ``(q_r, v_r, a_r)`` of shapes ``(N, nq)``, ``(N, nv)`` [rad/s], ``(N, nv)`` [rad/s²].
        """

    def sample(self, t: float) -> ReferenceSample:
        """The reference at one instant ``t`` [s]."""
        q, v, a = self.evaluate(np.array([float(t)]))
        return ReferenceSample(q[0], v[0], a[0])


class SinusoidalJointReference(Reference):
    r"""Sums of sinusoids about a centre pose, per joint.

    .. math:: \theta_i(t) = c_i + \sum_j A_{ji} \sin(\omega_{ji} t + \phi_{ji})

    and ``q_r = robot.configuration(θ)``, so continuous joints are handled.

    Args:
        robot: The robot.
        amplitudes: A [rad or m], shape ``(K, nv)`` or ``(nv,)`` for one component.
        frequencies: ω [rad/s], same shape as ``amplitudes`` (or broadcastable).
        phases: φ [rad], same shape (default 0).
        center: c [rad or m], shape ``(nv,)``; default the robot's home.
    """

    def __init__(
        self,
        robot: Robot,
        amplitudes: np.ndarray,
        frequencies: np.ndarray,
        phases: np.ndarray | float = 0.0,
        center: np.ndarray | None = None,
    ):
        self.robot = robot
        self.nq, self.nv = robot.nq, robot.nv
        amplitudes = np.atleast_2d(np.asarray(amplitudes, dtype=float))
        if amplitudes.shape[-1] != self.nv:
            raise SettingsError(
                f"amplitudes must have {self.nv} columns (one per joint of '{robot.name}'), "
                f"got shape {amplitudes.shape}"
            )
        try:
            frequencies = np.broadcast_to(np.asarray(frequencies, dtype=float), amplitudes.shape)
            phases = np.broadcast_to(np.asarray(phases, dtype=float), amplitudes.shape)
        except ValueError as exc:
            raise SettingsError(
                f"frequencies and phases must broadcast to the amplitudes' shape {amplitudes.shape}"
            ) from exc
        for name, value in (
            ("amplitudes", amplitudes),
            ("frequencies", frequencies),
            ("phases", phases),
        ):
            if not np.all(np.isfinite(value)):
                raise SettingsError(f"{name} must be finite, got {value}")
        self.amplitudes, self.frequencies, self.phases = amplitudes, frequencies, phases
        self.center = (
            robot.home_theta if center is None else robot.check_velocity_vector(center, "center")
        )

    def joint_coordinates(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """θ, θ̇, θ̈ of shape ``(N, nv)``."""
        t = np.asarray(t, dtype=float)[:, None, None]
        arg = self.frequencies * t + self.phases
        A, w = self.amplitudes, self.frequencies
        theta = self.center + np.sum(A * np.sin(arg), axis=1)
        dtheta = np.sum(A * w * np.cos(arg), axis=1)
        ddtheta = -np.sum(A * w**2 * np.sin(arg), axis=1)
        return theta, dtheta, ddtheta

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_r ``(N, nq)``, q̇_r ``(N, nv)``, q̈_r ``(N, nv)`` at times ``t`` [s]."""
        theta, dtheta, ddtheta = self.joint_coordinates(t)
        return configurations(self.robot, theta), dtheta, ddtheta


def configurations(robot: Robot, theta: np.ndarray) -> np.ndarray:
    """Configurations ``(N, nq)`` from joint coordinates ``(N, nv)``."""
    if not robot.has_continuous_joints:
        return np.array(theta, dtype=float)
    return np.array([robot.configuration(row) for row in theta])
