"""Command-line interface: ``lumptrack <command>``.

Commands:
    demo: Track a sum-of-sinusoids joint reference on any arm with the robust controller.
    snapshot: Render a saved result as an animated, self-contained HTML file (meshcat).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from lumptrack.errors import LumptrackError


def _progress_bar(label: str):
    def report(fraction: float) -> None:
        width = 30
        done = int(round(width * fraction))
        sys.stderr.write(f"\r{label:<24} [{'#' * done}{'.' * (width - done)}] {fraction:4.0%}")
        if fraction >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return report


def _demo(args: argparse.Namespace) -> int:
    from lumptrack.controllers import RobustTrackingController, TrackingGains, nominal_diagonal_A_e
    from lumptrack.disturbances import SinusoidalDisturbance
    from lumptrack.estimator import EstimatorGains
    from lumptrack.friction import JointFriction
    from lumptrack.metrics import tracking_metrics
    from lumptrack.plant import Plant, perturbed_model
    from lumptrack.references import SinusoidalJointReference
    from lumptrack.robots import load_robot
    from lumptrack.simulate import simulate

    robot = load_robot(args.robot)
    nv = robot.nv
    plant = Plant(
        robot,
        model=perturbed_model(robot, mass_scale=1.0 + args.mass_error),
        friction=JointFriction(0.45, 0.5, 0.005, 0.5, 0.0025),
        disturbance=SinusoidalDisturbance(np.full(nv, args.disturbance), frequency=1.0),
        substeps=2,
    )
    A_e = nominal_diagonal_A_e(robot.model, robot.home())
    controller = RobustTrackingController(
        robot.model, A_e, EstimatorGains(args.lam), TrackingGains.from_bandwidth(args.omega_c),
        args.Ts,
    )  # fmt: skip
    reference = SinusoidalJointReference(robot, np.full(nv, 0.3), 1.5)
    result = simulate(
        plant, controller, reference, duration=args.duration, Ts=args.Ts,
        progress=_progress_bar(f"{robot.name} robust"),
    )  # fmt: skip
    m = tracking_metrics(result, robot, transient=min(1.0, args.duration / 2))
    print(
        f"robot {robot.name}: {nv} joints, true masses ×{1 + args.mass_error:g}, "
        f"λ = {args.lam:g} rad/s, ω_c = {args.omega_c:g} rad/s, Ts = {args.Ts * 1e3:g} ms"
    )
    print(f"RMS joint error [mrad]: {np.round(m.rms_joint_error * 1e3, 3).tolist()}")
    print(
        f"RMS end-effector error: {m.rms_ee_error * 1e3:.3f} mm, max {m.max_ee_error * 1e3:.3f} mm"
    )
    print(f"peak torque [N·m]: {np.round(m.peak_torque, 2).tolist()}")
    return 0


def _snapshot(args: argparse.Namespace) -> int:
    from pathlib import Path

    from lumptrack.robots import load_robot
    from lumptrack.simulate import SimulationResult
    from lumptrack.viz import SnapshotSettings, write_snapshot

    result = SimulationResult.load(args.result)
    robot = load_robot(args.robot or result.robot)
    out = Path(args.out) if args.out else Path(args.result).with_suffix(".html")
    settings = SnapshotSettings(fps=args.fps, max_frames=args.max_frames, ghost=args.ghost)
    path = write_snapshot(
        robot, result, out, settings=settings, zmq_url=args.zmq_url, timeout=args.timeout
    )
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB, robot {robot.name})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``lumptrack``."""
    parser = argparse.ArgumentParser(
        prog="lumptrack",
        description="Robust tracking control of robot manipulators from any URDF.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="track sinusoids on any arm with the robust controller")
    demo.add_argument("--robot", default="ur5", help="registry name or URDF path (default ur5)")
    demo.add_argument("--duration", type=float, default=5.0, help="simulated time [s]")
    demo.add_argument("--Ts", type=float, default=1e-3, help="control period [s]")
    demo.add_argument("--lam", type=float, default=200.0, help="estimator gain λ [rad/s]")
    demo.add_argument("--omega-c", type=float, default=20.0, help="tracking bandwidth [rad/s]")
    demo.add_argument("--mass-error", type=float, default=0.2, help="true/nominal mass − 1")
    demo.add_argument("--disturbance", type=float, default=2.0, help="amplitude [N·m]")
    demo.set_defaults(run=_demo)
    snap = sub.add_parser("snapshot", help="render a saved result (.npz) as animated HTML")
    snap.add_argument("result", help="result file written by SimulationResult.save")
    snap.add_argument("--robot", help="registry name or URDF path (default: the result's)")
    snap.add_argument("--out", help="output .html (default: the result's name, .html)")
    snap.add_argument("--fps", type=float, default=30.0, help="animation frame rate [1/s]")
    snap.add_argument("--max-frames", type=int, default=900, help="frames at most")
    snap.add_argument(
        "--ghost", default="auto", choices=("auto", "full", "skeleton", "none"),
        help="how the reference configuration is drawn",
    )  # fmt: skip
    snap.add_argument("--zmq-url", help="use this running meshcat server (default: start one)")
    snap.add_argument("--timeout", type=float, default=60.0, help="server answer wait [s]")
    snap.set_defaults(run=_snapshot)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lumptrack`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except LumptrackError as exc:
        print(f"lumptrack: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
