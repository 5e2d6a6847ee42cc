"""What a written video holds, read back through ffmpeg: frames, size, rate, motion.

Shared by ``tests/test_video.py`` and ``benchmarks/ur5_video.py``.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np

CHANGED = 24
"""Largest change of a pixel's channel [0-255] that still counts as the same pixel."""


def kinematic_run(robot, duration: float, Ts: float = 1e-3):
    """A result that follows the arm scenario's reference exactly (no dynamics needed)."""
    from lumptrack.sim.simulate import SimulationResult
    from lumptrack.studies.scenarios import arm_tracking_scenario

    t = np.arange(int(round(duration / Ts)) + 1) * Ts
    q, v, a = arm_tracking_scenario(robot).reference.evaluate(t)
    zeros = np.zeros_like(v)
    return SimulationResult(
        t=t, q=q, v=v, q_ref=q, v_ref=v, a_ref=a, tau=zeros, tau_command=zeros, v_hat=v,
        eta_hat=zeros, eta=zeros, qdd=a, friction=zeros, disturbance=zeros, y=q, Ts=Ts,
        robot=robot.name, controller="kinematic", joint_names=robot.joint_names,
    )  # fmt: skip


def mp4_frames(path: Path) -> tuple[list[np.ndarray], tuple[int, int], float]:
    """The decoded frames of an H.264 video, its frame size [px] and rate [1/s]."""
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
    """Share of the pixels that differ between two frames."""
    return float(np.mean(np.max(np.abs(a - b), axis=-1) > CHANGED))


def check_frames(frames: list[np.ndarray], *, least_cover: float = 0.005) -> dict:
    """Assert that no frame is blank, the robot covers part of each, and the frames change.

    Returns:
        ``covered`` (least share of a frame the robot covers) and ``moved`` (largest
        share of the pixels that changed from the first frame).
    """
    background = np.median(np.stack([f.reshape(-1, 3) for f in frames]), axis=0)
    covers = []
    for k, frame in enumerate(frames):
        drawn = np.mean(np.max(np.abs(frame.reshape(-1, 3) - background), axis=-1) > CHANGED)
        assert frame.std() > 10, f"frame {k} is blank"
        assert drawn > least_cover, f"frame {k}: the robot covers {drawn:.2%}"
        covers.append(float(drawn))
    moved = [changed_share(frames[0], f) for f in frames[1:]]
    assert max(moved) > 0.01, f"the frames hardly change: {max(moved):.2%} of the pixels at most"
    assert changed_share(frames[len(frames) // 2], frames[-1]) > 0.005  # still moving late
    return {"covered": min(covers), "moved": max(moved)}
