"""A 3 s video of the UR5 (a robust run), written and checked: frames, size, motion, time.

Simulates the UR5's arm scenario for ``--duration`` seconds, writes it as an MP4 through
:func:`lumptrack.viz.video.write_video` (the same path as ``lumptrack snapshot RESULT
--video run.mp4``), reads the video back through ffmpeg and checks its frame count
(``floor(T fps) + 1``), frame size and rate, that no frame is blank, that the robot covers
part of every frame and that the frames change. Prints the time each step took::

    PYTHONPATH=src:tests python benchmarks/ur5_video.py [--fps 30] [--size 1280x720]
        [--duration 3] [--out ur5.mp4]

``tests/test_video.py`` checks a 3 s video of the RR arm the same way (its meshes are
primitives, so it renders in seconds); this script is the UR5's, meshes and all.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from lumptrack.control.controllers import RobustTrackingController  # noqa: E402
from lumptrack.model.robots import load_robot  # noqa: E402
from lumptrack.sim.simulate import simulate  # noqa: E402
from lumptrack.studies.scenarios import arm_tracking_scenario  # noqa: E402
from lumptrack.viz.video import VideoSettings, frame_times, write_video  # noqa: E402
from support.video import check_frames, mp4_frames  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3.0, help="simulated time [s]")
    parser.add_argument("--fps", type=float, default=30.0, help="frame rate [1/s]")
    parser.add_argument("--size", default="1280x720", help="frame size WIDTHxHEIGHT [px]")
    parser.add_argument("--out", type=Path, default=None, help="the .mp4 (default: temporary)")
    parser.add_argument(
        "--short", action="store_true", help="5 frames per second at 320x180 (seconds)"
    )
    args = parser.parse_args(argv)
    fps, size = (5.0, "320x180") if args.short else (args.fps, args.size)
    width, height = (int(x) for x in size.lower().split("x"))
    settings = VideoSettings(fps=fps, width=width, height=height)
    out = args.out or Path(tempfile.mkdtemp(prefix="lumptrack-video-")) / "ur5.mp4"

    robot = load_robot("ur5")
    sc = arm_tracking_scenario(robot)
    controller = RobustTrackingController(
        robot, A_e=sc.A_e, estimator_gains=sc.estimator_gains,
        tracking_gains=sc.tracking_gains, Ts=sc.Ts,
    )  # fmt: skip
    start = time.perf_counter()
    result = simulate(sc.plant, controller, sc.reference, duration=args.duration, A_e=sc.A_e)
    simulated = time.perf_counter() - start
    start = time.perf_counter()
    write_video(result, out, robot=robot, settings=settings)
    written = time.perf_counter() - start
    frames, drawn_size, drawn_fps = mp4_frames(out)
    expected = len(frame_times(result, fps))
    assert drawn_size == (width, height), drawn_size
    assert abs(drawn_fps - fps) < 1e-6 * fps + 0.01, drawn_fps
    assert len(frames) == expected, (len(frames), expected)
    seen = check_frames(frames)
    print(
        f"ur5 video {out}: {args.duration:g} s at {fps:g} 1/s, {width} x {height} px, "
        f"{len(frames)} frames (expected {expected}), {out.stat().st_size / 1e3:.0f} kB; "
        f"the robot covers ≥ {seen['covered']:.1%} of each frame, up to "
        f"{seen['moved']:.1%} of the pixels change; simulated in {simulated:.1f} s, "
        f"video written in {written:.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
