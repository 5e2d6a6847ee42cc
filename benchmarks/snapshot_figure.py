"""Snapshots of the RR arm and the UR5 (20 s robust runs): file sizes, build times, PNGs.

Writes ``rr_snapshot.html`` / ``ur5_snapshot.html`` into ``--out`` (default a temporary
folder) and the user guide's pictures ``notebooks/figures/{rr,ur5}_snapshot.png``, taken in
headless Chromium at t = 1 s::

    PYTHONPATH=src python benchmarks/snapshot_figure.py [--duration 20] [--out DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from lumptrack.control.controllers import RobustTrackingController
from lumptrack.model.robots import load_robot
from lumptrack.sim.simulate import simulate
from lumptrack.studies.scenarios import arm_tracking_scenario
from lumptrack.viz import write_snapshot
from support.browser import HeadlessChromium

FIGURES = Path(__file__).resolve().parent.parent / "notebooks" / "figures"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated time [s]")
    parser.add_argument("--out", type=Path, default=None, help="folder for the HTML files")
    parser.add_argument("--figures", type=Path, default=FIGURES, help="folder for the PNGs")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="lumptrack-snapshots-"))
    args.figures.mkdir(parents=True, exist_ok=True)
    for name in ("rr", "ur5"):
        robot = load_robot(name)
        sc = arm_tracking_scenario(robot)
        controller = RobustTrackingController(
            robot,
            A_e=sc.A_e,
            estimator_gains=sc.estimator_gains,
            tracking_gains=sc.tracking_gains,
            Ts=sc.Ts,
        )
        result = simulate(sc.plant, controller, sc.reference, duration=args.duration, A_e=sc.A_e)
        start = time.perf_counter()
        html = write_snapshot(result, out / f"{name}_snapshot.html", robot=robot)
        elapsed = time.perf_counter() - start
        with HeadlessChromium(width=640, height=480) as browser:
            report = browser.load(html)
            browser.show_snapshot_time(1.0)
            png = args.figures / f"{name}_snapshot.png"
            png.write_bytes(browser.screenshot())
        print(
            f"{name}: {args.duration:g} s run -> {html} {html.stat().st_size / 1e6:.2f} MB "
            f"in {elapsed:.2f} s (server start to stop); page errors: {len(report.errors)}; "
            f"picture {png}"
        )


if __name__ == "__main__":
    main()
