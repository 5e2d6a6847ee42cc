"""Videos of a run: the snapshot's scene rendered in headless Chromium, encoded as MP4 or GIF.

The browser tests render small, few frames (240 × 180 px, 2 frames per second) and share
one 3 s video of the RR arm, written once through ``lumptrack snapshot --video``: the
scene costs what it costs, the pixels and frames are what can be cut. The GIF encoder is
checked on that video's frames. The 3 s UR5 video
(its meshes take seconds to simplify and load) is written and checked the same way by
``benchmarks/ur5_video.py``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lumptrack.cli import main
from lumptrack.errors import MissingDependencyError, SettingsError
from lumptrack.viz.video import VideoSettings, frame_times, write_video
from support.browser import find_chromium
from support.video import changed_share, check_frames, mp4_frames
from support.video import kinematic_run as _kinematic_run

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
    return _kinematic_run(robot(name), duration)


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


@pytest.fixture(scope="module")
def rr_video(tmp_path_factory):
    """A 3 s RR video, 2 frames per second, written once by ``lumptrack snapshot --video``."""
    require_browser()
    folder = tmp_path_factory.mktemp("video")
    result = folder / "rr.npz"
    kinematic_run("rr", 3.0).save(result)
    out = folder / "rr.mp4"
    with pytest.MonkeyPatch.context() as patch:  # Chromium's profile inside the test folder
        patch.setattr(tempfile, "tempdir", str(folder))
        code = main(
            ["-q", "snapshot", str(result), "--video", str(out), "--video-fps", "2",
             "--video-size", f"{WIDTH}x{HEIGHT}"]
        )  # fmt: skip
    assert code == 0
    return out


@pytest.mark.browser
def test_a_3_s_video_has_its_frames_and_they_show_the_motion(rr_video):
    """Frame count and size as asked, frames that are not blank, and frames that change."""
    assert rr_video.read_bytes()[4:8] == b"ftyp"  # an MP4 (ISO base media) file
    frames, size, fps = mp4_frames(rr_video)
    assert size == (WIDTH, HEIGHT)
    assert fps == pytest.approx(2.0)
    assert len(frames) == len(frame_times(kinematic_run("rr", 3.0), 2.0)) == 7  # 0, 0.5, … 3 s
    seen = check_frames(frames)
    print(f"rr video: {len(frames)} frames, {seen['moved']:.1%} of the pixels change at most")
    folder = rr_video.parent
    assert processes_naming(str(folder)) == []  # Chromium and ffmpeg are gone
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]  # no partial file
    assert not (folder / "rr.html").exists()  # only the video was asked for


@pytest.mark.browser
def test_a_gif_holds_the_rendered_frames_at_its_rate(rr_video, tmp_path):
    """The GIF encoder on the frames Chromium drew: size, count, timing, the motion kept."""
    from lumptrack.viz.video import _GifWriter

    frames, size, _ = mp4_frames(rr_video)
    out = tmp_path / "rr.gif"
    writer = _GifWriter(out, VideoSettings(fps=4.0, width=WIDTH, height=HEIGHT))
    for frame in frames:
        writer.add(frame.astype(np.uint8))
    writer.close()
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.size == size == (WIDTH, HEIGHT)
        assert gif.n_frames == len(frames) == 7
        assert abs(gif.info["duration"] - 250) <= 5  # [ms], in whole hundredths
        gif.seek(0)
        first = np.asarray(gif.convert("RGB")).astype(int)
        gif.seek(gif.n_frames - 1)
        last = np.asarray(gif.convert("RGB")).astype(int)
    assert first.std() > 10
    assert changed_share(first, last) > 0.005
    assert np.abs(first - frames[0]).mean() < 8  # 256 colours: close to what was drawn


def test_the_meshcat_server_imports_no_lumptrack():
    """The server loads its own file only: no Pinocchio, no numba, seconds off each snapshot."""
    from lumptrack.viz.meshcat import MeshcatServer

    with MeshcatServer() as server:
        maps = Path(f"/proc/{server.pid}/maps").read_text()
    assert "zmq" in maps  # meshcat's bridge is loaded: the map is the server's
    assert "pinocchio" not in maps and "numba" not in maps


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
