"""Regenerate the user guide's MuJoCo robustness table: the same controllers on a foreign plant.

Every arm of the robot matrix (Duffing joint reference, 20 % mass error, disturbances)
and the paper's RR scenario, each on its Pinocchio plant and on its MuJoCo twin with
armature, damping, frictionloss and joint-limit constraints
(:mod:`lumptrack.studies.mujoco_study`). Controllers: the robust law with A_e from the
nominal Pinocchio model, the η̂ = 0 ablation and computed torque on the nominal model.

    PYTHONPATH=src python benchmarks/mujoco_robustness.py [--duration 10] [--workers 2]
        [--armature-ratio 0.5] [--out table.json]
"""

import argparse
import json
import time

import numpy as np

from lumptrack.studies.mujoco_study import ARMATURE_RATIO, CONTROLLERS, paper_on_both_engines
from lumptrack.studies.paper import TRANSIENT, paper_scenario, summary
from lumptrack.studies.scenarios import ROBOT_MATRIX
from lumptrack.studies.sweep import Case, run_sweep

JOINT_BOUND = 25e-3  # [rad] the robot matrix's bound (tests/test_robot_matrix.py)
EE_BOUND = 15e-3  # [m]
PAPER_RATIO_BOUND = 2.0  # MuJoCo / Pinocchio RMS workspace error of the robust law


def arm_rows(names, duration: float, workers: int, armature_ratio: float) -> dict:
    cases = [
        Case(
            name,
            {
                "engine": engine,
                "controller": c,
                "duration": duration,
                "armature_ratio": armature_ratio,
            },
        )  # fmt: skip
        for name in names
        for engine in ("pinocchio", "mujoco")
        for c in CONTROLLERS
    ]
    from lumptrack.studies.mujoco_study import run_arm_on_mujoco

    table = run_sweep(cases, runner=run_arm_on_mujoco, max_workers=workers, label="mujoco")
    out: dict = {}
    for row in table.rows:
        key = (row["robot"], row["engine"], row["controller"])
        out[key] = row
    return out


def paper_rows(duration: float, armature_ratio: float) -> dict:
    sc = paper_scenario(duration=max(60.0, duration))
    runs = paper_on_both_engines(sc, duration=duration, armature_ratio=armature_ratio)
    out = {}
    for engine, results in runs.items():
        for c, result in results.items():
            s = summary(result, sc.robot, transient=TRANSIENT)
            out[("rr (paper)", engine, c)] = {
                "status": "ok",
                "rms_joint_error": max(s["rms_joint_error_rad"]),
                "rms_ee_error": 1e-3 * s["rms_workspace_error_mm"],
            }
    return out


def _cell(row: dict, what: str, scale: float, fmt: str = ".2f") -> str:
    if row.get("status") != "ok":
        return "failed"
    return format(scale * row[what], fmt)


def _ratio(a: dict, b: dict) -> str:
    if a.get("status") != "ok" or b.get("status") != "ok":
        return "—"
    return f"{a['rms_ee_error'] / b['rms_ee_error']:.2f}×"


def breakdown(names, duration: float, workers: int) -> None:
    """The robust law's EE error with one drive effect at a time, against none and all."""
    from lumptrack.studies.mujoco_study import EFFECTS, run_arm_on_mujoco

    variants = [("Pinocchio plant", {"engine": "pinocchio"})]
    variants += [(f"MuJoCo, {e} only", {"only": e}) for e in EFFECTS]
    variants += [("MuJoCo, all", {})]
    cases = [Case(n, {"duration": duration, **p}) for n in names for _, p in variants]
    table = run_sweep(cases, runner=run_arm_on_mujoco, max_workers=workers, label="effects")
    print("\n| robust law, RMS joint [mrad] / EE [mm] | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for k, (label, _) in enumerate(variants):
        cells = []
        for i in range(len(names)):
            row = table.rows[i * len(variants) + k]
            cells.append(
                f"{_cell(row, 'rms_joint_error', 1e3)} / {_cell(row, 'rms_ee_error', 1e3)}"
            )
        print(f"| {label} | " + " | ".join(cells) + " |")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="[s] per run")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--arms", nargs="+", default=list(ROBOT_MATRIX))
    parser.add_argument("--armature-ratio", type=float, default=ARMATURE_RATIO)
    parser.add_argument("--out", default=None, help="also save the rows (.json)")
    parser.add_argument(
        "--breakdown", nargs="*", default=["z1", "so101", "ur5"],
        help="arms whose robust error is also shown one drive effect at a time",
    )  # fmt: skip
    args = parser.parse_args(argv)
    start = time.perf_counter()
    rows = paper_rows(args.duration, args.armature_ratio)
    rows.update(arm_rows(args.arms, args.duration, args.workers, args.armature_ratio))
    wall = time.perf_counter() - start
    print(
        f"{args.duration:g} s per run, metrics after {TRANSIENT:g} s (paper) or 1 s (arms); "
        f"MuJoCo twins with armature {args.armature_ratio:g}·M_ii, damping, frictionloss and "
        f"joint limits ({wall:.0f} s wall)\n"
    )
    print(
        "| arm | robust, Pinocchio: joint [mrad] / EE [mm] | robust, MuJoCo: joint [mrad] / "
        "EE [mm] | bound | η̂ = 0 EE [mm] Pin. / MuJoCo | computed torque EE [mm] Pin. / "
        "MuJoCo | robust MuJoCo ÷ Pin. | CT MuJoCo ÷ Pin. | CT ÷ robust on MuJoCo |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name in ("rr (paper)", *args.arms):
        r_pin, r_mj = rows[(name, "pinocchio", "robust")], rows[(name, "mujoco", "robust")]
        n_pin, n_mj = rows[(name, "pinocchio", "no_eta")], rows[(name, "mujoco", "no_eta")]
        c_pin, c_mj = (
            rows[(name, "pinocchio", "computed_torque")],
            rows[(name, "mujoco", "computed_torque")],
        )
        ok = r_mj.get("status") == "ok" and r_pin.get("status") == "ok"
        if name == "rr (paper)":
            ratio = r_mj["rms_ee_error"] / r_pin["rms_ee_error"] if ok else np.nan
            bound = f"{ratio:.2f}× ≤ {PAPER_RATIO_BOUND:g}×: " + (
                "met" if ratio <= PAPER_RATIO_BOUND else "NOT met"
            )
        else:
            met = ok and r_mj["rms_joint_error"] < JOINT_BOUND and r_mj["rms_ee_error"] < EE_BOUND
            bound = "met" if met else "NOT met"
        ct_factor = (
            f"{c_mj['rms_ee_error'] / r_mj['rms_ee_error']:.0f}×"
            if ok and c_mj.get("status") == "ok"
            else "—"
        )
        cells = [
            f"{_cell(r_pin, 'rms_joint_error', 1e3)} / {_cell(r_pin, 'rms_ee_error', 1e3)}",
            f"{_cell(r_mj, 'rms_joint_error', 1e3)} / {_cell(r_mj, 'rms_ee_error', 1e3)}",
            bound,
            f"{_cell(n_pin, 'rms_ee_error', 1e3, '.1f')} / "
            f"{_cell(n_mj, 'rms_ee_error', 1e3, '.1f')}",
            f"{_cell(c_pin, 'rms_ee_error', 1e3, '.1f')} / "
            f"{_cell(c_mj, 'rms_ee_error', 1e3, '.1f')}",
            _ratio(r_mj, r_pin),
            _ratio(c_mj, c_pin),
            ct_factor,
        ]
        print(f"| {name} | " + " | ".join(cells) + " |")
    if args.breakdown:
        breakdown(args.breakdown, args.duration, args.workers)
    if args.out:
        with open(args.out, "w") as file:
            json.dump({" / ".join(k): v for k, v in rows.items()}, file, indent=1, default=str)


if __name__ == "__main__":
    main()
