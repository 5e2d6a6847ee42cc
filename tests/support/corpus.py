"""Robot descriptions for the corpus tests: example-robot-data's URDFs and broken variants.

Every URDF shipped by example-robot-data is found through ``importlib.metadata`` (as
:mod:`lumptrack.model.robots` does). The variants are generated from them the way real
descriptions are broken: every ``<inertial>`` stripped (kinematic-only industrial URDFs),
a two-finger gripper with a mimic joint added, a ROS package layout whose package name
differs from its folder, upper-case mesh extensions, a mesh missing, tiny inertia
violations (CAD rounding).
"""

from __future__ import annotations

import importlib.metadata
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

from lumptrack.model.robots import example_robot_data_share

ERD_PREFIX = "package://example-robot-data/robots/"


def erd_robots() -> Path:
    """The ``example-robot-data/robots`` folder."""
    return example_robot_data_share() / "example-robot-data" / "robots"


def erd_urdfs() -> list[Path]:
    """Every URDF file example-robot-data ships, sorted."""
    dist = importlib.metadata.distribution("example-robot-data")
    found = []
    for file in dist.files or ():
        text = str(file)
        if text.endswith(".urdf") and "example-robot-data/robots/" in text:
            found.append(Path(str(dist.locate_file(file))))
    return sorted(set(found))


def label(path: Path) -> str:
    """``folder/file.urdf`` relative to the robots folder."""
    return str(path.relative_to(erd_robots()))


def strip_inertials(xml: str) -> str:
    """Every ``<inertial>`` removed."""
    root = ET.fromstring(xml)
    for link in root.findall("link"):
        for inertial in link.findall("inertial"):
            link.remove(inertial)
    return ET.tostring(root, encoding="unicode")


def tiny_violation(xml: str, link: str | None = None) -> tuple[str, str]:
    """One link's inertia broken as CAD rounding breaks it: a slightly negative moment.

    The smallest principal moment becomes −3.5e-8 kg·m² (or −2e-5 of the middle one) and
    the largest equals the middle one, so the triangle inequality is missed by as much.

    Returns the text and the link's name (by default the first moving link with mass).
    """
    import numpy as np

    root = ET.fromstring(xml)
    moving = {
        j.find("child").get("link") for j in root.findall("joint") if j.get("type") != "fixed"
    }
    names = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    for element in root.findall("link"):
        tag = element.find("inertial/inertia")
        if tag is None or (link is not None and element.get("name") != link):
            continue
        if link is None and element.get("name") not in moving:
            continue  # a link that moves: its inertia matters
        if float(element.find("inertial/mass").get("value")) <= 0:
            continue
        xx, xy, xz, yy, yz, zz = (float(tag.get(n)) for n in names)
        moments, axes = np.linalg.eigh(np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]))
        # −3.5e-8 kg·m², or 2e-5 of the link's moments when that is more (beyond the
        # slack of printed digits, within the repair's threshold)
        moments = np.array([-max(3.5e-8, 2e-5 * moments[1]), moments[1], moments[1]])
        new = axes @ np.diag(moments) @ axes.T
        index = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
        for n, (i, j) in zip(names, index, strict=True):
            tag.set(n, repr(float(new[i, j])))
        return ET.tostring(root, encoding="unicode"), element.get("name")
    raise ValueError("no link with an inertia")


GRIPPER = """
  <joint name="{p}_mount" type="fixed"><parent link="{parent}"/><child link="{p}_palm"/>
    <origin xyz="0 0 0.02"/></joint>
  <link name="{p}_palm">
    <inertial><mass value="0.3"/><origin xyz="0 0 0.02"/>
      <inertia ixx="2e-4" iyy="2e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><box size="0.08 0.03 0.04"/></geometry></visual>
  </link>
  <joint name="{p}_finger_left_joint" type="prismatic"><parent link="{p}_palm"/>
    <child link="{p}_finger_left"/><origin xyz="0 0.01 0.04"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/></joint>
  <link name="{p}_finger_left">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0"
      iyz="0"/></inertial>
    <visual><geometry><box size="0.01 0.01 0.04"/></geometry></visual>
  </link>
  <joint name="{p}_finger_right_joint" type="prismatic"><parent link="{p}_palm"/>
    <child link="{p}_finger_right"/><origin xyz="0 -0.01 0.04"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/>
    <mimic joint="{p}_finger_left_joint" multiplier="1" offset="0"/></joint>
  <link name="{p}_finger_right">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0"
      iyz="0"/></inertial>
    <visual><geometry><box size="0.01 0.01 0.04"/></geometry></visual>
  </link>
"""


def add_mimic_gripper(xml: str, parent: str, prefix: str = "grip") -> str:
    """A two-finger gripper (second finger a mimic of the first) fixed to link ``parent``."""
    return xml.replace("</robot>", GRIPPER.format(p=prefix, parent=parent) + "</robot>", 1)


def mesh_uris(xml: str) -> list[str]:
    """Every mesh ``filename`` of a URDF, in order, without repeats."""
    return list(dict.fromkeys(re.findall(r'filename="([^"]+)"', xml)))


def ros_package(
    urdf: Path,
    where: Path,
    *,
    package: str,
    folder: str,
    missing: tuple[str, ...] = (),
    upper_case: bool = False,
) -> Path:
    """A ROS package made of an example-robot-data URDF: ``folder/urdf``, ``folder/meshes``.

    Meshes are copied into ``folder/meshes`` and referenced as ``package://PACKAGE/meshes/``;
    ``package.xml`` names the package ``package`` (not ``folder``).

    Args:
        urdf: The source URDF.
        where: Folder in which the package folder is made.
        package: The package's name.
        folder: The package folder's name.
        missing: File names of meshes not copied (referenced but absent).
        upper_case: Copy the mesh files with upper-case extensions (``.STL``), keeping the
            URDF's lower-case references.

    Returns:
        The URDF path inside the package.
    """
    xml = urdf.read_text()
    root = where / folder
    (root / "urdf").mkdir(parents=True, exist_ok=True)
    (root / "package.xml").write_text(
        f'<?xml version="1.0"?>\n<package format="2"><name>{package}</name>'
        "<version>1.0.0</version><description>test</description></package>\n"
    )
    for uri in mesh_uris(xml):
        if not uri.startswith(ERD_PREFIX):
            continue
        relative = uri.removeprefix(ERD_PREFIX)
        parts = relative.split("/")
        inside = "/".join(parts[parts.index("meshes") + 1 :]) if "meshes" in parts else parts[-1]
        new_uri = f"package://{package}/meshes/{inside}"
        xml = xml.replace(f'"{uri}"', f'"{new_uri}"')
        if Path(inside).name in missing:
            continue
        target = root / "meshes" / inside
        if upper_case:
            target = target.with_suffix(target.suffix.upper())
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(erd_robots() / relative, target)
    path = root / "urdf" / urdf.name
    path.write_text(xml)
    return path


def kinematic_result(robot, duration: float = 1.0, Ts: float = 1 / 30):
    """A result that moves every joint by 0.3 rad around home (no dynamics: for drawing)."""
    import numpy as np

    from lumptrack.sim.simulate import SimulationResult

    t = np.arange(0.0, duration + 1e-9, Ts)
    theta = robot.home_theta[None, :] + 0.3 * np.sin(2 * np.pi * t)[:, None]
    q = np.array([robot.configuration(x) for x in theta])
    z = np.zeros((t.size, robot.nv))
    return SimulationResult(
        t=t, q=q, v=z, q_ref=q, v_ref=z, a_ref=z, tau=z, tau_command=z, v_hat=z,
        eta_hat=z, eta=z, qdd=z, friction=z, disturbance=z, y=q, Ts=Ts, robot=robot.name,
        controller="kinematic", joint_names=robot.joint_names,
        info={"robot_source": robot.source.to_dict()},
    )  # fmt: skip
