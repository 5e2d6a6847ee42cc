"""Videos of a run: the snapshot's scene rendered in headless Chromium, encoded as MP4 or GIF."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lumptrack.cli import main
from lumptrack.errors import MissingDependencyError, SettingsError
from lumptrack.viz import SnapshotSettings, write_snapshot
from lumptrack.viz.video import VideoSettings, frame_times, render_video, write_video
from support.browser import find_chromium

from conftest import robot

WIDTH, HEIGHT = 240, 180  # [px] small frames: the scene costs the same, the pixels less


def require_browser() -> None:
    if find_chromium() is None:
        reason = "headless Chromium not found (Debian: apt-get install chromium)"
        if os.environ.get("LUMPTRACK_REQUIRE_BROWSER") == "1":
            pytest.fail(f"LUMPTRACK_REQUIRE_BROWSER=1 but {reason}")
        pytest.skip(reason)


def kinematic_run(name: str, duration: float):
    """A result that follows the scenario's reference exactly (no dynamics needed)."""
    from lumptrack.sim.simulate import SimulationResult
    from lumptrack.studies.scenarios import arm_tracking_scenario

    arm = robot(name)
    Ts = 1e-3
    t = np.arange(int(round(duration / Ts)) + 1) * Ts
    q, v, a = arm_tracking_scenario(arm).reference.evaluate(t)
    zeros = np.zeros_like(v)
    return SimulationResult(
        t=t, q=q, v=v, q_ref=q, v_ref=v, a_ref=a, tau=zeros, tau_command=zeros, v_hat=v,
        eta_hat=zeros, eta=zeros, qdd=a, friction=zeros, disturbance=zeros, y=q, Ts=Ts,
        robot=arm.name, controller="kinematic", joint_names=arm.joint_names,
    )  # fmt: skip


def processes_naming(text: str) -> list[int]:
    """Live processes whose command line contains ``text``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                if text.encode() in (entry / "cmdline").read_bytes():
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """Temporary folders (Chromium's profile among them) inside this test's own folder."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    return tmp_path


def mp4_frames(path: Path) -> tuple[list[np.ndarray], tuple[int, int], float]:
    """The decoded frames of a video, its frame size [px] and rate [1/s], read by ffmpeg."""
    import imageio_ffmpeg

    ffmpeg = imageio_ffmpeg.get_ffmpeg_exe()
    probe = subprocess.run([ffmpeg, "-hide_banner", "-i", str(path)], capture_output=True)
    stream = re.search(rb"Video: h264.*?, (\d+)x(\d+).*?, ([\d.]+) fps", probe.stderr)
    assert stream, probe.stderr.decode(errors="replace")
    width, height, fps = int(stream[1]), int(stream[2]), float(stream[3])
    raw = subprocess.run(
        [ffmpeg, "-v", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
        capture_output=True, check=True,
    ).stdout  # fmt: skip
    assert len(raw) % (width * height * 3) == 0
    frames = np.frombuffer(raw, np.uint8).reshape(-1, height, width, 3).astype(int)
    return list(frames), (width, height), fps


def changed_share(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(np.max(np.abs(a - b), axis=-1) > 24))


def test_frame_times_cover_the_run_at_the_frame_rate():
    run = kinematic_run("rr", 3.0)
    times = frame_times(run, 30.0)
    assert len(times) == 91 and times[-1] == pytest.approx(3.0)
    np.testing.assert_allclose(np.diff(times), 1 / 30.0)


@pytest.mark.parametrize("kwargs", [{"fps": 0.0}, {"width": 321}, {"height": 8}, {"quality": 11.0}])
def test_video_settings_refuse_what_cannot_be_encoded(kwargs):
    with pytest.raises(SettingsError):
        VideoSettings(**kwargs)


def test_an_unknown_video_extension_is_refused_before_any_work(tmp_path):
    with pytest.raises(SettingsError, match=r"\.mp4 or \.gif"):
        write_video(kinematic_run("rr", 0.5), tmp_path / "run.avi")
    assert not list(tmp_path.iterdir())


def test_an_mp4_without_imageio_ffmpeg_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails
    with pytest.raises(MissingDependencyError, match=r"lumptrack\[video\]"):
        write_video(kinematic_run("rr", 0.5), tmp_path / "run.mp4")
    result = tmp_path / "rr.npz"
    kinematic_run("rr", 0.5).save(result)
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        code = main(["snapshot", str(result), "--video", str(tmp_path / "run.mp4")])
    assert code != 0
    assert not (tmp_path / "run.mp4").exists()


@pytest.mark.browser
def test_a_3_s_ur5_video_has_its_frames_and_they_show_the_motion(private_tmp):
    """Frame count and size as asked, frames that are not blank, and frames that change."""
    require_browser()
    run = kinematic_run("ur5", 3.0)
    # 8 frames over the 3 s (each frame is a draw in a software-rendered browser)
    settings = VideoSettings(fps=2.5, width=WIDTH, height=HEIGHT)
    scene = SnapshotSettings(fps=settings.fps, max_frames=16)
    page = write_snapshot(run, private_tmp / "ur5.html", robot=robot("ur5"), settings=scene)
    times = frame_times(run, settings.fps)
    assert len(times) == 8
    path = render_video(page, private_tmp / "ur5.mp4", times, settings=settings)
    assert path.read_bytes()[4:8] == b"ftyp"  # an MP4 (ISO base media) file
    frames, size, fps = mp4_frames(path)
    assert size == (WIDTH, HEIGHT)
    assert fps == pytest.approx(2.5)
    assert len(frames) == 8
    background = np.median(np.stack([f.reshape(-1, 3) for f in frames]), axis=0)
    for k, frame in enumerate(frames):  # the robot covers part of every frame
        drawn = np.mean(np.max(np.abs(frame.reshape(-1, 3) - background), axis=-1) > 24)
        assert frame.std() > 10, f"frame {k} is blank"
        assert drawn > 0.005, f"frame {k}: the robot covers {drawn:.2%}"
    moved = [changed_share(frames[0], f) for f in frames[1:]]
    print(f"ur5 video: {len(frames)} frames, {max(moved):.1%} of the pixels change at most")
    assert max(moved) > 0.01
    assert changed_share(frames[3], frames[-1]) > 0.005
    assert processes_naming(str(private_tmp)) == []  # Chromium and ffmpeg are gone
    assert not [p.name for p in private_tmp.iterdir() if p.name.startswith(".")]


@pytest.mark.browser
def test_snapshot_video_command_writes_a_gif(private_tmp):
    require_browser()
    result = private_tmp / "rr.npz"
    kinematic_run("rr", 0.5).save(result)
    out = private_tmp / "rr.gif"
    code = main(
        ["-q", "snapshot", str(result), "--video", str(out), "--video-fps", "8",
         "--video-size", f"{WIDTH}x{HEIGHT}"]
    )  # fmt: skip
    assert code == 0
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.size == (WIDTH, HEIGHT)
        assert gif.n_frames == 5  # 0, 1/8, ..., 1/2 s
        assert abs(gif.info["duration"] - 125) <= 5  # [ms], in whole hundredths
        gif.seek(0)
        first = np.asarray(gif.convert("RGB")).astype(int)
        gif.seek(4)
        last = np.asarray(gif.convert("RGB")).astype(int)
    assert first.std() > 10
    assert changed_share(first, last) > 0.005
    assert not result.with_suffix(".html").exists()  # only the video was asked for
    assert processes_naming(str(private_tmp)) == []


def test_snapshot_video_size_is_checked(tmp_path):
    result = tmp_path / "rr.npz"
    kinematic_run("rr", 0.5).save(result)
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        code = main(
            ["snapshot", str(result), "--video", str(tmp_path / "a.gif"), "--video-size", "big"]
        )
    assert code == 2
    assert not (tmp_path / "a.gif").exists()
