"""Any arm a user brings: ROS packages, mimic grippers, broken inertials, snapshots of it all."""

from __future__ import annotations

import io
import os
import warnings
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from PIL import Image

from lumptrack.cli import main
from lumptrack.control.controllers import (
    RobustTrackingController,
    TrackingGains,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import (
    EndEffectorWarning,
    InertiaRepairWarning,
    MissingMeshWarning,
    RobotLoadWarning,
    RobotMismatchError,
    RobotModelError,
    SaturationWarning,
    SettingsError,
)
from lumptrack.model._inertia import REPAIR_ABSOLUTE
from lumptrack.model._packages import resolve_mesh
from lumptrack.model.robots import load_robot, robot_for_result
from lumptrack.references.trajectories import SinusoidalJointReference
from lumptrack.sim.plant import Plant
from lumptrack.sim.simulate import SimulationResult, simulate
from lumptrack.viz import SnapshotSettings, write_snapshot
from support.browser import HeadlessChromium, find_chromium
from support.corpus import (
    add_mimic_gripper,
    erd_robots,
    ros_package,
    strip_inertials,
)
from support.corpus import kinematic_result as kinematic

UR5 = "ur_description/urdf/ur5_robot.urdf"


def quiet_load(*args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EndEffectorWarning)
        return load_robot(*args, **kwargs)


# -- a ROS package -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    """UR5 as a ROS package: package 'ur_description' in folder 'ur_e_description', one mesh
    (the forearm's visual) missing."""
    where = tmp_path_factory.mktemp("ros")
    return ros_package(
        erd_robots() / UR5, where, package="ur_description", folder="ur_e_description",
        missing=("forearm.dae",),
    )  # fmt: skip


def test_ros_package_loads_from_its_path_and_names_the_missing_mesh(package):
    with pytest.warns(MissingMeshWarning) as caught:
        robot = load_robot(package, end_effector="tool0")
    message = str(caught[0].message)
    assert "forearm_link" in message and "package://ur_description/meshes/ur5/visual/forearm.dae"
    assert "ur_e_description" in message  # where it looked
    assert [m.link for m in robot.missing_meshes] == ["forearm_link"]
    assert robot.name == "ur5" and robot.source.kind == "urdf"
    # every other mesh is found inside the package folder, not in example-robot-data
    visual = robot.geometry("visual")
    paths = [o.meshPath for o in visual.geometryObjects]
    assert len(paths) == 6 and all("ur_e_description/meshes" in p for p in paths)


@pytest.fixture(scope="module")
def package_snapshot(package, tmp_path_factory):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MissingMeshWarning)
        robot = load_robot(package, end_effector="tool0")
    folder = tmp_path_factory.mktemp("run")
    saved = kinematic(robot).save(folder / "run.npz")
    with pytest.warns(MissingMeshWarning) as caught:  # at load, then at drawing
        html = write_snapshot(saved, folder / "run.html")
    assert any("'forearm_link' as its collision geometry" in str(w.message) for w in caught)
    return robot, saved, html


def test_cli_snapshot_from_another_folder_needs_no_robot(package_snapshot, tmp_path, capsys):
    _, saved, _ = package_snapshot
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    cwd = os.getcwd()
    try:
        os.chdir(elsewhere)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MissingMeshWarning)
            assert main(["snapshot", str(saved), "--out", "here.html"]) == 0
    finally:
        os.chdir(cwd)
    assert (elsewhere / "here.html").stat().st_size > 1e6
    err = capsys.readouterr().err
    assert "ur_e_description/urdf/ur5_robot.urdf" in err  # says where the robot came from


def test_snapshot_rebuilds_from_embedded_text_when_the_file_is_gone(package, tmp_path):
    copy = tmp_path / "copy" / "urdf"
    copy.mkdir(parents=True)
    moved = copy / "arm.urdf"
    moved.write_text(package.read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MissingMeshWarning)
        robot = load_robot(moved, end_effector="tool0")
    result = kinematic(robot)
    moved.unlink()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MissingMeshWarning)
        rebuilt, how = robot_for_result(
            result.info, result.robot, result.joint_names, package_dirs=[package.parent.parent]
        )
    assert "embedded" in how and "gone" in how
    assert rebuilt.joint_names == robot.joint_names
    assert len(rebuilt.geometry().geometryObjects) == 6  # meshes from --package-dir


def test_a_robot_whose_joints_differ_is_refused_by_name(package_snapshot):
    robot, saved, _ = package_snapshot
    result = SimulationResult.load(saved)
    with pytest.raises(RobotMismatchError, match="'panda_joint1'.*'shoulder_pan_joint'"):
        robot_for_result(result.info, result.robot, result.joint_names, robot="panda")
    assert main(["snapshot", str(saved), "--robot", "panda", "--out", "x.html"]) == 2


@pytest.mark.browser
def test_package_snapshot_draws_real_meshes_and_the_stand_in(package_snapshot):
    if find_chromium() is None:
        pytest.skip("headless Chromium not found")
    _, _, html = package_snapshot
    node = "viewer.scene_tree.find(['meshcat', 'lumptrack', 'robot', 'elbow_joint', {name}])"
    with HeadlessChromium(width=480, height=360) as browser:
        report = browser.load(html, settle=0.5)
        assert report.errors == [], report.errors
        browser.wait_for("window.viewer && viewer.animator.actions.length > 0")
        names = browser.evaluate(
            "Object.keys(viewer.scene_tree.find(['meshcat','lumptrack','robot','elbow_joint'])"
            ".children)"
        )
        stand_in = [n for n in names if n.startswith("stand_in_")]
        assert stand_in, names
        shots = {}
        for label, hide in (("all", None), ("no stand-in", stand_in[0]), ("no robot", "*")):
            if hide == "*":
                browser.evaluate(
                    "viewer.scene_tree.find(['meshcat','lumptrack','robot']).object.visible"
                    " = false; true"
                )
            elif hide is not None:
                browser.evaluate(node.format(name=repr(hide)) + ".object.visible = false; true")
            browser.show_snapshot_time(0.0)
            shots[label] = np.asarray(Image.open(io.BytesIO(browser.screenshot())).convert("RGB"))
        report = browser.report()

    def changed(a, b):
        return float(np.mean(np.max(np.abs(a.astype(int) - b.astype(int)), axis=-1) > 24))

    robot_share = changed(shots["all"], shots["no robot"])
    stand_in_share = changed(shots["all"], shots["no stand-in"])
    print(f"robot covers {robot_share:.1%} of the view, the stand-in {stand_in_share:.1%}")
    assert stand_in_share > 0.002  # the stand-in is drawn
    assert robot_share > stand_in_share + 0.01  # and the real meshes besides it
    assert report.errors == []


# -- mesh resolution -----------------------------------------------------------------------


def _mesh_package(tmp_path, name="arm_description", folder="arm_pkg"):
    root = tmp_path / folder
    (root / "meshes").mkdir(parents=True)
    (root / "urdf").mkdir()
    (root / "package.xml").write_text(f"<package><name>{name}</name></package>")
    (root / "meshes" / "Link.STL").write_bytes(b"solid x\nendsolid x\n")
    return root


@pytest.mark.parametrize(
    "uri",
    [
        "package://arm_description/meshes/link.stl",  # any-case name and extension
        "../meshes/Link.STL",  # relative to the URDF
        "package://meshes/Link.STL",  # broken: package name is a sub-folder
    ],
)
def test_meshes_are_found_as_ros_finds_them(tmp_path, uri):
    root = _mesh_package(tmp_path)
    lookup = resolve_mesh(uri, urdf_dir=root / "urdf")
    assert lookup.path == str((root / "meshes" / "Link.STL").resolve()), lookup


def test_package_dirs_and_ros_environment_are_searched(tmp_path, monkeypatch):
    root = _mesh_package(tmp_path, folder="src/somewhere")
    uri = "package://arm_description/meshes/Link.STL"
    assert resolve_mesh(uri, urdf_dir=None).path is None
    assert resolve_mesh(uri, urdf_dir=None, package_dirs=(str(tmp_path / "src"),)).path
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path))
    assert resolve_mesh(uri, urdf_dir=None).path == str(root / "meshes" / "Link.STL")
    monkeypatch.delenv("ROS_PACKAGE_PATH")
    share = tmp_path / "install" / "share" / "arm_description" / "meshes"
    share.mkdir(parents=True)
    (share / "Link.STL").write_bytes(b"solid x\nendsolid x\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "install"))
    assert resolve_mesh(uri, urdf_dir=None).path == str(share / "Link.STL")


def test_a_mesh_found_only_by_name_is_said(tmp_path):
    root = _mesh_package(tmp_path)
    lookup = resolve_mesh("package://arm_description/visual/link.stl", urdf_dir=root / "urdf")
    assert lookup.guessed and lookup.path.endswith("Link.STL")


def test_upper_case_mesh_files_load_and_draw(tmp_path):
    path = ros_package(
        erd_robots() / "so_arm_description/urdf/so101.urdf", tmp_path, package="so_arm",
        folder="so_arm_ws", upper_case=True,
    )  # fmt: skip
    robot = load_robot(path, end_effector="gripper_frame_link")
    assert robot.missing_meshes == ()
    assert all(o.meshPath.endswith(".STL") for o in robot.geometry().geometryObjects)


# -- mimic joints and grippers -------------------------------------------------------------


def test_talos_left_arm_loads_as_an_arm_with_its_gripper_locked():
    """Talos' left arm: its gripper joint leads six <mimic> joints (typed fixed here)."""
    path = erd_robots() / "talos_data/robots/talos_left_arm.urdf"
    assert path.read_text().count("<mimic") >= 6
    with pytest.warns(EndEffectorWarning, match="arm_left_7_joint"):
        robot = load_robot(path)
    assert robot.joint_names == [f"arm_left_{k}_joint" for k in range(2, 8)]
    assert robot.locked_joints == ("gripper_left_joint",)
    assert "'gripper'" in robot.locked_reasons["gripper_left_joint"]
    assert robot.mimic["gripper_left_inner_double_joint"][0] == "gripper_left_joint"
    # the gripper can be freed: then it is a seventh joint
    assert load_robot(path, lock_grippers=False, end_effector="arm_left_7_link").nv == 7


def test_an_arm_with_a_mimic_gripper_loads_with_the_gripper_locked(tmp_path):
    xml = add_mimic_gripper((erd_robots() / UR5).read_text(), parent="tool0")
    path = tmp_path / "ur5_gripper.urdf"
    path.write_text(xml)
    robot = load_robot(path, end_effector="tool0")
    assert robot.nv == 6
    assert set(robot.locked_joints) == {"grip_finger_left_joint", "grip_finger_right_joint"}
    assert "finger" in robot.locked_reasons["grip_finger_left_joint"]
    # the locked fingers' mass rides on the wrist
    plain = load_robot("ur5")
    wrist = robot.model.getJointId("wrist_3_joint")
    assert robot.model.inertias[wrist].mass == pytest.approx(plain.model.inertias[wrist].mass + 0.4)
    # free the gripper: the mimic follower is refused by name, with the remedy
    with pytest.raises(RobotModelError, match="'grip_finger_right_joint' is a mimic joint"):
        load_robot(path, end_effector="tool0", lock_grippers=False, mimic="lock")
    free = load_robot(path, end_effector="tool0", lock_grippers=False)  # the follower follows
    assert free.nv == 7 and free.joint_names[-1] == "grip_finger_left_joint"
    # any joint may be named, the follower too: its leader is locked with it
    with pytest.warns(RobotLoadWarning, match="'grip_finger_left_joint' is locked too"):
        pair = load_robot(
            path, end_effector="tool0", lock_grippers=False,
            locked_joints=["grip_finger_right_joint"],
        )  # fmt: skip
    assert pair.nv == 6 and "locked together" in pair.locked_reasons["grip_finger_left_joint"]


def test_baxter_left_arm_gets_an_end_effector_on_that_arm_and_saturation_is_said():
    path = erd_robots() / "baxter_description/urdf/baxter.urdf"
    left = [f"left_{j}" for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2")]
    with pytest.warns(EndEffectorWarning) as caught:
        robot = load_robot(path, free_joints=left)
    assert robot.joint_names == left
    frame = robot.model.frames[robot.end_effector_id]
    assert robot.model.names[frame.parentJoint] == "left_w2"
    assert robot.end_effector in str(caught[0].message)
    assert robot.end_effector != "sonar_ring"
    # a fast reference with stiff gains: the URDF effort limits clip it, and it is said
    A_e = nominal_diagonal_A_e(robot)
    controller = RobustTrackingController(
        robot, A_e=A_e, estimator_gains=EstimatorGains(100.0),
        tracking_gains=TrackingGains.from_bandwidth(20.0), Ts=2e-3,
    )  # fmt: skip
    reference = SinusoidalJointReference(robot, np.full(7, 0.5), 2.0, center=robot.home_theta)
    with pytest.warns(SaturationWarning, match="left_"):
        result = simulate(Plant(robot), controller, reference, duration=0.5)
    fraction = np.asarray(result.info["saturated_fraction"])
    assert fraction.shape == (7,) and fraction.max() > 0.05
    clipped = np.isclose(np.abs(result.tau), robot.effort_limits, rtol=1e-9)
    assert np.allclose(fraction, clipped.mean(axis=0))


# -- inertia -------------------------------------------------------------------------------


def _rr_text():
    from lumptrack.model.rr_urdf import rr_arm_urdf

    return rr_arm_urdf()


def test_a_tiny_inertia_violation_is_repaired_with_a_warning(tmp_path):
    xml = _rr_text().replace('ixx="1e-05"', f'ixx="{-0.35 * REPAIR_ABSOLUTE}"', 1)
    path = tmp_path / "arm.urdf"
    path.write_text(xml)
    with pytest.warns(InertiaRepairWarning, match="link 'link1'"):
        robot = load_robot(path, end_effector="tip")
    (repair,) = robot.inertia_repairs
    assert repair.before[0] < 0 and repair.after[0] == 0.0
    assert "inertia repaired: link 'link1'" in robot.describe()
    moments = np.linalg.eigvalsh(robot.model.inertias[1].inertia)
    assert moments.min() >= 0


def test_a_gross_violation_is_refused_with_both_remedies(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(_rr_text().replace('ixx="1e-05"', 'ixx="-0.001"', 1))
    with pytest.raises(RobotModelError, match="link 'link1'.*inertia=\"geometry\""):
        load_robot(path, end_effector="tip")


def test_geometry_inertia_matches_the_closed_form_of_a_cylinder(tmp_path):
    """The RR arm without inertials: each link is its 0.015 m x l cylinder plus a sphere."""
    path = tmp_path / "arm.urdf"
    path.write_text(strip_inertials(_rr_text()))
    with pytest.raises(RobotModelError, match='moves nothing with mass.*inertia="geometry"'):
        load_robot(path, end_effector="tip")
    with pytest.warns(InertiaRepairWarning, match="given an inertial from their geometry"):
        robot = load_robot(path, end_effector="tip", inertia="geometry", density=2700.0)
    root = ET.fromstring(_rr_text())
    link = root.find("link[@name='link1']")
    length = float(link.find("visual/geometry/cylinder").get("length"))
    radius = 0.015
    sphere = 0.025
    v_cyl, v_sph = np.pi * radius**2 * length, 4 / 3 * np.pi * sphere**3
    fill = next(f for f in robot.inertia_fills if f.link == "link1")
    assert fill.mass == pytest.approx(2700.0 * (v_cyl + v_sph))
    assert fill.com[0] == pytest.approx(v_cyl * length / 2 / (v_cyl + v_sph))
    assert "visual: cylinder, sphere" in fill.source
    # the inertia about the joint axis (y): cylinder along x about its end plus the sphere
    m_c, m_s = 2700.0 * v_cyl, 2700.0 * v_sph
    about_joint = m_c * (3 * radius**2 + length**2) / 12 + m_c * (length / 2) ** 2
    about_joint += 0.4 * m_s * sphere**2
    inertia = robot.model.inertias[1]
    c = np.asarray(inertia.lever)
    about_origin = inertia.inertia[1, 1] + inertia.mass * (c[0] ** 2 + c[2] ** 2)
    assert about_origin == pytest.approx(about_joint, rel=1e-9)
    # a total mass instead of a density
    with pytest.warns(InertiaRepairWarning, match="total 3 kg"):
        heavy = load_robot(path, end_effector="tip", inertia="geometry", total_mass=3.0)
    assert sum(f.mass for f in heavy.inertia_fills) == pytest.approx(3.0)
    with pytest.raises(SettingsError, match="either density or total_mass"):
        load_robot(path, inertia="geometry", density=1.0, total_mass=1.0)


def test_repr_is_one_line_and_describe_says_it_all():
    robot = load_robot("panda")
    assert "\n" not in repr(robot) and "panda" in repr(robot)
    text = robot.describe()
    for fragment in ("panda_joint1", "effort", "body mass", "locked panda_finger_joint1"):
        assert fragment in text


@pytest.mark.slow
def test_snapshot_of_baxter_fits_the_byte_budget(tmp_path):
    path = erd_robots() / "baxter_description/urdf/baxter.urdf"
    left = [f"left_{j}" for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2")]
    robot = quiet_load(path, free_joints=left)
    result = kinematic(robot, duration=3.0)
    out = write_snapshot(result, tmp_path / "baxter.html", robot=robot)
    size = out.stat().st_size
    print(f"3 s Baxter snapshot: {size / 1e6:.2f} MB (meshes simplified to fit 15 MB)")
    assert size <= 15e6


def test_snapshot_meshes_are_simplified_to_the_budget_asked(tmp_path):
    robot = load_robot("ur5")
    result = kinematic(robot, duration=1.0)
    full = write_snapshot(result, tmp_path / "full.html", robot=robot)
    small = write_snapshot(
        result, tmp_path / "small.html", robot=robot, settings=SnapshotSettings(max_bytes=4e6)
    )
    print(f"UR5: {full.stat().st_size / 1e6:.2f} MB as is, {small.stat().st_size / 1e6:.2f} MB")
    assert small.stat().st_size <= 4e6 < full.stat().st_size
