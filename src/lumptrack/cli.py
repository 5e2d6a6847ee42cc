"""Command-line interface: ``lumptrack <command>``.

Commands:
    paper: Reproduce the paper's RR example: every controller, the λ study, figures.
    demo: Track a sum-of-sinusoids joint reference on any arm with the robust controller.
    plot: Draw the figures of a saved result (.npz) for any arm.
    snapshot: Render a saved result as an animated, self-contained HTML file (meshcat).
    export-c: Write one configured robust controller as dependency-free C99.
    ros2: Run the controller node or a simulated robot over ROS 2 (extra ``ros``).
    replay: Run the estimator over a rosbag2 file and write a result (.npz).

Every output is checked before any work (never the input, never anything but a regular
file, its folder writable), written to a temporary sibling and moved into place; the
``paper`` folder is built whole beside the old one and swapped in, under a lock (see
:mod:`lumptrack.sim.io`). Errors are one line, ``lumptrack: error: ...``, never a
traceback.

Exit codes:

- 0: success.
- 1: the work failed: a run diverged, a file could not be written or read (disk full,
  permission denied), the meshcat server failed, memory ran out.
- 2: misuse: a bad option or setting, an unknown robot, a corrupt or foreign result
  file, an output refused before any work (``export-c`` refusing a controller its
  certificate finds unstable is one).
- 3: ``demo`` ran to the end but the arm did not track its reference (the printed
  verdict names the cause).
- 128 + N: ended by signal N, after cleaning up (130 for Ctrl-C/SIGINT, 143 for
  SIGTERM, 129 for SIGHUP).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lumptrack._lifetime import Interrupted, raise_on_termination
from lumptrack.errors import (
    LumptrackError,
    OutputPathError,
    ResultFileError,
    RobotModelError,
    SettingsError,
)

EXIT_OK = 0
EXIT_FAILURE = 1
"""The work failed (a diverged run, an I/O error, a server that failed, no memory)."""
EXIT_USAGE = 2
"""Misuse: bad options or settings, unknown robot, bad result file, refused output."""
EXIT_NOT_TRACKED = 3
"""``demo``: the run finished but the arm did not track (the printed verdict says why)."""
_USAGE_ERRORS = (SettingsError, RobotModelError, ResultFileError, OutputPathError)


class _RunProgress:
    """One tqdm display per labelled run; a label change closes the previous one."""

    def __init__(self):
        self.bar = None

    def __call__(self, label: str, fraction: float) -> None:
        from lumptrack._progress import Progress

        if self.bar is not None and self.bar.label != label:
            self.close()
        if self.bar is None:
            self.bar = Progress(label, 100, counts=False)
        self.bar.fraction(fraction)
        if fraction >= 1.0:
            self.close()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close(stopped=self.bar.n < self.bar.total)  # a run that diverged
            self.bar = None


def _explicit_gains_warning(sc, robot) -> None:
    """Warn when given gains are not certified on the scenario's region (and by how much)."""
    import warnings

    from lumptrack.control.tuning import certify_A_e
    from lumptrack.errors import SampledStabilityWarning

    tuning = sc.tuning
    cert = certify_A_e(robot, sc.settings, region=tuning.region)
    if cert.stable:
        return
    theta = np.round(robot.joint_coordinates(cert.worst_q), 3).tolist()
    warnings.warn(
        f"the gains given are outside the certified region: the frozen sampled loop on "
        f"{cert.region} has spectral radius {cert.spectral_radius:.4f} (1 − ρ = "
        f"{cert.margin:.3g} < 0), mostly in joint '{robot.joint_names[cert.worst_joint]}' at "
        f"θ = {theta}; the tuner would choose {tuning.describe()}",
        SampledStabilityWarning,
        stacklevel=2,
    )


def _demo(args: argparse.Namespace) -> int:
    from lumptrack.model.robots import load_robot
    from lumptrack.sim.metrics import tracking_metrics
    from lumptrack.sim.simulate import simulate
    from lumptrack.studies.scenarios import arm_tracking_scenario

    if args.out:
        from lumptrack.files import check_output_file

        check_output_file(args.out)  # before any work
    robot = load_robot(args.robot)
    nv = robot.nv
    sc = arm_tracking_scenario(
        robot, mass_scale=args.mass_scale, friction_scale=args.friction_scale, lam=args.lam,
        omega_c=args.omega_c, Ts=args.Ts, duration=args.duration, tuned=True,
        home=args.home,
    )  # fmt: skip
    given = args.lam is not None or args.omega_c is not None
    if given:
        _explicit_gains_warning(sc, robot)
    controller = sc.robust()
    progress = _RunProgress()
    try:
        result = simulate(
            sc.plant, controller, sc.reference, duration=args.duration,
            progress=lambda f: progress(f"{robot.name} robust", f),
        )  # fmt: skip
    finally:
        progress.close()  # a diverged run's bar says it stopped before the error is printed
    m = tracking_metrics(
        result, robot, transient=min(1.0, args.duration / 2), controller=controller,
        joint_tolerance=args.joint_tolerance * 1e-3, ee_tolerance=args.ee_tolerance * 1e-3,
    )  # fmt: skip
    lam = float(sc.estimator_gains.lam[0])
    omega = float(np.sqrt(sc.tracking_gains.K1[0]))
    source = "given" if given else "tuned"
    if getattr(args, "json", False):
        path = result.save(args.out) if args.out else None
        _print_json(_demo_summary(robot, args, m, path, lam, omega, source))
        return EXIT_OK if m.verdict.tracked else EXIT_NOT_TRACKED
    print(
        f"robot {robot.name}: {nv} joints, true masses ×{args.mass_scale:g}, "
        f"λ = {lam:.4g} rad/s, ω_c = {omega:.4g} rad/s ({source}), Ts = {args.Ts * 1e3:g} ms"
    )
    if not given:
        cert = sc.tuning.certificate
        print(
            f"certificate on {cert.region}: stable, margin 1 − ρ = {cert.margin:.3g}, "
            f"inertia may be off ×{sc.tuning.inertia_margin:g} (tuned in "
            f"{sc.tuning.seconds:.2f} s)"
        )
    print(f"RMS joint error [mrad]: {np.round(m.rms_joint_error * 1e3, 3).tolist()}")
    print(
        f"RMS joint error after {m.transient:g} s: {np.max(m.rms_joint_error) * 1e3:.3f} mrad "
        f"(worst joint; tolerance {args.joint_tolerance:g} mrad)"
    )
    print(
        f"RMS end-effector error: {m.rms_ee_error * 1e3:.3f} mm, max {m.max_ee_error * 1e3:.3f} mm "
        f"(tolerance {args.ee_tolerance:g} mm)"
    )
    print(f"peak torque [N·m]: {np.round(m.peak_torque, 2).tolist()}")
    print(m.verdict.summary())
    if args.out:
        path = result.save(args.out)
        print(f"wrote {path}: `lumptrack plot {path}` draws it, `lumptrack snapshot` animates it")
    return EXIT_OK if m.verdict.tracked else EXIT_NOT_TRACKED


SNAPSHOT_FILE = "rr_paper.html"
"""Offline HTML snapshot of the robust run, written into the ``lumptrack paper`` folder.

It is made by ``lumptrack.viz`` (meshcat, imported lazily: the core never imports it).
"""


def _warm_up(friction: str) -> None:
    """Run every controller of the paper for a few periods, so the kernels are ready."""
    from lumptrack.studies.paper import paper_scenario

    scenario = paper_scenario(friction_reading=friction, duration=0.1)
    for controller in scenario.controllers().values():
        scenario.run(controller, duration=5 * scenario.Ts)


def _paper(args: argparse.Namespace) -> int:
    from lumptrack._progress import status
    from lumptrack.files import atomic_folder, check_output_folder
    from lumptrack.plot.paper import save_paper_figures
    from lumptrack.sim.io import write_json
    from lumptrack.studies.paper import LAMBDAS, reproduce, substep_check

    progress = _RunProgress()
    out = check_output_folder(Path(args.out))  # before any work
    print(
        f"lumptrack paper: RR arm, {args.friction} friction, {args.duration:g} s per run, "
        f"results in {out}/",
        file=sys.stderr,
    )
    with status(
        "preparing the compiled kernels (compiled on the first run: 10 s to a few minutes "
        "on 2 cores, by the load; then loaded from the cache)"
    ):
        _warm_up(args.friction)
    try:
        reproduction = reproduce(
            friction_reading=args.friction,
            duration=args.duration,
            lambdas=() if args.no_lambda_study else LAMBDAS,
            payload_mass=args.payload,
            progress=progress,
        )
    finally:
        progress.close()
    metrics = reproduction.metrics()
    if args.check_substeps:
        check = substep_check(
            reproduction.scenario, duration=args.duration, transient=reproduction.transient
        )
        metrics["substep_check"] = {
            "substeps": [
                reproduction.scenario.plant.substeps,
                2 * reproduction.scenario.plant.substeps,
            ],
            "rms_workspace_error_mm": [
                check.base["rms_workspace_error_mm"],
                check.doubled["rms_workspace_error_mm"],
            ],
            "rms_change": check.rms_change,
            "max_change": check.max_change,
        }
    from lumptrack.viz import write_snapshot

    with atomic_folder(out) as folder:  # the whole run appears at once, or nothing
        with status(f"writing metrics.json and {len(reproduction.results)} results (.npz)"):
            write_json(folder / "metrics.json", metrics)
            for name, result in reproduction.results.items():
                result.save(folder / f"{name}.npz")
        with status("drawing the figures (PNG)"):
            figures = save_paper_figures(
                reproduction.results, reproduction.lambda_points or None, folder
            )
        with status(f"rendering the animated snapshot {SNAPSHOT_FILE} (meshcat)"):
            snapshot = write_snapshot(
                reproduction.results["robust"], folder / SNAPSHOT_FILE,
                robot=reproduction.scenario.robot,
            )  # fmt: skip
    if getattr(args, "json", False):  # what metrics.json holds, as written
        import json

        _print_json(json.loads((out / "metrics.json").read_text()))
        return 0
    s = metrics["scenario"]
    print(
        f"RR arm, {s['friction']} friction ({s['substeps']} substeps), "
        f"Ts = {s['Ts_s'] * 1e3:g} ms, "
        f"λ = {s['lambda_rad_s'][0]:g} rad/s, K1 = {s['K1'][0]:g}, K2 = {s['K2'][0]:g}, "
        f"metrics after {s['transient_s']:g} s"
    )
    print(reproduction.table(metrics))
    if metrics["lambda_sweep"]:
        sweep = ", ".join(
            f"{p['lambda']:g}: "
            + ("diverged" if p["rms_workspace_error_mm"] is None
               else f"{p['rms_workspace_error_mm']:.3g}")
            for p in metrics["lambda_sweep"]
        )  # fmt: skip
        print(
            f"λ study [λ rad/s: RMS workspace error mm, "
            f"{s['lambda_study_duration_s']:g} s runs]: {sweep}"
        )
    if args.check_substeps:
        c = metrics["substep_check"]
        print(
            f"substeps {c['substeps'][0]} → {c['substeps'][1]}: RMS workspace error changes by "
            f"{c['rms_change']:.3%}, max by {c['max_change']:.3%}"
        )
    print(
        f"wrote metrics.json, {len(reproduction.results)} .npz files, "
        f"{len(figures)} figures and {snapshot.name} to {out}/"
    )
    return 0


def _plot(args: argparse.Namespace) -> int:
    from lumptrack._progress import status
    from lumptrack.files import check_output_folder
    from lumptrack.plot import save_result_figures
    from lumptrack.sim.simulate import SimulationResult

    out = Path(args.out) if args.out else Path(args.result).with_suffix("")
    check_output_folder(out, replace=False)  # before any work
    result = SimulationResult.load(args.result)
    with status(f"drawing the figures of {args.result} (PNG)"):
        paths = save_result_figures(
            result, out, robot=args.robot, transient=args.transient, size=args.size
        )
    print(f"wrote {', '.join(p.name for p in paths)} to {out}/")
    return 0


def _snapshot(args: argparse.Namespace) -> int:
    from pathlib import Path

    from lumptrack.files import check_output_file
    from lumptrack.model.robots import robot_for_result
    from lumptrack.sim.simulate import SimulationResult
    from lumptrack.viz import SnapshotSettings, write_snapshot

    if args.video:
        return _snapshot_video(args)
    out = Path(args.out) if args.out else Path(args.result).with_suffix(".html")
    check_output_file(out, inputs=[args.result])  # before any work
    result = SimulationResult.load(args.result)
    robot, how = robot_for_result(
        result.info, result.robot, result.joint_names, robot=args.robot,
        package_dirs=args.package_dir or (),
    )  # fmt: skip
    print(f"robot {robot.name} from {how}", file=sys.stderr)
    settings = SnapshotSettings(fps=args.fps, max_frames=args.max_frames, ghost=args.ghost)
    path = write_snapshot(
        result, out, robot=robot, settings=settings, zmq_url=args.zmq_url, timeout=args.timeout
    )
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB, robot {robot.name})")
    return 0


def _snapshot_video(args: argparse.Namespace) -> int:
    """``snapshot --video``: the snapshot's scene rendered in headless Chromium, encoded."""
    from pathlib import Path

    from lumptrack.files import check_output_file
    from lumptrack.model.robots import robot_for_result
    from lumptrack.sim.simulate import SimulationResult
    from lumptrack.viz import SnapshotSettings, write_snapshot
    from lumptrack.viz.video import VideoSettings, video_format, write_video

    video = Path(args.video)
    video_format(video)
    width, height = _frame_size(args.video_size)
    settings = VideoSettings(fps=args.video_fps, width=width, height=height)
    check_output_file(video, inputs=[args.result])  # before any work
    if args.out:
        check_output_file(Path(args.out), inputs=[args.result])
    result = SimulationResult.load(args.result)
    robot, how = robot_for_result(
        result.info, result.robot, result.joint_names, robot=args.robot,
        package_dirs=args.package_dir or (),
    )  # fmt: skip
    print(f"robot {robot.name} from {how}", file=sys.stderr)
    scene = SnapshotSettings(fps=args.fps, max_frames=args.max_frames, ghost=args.ghost)
    if args.out:
        page = write_snapshot(result, args.out, robot=robot, settings=scene, timeout=args.timeout)
        print(f"wrote {page} ({page.stat().st_size / 1e6:.2f} MB, robot {robot.name})")
    path = write_video(
        result, video, robot=robot, settings=settings, snapshot=scene, timeout=args.timeout
    )
    print(
        f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB, {width} × {height} px at "
        f"{settings.fps:g} frames/s, robot {robot.name})"
    )
    return 0


def _frame_size(text: str) -> tuple[int, int]:
    """``"1280x720"`` -> ``(1280, 720)``; anything else is refused with the form it takes."""
    parts = text.lower().replace("×", "x").split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise SettingsError(
            f"--video-size takes WIDTHxHEIGHT in pixels (e.g. 1280x720), got {text!r}"
        )
    return int(parts[0]), int(parts[1])


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Show every option's default, except where there is none to show (flags, None)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default is None or action.default is False or action.nargs == 0:
            return action.help or ""
        return super()._get_help_string(action)


def _version() -> str:
    from importlib.metadata import version

    return version("lumptrack")


def _bounds(text: str) -> list[float]:
    """A per-joint bound of ``export-c``: one number or several, comma-separated (off: none)."""
    try:
        return [np.inf if x.strip().lower() == "off" else float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a number or comma-separated numbers per joint (inf or off for none), "
            f"got {text!r}"
        ) from None


def _export_c(args: argparse.Namespace) -> int:
    from lumptrack.control.c_export import check_prefix, export_c, safeguards, with_safeguards
    from lumptrack.control.controllers import (
        RobustTrackingController,
        TrackingGains,
        nominal_diagonal_A_e,
    )
    from lumptrack.control.estimator import EstimatorGains
    from lumptrack.control.tuning import certify_A_e, reference_region
    from lumptrack.files import check_output_file, check_output_folder
    from lumptrack.model.robots import load_robot

    check_prefix(args.prefix)  # a file name too: no path of its own
    check_output_folder(args.out, replace=False)  # before any work
    for suffix in (".h", ".c"):
        check_output_file(Path(args.out) / f"{args.prefix}{suffix}")
    if args.paper:
        from lumptrack.studies.paper import paper_scenario

        scenario = paper_scenario(Ts=args.Ts)
        controller = scenario.robust()
        robot, reference, source = scenario.robot, scenario.reference, "the paper's"
    else:
        from lumptrack.studies.scenarios import arm_tracking_scenario

        robot = load_robot(args.robot)
        given = args.lam is not None or args.omega_c is not None
        sc = arm_tracking_scenario(
            robot, Ts=args.Ts, tuned=not given, lam=args.lam, omega_c=args.omega_c
        )
        reference = sc.reference
        if given:
            controller = RobustTrackingController(
                robot,
                A_e=nominal_diagonal_A_e(robot),
                estimator_gains=EstimatorGains(400.0 if args.lam is None else args.lam),
                tracking_gains=TrackingGains.from_bandwidth(
                    10.0 if args.omega_c is None else args.omega_c
                ),
                Ts=args.Ts,
            )
            source = "given"
        else:
            controller, source = sc.robust(), "tuned"
    cert = certify_A_e(robot, controller.settings, region=reference_region(robot, reference))
    if not cert.stable:
        theta = np.round(robot.joint_coordinates(cert.worst_q), 3).tolist()
        problem = (
            f"the controller's frozen sampled loop is UNSTABLE on {cert.region} of the standard "
            f"scenario (spectral radius {cert.spectral_radius:.4f} > 1, mostly joint "
            f"'{robot.joint_names[cert.worst_joint]}', at θ = {theta})"
        )
        from lumptrack.sim.diagnosis import lambda_beyond_limit

        beyond = lambda_beyond_limit(controller.settings)
        if beyond is not None and beyond[1] > 0:
            problem += (
                f"; λ is beyond the largest stable λ of the sampled loop, {beyond[1]:.4g} rad/s"
            )
        if not args.force:
            raise SettingsError(
                f"export-c refused: {problem}; drop --lam/--omega-c to export the tuned "
                "controller, or give --force to write it anyway"
            )
        sys.stderr.write(
            f"lumptrack: WARNING: writing an UNSTABLE controller (--force): {problem}\n"
        )
    controller = with_safeguards(
        controller, robot, v_max=args.v_max, eta_max=args.eta_max, jump_speed=args.jump_speed,
        max_consecutive=args.max_consecutive, torque_limit=args.torque_limit,
        rate_limit=args.rate_limit, jump_acceleration=args.jump_acceleration,
    )  # fmt: skip
    monitored = (args.monitor or args.following_error is not None
                 or args.no_good_sample is not None)  # fmt: skip
    if monitored:  # the description's monitor, with the bounds given
        from lumptrack.control.controllers import SafetyMonitor

        monitor = SafetyMonitor.from_robot(
            robot, following_error=args.following_error, no_good_sample=args.no_good_sample,
            decay=args.decay,
        )  # fmt: skip
        controller = RobustTrackingController(
            robot, settings=controller.settings.replace(monitor=monitor), name=controller.name
        )
    off = []
    for _, symbol, values in safeguards(controller):
        if symbol == "RATE_MAX" or symbol in MONITOR_SYMBOLS:  # the header says why
            continue
        if values.size == controller.nv and not np.all(np.isfinite(values)):
            joints = [j for j, v in zip(controller.joint_names, values, strict=True) if v == np.inf]
            off.append(f"{symbol} on {', '.join(joints)}")
    header, source_file = export_c(controller, args.out, prefix=args.prefix)
    if off:
        sys.stderr.write(
            f"lumptrack: WARNING: safeguards OFF in the export: {'; '.join(off)} (given as "
            "inf, or the description has no limit there: give --v-max, --eta-max, "
            "--jump-speed, --torque-limit); the header lists every safeguard\n"
        )
    lam = float(controller.estimator.lam[0])
    print(
        f"wrote {header} and {source_file} ({controller.nv} joints, Ts = {controller.Ts:g} s, "
        f"{source} λ = {lam:.4g} rad/s, ω_c = {np.sqrt(controller.K1[0]):.4g} rad/s; "
        f"certificate on the task region: {'stable' if cert.stable else 'UNSTABLE'}, "
        f"margin 1 − ρ = {cert.margin:.3g})"
    )
    return 0


def _add_export_c(command) -> None:
    """The ``export-c`` subcommand, added with ``build_parser``'s ``command`` helper."""
    export = command(
        "export-c",
        "write one configured robust controller as dependency-free C99",
        "Write <prefix>.h and <prefix>.c: the robust controller's update in C99 (only "
        "math.h, no allocation, coefficients baked in) with its bad-sample rules, measured "
        "periods and take-over, and the safeguards the header lists (anti-peaking bounds, "
        "jump check and torque limits from the description's limits unless given, off where "
        "it has none; a torque-rate limit only if given); "
        "compile with -std=c99 -O2 -ffp-contract=off, never -ffast-math. --paper exports the "
        "paper's RR controller, otherwise --robot with the tuner's A_e, λ and ω_c for the "
        "standard scenario (lumptrack.tune), or A_e = diag M⁻¹(home) with the gains given. "
        "A controller whose certificate on the task region is unstable is refused (exit 2) "
        "unless --force, which writes it with a warning.",
    )
    export.add_argument("--robot", default="ur5", help="registry name or URDF path")
    export.add_argument(
        "--paper", action="store_true", help="the paper's RR controller (ignores --robot, gains)"
    )
    export.add_argument("--Ts", type=float, default=1e-3, help="control period [s]")
    export.add_argument(
        "--lam", type=float, default=None, help="estimator gain λ [rad/s] (default: tuned)"
    )
    export.add_argument(
        "--omega-c", type=float, default=None, help="tracking bandwidth [rad/s] (default: tuned)"
    )
    export.add_argument(
        "--force", action="store_true",
        help="write the controller even when its certificate finds it unstable (warns)",
    )  # fmt: skip
    for flag, default in (
        ("--v-max", "1.5 × the description's velocity limit"),
        ("--eta-max", "|A_e| × the description's effort limits"),
        ("--jump-speed", "2 × the description's velocity limit"),
    ):
        what = {
            "--v-max": "anti-peaking bound on the |ẑ2| the law uses [rad/s]",
            "--eta-max": "anti-peaking bound on the |η̂| the law uses [rad/s²]",
            "--jump-speed": "sample guard's jump-check speed [rad/s]",
        }[flag]
        export.add_argument(
            flag, type=_bounds, default=None,
            help=f"{what}: one number or one per joint, comma-separated, inf for none "
            f"(default: {default}; off where the description has no limit)",
        )  # fmt: skip
    export.add_argument(
        "--max-consecutive", type=int, default=None,
        help="bad samples in a row that stop the controller (default: 20)",
    )  # fmt: skip
    export.add_argument(
        "--jump-acceleration", type=_bounds, default=None,
        help="the jump check's allowance for the prediction's acceleration error [rad/s²]: "
        "one number or one per joint, 0 for none (default: twice the acceleration the "
        "description's effort limits give at the neutral configuration, 0 where it has none)",
    )  # fmt: skip
    export.add_argument(
        "--torque-limit", type=_bounds, default=None,
        help="torque limit on the command [N·m]: one number or one per joint, comma-separated, "
        "off for none (default: the description's effort limits; off where it has none)",
    )  # fmt: skip
    export.add_argument(
        "--rate-limit", type=_bounds, default=None,
        help="torque-rate limit on the command [N·m/s]: one number or one per joint, "
        "comma-separated (default: off, because no description states a torque rate and a "
        "rate limit adds a lag inside the loop that the gain window does not account for: "
        "choose it for the drive, several times the steepest torque the task needs)",
    )  # fmt: skip
    export.add_argument(
        "--monitor", action="store_true",
        help="export a safety monitor: the reference and the sample within the description's "
        "joint limits (the sample 0.05 rad or m beyond), |ẑ2| within 2 × its velocity limits, "
        "and the bounds below if given (implied by either of them)",
    )  # fmt: skip
    export.add_argument(
        "--following-error", type=_bounds, default=None,
        help="safety monitor: bound on the following error |y ⊖ q_r| [rad or m], one number "
        "or one per joint (default: none)",
    )  # fmt: skip
    export.add_argument(
        "--no-good-sample", type=float, default=None,
        help="safety monitor: longest time without a good sample of a joint [s] (default: none)",
    )  # fmt: skip
    export.add_argument(
        "--decay", type=float, default=0.05,
        help="safety monitor: time constant of the safe command's decay to zero after a trip "
        "[s], 0 for zero torque at once (default: 0.05)",
    )  # fmt: skip
    export.add_argument("--out", default=".", help="output folder")
    export.add_argument("--prefix", default="lumptrack", help="file and symbol prefix")
    export.set_defaults(run=_export_c)


MONITOR_SYMBOLS = frozenset(
    ("REF_LOW", "REF_HIGH", "GOOD_TIMEOUT", "POS_LOW", "POS_HIGH", "FOLLOW_MAX", "Z2_BOUND",
     "ETA_BOUND", "DECAY")
)  # fmt: skip
"""The safety monitor's rows of ``safeguards``: off where not asked for, not warned about."""


def _settings_overrides(pairs) -> dict:
    """``NAME=VALUE`` pairs of ``--set`` as a mapping (values read as YAML)."""
    import yaml

    values = {}
    for pair in pairs or ():
        name, sep, text = pair.partition("=")
        if not sep or not name:
            raise SettingsError(f"--set takes NAME=VALUE, got {pair!r}")
        try:
            values[name.strip()] = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise SettingsError(f"--set {pair!r}: the value is not valid YAML: {exc}") from None
    return values


def _ros_arguments(args: argparse.Namespace) -> list[str]:
    """``--remap FROM:=TO`` options as ROS arguments."""
    remaps = []
    for remap in args.remap or ():
        if ":=" not in remap:
            raise SettingsError(f"--remap takes FROM:=TO, got {remap!r}")
        remaps += ["-r", remap]
    return ["--ros-args", *remaps] if remaps else []


def _ros2(args: argparse.Namespace) -> int:
    from lumptrack.ros2 import require_rclpy
    from lumptrack.ros2.settings import (
        ControllerSettings,
        SimSettings,
        read_yaml,
        settings_from,
    )

    require_rclpy()
    values = read_yaml(args.params) if args.params else {}
    values.update(_settings_overrides(args.set))
    if args.robot:
        values["robot"] = args.robot
    if args.role == "controller":
        from lumptrack.ros2.controller_node import run_controller

        if args.out:
            values["out"] = args.out
        settings = settings_from(ControllerSettings, values, where="controller settings")
        info = run_controller(
            values, ros_args=_ros_arguments(args), autostart=not args.managed,
            duration=args.duration, out=settings.out or None,
        )  # fmt: skip
        print(f"controller stopped: {info}")
        if info.get("tripped"):
            return _error(f"the controller tripped: {info['tripped']}", EXIT_FAILURE)
        if info.get("trip"):
            return _error(f"the controller ended tripped: {info['trip']['message']}", EXIT_FAILURE)
        return 0
    from lumptrack.ros2.sim_node import run_sim

    settings = settings_from(SimSettings, values, where="sim settings")
    counts = run_sim(settings, ros_args=_ros_arguments(args), duration=args.duration,
                     report=args.report)  # fmt: skip
    print(f"simulated robot stopped: {counts}")
    return 0


def _add_ros2(command) -> None:
    """The ``ros2`` subcommand (``controller`` and ``sim``)."""
    ros2 = command(
        "ros2",
        "run the controller node or a simulated robot over ROS 2 (extra 'ros')",
        "ROS 2 nodes with ros2_control's topics: `controller` subscribes /joint_states and "
        "publishes efforts on /<controller_name>/commands (a managed node; it configures and "
        "activates at once unless --managed); `sim` is a simulated robot behind the same "
        "topics. Each runs until SIGINT or SIGTERM and then leaves the DDS graph cleanly.",
    )
    ros2.add_argument("role", choices=("controller", "sim"), help="which node to run")
    ros2.add_argument("--robot", help="registry name or URDF path (overrides the params file)")
    ros2.add_argument("--params", help="YAML settings (flat, or node: {ros__parameters: ...})")
    ros2.add_argument(
        "--set", action="append", metavar="NAME=VALUE", help="one setting (repeatable)"
    )
    ros2.add_argument(
        "--remap", action="append", metavar="FROM:=TO", help="a ROS topic remapping (repeatable)"
    )
    ros2.add_argument("--duration", type=float, help="stop after this time [s] (default: a signal)")
    ros2.add_argument("--out", help="controller: write its log as a result .npz when it stops")
    ros2.add_argument("--report", help="sim: write its counters as JSON when it stops")
    ros2.add_argument(
        "--managed", action="store_true",
        help="controller: wait for a life-cycle manager to configure and activate it",
    )  # fmt: skip
    ros2.set_defaults(run=_ros2)


def _replay(args: argparse.Namespace) -> int:
    from lumptrack.files import check_output_file
    from lumptrack.ros2.bag import replay_bag
    from lumptrack.ros2.settings import read_yaml

    out = Path(args.out) if args.out else Path(str(args.bag).rstrip("/")).with_suffix(".npz")
    check_output_file(out, inputs=[args.bag])  # before any work
    values = read_yaml(args.params) if args.params else {}
    values.update(_settings_overrides(args.set))
    if args.robot:
        values["robot"] = args.robot
    result = replay_bag(args.bag, values)
    result.save(out)
    info = result.info
    print(
        f"replayed {len(result)} samples of {args.bag} ({info['replay']}); wrote {out}: "
        f"`lumptrack plot {out}` draws it"
    )
    return 0


def _tune(args: argparse.Namespace) -> int:
    from lumptrack.model.robots import load_robot
    from lumptrack.studies.scenarios import arm_tracking_scenario

    if args.out:
        from lumptrack.files import check_output_file

        check_output_file(args.out)  # before any work
    robot = load_robot(args.robot)
    sc = arm_tracking_scenario(
        robot, Ts=args.Ts, duration=args.duration, tuned=True, home=args.home,
        mass_scale=args.mass_scale,
    )  # fmt: skip
    tuning = sc.tuning
    settings = tuning.settings.to_dict()
    if args.out:
        import json

        from lumptrack.files import atomic_write

        with atomic_write(args.out, "w") as file:
            json.dump(settings, file, indent=2, allow_nan=False)
            file.write("\n")
    if getattr(args, "json", False):
        cert = tuning.certificate
        _print_json({
            "robot": robot.name, "joints": list(robot.joint_names),
            "start_pose": sc.home, "Ts_s": tuning.Ts, "lambda_rad_s": tuning.lam,
            "omega_c_rad_s": tuning.omega_c, "limited_by": tuning.limited_by,
            "maximized": tuning.objective,
            "certificate": {
                "region": cert.region, "stable": cert.stable, "margin": cert.margin,
                "spectral_radius": cert.spectral_radius, "g_window": list(cert.g_window),
                "inertia_margin": tuning.inertia_margin, "worst_q": cert.worst_q,
            },
            "candidates": tuning.tried, "seconds": tuning.seconds, "settings": settings,
            "settings_file": args.out,
        })  # fmt: skip
        return EXIT_OK
    print(f"robot {robot.name}: {robot.nv} joints, start pose {np.round(sc.home, 4).tolist()}")
    print(tuning.summary())
    if args.out:
        print(
            f"wrote {args.out}: RobustLawSettings.from_dict(json.load(open({args.out!r}))) "
            "reads it back"
        )
    return EXIT_OK


def _add_tune(command) -> None:
    """The ``tune`` subcommand."""
    tune = command(
        "tune",
        "choose A_e, λ and ω_c for an arm and its task, with their certificate",
        "Tune the robust controller for an arm and the standard arm scenario's reference "
        "(the task `lumptrack demo` runs, about the same start pose): A_e, λ and ω_c, the "
        "largest tracking bandwidth whose frozen sampled loop the certificate finds stable "
        "on the task's region within the torque limits. Prints the choice, what bounded it "
        "and the certificate; --out writes the law's settings as JSON "
        "(RobustLawSettings.to_dict).",
    )
    tune.add_argument("--robot", default="ur5", help="registry name or URDF path")
    tune.add_argument("--Ts", type=float, default=1e-3, help="control period [s]")
    tune.add_argument(
        "--duration", type=float, default=5.0, help="length of the task's reference [s]"
    )
    tune.add_argument(
        "--home", type=float, nargs="+", metavar="THETA",
        help="start pose, one value per joint [rad or m] (default: as `lumptrack demo`)",
    )  # fmt: skip
    tune.add_argument(
        "--mass-scale", type=float, default=1.2,
        help="true/nominal masses of the plant whose torque budget is checked",
    )  # fmt: skip
    tune.add_argument("--out", help="write the settings to this .json file")
    tune.add_argument(
        "--json", action="store_true", help="print the choice and certificate as one JSON object"
    )
    tune.set_defaults(run=_tune)


def _add_replay(command) -> None:
    """The ``replay`` subcommand."""
    replay = command(
        "replay",
        "run the estimator over a rosbag2 file's joint states; write a result .npz",
        "Read a rosbag2 file's /joint_states (and the lumptrack controller's state topic if "
        "it was recorded), run the robust controller's estimator over the recorded samples "
        "and stamps, and write a result (.npz, the format of simulate's results) with the "
        "estimated velocities and η̂. A bag of the lumptrack controller replays its run "
        "exactly (same take-over, same references).",
    )
    replay.add_argument("bag", help="rosbag2 folder (MCAP or SQLite storage)")
    replay.add_argument("--robot", help="registry name or URDF path")
    replay.add_argument("--params", help="the controller's YAML settings")
    replay.add_argument(
        "--set", action="append", metavar="NAME=VALUE", help="one setting (repeatable)"
    )
    replay.add_argument("--out", help="output .npz (default: the bag's name, .npz)")
    replay.set_defaults(run=_replay)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``lumptrack``."""
    parser = argparse.ArgumentParser(
        prog="lumptrack",
        description="Robust tracking control of robot manipulators from any URDF.",
        formatter_class=_HelpFormatter,
        epilog=(
            "exit codes: 0 success; 1 the work failed (a run diverged, a file could not be "
            "written, the meshcat server failed); 2 misuse (bad option or setting, unknown "
            "robot, bad result file, output refused before any work); 3 demo: the arm did "
            "not track (the verdict says why); 128+N ended by "
            "signal N (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP) after removing partial outputs"
        ),
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    parser.set_defaults(run=None)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    _add_verbosity(parser, top=True)

    def command(name: str, help: str, description: str) -> argparse.ArgumentParser:
        child = sub.add_parser(
            name, help=help, description=description, formatter_class=_HelpFormatter
        )
        _add_verbosity(child, top=False)  # after the command too: `demo -q`
        return child

    paper = command(
        "paper",
        "reproduce the paper's RR example: all controllers, λ study, figures",
        "Reproduce Section 4 of the paper on its RR arm: the robust controller, the "
        "perfect controller, the η̂ = 0 ablation, computed torque with a mass error, the "
        "robust controller picking up a payload, and the λ study. Writes metrics.json, "
        "one .npz per run, the figures and an animated HTML snapshot into --out.",
    )
    paper.add_argument("--duration", type=float, default=10.0, help="simulated time per run [s]")
    paper.add_argument(
        "--friction", choices=("literal", "sharp"), default="literal",
        help="reading of the paper's friction sharpness",
    )  # fmt: skip
    paper.add_argument("--out", default="./lumptrack-results", help="output folder")
    paper.add_argument(
        "--payload", type=float, default=0.3,
        help="tip payload picked up mid-run by the robust controller [kg] (0 skips it)",
    )  # fmt: skip
    paper.add_argument(
        "--no-lambda-study", action="store_true", help="skip the λ study (8 runs of 4.5 s)"
    )
    paper.add_argument(
        "--check-substeps", action="store_true",
        help="rerun the robust controller with twice the plant substeps and report the change",
    )  # fmt: skip
    paper.add_argument(
        "--json", action="store_true",
        help="print metrics.json's content on standard output instead of the tables",
    )  # fmt: skip
    paper.set_defaults(run=_paper)
    demo = command(
        "demo",
        "track a reference on any arm with the robust controller",
        "Track a reference on any arm (registry name or URDF) with the robust controller: "
        "the standard arm scenario (lumptrack.studies.scenarios), a heavier true plant, "
        "friction and a disturbance scaled to each joint, sinusoids about the home pose "
        "(or a well-conditioned start pose when home is singular or at a limit). A_e, λ "
        "and ω_c come from the tuner (lumptrack.tune) unless --lam/--omega-c are given. "
        "Prints the tracking metrics and the verdict, and exits 3 when the arm did not "
        "track; --out saves the run as .npz for `lumptrack plot` and `lumptrack snapshot`.",
    )
    demo.add_argument("--robot", default="ur5", help="registry name or URDF path")
    demo.add_argument("--duration", type=float, default=5.0, help="simulated time [s]")
    demo.add_argument("--Ts", type=float, default=1e-3, help="control period [s]")
    demo.add_argument(
        "--lam", type=float, default=None, help="estimator gain λ [rad/s] (default: tuned)"
    )
    demo.add_argument(
        "--omega-c", type=float, default=None, help="tracking bandwidth [rad/s] (default: tuned)"
    )
    demo.add_argument(
        "--home", type=float, nargs="+", metavar="THETA",
        help="start pose, one value per joint [rad or m] (default: home, or a "
        "well-conditioned pose near it)",
    )  # fmt: skip
    demo.add_argument(
        "--joint-tolerance", type=float, default=10.0,
        help="largest RMS joint error after the transient that counts as tracking [mrad]",
    )  # fmt: skip
    demo.add_argument(
        "--ee-tolerance", type=float, default=5.0,
        help="largest RMS end-effector error that counts as tracking [mm]",
    )  # fmt: skip
    demo.add_argument("--mass-scale", type=float, default=1.2, help="true/nominal masses")
    demo.add_argument("--friction-scale", type=float, default=1.0, help="factor on friction")
    demo.add_argument("--out", help="save the run to this .npz file (default: not saved)")
    demo.add_argument(
        "--json", action="store_true", help="print the metrics as one JSON object instead"
    )
    demo.set_defaults(run=_demo)
    plot = command(
        "plot",
        "draw the figures of a saved result (.npz), any arm",
        "Draw a saved result (SimulationResult.save, `lumptrack demo --out`, `lumptrack "
        "paper`) as PNG figures: joint tracking and error, end-effector path and error, "
        "torques with their limits and saturated spans, and η̂ against η when the run "
        "has an estimate.",
    )
    plot.add_argument("result", help="result file written by SimulationResult.save")
    plot.add_argument("--robot", help="registry name or URDF path (default: the result's)")
    plot.add_argument("--out", help="output folder (default: the result's path without .npz)")
    plot.add_argument(
        "--size", choices=("column", "page", "slide"),
        help="figure width: a paper column (3.5 in), a page (7 in) or a 16:9 slide (10 in) "
        "(default: 10-11 in wide, one 2.1 in row per joint)",
    )  # fmt: skip
    plot.add_argument(
        "--transient", type=float,
        help="start-up window [s] the η̂ error's RMS leaves out and the error panels' scale "
        "may leave out (default: 1 s, or half a run shorter than 2 s, as `lumptrack demo`)",
    )  # fmt: skip
    plot.set_defaults(run=_plot)
    snap = command(
        "snapshot",
        "render a saved result (.npz) as animated HTML",
        "Render a result saved by SimulationResult.save (or `lumptrack demo --out`) as a "
        "self-contained animated HTML page (meshcat), with the reference as a ghost.",
    )
    snap.add_argument("result", help="result file written by SimulationResult.save")
    snap.add_argument(
        "--robot", help="registry name, URDF or MJCF path (default: rebuilt from the result)"
    )
    snap.add_argument(
        "--package-dir", action="append", metavar="DIR",
        help="folder searched for package:// meshes (repeatable)",
    )  # fmt: skip
    snap.add_argument("--out", help="output .html (default: the result's name, .html)")
    snap.add_argument("--fps", type=float, default=30.0, help="animation frame rate [1/s]")
    snap.add_argument("--max-frames", type=int, default=900, help="frames at most")
    snap.add_argument(
        "--ghost", default="auto", choices=("auto", "full", "skeleton", "none"),
        help="how the reference configuration is drawn",
    )  # fmt: skip
    snap.add_argument("--zmq-url", help="use this running meshcat server (default: start one)")
    snap.add_argument("--timeout", type=float, default=60.0, help="server answer wait [s]")
    snap.add_argument(
        "--video", metavar="FILE",
        help="write a video instead (.mp4: needs the 'video' extra; .gif: Pillow), rendered "
        "in headless Chromium; with --out the HTML is written too",
    )  # fmt: skip
    snap.add_argument("--video-fps", type=float, default=30.0, help="video frame rate [1/s]")
    snap.add_argument("--video-size", default="1280x720", help="video frame size [px], WxH")
    snap.set_defaults(run=_snapshot)
    _add_tune(command)
    _add_export_c(command)
    _add_ros2(command)
    _add_replay(command)
    return parser


def _add_verbosity(parser: argparse.ArgumentParser, *, top: bool) -> None:
    """``-q`` and ``-v``, on ``lumptrack`` itself (``top``) and after any command.

    A command's own flags default to "not given" (``SUPPRESS``), so that
    ``lumptrack -q demo`` keeps the ``-q`` given before the command.
    """
    default = False if top else argparse.SUPPRESS
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "-q", "--quiet", action="store_true", default=default,
        help="print results and errors only: no progress, status lines or warnings",
    )  # fmt: skip
    group.add_argument(
        "-v", "--verbose", action="store_true", default=default,
        help="more detail: each warning's category and origin, a traceback with an error",
    )  # fmt: skip


def _print_json(data) -> None:
    """One JSON document on standard output (NaN and infinities written as null)."""
    import json

    def clean(value):
        if isinstance(value, dict):
            return {str(k): clean(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [clean(v) for v in value]
        if isinstance(value, np.ndarray):
            return clean(value.tolist())
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, float) and not np.isfinite(value):
            return None
        return value

    print(json.dumps(clean(data), indent=2, allow_nan=False))


def _demo_summary(robot, args: argparse.Namespace, m, path, lam, omega, source) -> dict:
    """What ``lumptrack demo --json`` prints: the settings, the metrics (SI units), the verdict."""
    return {
        "robot": robot.name,
        "joints": list(robot.joint_names),
        "settings": {
            "duration_s": args.duration, "Ts_s": args.Ts, "lambda_rad_s": lam,
            "omega_c_rad_s": omega, "gains": source, "mass_scale": args.mass_scale,
            "friction_scale": args.friction_scale,
        },
        "verdict": {
            "tracked": m.verdict.tracked, "cause": m.verdict.cause, "reason": m.verdict.reason,
            "suggestion": m.verdict.suggestion,
        },
        "transient_s": m.transient,
        "rms_joint_error_rad": m.rms_joint_error,
        "rms_ee_error_m": m.rms_ee_error,
        "max_ee_error_m": m.max_ee_error,
        "peak_torque_Nm": m.peak_torque,
        "result_file": None if path is None else str(path),
    }  # fmt: skip


_OUTPUT_SUFFIXES = {"demo": (".npz",), "snapshot": (".html",), "tune": (".json",)}
"""The file formats a command writes with ``--out``, by extension."""


def _check_output_suffix(args: argparse.Namespace) -> None:
    """Refuse an ``--out`` whose extension names another format (``demo --out x.csv``)."""
    suffixes = _OUTPUT_SUFFIXES.get(getattr(args, "command", None))
    out = getattr(args, "out", None)
    if not suffixes or not out or not Path(out).suffix:
        return  # no extension (a device, a bare name): the output checks decide
    given = getattr(args, "result", None)
    if given and Path(out).resolve() == Path(given).resolve():
        return  # the input itself: refused as such by the command's own check
    if Path(out).suffix.lower() not in suffixes:
        wanted = " or ".join(suffixes)
        raise OutputPathError(
            f"--out {out}: `lumptrack {args.command}` writes {wanted}, not "
            f"{Path(out).suffix}; give --out {Path(out).with_suffix(suffixes[0])}"
        )


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Print a warning as ``lumptrack: warning: ...`` on one line (``-v``: with its origin)."""
    text = " ".join(str(message).split())
    if _VERBOSE[0]:
        text += f" [{category.__name__}, {Path(filename).name}:{lineno}]"
    stream = sys.stderr if file is None else file
    try:
        stream.write(f"lumptrack: warning: {text}\n")
    except OSError:
        pass


_VERBOSE = [False]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lumptrack`` console script; returns the exit code.

    See the module docstring for the exit codes. SIGINT, SIGTERM and SIGHUP end the
    command cleanly (child processes stopped, partial files removed) with one line.
    ``-q`` keeps only results and errors, ``-v`` adds each warning's origin and an
    error's traceback; warnings print as one line each (``lumptrack: warning: ...``). A
    reader that goes away (``lumptrack demo | head -1``) ends the command quietly, with
    exit code 0 once the work is done.
    """
    import warnings

    from lumptrack import _progress

    parser = build_parser()
    args = parser.parse_args(argv)
    if args.run is None:  # bare `lumptrack`: say what it can do
        parser.print_help()
        return 0
    verbose_before = _VERBOSE[0]
    _VERBOSE[0] = bool(args.verbose)
    try:
        with warnings.catch_warnings(), _progress.quiet(bool(args.quiet)):
            warnings.showwarning = _one_line_warning
            if args.quiet:
                warnings.simplefilter("ignore", UserWarning)
            return _run(args)
    finally:
        _VERBOSE[0] = verbose_before


def _run(args: argparse.Namespace) -> int:
    """Run the chosen command; every failure becomes one line and an exit code."""
    try:
        with raise_on_termination():
            _check_output_suffix(args)
            code = args.run(args)
            sys.stdout.flush()  # a reader that went away is seen here, not at exit
            return code
    except BrokenPipeError:
        return _reader_gone()
    except KeyboardInterrupt:
        return _stopped("SIGINT", 130)
    except Interrupted as stop:
        return _stopped(stop.name, 128 + stop.signum)
    except _USAGE_ERRORS as exc:
        return _error(exc, EXIT_USAGE)
    except LumptrackError as exc:  # a diverged run, a failed server
        return _error(exc, EXIT_FAILURE)
    except OSError as exc:
        where = f"'{exc.filename}'" if exc.filename is not None else "a file"
        reason = exc.strerror or str(exc) or type(exc).__name__
        return _error(f"cannot access {where}: {reason}", EXIT_FAILURE)
    except MemoryError as exc:
        return _error(f"out of memory ({exc or 'no detail'}); try a shorter run", EXIT_FAILURE)


def _error(exc: object, code: int) -> int:
    if _VERBOSE[0] and isinstance(exc, BaseException):
        import traceback

        traceback.print_exception(exc, file=sys.stderr)
    sys.stderr.write(f"lumptrack: error: {' '.join(str(exc).split())}\n")
    sys.stderr.flush()
    return code


def _reader_gone() -> int:
    """Standard output's reader closed it (``| head``): stop writing, quietly, exit 0."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's last flush goes nowhere
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass
    return EXIT_OK


def _stopped(name: str, code: int) -> int:
    sys.stderr.write(f"lumptrack: stopped by {name}; partial outputs were removed\n")
    sys.stderr.flush()
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
