"""Animated, self-contained HTML snapshots of a simulation, built by a real meshcat server.

A snapshot is one HTML file (meshcat's ``static_html``) that holds the viewer's
JavaScript, the robot's visual geometry (primitives, or the meshes of an
example-robot-data arm) and one animation clip per moving joint, so it plays the
simulated motion in any browser, offline, with no server.

Scene layout (meshcat paths below ``/meshcat/lumptrack``):

- ``robot/<joint>/<geometry>``: the visual geometry, grouped by its parent joint; the
  animation moves the joint groups only (one track per joint, not per geometry, which
  keeps the file small).
- ``ghost/<joint>/...``: the reference configuration ``q_ref(t)``, translucent: the full
  visual geometry when the robot is drawn by primitives only, a skeleton of cylinders
  between joint origins otherwise (a second copy of an arm's meshes would double the file).
- ``reference_path``: the end-effector reference path as a line.

Meshes (see :mod:`lumptrack.viz._meshes`): a part whose mesh is missing or unreadable is
drawn as a stand-in (its collision geometry, else a capsule along the link) with a
:class:`~lumptrack.errors.MissingMeshWarning` naming it; the meshes of the whole robot,
fixed and locked parts included, are simplified when they would not fit
``SnapshotSettings.max_bytes`` (15 MB) beside the page and the animation.

The whole scene is shifted so that the centre of the motion sits at the origin, where the
viewer's orbit controls look; the camera is placed per arm from the extent of the motion
(looking along the normal of a planar motion, such as the RR arm's).

Server lifetime: :func:`snapshot_html` either connects to a running server (``zmq_url``)
and leaves it running, or starts one in its own process group and kills the whole group
before returning, whatever happened (see :class:`MeshcatServer`).

Interactive use in a notebook (keep one server open and watch it live)::

    from lumptrack.viz import MeshcatServer, build_scene, connect
    server = MeshcatServer().start()          # stays up until server.stop()
    vis = connect(server.zmq_url)
    build_scene(vis, robot, result)           # animates in the browser tab / cell
    vis.jupyter_cell()                        # or open server.web_url
    ...
    server.stop()                             # or use ``with MeshcatServer() as server:``

or from a terminal, ``meshcat-server`` (prints its ``zmq_url``), then
``write_snapshot(result, "run.html", zmq_url=...)`` renders into that viewer too.
"""

from __future__ import annotations

import math
import os
import select
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from html import escape as html_escape
from pathlib import Path

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
import zmq
from meshcat.animation import Animation
from meshcat.visualizer import ViewerWindow
from pinocchio.visualize import MeshcatVisualizer

from lumptrack._compat import deprecated
from lumptrack.errors import (
    LumptrackError,
    MissingMeshWarning,
    SettingsError,
    VisualizationError,
)
from lumptrack.files import atomic_write, check_output_file
from lumptrack.model.robots import Robot, frame_index, robot_for_result
from lumptrack.sim.simulate import SimulationResult
from lumptrack.viz import _meshes
from lumptrack.viz._processes import kill_process_group

ROOT = "lumptrack"
"""Name of the scene node under which everything lumptrack draws lives."""

OWNER_ENV = "LUMPTRACK_MESHCAT_OWNER"
"""Environment variable set in a server started here: the pid of the starting process."""

GHOST_MODES = ("auto", "full", "skeleton", "none")

_GHOST_RGBA = (0.2, 0.85, 0.35, 0.35)
_PAGE_BYTES = 1.5e6  # the viewer's JavaScript and the scene besides meshes and animation [B]
_PATH_COLOR = 0x22CC55
_FIELD_OF_VIEW = math.radians(75.0)  # meshcat's default perspective camera [rad]


# -- server --------------------------------------------------------------------------------


LIFETIME_TIES = ("pdeathsig", "pipe")
"""Ways a started server is tied to the process that started it (both by default):
``"pdeathsig"``, the kernel's parent-death signal (``prctl(PR_SET_PDEATHSIG)``, Linux; it
fires when the *thread* that started the server ends, so start it from a thread that
lives as long as the server), and ``"pipe"``, a watchdog pipe the server reads until the
parent's end closes. Either alone ends the server when the parent is killed, SIGKILL
included."""


class MeshcatServer:
    """A meshcat zmq/web server in its own process group, stopped with the whole group.

    Use it as a context manager, or call :meth:`start` and :meth:`stop` (a notebook that
    keeps the viewer open). :meth:`stop` kills the process group and waits until the
    process is gone; it is safe to call twice. The server dies with the process that
    started it, even one killed with SIGKILL (see :data:`LIFETIME_TIES`), and listens on
    the loopback interface only unless ``host`` says otherwise.

    Attributes:
        zmq_url: Address clients connect to (``tcp://127.0.0.1:6000``), once started.
        web_url: Page of the live viewer, once started.
    """

    def __init__(
        self,
        *,
        startup_timeout: float = 30.0,
        host: str = "127.0.0.1",
        lifetime: tuple[str, ...] = LIFETIME_TIES,
    ):
        """Prepare a server (not started).

        Args:
            startup_timeout: Longest wait for the server to print its addresses [s].
            host: Interface both the zmq socket and the web viewer listen on; default
                loopback only. ``"0.0.0.0"`` opens the viewer to the network.
            lifetime: Which of :data:`LIFETIME_TIES` tie the server to this process (at
                least one).
        """
        if not startup_timeout > 0:
            raise SettingsError(f"startup_timeout must be > 0 s, got {startup_timeout}")
        lifetime = tuple(lifetime)
        if not lifetime or set(lifetime) - set(LIFETIME_TIES):
            raise SettingsError(
                f"lifetime must be a non-empty subset of {LIFETIME_TIES}, got {lifetime}"
            )
        if not isinstance(host, str) or not host or any(c in host for c in " /:"):
            raise SettingsError(f"host must be an interface address like 127.0.0.1, got {host!r}")
        self._startup_timeout = float(startup_timeout)
        self._host = host
        self._lifetime = lifetime
        self._proc: subprocess.Popen | None = None
        self._watchdog: int | None = None
        self._pending = b""
        self.zmq_url: str | None = None
        self.web_url: str | None = None

    @property
    def pid(self) -> int | None:
        """Process id of the server (also its process-group id), or ``None``."""
        return None if self._proc is None else self._proc.pid

    def start(self) -> MeshcatServer:
        """Start the server process and read its addresses; returns ``self``."""
        if self._proc is not None:
            raise VisualizationError("this MeshcatServer is already started")
        env = dict(os.environ, **{OWNER_ENV: str(os.getpid())})
        from lumptrack.viz._meshcat_server import BOOTSTRAP, SERVER_FILE

        command = [sys.executable, "-u", "-c", BOOTSTRAP]  # the ties first, then the imports
        command += ["--server-file", SERVER_FILE]
        command += ["--host", self._host, "--parent", str(os.getpid())]
        pass_fds: tuple[int, ...] = ()
        if "pdeathsig" in self._lifetime:
            command.append("--pdeathsig")
        if "pipe" in self._lifetime:
            read_end, self._watchdog = os.pipe()  # both ends non-inheritable
            command += ["--watchdog-fd", str(read_end)]
            pass_fds = (read_end,)
        try:
            self._proc = subprocess.Popen(
                command,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                bufsize=0,
                env=env,
                pass_fds=pass_fds,
                start_new_session=True,  # its own process group, killed as a whole in stop()
            )
        except BaseException:
            self._close_watchdog()
            raise
        finally:
            for fd in pass_fds:
                os.close(fd)  # only the server holds the read end
        try:
            self.zmq_url = self._read_address("zmq_url=")
            self.web_url = self._read_address("web_url=")
        except BaseException:
            self.stop()
            raise
        return self

    def _close_watchdog(self) -> None:
        fd, self._watchdog = self._watchdog, None
        if fd is not None:
            os.close(fd)

    def _read_address(self, prefix: str) -> str:
        """The rest of the first line of the server's output that starts with ``prefix``."""
        assert self._proc is not None and self._proc.stdout is not None
        fd = self._proc.stdout.fileno()
        deadline = time.monotonic() + self._startup_timeout
        while True:
            lines = self._pending.split(b"\n")
            for k, line in enumerate(lines[:-1]):
                text = line.decode(errors="replace").strip()
                if text.startswith(prefix):
                    self._pending = b"\n".join(lines[k + 1 :])
                    return text.removeprefix(prefix)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise VisualizationError(
                    f"the meshcat server did not print its address within "
                    f"{self._startup_timeout:g} s; is the port range 6000-7000 exhausted?"
                )
            ready, _, _ = select.select([fd], [], [], remaining)
            if not ready:
                continue
            chunk = os.read(fd, 4096)  # unbuffered: select() sees what is still unread
            if not chunk:
                raise VisualizationError(
                    f"the meshcat server exited with code {self._proc.wait()} before "
                    "printing its address; run 'python -m meshcat.servers.zmqserver' to see why"
                )
            self._pending += chunk

    def stop(self) -> None:
        """Kill the server's process group and wait until the server process is gone."""
        proc, self._proc = self._proc, None
        if proc is None:
            self._close_watchdog()
            return
        try:
            kill_process_group(proc)
        finally:
            self._close_watchdog()
            if proc.stdout is not None:
                proc.stdout.close()

    def __enter__(self) -> MeshcatServer:
        return self.start()

    def __exit__(self, *exc_info) -> None:
        self.stop()


class _Window(ViewerWindow):
    """meshcat's client window, with a receive timeout instead of an endless wait."""

    context = zmq.Context.instance()

    def __init__(self, zmq_url: str, timeout: float):
        self.server_proc = None
        self.zmq_url = zmq_url
        self._timeout_ms = int(timeout * 1e3)
        self.zmq_socket = None
        try:
            self.connect_zmq()
            self.web_url = self.request_web_url()
            self.connect_zmq()  # meshcat reconnects after asking the URL (see ViewerWindow)
        except BaseException:
            self.close()
            raise

    def connect_zmq(self) -> None:
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
        self.zmq_socket = self.context.socket(zmq.REQ)
        self.zmq_socket.setsockopt(zmq.RCVTIMEO, self._timeout_ms)
        self.zmq_socket.setsockopt(zmq.SNDTIMEO, self._timeout_ms)
        self.zmq_socket.setsockopt(zmq.LINGER, 0)
        self.zmq_socket.connect(self.zmq_url)

    def close(self) -> None:
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
            self.zmq_socket = None


def connect(zmq_url: str, *, timeout: float = 30.0) -> meshcat.Visualizer:
    """A meshcat ``Visualizer`` talking to the server at ``zmq_url``.

    Args:
        zmq_url: The server's address, e.g. ``"tcp://127.0.0.1:6000"``.
        timeout: Longest wait for any answer of the server [s].

    Raises:
        VisualizationError: Nobody answers at ``zmq_url`` within ``timeout``.
    """
    if not timeout > 0:
        raise SettingsError(f"timeout must be > 0 s, got {timeout}")
    try:
        window = _Window(zmq_url, timeout)
    except zmq.ZMQError as exc:
        raise VisualizationError(
            f"no meshcat server answers at '{zmq_url}' within {timeout:g} s ({exc}); start "
            "one with 'meshcat-server' or leave zmq_url unset to start one for this call"
        ) from exc
    return meshcat.Visualizer(window=window)


# -- scene ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class SnapshotSettings:
    """How a snapshot looks and how large it gets.

    Attributes:
        fps: Animation frame rate [1/s]; the played time is the simulated time.
        max_frames: Most frames in the animation; a longer run is shown at a lower rate
            (``fps`` is reduced so that the whole run fits), which bounds the file size.
        ghost: ``"auto"`` (full ghost for primitive-only robots, skeleton for meshed
            ones), ``"full"``, ``"skeleton"`` or ``"none"``.
        reference_path: Draw the end-effector reference path as a line.
        loop: Play the animation in a loop (else once).
        max_bytes: Size the file aims at [B]: meshes (fixed and locked parts included)
            are simplified when they would not fit beside the page and the animation.
    """

    fps: float = 30.0
    max_frames: int = 900
    ghost: str = "auto"
    reference_path: bool = True
    loop: bool = True
    max_bytes: float = 15e6

    def __post_init__(self):
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise SettingsError(f"fps must be a positive frame rate [1/s], got {self.fps}")
        if int(self.max_frames) != self.max_frames or self.max_frames < 2:
            raise SettingsError(f"max_frames must be an integer ≥ 2, got {self.max_frames}")
        if self.ghost not in GHOST_MODES:
            raise SettingsError(f"ghost must be one of {GHOST_MODES}, got {self.ghost!r}")
        if not (math.isfinite(self.max_bytes) and self.max_bytes >= 3e6):
            raise SettingsError(f"max_bytes must be at least 3e6 B, got {self.max_bytes}")


@dataclass(frozen=True, eq=False)
class AnimationFrames:
    """The instants an animation shows, picked from the rows of a result.

    Attributes:
        index: Row of the result shown by each frame, ``(F,)``; frame ``f`` plays at
            ``f / fps`` seconds after the start.
        fps: Effective frame rate [1/s] (lower than asked when ``max_frames`` binds).
    """

    index: np.ndarray
    fps: float


def _frames(result: SimulationResult, settings: SnapshotSettings) -> AnimationFrames:
    t = np.asarray(result.t, dtype=float)
    duration = float(t[-1] - t[0])
    fps = settings.fps
    if duration * fps + 1 > settings.max_frames:
        fps = (settings.max_frames - 1) / duration
    count = int(math.floor(duration * fps + 1e-9)) + 1
    wanted = t[0] + np.arange(count) / fps
    index = np.clip(np.searchsorted(t, wanted - 0.5 * (t[1] - t[0])), 0, t.size - 1)
    return AnimationFrames(index=index, fps=fps)


def _check_result(robot: Robot, result: SimulationResult) -> None:
    names = list(result.joint_names or ())
    if names and names != list(robot.joint_names):
        differ = [
            f"{a!r} ≠ {b!r}" for a, b in zip(names, robot.joint_names, strict=False) if a != b
        ]
        raise VisualizationError(
            f"the result's joints {names} are not those of robot '{robot.name}' "
            f"{list(robot.joint_names)} ({', '.join(differ) or 'another count'}): a result "
            f"of another robot ('{result.robot}'); draw it on that robot"
        )
    t = np.asarray(result.t)
    if t.ndim != 1 or t.size < 2:
        raise VisualizationError(f"a snapshot needs at least 2 samples, the result has {t.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
        raise VisualizationError("the result's times t are not finite and increasing")
    for name in ("q", "q_ref"):
        value = np.asarray(getattr(result, name))
        if value.shape != (t.size, robot.nq):
            raise VisualizationError(
                f"result.{name} has shape {value.shape}, robot '{robot.name}' needs "
                f"({t.size}, {robot.nq}): is the result from another robot "
                f"(it says '{result.robot}')?"
            )
        if not np.all(np.isfinite(value)):
            raise VisualizationError(f"result.{name} holds non-finite values (a diverged run?)")


class _JointGroupedVisualizer(MeshcatVisualizer):
    """Pinocchio's meshcat loader, with every geometry placed under its parent joint."""

    def __init__(self, model, visual_model, root: str):
        super().__init__(model, None, visual_model)
        self._root = root

    def getViewerNodeName(self, geometry_object, geometry_type):  # noqa: N802 - Pinocchio API
        joint = self.model.names[geometry_object.parentJoint]
        return f"{self._root}/{joint}/{geometry_object.name}"


def _has_meshes(geom: pin.GeometryModel) -> bool:
    return any(obj.meshPath for obj in geom.geometryObjects)


def _load_geometry(
    vis, robot: Robot, geom: pin.GeometryModel, root: str, rgba, targets=None
) -> list[tuple[pin.GeometryObject, str]]:
    """Load each geometry object below ``root/<joint>/<name>`` at its joint placement.

    Args:
        vis: The connected visualizer.
        robot: The robot (its reduced model places the joints).
        geom: The geometry to draw.
        root: Scene path below which the joint groups are made.
        rgba: Colour forced on every object, or ``None`` for their own.
        targets: Triangles each mesh (by index) may keep (see :mod:`lumptrack.viz._meshes`);
            a mesh with a target is simplified and embedded as a triangle buffer.

    Returns:
        The objects that could not be drawn, each with the reason (for stand-ins).
    """
    viz = _JointGroupedVisualizer(robot.model, geom, root)
    viz.viewer = vis
    failed = []
    for index, obj in enumerate(geom.geometryObjects):
        if rgba is not None:
            obj.overrideMaterial = True
        node = vis[viz.getViewerNodeName(obj, pin.GeometryType.VISUAL)]
        placement = obj.placement.homogeneous @ np.diag([*obj.meshScale, 1.0])
        if targets and index in targets:
            try:
                vertices, faces, color = _meshes.load_triangles(obj.meshPath)
                vertices, faces = _meshes.simplify(vertices, faces, targets[index])
            except Exception as exc:  # noqa: BLE001 - any reader failure: a stand-in
                failed.append((obj, f"unreadable ({type(exc).__name__}: {exc})"))
                continue
            rgb = tuple(rgba[:3]) if rgba is not None else (
                color if color is not None and not obj.overrideMaterial else obj.meshColor[:3]
            )  # fmt: skip
            opacity = float(rgba[3]) if rgba is not None else 1.0
            node.set_object(
                mg.TriangularMeshGeometry(vertices.astype(np.float32), faces.astype(np.uint32)),
                mg.MeshLambertMaterial(
                    color=_rgb_int(rgb), transparent=opacity < 1, opacity=opacity
                ),
            )
            node.set_transform(placement)
            continue
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            viz.loadViewerGeometryObject(obj, pin.GeometryType.VISUAL, rgba)
        problems = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
        if problems:
            failed.append((obj, "; ".join(problems).replace("\n", " ")))
            continue
        node.set_transform(placement)
    return failed


def _rgb_int(rgb) -> int:
    r, g, b = (int(round(255 * min(max(float(c), 0.0), 1.0))) for c in rgb[:3])
    return r << 16 | g << 8 | b


_STAND_IN_RGBA = (0.95, 0.55, 0.1, 0.8)


def _load_stand_ins(vis, robot: Robot, root: str, parts: list[tuple[str, str]]) -> None:
    """Draw each ``(link, reason)`` part as its collision geometry or a capsule, and warn."""
    if not parts:
        return
    model = robot.model
    collision = None
    drawn = []
    for k, (link, reason) in enumerate(dict.fromkeys(parts)):
        if not model.existFrame(link):
            drawn.append(f"'{link}' not drawn ({reason}; the link is not in the model)")
            continue
        frame_id = frame_index(model, link)  # the link's frame, not a joint's of its name
        joint = model.frames[frame_id].parentJoint
        if collision is None:
            try:
                collision = robot.geometry("collision")
            except LumptrackError:
                collision = pin.GeometryModel()
        shapes = [
            o for o in collision.geometryObjects if o.parentFrame == frame_id and not (
                o.meshPath and not os.path.isfile(o.meshPath)
            )
        ]  # fmt: skip
        node = vis[f"{root}/{model.names[joint]}/stand_in_{k}_{link}"]
        if shapes:
            sub = pin.GeometryModel()
            for shape in shapes:
                copy = shape.copy()
                copy.name = f"stand_in_{k}_{shape.name}"
                sub.addGeometryObject(copy)
            still = _load_geometry(vis, robot, sub, root, _STAND_IN_RGBA)
            if len(still) < len(shapes):
                drawn.append(f"'{link}' as its collision geometry ({reason})")
                continue
        material = mg.MeshLambertMaterial(
            color=_rgb_int(_STAND_IN_RGBA), transparent=True, opacity=_STAND_IN_RGBA[3]
        )
        start, end = _meshes.capsule_ends(model, frame_id)
        radius = 0.02 * max(_reach(robot), 0.2)
        node["a"].set_object(mg.Sphere(radius), material)
        node["a"].set_transform(pin.SE3(np.eye(3), start).homogeneous)
        T = _segment(start, end)
        if T is not None:
            length = float(np.linalg.norm(end - start))
            node["b"].set_object(mg.Sphere(radius), material)
            node["b"].set_transform(pin.SE3(np.eye(3), end).homogeneous)
            node["c"].set_object(mg.Cylinder(1.0, radius), material)
            node["c"].set_transform(T @ np.diag([1.0, length, 1.0, 1.0]))
        drawn.append(f"'{link}' as a capsule along the link ({reason})")
    warnings.warn(
        f"robot '{robot.name}': {len(drawn)} part(s) drawn as stand-ins: " + "; ".join(drawn),
        MissingMeshWarning,
        stacklevel=4,
    )


def _segment(start: np.ndarray, end: np.ndarray) -> np.ndarray | None:
    """Transform placing meshcat's y-axis cylinder of unit placement between two points."""
    axis = end - start
    length = float(np.linalg.norm(axis))
    if length < 1e-6:
        return None
    T = np.eye(4)
    T[:3, :3] = pin.Quaternion.FromTwoVectors(np.array([0.0, 1.0, 0.0]), axis / length).matrix()
    T[:3, 3] = 0.5 * (start + end)
    return T


def _load_skeleton(vis, robot: Robot, root: str, rgba) -> None:
    """Cylinders from each joint to its children (and the end effector), spheres at joints."""
    model = robot.model
    material = mg.MeshPhongMaterial(
        color=int(rgba[0] * 255) << 16 | int(rgba[1] * 255) << 8 | int(rgba[2] * 255),
        transparent=True,
        opacity=rgba[3],
    )
    radius = 0.015 * max(_reach(robot), 0.2)
    ends: dict[int, list[np.ndarray]] = {j: [] for j in range(model.njoints)}
    for child in range(1, model.njoints):
        ends[model.parents[child]].append(model.jointPlacements[child].translation)
    ee = model.frames[robot.end_effector_id]
    ends[ee.parentJoint].append(ee.placement.translation)
    for joint in range(model.njoints):
        node = vis[f"{root}/{model.names[joint]}"]
        if joint > 0:
            node["joint"].set_object(mg.Sphere(1.4 * radius), material)
        for k, end in enumerate(ends[joint]):
            T = _segment(np.zeros(3), np.asarray(end))
            if T is not None:
                node[f"link_{k}"].set_object(mg.Cylinder(1.0, radius), material)
                node[f"link_{k}"].set_transform(T @ np.diag([1.0, np.linalg.norm(end), 1.0, 1.0]))


def _reach(robot: Robot) -> float:
    """Sum of the distances between consecutive joints and to the end effector [m]."""
    model = robot.model
    total = sum(float(np.linalg.norm(p.translation)) for p in model.jointPlacements[1:])
    return total + float(np.linalg.norm(model.frames[robot.end_effector_id].placement.translation))


def _joint_poses(robot: Robot, configurations: np.ndarray) -> np.ndarray:
    """World placement of every joint, ``(F, njoints, 4, 4)``."""
    model = robot.model
    data = model.createData()
    poses = np.empty((len(configurations), model.njoints, 4, 4))
    for f, q in enumerate(configurations):
        pin.forwardKinematics(model, data, q)
        for j in range(model.njoints):
            poses[f, j] = data.oMi[j].homogeneous
    return poses


def _camera(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scene centre and camera position (world, z up) that frame ``points`` ``(P, 3)`` [m]."""
    center = 0.5 * (points.min(axis=0) + points.max(axis=0))
    radius = max(float(np.max(np.linalg.norm(points - center, axis=1))), 0.05)
    spread = points - points.mean(axis=0)
    _, s, vt = np.linalg.svd(spread, full_matrices=False)
    if len(s) == 3 and s[2] < 0.05 * s[0]:  # planar motion: look along the plane normal
        normal = vt[2] * (1.0 if vt[2][1] <= 0 else -1.0)  # from the −y side if possible
        direction = normal + np.array([0.3, 0.0, 0.25])
    else:
        direction = np.array([1.0, -1.0, 0.7])
    direction /= np.linalg.norm(direction)
    distance = 0.85 * radius / math.sin(0.5 * _FIELD_OF_VIEW)  # the sphere overestimates
    return center, distance * direction


def build_scene(
    vis: meshcat.Visualizer,
    robot: Robot,
    result: SimulationResult,
    *,
    settings: SnapshotSettings | None = None,
) -> AnimationFrames:
    """Draw the robot, the reference and the animation of ``result`` into ``vis``.

    Args:
        vis: A connected meshcat visualizer (see :func:`connect`).
        robot: The robot the result was simulated on.
        result: The run; ``t`` ``(N,)``, ``q`` and ``q_ref`` ``(N, nq)`` are used.
        settings: Frame rate, ghost and path options; defaults to :class:`SnapshotSettings`.

    Returns:
        The frames the animation plays (rows of ``result`` and the effective rate).
    """
    settings = SnapshotSettings() if settings is None else settings
    _check_result(robot, result)
    frames = _frames(result, settings)
    q = np.asarray(result.q)[frames.index]
    q_ref = np.asarray(result.q_ref)[frames.index]
    geom = robot.geometry("visual")
    ghost = settings.ghost
    if ghost == "auto":
        ghost = "skeleton" if _has_meshes(geom) else "full"

    scene = vis[ROOT]
    scene.delete()
    groups = 1 if ghost in ("none", "skeleton") else 2
    animation_bytes = 110.0 * len(frames.index) * robot.model.njoints * groups
    budget = max(1e6, settings.max_bytes - _PAGE_BYTES - animation_bytes)
    failed = _load_geometry(
        vis, robot, geom, f"{ROOT}/robot", None, _meshes.face_targets(geom, budget)
    )
    parts = [
        (m.link, f"mesh {m.uri} not found") for m in robot.missing_meshes if m.kind == "visual"
    ]
    for obj, reason in failed:
        frame = robot.model.frames[obj.parentFrame].name if obj.parentFrame < len(
            robot.model.frames
        ) else obj.name  # fmt: skip
        parts.append((frame, f"{obj.name}: {reason}"))
    _load_stand_ins(vis, robot, f"{ROOT}/robot", parts)
    poses = {"robot": _joint_poses(robot, q)}
    if ghost == "full":
        _load_geometry(vis, robot, robot.geometry("visual"), f"{ROOT}/ghost", _GHOST_RGBA)
    elif ghost == "skeleton":
        _load_skeleton(vis, robot, f"{ROOT}/ghost", _GHOST_RGBA)
    if ghost != "none":
        poses["ghost"] = _joint_poses(robot, q_ref)

    ee_ref = np.array([robot.frame_position(qr) for qr in q_ref])
    if settings.reference_path:
        scene["reference_path"].set_object(
            mg.Line(mg.PointsGeometry(ee_ref.T), mg.LineBasicMaterial(color=_PATH_COLOR))
        )
    joint_points = np.concatenate([p[:, :, :3, 3].reshape(-1, 3) for p in poses.values()])
    center, eye = _camera(np.concatenate([joint_points, ee_ref]))
    shift = np.eye(4)
    shift[:3, 3] = -center
    scene.set_transform(shift)
    # The camera lives in meshcat's y-up "rotated" frame: world (x, y, z) is (x, z, −y).
    vis["/Cameras/default/rotated/<object>"].set_property("position", [eye[0], eye[2], -eye[1]])
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)

    animation = Animation(default_framerate=frames.fps)
    moving = range(1, robot.model.njoints)
    for group, group_poses in poses.items():
        for j in moving:
            node = scene[group][robot.model.names[j]]
            node.set_transform(group_poses[0, j])
            for f in range(len(frames.index)):
                with animation.at_frame(node, f) as frame:
                    frame.set_transform(group_poses[f, j])
    vis.set_animation(animation, play=True, repetitions=math.inf if settings.loop else 1)
    return frames


# -- snapshot ------------------------------------------------------------------------------


def snapshot_html(
    robot: Robot,
    result: SimulationResult,
    *,
    settings: SnapshotSettings | None = None,
    zmq_url: str | None = None,
    timeout: float = 60.0,
) -> str:
    """The self-contained HTML of an animated snapshot of ``result``.

    Args:
        robot: The robot the result was simulated on.
        result: The run to show.
        settings: Look and size options; defaults to :class:`SnapshotSettings`.
        zmq_url: A running meshcat server to use (it is left running, with the scene in
            it); ``None`` starts a private server and stops it before returning.
        timeout: Longest wait for any answer of the server [s].

    Raises:
        VisualizationError: No server, an undrawable geometry, a result of another robot.
    """
    _check_result(robot, result)
    server = MeshcatServer(startup_timeout=timeout) if zmq_url is None else None
    try:
        if server is not None:
            zmq_url = server.start().zmq_url
        vis = connect(zmq_url, timeout=timeout)
        try:
            build_scene(vis, robot, result, settings=settings)
            html = vis.static_html()
        except zmq.ZMQError as exc:
            raise VisualizationError(
                f"the meshcat server at '{zmq_url}' stopped answering ({exc})"
            ) from exc
        finally:
            vis.window.close()
    finally:
        if server is not None:
            server.stop()
    return html


def write_snapshot(
    result: SimulationResult | str | os.PathLike[str],
    path: str | os.PathLike[str],
    *args,
    robot: Robot | str | None = None,
    settings: SnapshotSettings | None = None,
    zmq_url: str | None = None,
    timeout: float = 60.0,
) -> Path:
    """Write an animated, self-contained HTML snapshot of a run (atomically).

    Args:
        result: The run, or the path of a ``.npz`` written by ``SimulationResult.save``.
        path: Output ``.html`` file; folders are created.
        *args: Deprecated: the old order ``(robot, result, path)`` (warns).
        robot: The robot, or its registry name or URDF path; default the result's own.
        settings: Look and size options; defaults to :class:`SnapshotSettings`.
        zmq_url: A running meshcat server to use; ``None`` starts and stops a private one.
        timeout: Longest wait for any answer of the server [s].

    Returns:
        The path written.
    """
    if args:  # the old order, write_snapshot(robot, result, path)
        if len(args) > 1 or robot is not None:
            raise SettingsError("write_snapshot takes (result, path, robot=...)")
        deprecated("write_snapshot(robot, result, path): call write_snapshot(result, path, "
                   "robot=robot)")  # fmt: skip
        robot, result, path = result, path, args[0]
    # the output is checked before any work: never the input, never a non-regular file
    check_output_file(path, inputs=() if isinstance(result, SimulationResult) else [result])
    if not isinstance(result, SimulationResult):
        result = SimulationResult.load(result)
    robot, _ = robot_for_result(result.info, result.robot, result.joint_names, robot=robot)
    html = snapshot_html(robot, result, settings=settings, zmq_url=zmq_url, timeout=timeout)
    with atomic_write(path, "w") as file:
        file.write(html)
    return Path(path)


def notebook_view(snapshot: str | os.PathLike[str], *, height: int = 480):
    """Show a snapshot file inline in a Jupyter notebook (an ``<iframe srcdoc>``).

    The HTML is copied into the notebook's output, so the notebook shows it offline and
    after a restart, at the price of the snapshot's size in the ``.ipynb``.

    Args:
        snapshot: An HTML file written by :func:`write_snapshot`.
        height: Height of the view [px].

    Returns:
        An ``IPython.display.HTML`` object (the last expression of a cell displays it).
    """
    from IPython.display import HTML

    path = Path(snapshot)
    if not path.is_file():
        raise VisualizationError(f"snapshot '{path}' does not exist: write it with write_snapshot")
    source = html_escape(path.read_text(), quote=True)
    return HTML(
        f'<div style="width: 100%; height: {int(height)}px">'
        f'<iframe srcdoc="{source}" style="width: 100%; height: 100%; border: none"></iframe>'
        "</div>"
    )
