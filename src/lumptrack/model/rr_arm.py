r"""The paper's planar RR arm: parameters, closed-form dynamics and kinematics.

Two revolute links in a vertical plane, angles measured from the horizontal
(``docs/theory/paper-readings.md``).
In the generated URDF the links lie along +x, both joint axes are (0, −1, 0) and gravity
is −z, so the arm moves in the x–z plane and a positive angle raises the link.
The Cartesian position of the tip is ``Y = (x, z)``.

.. math::

    M = \begin{bmatrix} P_1 + P_2 + 2 P_3 \cos q_2 & P_2 + P_3 \cos q_2 \\
                        P_2 + P_3 \cos q_2 & P_2 \end{bmatrix}

with :math:`P_1 = m_1 l_{c1}^2 + m_2 l_1^2 + I_1`, :math:`P_2 = m_2 l_{c2}^2 + I_2`,
:math:`P_3 = m_2 l_1 l_{c2}`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lumptrack.errors import ReferenceTrackingError

GRAVITY = 9.81
"""Gravitational acceleration [m/s²], Pinocchio's default magnitude."""


@dataclass(frozen=True)
class RRArmParameters:
    """Geometric and inertial parameters of the RR arm (paper Section 4).

    Attributes:
        l1: Length of link 1 [m].
        lc1: Distance from joint 1 to the centre of mass of link 1 [m].
        m1: Mass of link 1 [kg].
        I1: Inertia of link 1 about its centre of mass, normal to the plane [kg·m²].
        l2: Length of link 2 [m].
        lc2: Distance from joint 2 to the centre of mass of link 2 [m].
        m2: Mass of link 2 [kg].
        I2: Inertia of link 2 about its centre of mass, normal to the plane [kg·m²].
        g: Gravitational acceleration [m/s²].
    """

    l1: float = 0.35
    lc1: float = 0.175
    m1: float = 0.479
    I1: float = 0.0064
    l2: float = 0.30
    lc2: float = 0.145
    m2: float = 0.341
    I2: float = 0.004
    g: float = GRAVITY

    @property
    def P1(self) -> float:
        """:math:`m_1 l_{c1}^2 + m_2 l_1^2 + I_1` [kg·m²]."""
        return self.m1 * self.lc1**2 + self.m2 * self.l1**2 + self.I1

    @property
    def P2(self) -> float:
        """:math:`m_2 l_{c2}^2 + I_2` [kg·m²]."""
        return self.m2 * self.lc2**2 + self.I2

    @property
    def P3(self) -> float:
        """:math:`m_2 l_1 l_{c2}` [kg·m²]."""
        return self.m2 * self.l1 * self.lc2

    @property
    def g1(self) -> float:
        """:math:`(m_1 l_{c1} + m_2 l_1) g` [N·m]."""
        return (self.m1 * self.lc1 + self.m2 * self.l1) * self.g

    @property
    def g2(self) -> float:
        """:math:`m_2 l_{c2} g` [N·m]."""
        return self.m2 * self.lc2 * self.g


PAPER_RR = RRArmParameters()
"""The parameters printed in the paper."""


# -- closed-form dynamics ------------------------------------------------------------------


def mass_matrix(q: np.ndarray, p: RRArmParameters = PAPER_RR) -> np.ndarray:
    """Inertia matrix M(q) [kg·m²], shape ``(2, 2)``."""
    c2 = np.cos(q[1])
    m12 = p.P2 + p.P3 * c2
    return np.array([[p.P1 + p.P2 + 2 * p.P3 * c2, m12], [m12, p.P2]])


def coriolis_vector(q: np.ndarray, v: np.ndarray, p: RRArmParameters = PAPER_RR) -> np.ndarray:
    """Coriolis and centrifugal torques C(q, q̇) q̇ [N·m], shape ``(2,)``."""
    s2 = np.sin(q[1])
    return np.array([-2 * p.P3 * s2 * v[0] * v[1] - p.P3 * s2 * v[1] ** 2, p.P3 * s2 * v[0] ** 2])


def gravity_vector(q: np.ndarray, p: RRArmParameters = PAPER_RR) -> np.ndarray:
    """Gravity torques G(q) [N·m], shape ``(2,)``."""
    c12 = np.cos(q[0] + q[1])
    return np.array([p.g1 * np.cos(q[0]) + p.g2 * c12, p.g2 * c12])


# -- kinematics ----------------------------------------------------------------------------


def forward_kinematics(q: np.ndarray, p: RRArmParameters = PAPER_RR) -> np.ndarray:
    """Tip position Y = (x, z) [m] in the arm's plane; ``q`` may be ``(2,)`` or ``(N, 2)``."""
    q = np.asarray(q, dtype=float)
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    return np.stack(
        [p.l1 * np.cos(q1) + p.l2 * np.cos(q12), p.l1 * np.sin(q1) + p.l2 * np.sin(q12)], axis=-1
    )


def jacobian(q: np.ndarray, p: RRArmParameters = PAPER_RR) -> np.ndarray:
    """Tip Jacobian ∂Y/∂q [m/rad]; shape ``(..., 2, 2)``."""
    q = np.asarray(q, dtype=float)
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q12), np.cos(q12)
    row0 = np.stack([-p.l1 * s1 - p.l2 * s12, -p.l2 * s12], axis=-1)
    row1 = np.stack([p.l1 * c1 + p.l2 * c12, p.l2 * c12], axis=-1)
    return np.stack([row0, row1], axis=-2)


def jacobian_derivative(q: np.ndarray, v: np.ndarray, p: RRArmParameters = PAPER_RR) -> np.ndarray:
    """Time derivative of the tip Jacobian J̇(q, q̇) [m/(rad·s)]; shape ``(..., 2, 2)``."""
    q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    w1, w12 = v[..., 0], v[..., 0] + v[..., 1]
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q12), np.cos(q12)
    row0 = np.stack([-p.l1 * c1 * w1 - p.l2 * c12 * w12, -p.l2 * c12 * w12], axis=-1)
    row1 = np.stack([-p.l1 * s1 * w1 - p.l2 * s12 * w12, -p.l2 * s12 * w12], axis=-1)
    return np.stack([row0, row1], axis=-2)


def inverse_kinematics(
    Y: np.ndarray,
    p: RRArmParameters = PAPER_RR,
    *,
    elbow: int = 1,
    times: np.ndarray | None = None,
) -> np.ndarray:
    """Closed-form inverse kinematics of the RR arm.

    Args:
        Y: Tip positions (x, z) [m], shape ``(2,)`` or ``(N, 2)``.
        p: Arm parameters.
        elbow: ``+1`` for the branch with q2 > 0, ``−1`` for q2 < 0; the branch is kept
            for every point, so the joint path stays continuous.
        times: Time of each point [s], only used to name the first unreachable one.

    Returns:
        Joint angles [rad], same leading shape as ``Y``.

    Raises:
        ReferenceTrackingError: A point lies outside the reachable annulus
            ``|l1 − l2| ≤ |Y| ≤ l1 + l2`` (or exactly on its boundary, a singularity).
    """
    if elbow not in (1, -1):
        raise ValueError(f"elbow must be +1 or -1, got {elbow}")
    Y = np.asarray(Y, dtype=float)
    x, z = Y[..., 0], Y[..., 1]
    c2 = (x**2 + z**2 - p.l1**2 - p.l2**2) / (2 * p.l1 * p.l2)
    bad = ~(np.abs(c2) < 1.0)
    if np.any(bad):
        index = int(np.flatnonzero(np.atleast_1d(bad))[0])
        radius = float(np.hypot(np.atleast_1d(x)[index], np.atleast_1d(z)[index]))
        when = f" at t = {float(times[index]):.4f} s" if times is not None else f" (point {index})"
        raise ReferenceTrackingError(
            f"Cartesian reference leaves the reachable annulus of the RR arm{when}: "
            f"|Y| = {radius:.4f} m, reachable only for {abs(p.l1 - p.l2):.4f} m < |Y| < "
            f"{p.l1 + p.l2:.4f} m; move the path's centre or shrink its scale"
        )
    s2 = elbow * np.sqrt(1.0 - c2**2)
    q2 = np.arctan2(s2, c2)
    q1 = np.arctan2(z, x) - np.arctan2(p.l2 * s2, p.l1 + p.l2 * c2)
    return np.stack([q1, q2], axis=-1)
