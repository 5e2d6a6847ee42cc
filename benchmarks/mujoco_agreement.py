"""Regenerate the user guide's engine-agreement table: MuJoCo against Pinocchio on seven arms.

Per arm: the worst relative mismatch of M(q) and of the bias forces C(q, q̇)q̇ + G(q)
over 20 random states, and the largest joint-angle gap when both engines replay one
torque sequence with RK4 at 1 ms for 2 s (friction, armature and limits off)
(:func:`lumptrack.studies.mujoco_study.dynamics_agreement` and
:func:`~lumptrack.studies.mujoco_study.trajectory_agreement`; the bounds are tested in
tests/test_mujoco_plant.py).

    PYTHONPATH=src python benchmarks/mujoco_agreement.py [--arms rr ur5 ...]
"""

import argparse

import numpy as np

from lumptrack.model.robots import ROBOTS, load_robot
from lumptrack.sim.mujoco_plant import MujocoPlant
from lumptrack.studies.mujoco_study import dynamics_agreement, trajectory_agreement

ARMS = ("rr", "ur5", "panda", "kinova", "xarm7", "z1", "so101")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arms", nargs="+", default=list(ARMS))
    parser.add_argument("--duration", type=float, default=2.0, help="[s] of the replay")
    args = parser.parse_args(argv)
    print("| arm | M(q), relative | bias forces, relative | RK4 replay gap over "
          f"{args.duration:g} s [rad] |")  # fmt: skip
    print("|---|---|---|---|")
    for name in args.arms:
        robot = load_robot(name)
        plant = MujocoPlant(robot, joint_limits=False, substeps=1, torque_limits=np.inf)
        worst_M, worst_b = dynamics_agreement(robot, plant)
        gap = trajectory_agreement(robot, plant, duration=args.duration)
        print(f"| {name} ({ROBOTS[name].description}) | {worst_M:.1e} | {worst_b:.1e} "
              f"| {gap:.1e} |")  # fmt: skip


if __name__ == "__main__":
    main()
