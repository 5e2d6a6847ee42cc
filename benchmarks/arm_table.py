"""Every arm lumptrack can load, run as the default demo: tuned settings, default reference.

    PYTHONPATH=src python benchmarks/arm_table.py          # registry, example-robot-data, variants
    PYTHONPATH=src python benchmarks/arm_table.py --short  # the registry arms, 2 s each (tests)

For each description: ``arm_tracking_scenario(robot)`` (the tuner's A_e, λ and
ω_c for the scenario's reference, a heavier true plant with friction and a disturbance,
the start pose of ``start_pose``), one run, and the verdict with the demo's tolerances
(RMS joint error ≤ 10 mrad and end effector ≤ 5 mm after 1 s). Prints per arm the tuned
λ and ω_c, the certificate's margin 1 − ρ, the tuner's time, the RMS errors and the
verdict, then the counts. Descriptions that do not load (floating bases, no movable
joint, …) are counted apart: they are not arms lumptrack can load. Those the scenario
refuses because a joint cannot hold the start pose within its effort limits
(``TorqueBudgetError``) are counted apart too, with the share of the others.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from lumptrack.errors import LumptrackError, StartPoseWarning, TorqueBudgetError, TuningError
from lumptrack.model.robots import load_robot, robot_names
from lumptrack.sim.metrics import tracking_metrics
from lumptrack.sim.simulate import simulate
from lumptrack.studies.scenarios import arm_tracking_scenario

TESTS = Path(__file__).resolve().parents[1] / "tests"
JOINT_TOLERANCE = 10e-3  # [rad]
EE_TOLERANCE = 5e-3  # [m]
TRANSIENT = 1.0  # [s]


def _corpus_cases(folder: Path) -> dict:
    """example-robot-data's URDFs and the suite's generated variants: name → (loader)."""
    sys.path.insert(0, str(TESTS))
    spec = importlib.util.spec_from_file_location("corpus_cases", TESTS / "test_corpus.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    cases = {f"erd: {module.label(p)}": (p, {}) for p in module.erd_urdfs()}
    cases.update({f"variant: {k}": v for k, v in module.variants(str(folder)).items()})
    return cases


def run_one(load, duration: float) -> dict:
    """Load, tune and run one description; the row of the table."""
    row: dict = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            robot = load()
        except LumptrackError as exc:
            return {"status": "not loadable", "detail": str(exc).split(":")[0][:80]}
        row["joints"] = robot.nv
        try:
            sc = arm_tracking_scenario(robot, duration=duration)
        except TorqueBudgetError as exc:
            return {**row, "status": "refused: effort limits", "detail": str(exc)[:160]}
        except TuningError as exc:
            return {**row, "status": "tuner refused", "detail": str(exc)[:160]}
        except LumptrackError as exc:
            return {**row, "status": "scenario refused", "detail": str(exc)[:160]}
        tuning = sc.tuning
        row.update(
            lam=tuning.lam, omega_c=tuning.omega_c, margin=tuning.certificate.margin,
            tune_s=tuning.seconds,
            start_moved=any(w.category is StartPoseWarning for w in caught),
        )  # fmt: skip
        controller = sc.robust()
        try:
            result = simulate(sc.plant, controller, sc.reference, duration=duration)
        except LumptrackError as exc:
            return {**row, "status": "diverged", "detail": str(exc)[:160]}
    m = tracking_metrics(
        result, robot, transient=TRANSIENT, controller=controller,
        joint_tolerance=JOINT_TOLERANCE, ee_tolerance=EE_TOLERANCE,
    )  # fmt: skip
    row.update(
        rms_joint_mrad=1e3 * float(np.max(m.rms_joint_error)),
        rms_ee_mm=1e3 * m.rms_ee_error,
        status="tracked" if m.verdict.tracked else f"not tracked ({m.verdict.cause})",
        detail="" if m.verdict.tracked else m.verdict.reason[:160],
    )
    return row


def _fmt(row: dict) -> str:
    if "lam" not in row:
        return f"| {row.get('joints', '')} | | | | | | | {row['status']}: {row['detail']} |"
    errors = (
        f"{row['rms_joint_mrad']:.3g} | {row['rms_ee_mm']:.3g}"
        if "rms_joint_mrad" in row
        else " | "
    )
    moved = " (start pose moved)" if row.get("start_moved") else ""
    return (
        f"| {row['joints']} | {row['lam']:.4g} | {row['omega_c']:.4g} | {row['margin']:.3g} "
        f"| {row['tune_s']:.2f} | {errors} | {row['status']}{moved} |"
    )


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3.0, help="[s] per arm")
    parser.add_argument("--short", action="store_true", help="registry arms only, 2 s each")
    parser.add_argument("--out", help="also save the rows as JSON")
    parser.add_argument("--start-at", help="resume at this case name (e.g. 'erd: …')")
    args = parser.parse_args(argv)
    duration = 2.0 if args.short else args.duration
    cases = {f"registry: {name}": (lambda name=name: load_robot(name)) for name in robot_names()}
    folder = tempfile.TemporaryDirectory()
    if not args.short:
        for name, (path, options) in _corpus_cases(Path(folder.name)).items():
            cases[name] = lambda path=path, options=options: load_robot(path, **options)
    print(
        f"default demo per arm: tuned settings, {duration:g} s, metrics after {TRANSIENT:g} s, "
        f"tracked = RMS joint ≤ {1e3 * JOINT_TOLERANCE:g} mrad and end effector ≤ "
        f"{1e3 * EE_TOLERANCE:g} mm and ≤ 10 % of the reference amplitude, not growing\n"
    )
    print(
        "| arm | joints | λ [rad/s] | ω_c [rad/s] | margin 1 − ρ | tune [s] "
        "| RMS joint [mrad] | RMS EE [mm] | verdict |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---|")
    rows = {}
    start = time.perf_counter()
    names = list(cases)
    if args.start_at:
        names = names[names.index(args.start_at) :]
    for name in names:
        load = cases[name]
        try:
            rows[name] = run_one(load, duration)
        except Exception as exc:  # a bug of lumptrack's on this description: say so, go on
            rows[name] = {"status": "error", "detail": f"{type(exc).__name__}: {exc}"[:160]}
        print(f"| {name} {_fmt(rows[name])}", flush=True)
    wall = time.perf_counter() - start
    print()
    for group in ("registry", "erd", "variant"):
        mine = {k: r for k, r in rows.items() if k.startswith(group + ":")}
        if not mine:
            continue
        loaded = [r for r in mine.values() if r["status"] not in ("not loadable", "error")]
        tracked = [r for r in loaded if r["status"] == "tracked"]
        flagged = [r for r in loaded if r["status"].startswith("not tracked")]
        budget = sum(r["status"] == "refused: effort limits" for r in loaded)
        other = len(loaded) - len(tracked) - len(flagged) - budget
        times = [r["tune_s"] for r in loaded if "tune_s" in r]
        print(
            f"{group}: {len(mine)} descriptions, {len(loaded)} load, {len(tracked)} track "
            f"({100 * len(tracked) / max(1, len(loaded)):.0f} %), {len(flagged)} flagged by "
            f"the verdict, {budget} refused (cannot hold the start pose within the effort "
            f"limits), {other} refused by the tuner or diverged "
            f"({100 * len(tracked) / max(1, len(loaded) - budget):.0f} % of those not "
            "refused for their limits), "
            f"{sum(r['status'] == 'error' for r in mine.values())} errors; tuner "
            f"{np.median(times) if times else float('nan'):.2f} s median, "
            f"{max(times) if times else float('nan'):.2f} s max"
        )
    seven = [r["tune_s"] for r in rows.values() if r.get("joints") == 7 and "tune_s" in r]
    if seven:
        print(f"tuner on 7-joint arms: {max(seven):.2f} s at most ({len(seven)} arms)")
    print(f"({wall:.0f} s wall)")
    folder.cleanup()
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    main()
