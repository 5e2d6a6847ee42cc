r"""The paper's planar RR arm: parameters, closed-form dynamics and kinematics, and its URDF.

Two revolute links in a vertical plane, angles measured from the horizontal (DESIGN.md §6).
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
from pathlib import Path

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


# -- URDF ----------------------------------------------------------------------------------

REPO_URDF = Path(__file__).resolve().parents[2] / "urdf" / "rr_arm.urdf"
"""Where the committed copy of the generated URDF lives in a source checkout."""


def rr_arm_urdf(p: RRArmParameters = PAPER_RR, *, name: str = "rr_arm") -> str:
    """Generate the RR arm's URDF text with yourdfpy.

    Link ``k`` lies along its +x axis with its centre of mass at ``lc_k``; the joint axes
    are (0, −1, 0); a massless frame ``tip`` sits at the end of link 2. The inertia normal
    to the plane is the paper's ``I_k`` (URDF ``iyy``); the out-of-plane inertias are
    chosen as for a thin rod (they do not enter the planar dynamics).

    Args:
        p: Arm parameters.
        name: Robot name written into the URDF.

    Returns:
        The URDF as a string (deterministic: the same parameters give the same text).
    """
    from lxml import etree  # yourdfpy's own XML backend
    from yourdfpy import (
        URDF,
        Color,
        Cylinder,
        Geometry,
        Inertial,
        Joint,
        Limit,
        Link,
        Material,
        Robot,
        Sphere,
        Visual,
    )

    def translation(x: float, z: float = 0.0) -> np.ndarray:
        pose = np.eye(4)
        pose[0, 3], pose[2, 3] = x, z
        return pose

    def along_x(x: float) -> np.ndarray:
        pose = np.array(
            [[0.0, 0.0, 1.0, x], [0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0, 0, 0, 1]]
        )
        return pose  # a cylinder (axis z) turned onto +x and centred at x

    def material(rgba: tuple[float, float, float, float], label: str) -> Material:
        return Material(name=label, color=Color(rgba=np.array(rgba)))

    def arm_link(label: str, length: float, lc: float, mass: float, inertia: float, rgba) -> Link:
        thin = 1e-5  # [kg·m²] inertia about the link's own axis
        return Link(
            name=label,
            inertial=Inertial(
                origin=translation(lc),
                mass=mass,
                inertia=np.diag([thin, inertia, inertia]),
            ),
            visuals=[
                Visual(
                    name=f"{label}_bar",
                    origin=along_x(length / 2),
                    geometry=Geometry(cylinder=Cylinder(radius=0.015, length=length)),
                    material=material(rgba, f"{label}_color"),
                ),
                Visual(
                    name=f"{label}_joint",
                    origin=translation(0.0),
                    geometry=Geometry(sphere=Sphere(radius=0.025)),
                    material=material((0.2, 0.2, 0.2, 1.0), f"{label}_joint_color"),
                ),
            ],
        )

    axis = np.array([0.0, -1.0, 0.0])
    limit = Limit(effort=0.0, velocity=0.0, lower=-np.pi, upper=np.pi)
    robot = Robot(
        name=name,
        links=[
            Link(
                name="base_link",
                visuals=[
                    Visual(
                        name="base_block",
                        origin=translation(0.0, -0.06),
                        geometry=Geometry(cylinder=Cylinder(radius=0.04, length=0.1)),
                        material=material((0.5, 0.5, 0.5, 1.0), "base_color"),
                    )
                ],
            ),
            arm_link("link1", p.l1, p.lc1, p.m1, p.I1, (0.9, 0.45, 0.1, 1.0)),
            arm_link("link2", p.l2, p.lc2, p.m2, p.I2, (0.1, 0.45, 0.9, 1.0)),
            Link(
                name="tip",
                visuals=[
                    Visual(
                        name="tip_marker",
                        origin=translation(0.0),
                        geometry=Geometry(sphere=Sphere(radius=0.018)),
                        material=material((0.9, 0.1, 0.1, 1.0), "tip_color"),
                    )
                ],
            ),
        ],
        joints=[
            Joint(
                name="joint1",
                type="revolute",
                parent="base_link",
                child="link1",
                origin=translation(0.0),
                axis=axis,
                limit=limit,
            ),
            Joint(
                name="joint2",
                type="revolute",
                parent="link1",
                child="link2",
                origin=translation(p.l1),
                axis=axis,
                limit=limit,
            ),
            Joint(
                name="tip_joint",
                type="fixed",
                parent="link2",
                child="tip",
                origin=translation(p.l2),
            ),
        ],
    )
    urdf = URDF(robot=robot, build_scene_graph=False, load_meshes=False)
    text = etree.tostring(urdf.write_xml(), pretty_print=True, encoding="unicode")
    return '<?xml version="1.0" encoding="utf-8"?>\n' + text


def write_rr_arm_urdf(path: str | Path = REPO_URDF, p: RRArmParameters = PAPER_RR) -> Path:
    """Write the generated URDF to ``path`` (default: ``urdf/rr_arm.urdf`` of the checkout)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(rr_arm_urdf(p))
    return path
