"""What a MuJoCo plant costs: the bare mj_step loop, MujocoPlant, and the Pinocchio plant.

For each arm, per 1 ms control period (2 RK4 substeps, the robot matrix's setting), in
microseconds, median over rounds; the variants run in turns inside each round, so a
loaded machine slows them alike:

- ``mj_step``: MuJoCo alone, the torque written to ``qfrc_applied``, no conversion;
- ``MujocoPlant.step``: the same through lumptrack's plant contract (state conversion,
  saturation, the acceleration at the sample);
- ``Plant.step``: lumptrack's Pinocchio plant, the same contract;
- ``closed loop, MuJoCo`` / ``closed loop, Pinocchio``: ``simulate`` with the robust
  controller (the MuJoCo plant runs the general loop, the Pinocchio plant the compiled
  one).

    PYTHONPATH=src python benchmarks/mujoco_plant.py [--arms rr ur5 panda] [--rounds 5]
"""

import argparse
import statistics
import time

import mujoco
import numpy as np
import pinocchio as pin

from lumptrack.control.controllers import RobustTrackingController
from lumptrack.model.robots import load_robot
from lumptrack.sim.mujoco_plant import MujocoPlant
from lumptrack.sim.plant import Plant
from lumptrack.sim.simulate import simulate
from lumptrack.studies.scenarios import arm_tracking_scenario

TS = 1e-3  # [s]
SUBSTEPS = 2


def bare_mj_step(plant: MujocoPlant, periods: int, tau: np.ndarray) -> float:
    m = plant.mujoco_model()
    d = mujoco.MjData(m)
    m.opt.timestep = TS / SUBSTEPS
    d.qpos[plant._qadr] = plant.to_mujoco(plant.robot.home())
    start = time.perf_counter()
    for _ in range(periods):
        d.qfrc_applied[plant._dadr] = tau
        for _ in range(SUBSTEPS):
            mujoco.mj_step(m, d)
    return time.perf_counter() - start


def plant_steps(plant, periods: int, tau: np.ndarray) -> float:
    q, v = plant.robot.home(), np.zeros(plant.robot.nv)
    start = time.perf_counter()
    for k in range(periods):
        q, v, _ = plant.step(k * TS, q, v, tau, TS)
    return time.perf_counter() - start


def closed_loop(plant, sc, duration: float) -> float:
    ctrl = RobustTrackingController(
        sc.robot, A_e=sc.A_e, estimator_gains=sc.estimator_gains,
        tracking_gains=sc.tracking_gains, Ts=sc.Ts,
    )  # fmt: skip
    start = time.perf_counter()
    simulate(plant, ctrl, sc.reference, duration=duration)
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arms", nargs="+", default=["rr", "ur5", "panda"])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--duration", type=float, default=2.0, help="[s] per measurement")
    args = parser.parse_args(argv)
    periods = int(round(args.duration / TS))
    print(
        f"µs per {TS * 1e3:g} ms period ({SUBSTEPS} RK4 substeps), median of {args.rounds} "
        f"rounds of {args.duration:g} s, variants in turns; mujoco {mujoco.__version__}, "
        f"pinocchio {pin.__version__}\n"
    )
    print(
        "| arm | mj_step loop | MujocoPlant.step | Plant.step (Pinocchio) "
        "| closed loop, MuJoCo | closed loop, Pinocchio |"
    )
    print("|---|---|---|---|---|---|")
    for name in args.arms:
        robot = load_robot(name)
        sc = arm_tracking_scenario(robot, substeps=SUBSTEPS, duration=args.duration)
        mj = MujocoPlant(robot, model=sc.plant.model, substeps=SUBSTEPS,
                         disturbance=sc.plant.disturbance)  # fmt: skip
        pn = Plant(robot, model=sc.plant.model, substeps=SUBSTEPS,
                   disturbance=sc.plant.disturbance)  # fmt: skip
        tau = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), robot.home())
        variants = {
            "bare": (bare_mj_step, mj, periods, tau),
            "mj": (plant_steps, mj, periods, tau),
            "pin": (plant_steps, pn, periods, tau),
            "loop_mj": (closed_loop, mj, sc, args.duration),
            "loop_pin": (closed_loop, pn, sc, args.duration),
        }
        times = {key: [] for key in variants}
        for fn, *fn_args in variants.values():  # warm up (compilation, caches)
            fn(*fn_args)
        for _ in range(args.rounds):
            for key, (fn, *fn_args) in variants.items():
                times[key].append(fn(*fn_args))
        us = {key: 1e6 * statistics.median(v) / periods for key, v in times.items()}
        print(
            f"| {name} ({robot.nv} joints) | {us['bare']:.1f} | {us['mj']:.1f} | {us['pin']:.1f} "
            f"| {us['loop_mj']:.1f} | {us['loop_pin']:.1f} |"
        )


if __name__ == "__main__":
    main()
