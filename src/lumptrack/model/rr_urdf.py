"""The paper's RR arm as a URDF, generated with yourdfpy from :mod:`lumptrack.model.rr_arm`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lumptrack.model.rr_arm import PAPER_RR, RRArmParameters

REPO_URDF = Path(__file__).resolve().parents[3] / "urdf" / "rr_arm.urdf"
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
