"""Animated HTML snapshots: built by a real meshcat server, checked in headless Chromium."""

from __future__ import annotations

import base64
import html
import io
import os
import re
from functools import cache

import numpy as np
import pytest
import umsgpack
from PIL import Image

from lumptrack.cli import main
from lumptrack.control.controllers import RobustTrackingController
from lumptrack.errors import (
    MissingMeshWarning,
    RobotMismatchError,
    SettingsError,
    VisualizationError,
)
from lumptrack.model.robots import load_robot
from lumptrack.model.rr_arm import RRArmParameters
from lumptrack.sim.simulate import SimulationResult, simulate
from lumptrack.studies.scenarios import arm_tracking_scenario
from lumptrack.viz import MeshcatServer, SnapshotSettings, connect, notebook_view, write_snapshot
from lumptrack.viz import meshcat as snapshot_module
from lumptrack.viz._processes import processes_with_env
from support.browser import HeadlessChromium, find_chromium

from conftest import robot

DURATION = {"rr": 20.0, "ur5": 5.0}  # [s] simulated runs (the issue bounds the 20 s RR's size)
SIZE_LIMIT = {"rr": 2e6, "ur5": 15e6}  # [bytes]
LONG = 60.0  # [s] a run long enough for the default max_frames to bind: the largest file
WIDTH, HEIGHT = 480, 360  # [px]


@cache
def run(name: str) -> SimulationResult:
    """The generic uncertain-arm experiment with the robust controller, once per session."""
    arm = robot(name)
    sc = arm_tracking_scenario(arm)
    controller = RobustTrackingController(
        arm,
        A_e=sc.A_e,
        estimator_gains=sc.estimator_gains,
        tracking_gains=sc.tracking_gains,
        Ts=sc.Ts,
    )
    return simulate(sc.plant, controller, sc.reference, duration=DURATION[name], A_e=sc.A_e)


def kinematic_run(name: str, duration: float) -> SimulationResult:
    """A result that follows the scenario's reference exactly (no dynamics needed)."""
    arm = robot(name)
    reference = arm_tracking_scenario(arm).reference
    Ts = 1e-3
    t = np.arange(int(round(duration / Ts)) + 1) * Ts
    q_ref, v_ref, a_ref = reference.evaluate(t)
    zeros = np.zeros_like(v_ref)
    return SimulationResult(
        t=t, q=q_ref, v=v_ref, q_ref=q_ref, v_ref=v_ref, a_ref=a_ref, tau=zeros,
        tau_command=zeros, v_hat=v_ref, eta_hat=zeros, eta=zeros, qdd=a_ref, friction=zeros,
        disturbance=zeros, y=q_ref, Ts=Ts, robot=arm.name, controller="kinematic",
        joint_names=arm.joint_names,
    )  # fmt: skip


@pytest.fixture(scope="module")
def snapshots(tmp_path_factory):
    folder = tmp_path_factory.mktemp("snapshots")
    return {
        name: write_snapshot(run(name), folder / f"{name}.html", robot=robot(name))
        for name in DURATION
    }


def our_servers() -> list[int]:
    """meshcat servers started by this test process (tagged with our pid)."""
    return processes_with_env(snapshot_module.OWNER_ENV, str(os.getpid()))


def commands(html: str) -> list[dict]:
    """The meshcat commands embedded in a static snapshot, decoded."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [umsgpack.unpackb(base64.b64decode(blob)) for blob in blobs]


def require_browser() -> str:
    path = find_chromium()
    if path is None:
        reason = "headless Chromium not found (Debian: apt-get install chromium)"
        if os.environ.get("LUMPTRACK_REQUIRE_BROWSER") == "1":
            pytest.fail(f"LUMPTRACK_REQUIRE_BROWSER=1 but {reason}")
        pytest.skip(reason)
    return path


@pytest.fixture(scope="module")
def browser():
    """One headless Chromium for every browser test of the module."""
    require_browser()
    with HeadlessChromium(width=WIDTH, height=HEIGHT) as chromium:
        yield chromium


def pixels(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def changed_share(a: np.ndarray, b: np.ndarray) -> float:
    """Share of pixels whose colour differs by more than 24 levels in some channel."""
    return float(np.mean(np.max(np.abs(a - b), axis=-1) > 24))


# -- the files -----------------------------------------------------------------------------


def test_rr_snapshot_of_a_20_s_run_is_under_2_mb(snapshots):
    assert DURATION["rr"] == 20.0
    size = snapshots["rr"].stat().st_size
    print(f"rr, 20 s robust run: {size / 1e6:.2f} MB")
    assert size < SIZE_LIMIT["rr"]


@pytest.mark.parametrize("name", sorted(SIZE_LIMIT))
def test_the_largest_snapshot_is_under_the_limit(tmp_path, name):
    """At the default max_frames any longer run gives the same size: this bounds them all."""
    result = kinematic_run(name, LONG)
    path = write_snapshot(result, tmp_path / f"{name}.html", robot=robot(name))
    (animation,) = [c for c in commands(path.read_text()) if c["type"] == "set_animation"]
    assert len(animation["animations"][0]["clip"]["tracks"][0]["keys"]) == 900
    size = path.stat().st_size
    print(f"{name}, {LONG:g} s run (900 frames): {size / 1e6:.2f} MB")
    assert size < SIZE_LIMIT[name], f"{name}: {size / 1e6:.2f} MB"


@pytest.mark.parametrize("name", sorted(DURATION))
def test_snapshot_is_self_contained(snapshots, name):
    html = snapshots[name].read_text()
    assert not re.search(r"<script[^>]+src=|<link[^>]+href=|https?://[^\s\"']+\.(js|dae|stl)", html)
    cmds = commands(html)
    kinds = {c["type"] for c in cmds}
    assert {"set_object", "set_transform", "set_animation"} <= kinds
    if name == "ur5":  # the real meshes travel inside the file
        meshes = [c for c in cmds if c["type"] == "set_object" and "dae" in str(c)[:100000]]
        assert len(meshes) >= 6


def test_rr_animation_follows_the_closed_form_kinematics(snapshots):
    """Joint 2's animated position is l1 (cos q1, 0, sin q1) of the simulated q (DESIGN §6)."""
    result = run("rr")
    cmds = commands(snapshots["rr"].read_text())
    (animation,) = [c for c in cmds if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in animation["animations"]}
    assert set(clips) == {
        f"/meshcat/lumptrack/{g}/joint{j}" for g in ("robot", "ghost") for j in (1, 2)
    }
    clip = clips["/meshcat/lumptrack/robot/joint2"]
    fps = clip["fps"]
    assert fps == pytest.approx(30.0)
    track = next(t for t in clip["tracks"] if t["name"] == ".position")
    times = np.array([k["time"] for k in track["keys"]]) / fps  # [s]
    assert len(times) == int((result.t[-1] - result.t[0]) * 30) + 1
    rows = np.rint(times / result.Ts).astype(int)
    q1 = result.q[rows, 0]
    l1 = RRArmParameters().l1
    expected = np.stack([l1 * np.cos(q1), np.zeros_like(q1), l1 * np.sin(q1)], axis=1)
    drawn = np.array([k["value"] for k in track["keys"]])  # in the robot base frame
    np.testing.assert_allclose(drawn, expected, atol=1e-9)
    # and the ghost follows the reference, not the robot
    ghost = next(
        t for t in clips["/meshcat/lumptrack/ghost/joint2"]["tracks"] if t["name"] == ".position"
    )
    q1_ref = result.q_ref[rows, 0]
    drawn_ref = np.array([k["value"] for k in ghost["keys"]])
    np.testing.assert_allclose(drawn_ref[:, 0], l1 * np.cos(q1_ref), atol=1e-9)


def test_long_runs_are_downsampled_to_max_frames(tmp_path):
    result = run("rr")
    settings = SnapshotSettings(fps=30.0, max_frames=101)
    path = write_snapshot(result, tmp_path / "short.html", robot=robot("rr"), settings=settings)
    (animation,) = [c for c in commands(path.read_text()) if c["type"] == "set_animation"]
    clip = animation["animations"][0]["clip"]
    keys = clip["tracks"][0]["keys"]
    assert len(keys) == 101
    assert clip["fps"] == pytest.approx(
        100 / (result.t[-1] - result.t[0])
    )  # the whole run still plays
    assert keys[-1]["time"] / clip["fps"] == pytest.approx(result.t[-1] - result.t[0])
    assert (
        path.stat().st_size
        < write_snapshot(result, tmp_path / "full.html", robot=robot("rr")).stat().st_size
    )


# -- in a real browser ---------------------------------------------------------------------


@pytest.mark.browser
@pytest.mark.parametrize("name", sorted(DURATION))
def test_snapshot_plays_in_headless_chromium(browser, snapshots, name):
    report = browser.load(snapshots[name], settle=0.5)
    assert report.errors == [], report.errors
    browser.wait_for("window.viewer && viewer.animator.actions.length > 0")
    assert browser.evaluate("viewer.animator.playing")  # autoplay
    duration = browser.evaluate("viewer.animator.duration")
    assert duration == pytest.approx(run(name).t[-1], abs=0.05)
    browser.show_snapshot_time(0.0)
    first = pixels(browser.screenshot())
    assert first.shape == (HEIGHT, WIDTH, 3)
    browser.evaluate(
        "viewer.scene_tree.find(['meshcat', 'lumptrack']).object.visible = false; true"
    )
    browser.show_snapshot_time(0.0)
    empty = pixels(browser.screenshot())
    browser.evaluate(
        "viewer.scene_tree.find(['meshcat', 'lumptrack']).object.visible = true;"
        "viewer.scene_tree.find(['meshcat', 'lumptrack', 'robot']).object.visible = false; true"
    )
    browser.show_snapshot_time(0.0)
    reference_only = pixels(browser.screenshot())  # the ghost and the path
    browser.evaluate(
        "viewer.scene_tree.find(['meshcat', 'lumptrack', 'robot']).object.visible = true; true"
    )
    browser.show_snapshot_time(0.5 * duration)
    later = pixels(browser.screenshot())
    browser.show_snapshot_time(0.0)
    again = pixels(browser.screenshot())
    report = browser.report()
    drawn, moved = changed_share(first, empty), changed_share(first, later)
    reference = changed_share(reference_only, empty)
    print(
        f"{name}: robot covers {drawn:.1%} of the view, the reference {reference:.1%}, "
        f"{moved:.1%} changes by t = T/2"
    )
    assert reference > 0.002, f"the reference (ghost, path) covers only {reference:.2%}"
    assert drawn > 0.01, f"the robot covers only {drawn:.2%} of the view"
    assert moved > 0.002, f"only {moved:.3%} of the pixels change: the animation does not play"
    assert changed_share(first, again) < 1e-4  # the change is the animation's, not noise
    assert report.errors == [], report.errors


@pytest.mark.browser
def test_browser_check_sees_script_errors(browser, snapshots, tmp_path):
    """The load check can fail: a snapshot with a throwing script is reported."""
    broken = tmp_path / "broken.html"
    html = snapshots["rr"].read_text()
    broken.write_text(html.replace("<body>", "<body><script>throw new Error('boom');</script>", 1))
    report = browser.load(broken, settle=0.5)
    assert any("boom" in e for e in report.errors), report


# -- the server ----------------------------------------------------------------------------


def _servers_seen_while_building(monkeypatch) -> list:
    """Record, at each scene build, the meshcat servers of this process then running."""
    seen = []
    build = snapshot_module.build_scene

    def spy(*args, **kwargs):
        seen.append(our_servers())
        return build(*args, **kwargs)

    monkeypatch.setattr(snapshot_module, "build_scene", spy)
    return seen


def test_no_server_outlives_a_snapshot(tmp_path, monkeypatch):
    seen = _servers_seen_while_building(monkeypatch)
    assert our_servers() == []
    write_snapshot(run("rr"), tmp_path / "rr.html", robot=robot("rr"))
    assert len(seen) == 1 and len(seen[0]) == 1  # a server did run during the call
    assert our_servers() == []


def test_no_server_outlives_a_failed_snapshot(tmp_path, monkeypatch):
    seen = []

    def failing(*args, **kwargs):
        seen.append(our_servers())
        raise RuntimeError("scene building failed")

    monkeypatch.setattr(snapshot_module, "build_scene", failing)
    with pytest.raises(RuntimeError, match="scene building failed"):
        write_snapshot(run("rr"), tmp_path / "rr.html", robot=robot("rr"))
    assert len(seen) == 1 and len(seen[0]) == 1
    assert our_servers() == []
    assert not (tmp_path / "rr.html").exists()


def test_a_running_server_is_used_and_left_running(tmp_path):
    with MeshcatServer() as server:
        path = write_snapshot(
            run("rr"), tmp_path / "rr.html", robot=robot("rr"), zmq_url=server.zmq_url
        )
        assert our_servers() == [server.pid]
        vis = connect(server.zmq_url)  # the scene stays in the live viewer
        paths = {c.get("path", "") for c in commands(vis.static_html())}
        assert "/meshcat/lumptrack/robot/joint2" in paths
        vis.window.close()
    assert path.stat().st_size > 0
    assert our_servers() == []


def test_nobody_at_the_address_is_a_clear_error():
    with pytest.raises(VisualizationError, match="no meshcat server answers"):
        connect("tcp://127.0.0.1:1", timeout=0.5)


def test_result_of_another_robot_is_refused_before_any_server_starts(tmp_path):
    with pytest.raises(RobotMismatchError, match="differ from the result's.*'joint1'"):
        write_snapshot(run("rr"), tmp_path / "x.html", robot=robot("ur5"))
    assert our_servers() == []


def test_settings_are_validated():
    for bad in ({"fps": 0.0}, {"fps": float("nan")}, {"max_frames": 1}, {"ghost": "shadow"}):
        with pytest.raises(SettingsError):
            SnapshotSettings(**bad)


# -- command line --------------------------------------------------------------------------


def test_cli_snapshot_takes_the_robot_from_the_result(tmp_path, capsys):
    saved = run("rr").save(tmp_path / "rr.npz")
    out = tmp_path / "out" / "rr.html"
    assert main(["snapshot", str(saved), "--out", str(out), "--fps", "10"]) == 0
    assert out.stat().st_size > 0
    assert str(out) in capsys.readouterr().out
    assert main(["snapshot", str(tmp_path / "missing.npz"), "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert our_servers() == []


def test_notebook_view_embeds_the_whole_snapshot(snapshots):
    view = notebook_view(snapshots["rr"], height=300)
    assert "<iframe srcdoc=" in view.data and "height: 300px" in view.data
    (source,) = re.findall(r'srcdoc="([^"]*)"', view.data)
    assert html.unescape(source) == snapshots["rr"].read_text()
    with pytest.raises(VisualizationError, match="does not exist"):
        notebook_view(snapshots["rr"].with_name("missing.html"))


BROKEN_URDF = """<robot name="broken_mesh">
  <link name="base"/>
  <link name="l1">
    <inertial><mass value="1"/><origin xyz="0.1 0 0"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="missing_mesh.stl"/></geometry></visual>
  </link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
  <link name="tip"/>
  <joint name="tip_joint" type="fixed"><parent link="l1"/><child link="tip"/>
    <origin xyz="0.2 0 0"/></joint>
</robot>
"""


def test_a_missing_mesh_never_stops_a_snapshot_and_a_failure_leaves_no_server(
    tmp_path, monkeypatch
):
    """The mesh file is gone: a stand-in is drawn. A real failure inside scene building
    (the stand-in drawing made to raise) leaves no server behind."""
    urdf = tmp_path / "broken_mesh.urdf"
    urdf.write_text(BROKEN_URDF)
    with pytest.warns(MissingMeshWarning, match="missing_mesh.stl"):
        arm = load_robot(urdf, end_effector="tip")
    t = np.linspace(0.0, 1.0, 11)
    q = np.sin(t)[:, None]
    zeros = np.zeros_like(q)
    result = SimulationResult(
        t=t, q=q, v=zeros, q_ref=q, v_ref=zeros, a_ref=zeros, tau=zeros, tau_command=zeros,
        v_hat=zeros, eta_hat=zeros, eta=zeros, qdd=zeros, friction=zeros, disturbance=zeros,
        y=q, Ts=0.1, robot=arm.name, controller="none", joint_names=arm.joint_names,
    )  # fmt: skip
    with pytest.warns(MissingMeshWarning, match="'l1' as a capsule along the link"):
        out = write_snapshot(result, tmp_path / "stand_in.html", robot=arm)
    paths = [str(c.get("path", "")) for c in commands(out.read_text())]
    assert any("/j1/stand_in_0_l1" in p for p in paths), paths
    seen = _servers_seen_while_building(monkeypatch)

    def fail(*args, **kwargs):
        raise VisualizationError("drawing failed")

    monkeypatch.setattr(snapshot_module, "_load_stand_ins", fail)
    with pytest.raises(VisualizationError, match="drawing failed"):
        write_snapshot(result, tmp_path / "broken.html", robot=arm)
    assert len(seen) == 1 and len(seen[0]) == 1
    assert our_servers() == []
