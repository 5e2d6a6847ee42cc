"""Descriptions as users write them: names, prefixes, ``~``, meshes, and rebuilt robots."""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.errors import MissingMeshWarning, RobotLoadWarning, RobotMismatchError
from lumptrack.model.robots import load_robot, robot_from_source

LINK = """  <link name="{name}">
    <inertial><origin xyz="0 0 0.1"/><mass value="{mass}"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.004" ixy="0" ixz="0" iyz="0"/></inertial>
    {visual}
  </link>
"""
JOINT = """  <joint name="{name}" type="{kind}">
    <parent link="{parent}"/><child link="{child}"/><origin xyz="0 0 {z}"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="50" velocity="3"/>
  </joint>
"""


def arm_urdf(visual: str = "", extra: str = "", tool: str = "tool", n_meshes: int = 0) -> str:
    """A 2-joint arm; ``tool`` names both a fixed joint and the link it carries."""
    meshes = "".join(
        f'<visual><geometry><mesh filename="{visual or "package://gone/m"}{k}.stl"/>'
        "</geometry></visual>"
        for k in range(n_meshes)
    )
    links = (
        LINK.format(name="base", mass=2.0, visual="")
        + LINK.format(name="upper", mass=1.0, visual=meshes)
        + LINK.format(name="fore", mass=0.6, visual="")
        + LINK.format(name=tool, mass=0.1, visual="")
    )
    joints = (
        JOINT.format(name="shoulder", kind="revolute", parent="base", child="upper", z=0.1)
        + JOINT.format(name="elbow", kind="revolute", parent="upper", child="fore", z=0.3)
        + JOINT.format(name=tool, kind="fixed", parent="fore", child=tool, z=0.25)
    )
    return f'<?xml version="1.0"?>\n<robot name="arm">\n{links}{joints}{extra}</robot>\n'


def _load(path, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RobotLoadWarning)
        return load_robot(path, **options)


def test_a_home_relative_path_is_expanded(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    (tmp_path / "arm.urdf").write_text(arm_urdf())
    robot = _load("~/arm.urdf", end_effector="tool")
    assert robot.source.location == str((tmp_path / "arm.urdf").resolve())


def test_an_undeclared_xml_prefix_is_accepted_as_urdfdom_does(tmp_path):
    gazebo = (
        '<gazebo reference="fore"><sensor:camera name="cam"><xacro:foo value="1"/>'
        "</sensor:camera></gazebo>\n"
    )
    path = tmp_path / "gazebo.urdf"
    path.write_text(arm_urdf(extra=gazebo))
    robot = _load(path, end_effector="tool")
    assert robot.joint_names == ["shoulder", "elbow"]
    # Pinocchio reads the same arm from the same text
    assert robot.model.nv == pin.buildModelFromXML(path.read_text()).nv
    broken = tmp_path / "broken.urdf"
    broken.write_text(arm_urdf().replace("</robot>", ""))
    with pytest.raises(Exception, match="not well-formed"):
        _load(broken)


def test_a_link_and_a_joint_of_one_name_never_crash_a_run(tmp_path):
    from lumptrack.control.controllers import ComputedTorqueController, TrackingGains
    from lumptrack.references.trajectories import SinusoidalJointReference
    from lumptrack.sim.metrics import tracking_metrics
    from lumptrack.sim.plant import Plant
    from lumptrack.sim.simulate import simulate

    path = tmp_path / "clash.urdf"
    path.write_text(arm_urdf(tool="gripper"))
    robot = _load(path, end_effector="gripper", lock_grippers=False)
    kinds = {f.type for f in robot.model.frames if f.name == "gripper"}
    assert len(kinds) == 2  # a link and a fixed joint frame
    assert robot.model.frames[robot.end_effector_id].type == pin.FrameType.BODY
    ref = SinusoidalJointReference(robot, [[0.1, 0.1]], [[1.0, 1.0]])
    ctrl = ComputedTorqueController(
        robot, tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3
    )
    run = simulate(Plant(robot), ctrl, ref, duration=0.2)
    metrics = tracking_metrics(run, robot, transient=0.1)
    assert np.isfinite(metrics.rms_joint_error).all()
    expected = robot.frame_position(robot.configuration([0.0, 0.0]))
    assert np.allclose(expected, [0, 0, 0.65])


def test_the_missing_mesh_warning_names_a_few_and_counts_the_rest(tmp_path):
    path = tmp_path / "meshless.urdf"
    path.write_text(arm_urdf(n_meshes=14))
    with pytest.warns(MissingMeshWarning) as caught:
        load_robot(path, end_effector="tool")
    (message,) = [str(w.message) for w in caught if "not found" in str(w.message)]
    assert "14 mesh file(s) not found" in message and "and 11 more" in message
    assert len(message) < 1000, len(message)


def test_results_keep_the_package_folders_and_rebuild_with_meshes(tmp_path):
    package = tmp_path / "somewhere" / "arm_description"
    (package / "meshes").mkdir(parents=True)
    (package / "package.xml").write_text("<package><name>arm_description</name></package>")
    from support.mjcf_corpus import box_stl

    box_stl(package / "meshes" / "m0.stl", [0, 0, 0], [0.05, 0.05, 0.3])
    urdf = tmp_path / "elsewhere" / "arm.urdf"
    urdf.parent.mkdir()
    urdf.write_text(arm_urdf(visual="package://arm_description/meshes/m", n_meshes=1))
    robot = _load(urdf, end_effector="tool", package_dirs=[package.parent])
    assert not robot.missing_meshes
    record = robot.source.to_dict()
    assert record["options"]["package_dirs"] == [str(package.parent.resolve())]
    with warnings.catch_warnings():
        warnings.simplefilter("error", MissingMeshWarning)  # found again, from the record
        rebuilt, _ = robot_from_source(record)
    assert not rebuilt.missing_meshes and rebuilt.geometry().ngeoms == 1


def test_plot_rebuilds_the_results_robot_and_refuses_other_joints(tmp_path):
    from lumptrack import plot
    from lumptrack.control.controllers import ComputedTorqueController, TrackingGains
    from lumptrack.references.trajectories import SinusoidalJointReference
    from lumptrack.sim.plant import Plant
    from lumptrack.sim.simulate import SimulationResult, simulate

    path = tmp_path / "variant.urdf"
    path.write_text(arm_urdf())
    robot = _load(path, end_effector="tool")
    ref = SinusoidalJointReference(robot, [[0.1, 0.1]], [[1.0, 1.0]])
    ctrl = ComputedTorqueController(
        robot, tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3
    )
    saved = simulate(Plant(robot), ctrl, ref, duration=0.1).save(tmp_path / "r.npz")
    result = SimulationResult.load(saved)
    figure = plot.end_effector(result)  # rebuilt from the result's file, not by its name
    assert figure is not None
    with pytest.raises(RobotMismatchError, match="does not match the result"):
        plot.end_effector(result, "ur5")


def test_an_unreadable_mesh_is_drawn_as_a_stand_in(tmp_path):
    from lumptrack.control.controllers import ComputedTorqueController, TrackingGains
    from lumptrack.references.trajectories import SinusoidalJointReference
    from lumptrack.sim.plant import Plant
    from lumptrack.sim.simulate import simulate
    from lumptrack.viz import write_snapshot

    (tmp_path / "m0.stl").write_bytes(b"solid \x00\xff not a mesh" * 9)
    path = tmp_path / "garbage.urdf"
    path.write_text(arm_urdf(visual=str(tmp_path / "m"), n_meshes=1))
    robot = _load(path, end_effector="tool")
    with pytest.warns(MissingMeshWarning, match="cannot be read.*'upper'"):
        geom = robot.geometry("visual")
    assert geom.ngeoms == 0 and [m.link for m in robot.missing_meshes] == ["upper"]
    ref = SinusoidalJointReference(robot, [[0.1, 0.1]], [[1.0, 1.0]])
    ctrl = ComputedTorqueController(
        robot, tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3
    )
    run = simulate(Plant(robot), ctrl, ref, duration=0.1)
    with pytest.warns(MissingMeshWarning, match="stand-in"):
        out = write_snapshot(run, tmp_path / "garbage.html", robot=robot)
    assert out.stat().st_size > 10_000


def test_a_mesh_under_a_wrong_package_name_is_found_in_the_descriptions_package(tmp_path):
    """ROS-Industrial layout: ``package://visual/x.stl`` for ``meshes/irb2400/visual/x.stl``."""
    import trimesh

    package = tmp_path / "abb_irb2400_support"
    (package / "urdf").mkdir(parents=True)
    (package / "meshes" / "irb2400" / "visual").mkdir(parents=True)
    (package / "package.xml").write_text(
        "<package format='2'><name>abb_irb2400_support</name><version>0.0.0</version>"
        "<description>x</description><maintainer email='a@b.c'>a</maintainer>"
        "<license>BSD</license></package>"
    )
    mesh = package / "meshes" / "irb2400" / "visual" / "link_1.stl"
    trimesh.creation.box((0.1, 0.1, 0.3)).export(mesh)
    shape = '<geometry><mesh filename="package://visual/link_1.stl"/></geometry>'
    urdf = package / "urdf" / "irb2400.urdf"
    urdf.write_text(f"""<robot name="irb"><link name="base_link"/>
<link name="link_1"><visual>{shape}</visual><collision>{shape}</collision></link>
<link name="link_2"><inertial><mass value="1"/>
<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
<joint name="joint_1" type="revolute"><parent link="base_link"/><child link="link_1"/>
<axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="100" velocity="2"/></joint>
<joint name="joint_2" type="revolute"><parent link="link_1"/><child link="link_2"/>
<origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
<limit lower="-3" upper="3" effort="100" velocity="2"/></joint></robot>""")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot = load_robot(urdf, inertia="geometry", end_effector="link_2")
    said = [str(w.message) for w in caught if issubclass(w.category, RobotLoadWarning)]
    assert any("found only by file name" in m and str(mesh) in m for m in said), said
    assert robot.missing_meshes == ()
    assert [lookup.path for lookup in robot.guessed_meshes] == [str(mesh.resolve())]
    (fill,) = robot.inertia_fills  # the link without an <inertial> is filled from that mesh
    assert fill.link == "link_1" and np.isclose(fill.mass, 1000 * 0.1 * 0.1 * 0.3)
