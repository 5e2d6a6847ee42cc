"""Regenerate the user guide's robot-matrix table: every arm tracking the joint-space Duffing
reference (the scenario of tests/test_robot_matrix.py, run longer).

    PYTHONPATH=src python benchmarks/robot_matrix.py [--duration 10] [--workers 2] [--out m.json]
"""

import argparse
import time

from lumptrack.model.robots import ROBOTS
from lumptrack.studies.scenarios import ROBOT_MATRIX
from lumptrack.studies.sweep import grid_cases, run_sweep


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="[s] per arm")
    parser.add_argument("--transient", type=float, default=1.0, help="[s] skipped")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default=None, help="also save the table (.json or .csv)")
    args = parser.parse_args()
    cases = grid_cases(
        ROBOT_MATRIX,
        fixed={"reference": "duffing", "duration": args.duration, "transient": args.transient},
    )
    start = time.perf_counter()
    table = run_sweep(cases, max_workers=args.workers, label="robot matrix")
    wall = time.perf_counter() - start
    print(
        f"Joint-space Duffing reference, {args.duration:g} s per arm, metrics after "
        f"{args.transient:g} s; tuned settings (lumptrack.tune), Ts = 1 ms ({wall:.0f} s wall)\n"
    )
    print(
        "| arm | joints | RMS joint error (worst joint) [mrad] | RMS end-effector error [mm] "
        "| peak torque [N·m] |"
    )
    print("|---|---|---|---|---|")
    for row in table.rows:
        if row["status"] != "ok":
            print(f"| {row['robot']} | | failed: {row['error']} | | |")
            continue
        spec = ROBOTS[row["robot"]]
        print(
            f"| {row['robot']} | {spec.description} | {1e3 * row['rms_joint_error']:.2f} "
            f"| {1e3 * row['rms_ee_error']:.2f} | {row['peak_torque']:.3g} |"
        )
    if args.out:
        (table.to_csv if args.out.endswith(".csv") else table.to_json)(args.out)


if __name__ == "__main__":
    main()
