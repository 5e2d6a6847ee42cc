"""xacro descriptions expanded without ROS: $(find), arguments, includes, and a rebuild."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("xacro")

from lumptrack.errors import MissingMeshWarning, RobotLoadWarning, RobotModelError  # noqa: E402
from lumptrack.model.robots import load_robot, robot_from_source  # noqa: E402
from support.mjcf_corpus import box_stl  # noqa: E402

MAIN = """<?xml version="1.0"?>
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="xarm">
  <xacro:arg name="prefix" default=""/>
  <xacro:arg name="upper_length" default="0.3"/>
  <xacro:include filename="$(find demo_description)/urdf/link.xacro"/>
  <link name="$(arg prefix)base"/>
  <xacro:arm_link name="$(arg prefix)upper" length="$(arg upper_length)" mass="1.0"/>
  <xacro:arm_link name="$(arg prefix)fore" length="0.25" mass="0.6"/>
  <joint name="$(arg prefix)shoulder" type="revolute">
    <parent link="$(arg prefix)base"/><child link="$(arg prefix)upper"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="40" velocity="3"/>
  </joint>
  <joint name="$(arg prefix)elbow" type="revolute">
    <parent link="$(arg prefix)upper"/><child link="$(arg prefix)fore"/>
    <origin xyz="0 0 $(arg upper_length)"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="20" velocity="3"/>
  </joint>
</robot>
"""

LINK = """<?xml version="1.0"?>
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="arm_link" params="name length mass">
    <link name="${name}">
      <inertial><origin xyz="0 0 ${length / 2}"/><mass value="${mass}"/>
        <inertia ixx="${mass * length**2 / 12}" iyy="${mass * length**2 / 12}" izz="0.001"
          ixy="0" ixz="0" iyz="0"/></inertial>
      <visual><geometry>
        <mesh filename="package://demo_description/meshes/link.stl"
          scale="1 1 ${length / 0.3}"/>
      </geometry></visual>
    </link>
  </xacro:macro>
</robot>
"""


@pytest.fixture
def package(tmp_path):
    root = tmp_path / "ws" / "src" / "demo_description"
    (root / "urdf").mkdir(parents=True)
    (root / "meshes").mkdir()
    (root / "package.xml").write_text("<package><name>demo_description</name></package>")
    (root / "urdf" / "arm.urdf.xacro").write_text(MAIN)
    (root / "urdf" / "link.xacro").write_text(LINK)
    box_stl(root / "meshes" / "link.stl", [-0.02, -0.02, 0.0], [0.02, 0.02, 0.3])
    return root


def _load(path, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RobotLoadWarning)
        return load_robot(path, **options)


def test_xacro_with_find_arguments_and_includes_loads_without_ros(package, tmp_path, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    monkeypatch.chdir(tmp_path)
    path = package / "urdf" / "arm.urdf.xacro"
    args = {"prefix": "left_", "upper_length": "0.4"}
    with warnings.catch_warnings():
        warnings.simplefilter("error", MissingMeshWarning)  # package:// meshes found
        robot = _load(path, xacro_args=args, end_effector="left_fore")
    assert robot.joint_names == ["left_shoulder", "left_elbow"]
    assert np.array_equal(robot.effort_limits, [40.0, 20.0])
    # the argument reached the kinematics and the inertia: the elbow 0.4 m up
    data = robot.model.createData()
    import pinocchio as pin

    pin.forwardKinematics(robot.model, data, robot.configuration([0.0, 0.0]))
    assert np.allclose(data.oMi[2].translation, [0, 0, 0.4])
    assert np.isclose(robot.model.inertias[1].mass, 1.0)
    assert robot.geometry("visual").ngeoms == 2 and not robot.missing_meshes
    assert robot.source.options["xacro_args"] == args
    # $(find) through the given folders too, from a package outside the file's tree
    elsewhere = tmp_path / "other" / "main.urdf.xacro"
    elsewhere.parent.mkdir()
    elsewhere.write_text(MAIN)
    with pytest.raises(RobotModelError, match=r"\$\(find demo_description\).*package_dirs"):
        _load(elsewhere)
    found = _load(elsewhere, package_dirs=[package.parent], end_effector="fore")
    assert found.joint_names == ["shoulder", "elbow"]


def test_a_saved_xacro_run_rebuilds_its_robot_and_renders(package, tmp_path):
    from lumptrack.control.controllers import ComputedTorqueController, TrackingGains
    from lumptrack.references.trajectories import SinusoidalJointReference
    from lumptrack.sim.plant import Plant
    from lumptrack.sim.simulate import SimulationResult, simulate
    from lumptrack.viz import write_snapshot

    path = package / "urdf" / "arm.urdf.xacro"
    robot = _load(path, xacro_args={"prefix": "r_"}, end_effector="r_fore")
    ref = SinusoidalJointReference(robot, [[0.1, 0.1]], [[1.0, 1.0]])
    ctrl = ComputedTorqueController(
        robot, tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3
    )
    run = simulate(Plant(robot), ctrl, ref, duration=0.1)
    result = SimulationResult.load(run.save(tmp_path / "run.npz"))
    rebuilt, how = robot_from_source(result.info["robot_source"])
    assert "recorded arguments" in how and rebuilt.joint_names == ["r_shoulder", "r_elbow"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RobotLoadWarning)
        warnings.simplefilter("error", MissingMeshWarning)
        out = write_snapshot(result, tmp_path / "xacro.html")
    assert out.stat().st_size > 10_000


def test_xacro_args_on_a_urdf_are_refused(tmp_path):
    from lumptrack.errors import SettingsError

    with pytest.raises(SettingsError, match="xacro_args apply to a .xacro file only"):
        load_robot("ur5", xacro_args={"a": "b"})
