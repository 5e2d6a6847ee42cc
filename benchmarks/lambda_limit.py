"""Largest stable estimator gain λ at Ts = 1 ms: the design check against the simulation.

The per-joint design check (:func:`lumptrack.tuning.design_gains`, b = b̂) predicts a
λ_max for the control period; the full nonlinear RR closed loop (paper friction, paper
disturbance, a smooth reference, diagonal A_e of M⁻¹ at home) is bisected for the λ at
which it stops being stable. The issue asks that the two agree within 25 %.

    PYTHONPATH=src python benchmarks/lambda_limit.py [--short]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lumptrack import (
    EstimatorGains,
    JointFriction,
    Plant,
    SinusoidalDisturbance,
    SinusoidalJointReference,
    TrackingGains,
    load_robot,
    nominal_diagonal_A_e,
)
from lumptrack.tuning import certify_A_e, design_gains, simulated_lambda_limit

TS = 1e-3  # [s]
OMEGA_C = 20.0  # [rad/s] tracking bandwidth, K1 = ω_c², K2 = 2 ω_c


def rr_experiment():
    """The RR setup: robot, plant, reference, A_e (the paper scenario's ingredients)."""
    robot = load_robot("rr")
    plant = Plant(
        robot,
        friction=JointFriction.paper("literal"),
        disturbance=SinusoidalDisturbance.paper(),
        torque_limits=np.inf,
    )
    reference = SinusoidalJointReference(robot, [0.3, 0.3], [1.3, 2.9])
    A_e = nominal_diagonal_A_e(robot.model, robot.home())
    return robot, plant, reference, A_e


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--short", action="store_true", help="shorter runs, coarser bracket")
    args = parser.parse_args()
    robot, plant, reference, A_e = rr_experiment()
    design = design_gains(TS, omega_c=OMEGA_C, lam=1000.0, nv=robot.nv)
    predicted = float(np.min(design.lam_max))
    print(design.summary())
    tracking = TrackingGains.from_bandwidth(OMEGA_C)
    start = time.perf_counter()
    found = simulated_lambda_limit(
        plant, reference, A_e=A_e, tracking_gains=tracking, Ts=TS,
        lam_low=0.5 * predicted, lam_high=2.0 * predicted,
        duration=2.0 if args.short else 3.0, rel_tol=0.05 if args.short else 0.02,
    )  # fmt: skip
    elapsed = time.perf_counter() - start
    for lam, stable, growth in found.runs:
        verdict = "stable  " if stable else "UNSTABLE"
        print(f"  simulated λ = {lam:8.1f} rad/s: {verdict} growth {growth:.3g}")
    cert = certify_A_e(
        robot, A_e, EstimatorGains(found.lam_limit), tracking, TS,
        friction=plant.friction, configurations=[robot.home()],
    )  # fmt: skip
    print(f"per-joint design check:  λ_max = {predicted:.0f} rad/s (λ·Ts = {predicted * TS:.2f})")
    print(
        f"nonlinear simulation:    λ_max ∈ [{found.lam_stable:.0f}, {found.lam_unstable:.0f}] "
        f"rad/s, ≈ {found.lam_limit:.0f} (λ·Ts = {found.lam_limit * TS:.2f}), {elapsed:.0f} s"
    )
    print(f"relative difference:     {(predicted - found.lam_limit) / found.lam_limit:+.1%}")
    print(
        f"2-joint frozen loop at home with viscous friction, at the simulated limit: "
        f"ρ = {cert.spectral_radius:.5f}"
    )


if __name__ == "__main__":
    main()
