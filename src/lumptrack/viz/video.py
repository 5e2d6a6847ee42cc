"""Videos of a simulation: the HTML snapshot's scene, rendered frame by frame, encoded.

The scene is the one :func:`~lumptrack.viz.write_snapshot` writes (same robot, ghost,
reference path and camera). The snapshot is written to a temporary folder, opened in
headless Chromium (driven through its DevTools protocol by
:class:`~lumptrack.viz._browser.HeadlessChromium`), its animation is paused and moved to
each frame's time, and every frame is screenshot and handed to an encoder:

- ``.mp4``: H.264 (``libx264``, ``yuv420p``, so any player reads it), through
  ``imageio-ffmpeg``, whose wheel carries an ffmpeg binary. It is the ``video`` extra
  (``pip install 'lumptrack[video]'``); without it, writing an ``.mp4`` raises
  :class:`~lumptrack.errors.MissingDependencyError`.
- ``.gif``: Pillow (installed with matplotlib), no extra needed; 256 colours per frame,
  and frame times in whole hundredths of a second (GIF's own unit).

The video plays the simulated time at real speed: frame ``k`` shows ``t0 + k / fps``,
up to the end of the run. Chromium runs in its own process group with a fresh profile
folder, and the whole group is killed when the video is written or fails, so nothing is
left running. No network is used.
"""

from __future__ import annotations

import base64
import contextlib
import io
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lumptrack._progress import Progress
from lumptrack.errors import MissingDependencyError, SettingsError, VisualizationError
from lumptrack.files import check_output_file
from lumptrack.model.robots import Robot, robot_for_result
from lumptrack.sim.simulate import SimulationResult
from lumptrack.viz.meshcat import SnapshotSettings, write_snapshot

__all__ = [
    "VIDEO_FORMATS",
    "VideoSettings",
    "frame_times",
    "render_video",
    "video_format",
    "write_video",
]

VIDEO_FORMATS = (".mp4", ".gif")
"""File extensions :func:`write_video` writes, each in its own format."""


@dataclass(frozen=True)
class VideoSettings:
    """Size and rate of a video.

    Attributes:
        fps: Frame rate [1/s]; the video plays the simulated time at real speed.
        width: Frame width [px] (even: H.264 in ``yuv420p`` needs it).
        height: Frame height [px] (even).
        quality: ``.mp4`` quality, 0 (smallest file) to 10 (best), imageio-ffmpeg's scale.
    """

    fps: float = 30.0
    width: int = 1280
    height: int = 720
    quality: float = 7.0

    def __post_init__(self):
        if not (math.isfinite(self.fps) and 1.0 <= self.fps <= 120.0):
            raise SettingsError(f"fps must be a frame rate in [1, 120] 1/s, got {self.fps}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if int(value) != value or not 16 <= value <= 3840 or int(value) % 2:
                raise SettingsError(
                    f"{name} must be an even number of pixels in [16, 3840], got {value}"
                )
        if not (math.isfinite(self.quality) and 0.0 <= self.quality <= 10.0):
            raise SettingsError(f"quality must be in [0, 10], got {self.quality}")


def frame_times(result: SimulationResult, fps: float) -> np.ndarray:
    """Times since the start of the run shown by the frames of a video [s].

    Args:
        result: The run.
        fps: Frame rate [1/s].

    Returns:
        ``k / fps`` for ``k = 0 … floor(T fps)``, where ``T`` is the run's duration.
    """
    duration = float(result.t[-1] - result.t[0])
    count = int(math.floor(duration * fps + 1e-9)) + 1
    return np.arange(count) / fps


def video_format(path: str | os.PathLike[str]) -> str:
    """The format a video path asks for (``".mp4"`` or ``".gif"``).

    Raises:
        SettingsError: Another extension; the message says which ones work.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in VIDEO_FORMATS:
        raise SettingsError(
            f"a video is written as {' or '.join(VIDEO_FORMATS)}, not '{suffix or path}': "
            f"give e.g. {Path(path).with_suffix('.mp4')}"
        )
    return suffix


def _ffmpeg():
    try:
        import imageio_ffmpeg
    except ImportError as exc:
        raise MissingDependencyError(
            "writing an .mp4 video needs imageio-ffmpeg: pip install 'lumptrack[video]' "
            "(or write a .gif, which needs nothing more)"
        ) from exc
    return imageio_ffmpeg


class _Mp4Writer:
    """Frames piped to imageio-ffmpeg's ffmpeg as raw RGB, encoded as H.264."""

    def __init__(self, path: Path, settings: VideoSettings):
        self._writer = _ffmpeg().write_frames(
            str(path), (settings.width, settings.height), fps=settings.fps,
            codec="libx264", pix_fmt_in="rgb24", pix_fmt_out="yuv420p",
            quality=settings.quality, macro_block_size=2, output_params=["-f", "mp4"],
            ffmpeg_log_level="error",
        )  # fmt: skip
        self._writer.send(None)  # starts ffmpeg

    def add(self, frame: np.ndarray) -> None:
        self._writer.send(np.ascontiguousarray(frame, dtype=np.uint8))

    def close(self) -> None:
        self._writer.close()  # waits for ffmpeg to finish the file (or ends it); idempotent


class _GifWriter:
    """Frames quantized to 256 colours as they come, saved as one looping GIF."""

    def __init__(self, path: Path, settings: VideoSettings):
        self._path, self._fps = path, settings.fps
        self._frames: list = []

    def add(self, frame: np.ndarray) -> None:
        from PIL import Image

        self._frames.append(Image.fromarray(frame, "RGB").quantize(colors=256))

    def close(self) -> None:
        if not self._frames:
            return
        first, *rest = self._frames
        self._frames = []
        first.save(
            self._path, format="GIF", save_all=True, append_images=rest, loop=0,
            duration=round(1000.0 / self._fps), optimize=False, disposal=1,
        )  # fmt: skip


_FRAME_JS = (
    "viewer.animator.pause(); viewer.animator.seek({t!r}); viewer.render();"
    "viewer.renderer.domElement.toDataURL('image/png')"
)
"""Move a snapshot's animation to ``t`` [s], draw it, and read the 3D canvas as a PNG.

The canvas is read in the same script task that drew it, so WebGL's drawing buffer still
holds the frame; reading the canvas rather than the page leaves out meshcat's control
panel."""


def _frame(browser, t: float, settings: VideoSettings, label: str | None) -> np.ndarray:
    from PIL import Image, ImageDraw

    url = browser.evaluate(_FRAME_JS.format(t=float(t)))
    if not isinstance(url, str) or not url.startswith("data:image/png;base64,"):
        raise VisualizationError("the snapshot page gave no frame: its 3D view did not draw")
    image = Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB")
    if image.size != (settings.width, settings.height):
        raise VisualizationError(
            f"Chromium drew {image.size[0]} × {image.size[1]} px frames, not the "
            f"{settings.width} × {settings.height} px asked for"
        )
    if label:
        ImageDraw.Draw(image).text((8, settings.height - 18), label, fill=(255, 255, 255))
    return np.asarray(image)


def render_video(
    page: str | os.PathLike[str],
    path: str | os.PathLike[str],
    times: np.ndarray,
    *,
    settings: VideoSettings | None = None,
    clock: bool = True,
    browser=None,
    timeout: float = 60.0,
) -> Path:
    """Render a written snapshot page at given times and encode the frames as a video.

    Args:
        page: An HTML snapshot written by :func:`~lumptrack.viz.write_snapshot`.
        path: Output ``.mp4`` (needs the ``video`` extra) or ``.gif``; folders are created.
        times: Animation time of each frame, since the start of the run [s].
        settings: Frame rate and size; defaults to :class:`VideoSettings`.
        clock: Write the time ``t = … s`` in a corner of each frame.
        browser: A started ``HeadlessChromium`` whose viewport is the frame size, to
            reuse; ``None`` starts one and ends it (with its whole process group).
        timeout: Longest wait for Chromium [s].

    Returns:
        The path written (replaced atomically: a failed run leaves no partial file).
    """
    from lumptrack.viz._browser import HeadlessChromium

    settings = VideoSettings() if settings is None else settings
    suffix = video_format(path)
    path = Path(path)
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or len(times) == 0 or not np.all(np.isfinite(times)):
        raise SettingsError("times must be a non-empty 1-D array of finite times [s]")
    if suffix == ".mp4":
        _ffmpeg()  # before any work
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.partial{suffix}")
    writer = (_Mp4Writer if suffix == ".mp4" else _GifWriter)(partial, settings)
    try:
        with contextlib.ExitStack() as stack:
            if browser is None:
                browser = stack.enter_context(
                    HeadlessChromium(width=settings.width, height=settings.height,
                                     timeout=timeout)
                )  # fmt: skip
            report = browser.load(page, settle=0.5)
            if report.errors:
                raise VisualizationError(
                    f"the snapshot page failed in Chromium: {'; '.join(report.errors)}"
                )
            browser.show_snapshot_time(0.0)  # the first drawing compiles the shaders
            with Progress(f"rendering {path.name}", len(times), unit="frame") as bar:
                for k, t in enumerate(times):
                    label = f"t = {t:.2f} s" if clock else None
                    writer.add(_frame(browser, t, settings, label))
                    bar.update_to(k + 1)
        writer.close()
        os.replace(partial, path)
    finally:
        writer.close()  # a failed run still ends ffmpeg
        partial.unlink(missing_ok=True)
    return path


def write_video(
    result: SimulationResult | str | os.PathLike[str],
    path: str | os.PathLike[str],
    *,
    robot: Robot | str | None = None,
    settings: VideoSettings | None = None,
    snapshot: SnapshotSettings | None = None,
    clock: bool = True,
    timeout: float = 60.0,
) -> Path:
    """Write a video of a run: the snapshot's scene rendered in headless Chromium.

    Example::

        from lumptrack.viz.video import VideoSettings, write_video
        write_video("ur5.npz", "ur5.mp4", settings=VideoSettings(fps=30, width=1280,
                    height=720))

    Args:
        result: The run, or the path of a ``.npz`` written by ``SimulationResult.save``.
        path: Output ``.mp4`` (needs the ``video`` extra) or ``.gif``; folders are created.
        robot: The robot, or its registry name or URDF path; default the result's own.
        settings: Frame rate and size; defaults to :class:`VideoSettings` (30 1/s,
            1280 × 720 px).
        snapshot: Look of the scene (ghost, reference path); its frame rate and frame
            count are set from ``settings`` (one animation key per video frame).
        clock: Write the simulated time ``t = … s`` in a corner of each frame.
        timeout: Longest wait for the meshcat server and for Chromium [s].

    Returns:
        The path written (replaced atomically: a failed run leaves no partial file).

    Raises:
        MissingDependencyError: An ``.mp4`` without imageio-ffmpeg installed.
        VisualizationError: No Chromium (the message says how to install it), or a page
            that did not render.
        SettingsError: An extension other than ``.mp4`` or ``.gif``.
    """
    settings = VideoSettings() if settings is None else settings
    suffix = video_format(path)
    path = Path(path)
    check_output_file(path, inputs=() if isinstance(result, SimulationResult) else [result])
    if suffix == ".mp4":
        _ffmpeg()  # before any work
    if not isinstance(result, SimulationResult):
        result = SimulationResult.load(result)
    robot, _ = robot_for_result(result.info, result.robot, result.joint_names, robot=robot)
    times = frame_times(result, settings.fps)
    base = SnapshotSettings() if snapshot is None else snapshot
    scene = SnapshotSettings(
        fps=settings.fps, max_frames=max(len(times), 2), ghost=base.ghost,
        reference_path=base.reference_path, loop=False, max_bytes=base.max_bytes,
    )  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="lumptrack-video-") as folder:
        page = write_snapshot(
            result, Path(folder) / "scene.html", robot=robot, settings=scene, timeout=timeout
        )
        return render_video(page, path, times, settings=settings, clock=clock, timeout=timeout)
