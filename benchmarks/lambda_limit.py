"""Largest stable estimator gain λ at Ts = 1 ms: the design check against the simulation.

The per-joint design check (:func:`lumptrack.control.tuning.design_gains`, b = b̂) predicts a
λ_max for the control period; the full nonlinear closed loop of the paper scenario
(:func:`lumptrack.studies.paper.paper_scenario`: RR arm, Duffing path, paper friction and
disturbances, its A_e and ω_c = 40 rad/s) is bisected for the λ at which it stops being
stable. The issue asks that the two agree within 25 %.

    PYTHONPATH=src python benchmarks/lambda_limit.py [--short]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lumptrack import EstimatorGains, RobustLawSettings
from lumptrack.control.tuning import certify_A_e, design_gains
from lumptrack.studies.lambda_bisection import simulated_lambda_limit
from lumptrack.studies.paper import paper_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--short", action="store_true", help="shorter runs, coarser bracket")
    args = parser.parse_args()
    scenario = paper_scenario()  # the paper's RR: Duffing path, friction, 8 / 7 N·m, Ts = 1 ms
    robot, plant, reference, A_e = scenario.robot, scenario.plant, scenario.reference, scenario.A_e
    omega_c = float(np.sqrt(scenario.tracking_gains.K1[0]))
    design = design_gains(scenario.Ts, omega_c=omega_c, lam=1000.0, nv=robot.nv)
    predicted = float(np.min(design.lam_max))
    print(design.summary())
    tracking = scenario.tracking_gains
    start = time.perf_counter()
    found = simulated_lambda_limit(
        plant, reference, A_e=A_e, tracking_gains=tracking, Ts=scenario.Ts, q0=scenario.q0,
        lam_low=0.5 * predicted, lam_high=2.0 * predicted,
        duration=2.0 if args.short else 3.0, rel_tol=0.05 if args.short else 0.02,
    )  # fmt: skip
    elapsed = time.perf_counter() - start
    for lam, stable, growth in found.runs:
        verdict = "stable  " if stable else "UNSTABLE"
        print(f"  simulated λ = {lam:8.1f} rad/s: {verdict} growth {growth:.3g}")
    cert = certify_A_e(
        robot,
        RobustLawSettings(
            A_e=A_e,
            estimator_gains=EstimatorGains(found.lam_limit),
            tracking_gains=tracking,
            Ts=scenario.Ts,
        ),
        friction=plant.friction,
        configurations=[robot.home()],
    )
    print(
        f"per-joint design check:  λ_max = {predicted:.0f} rad/s "
        f"(λ·Ts = {predicted * scenario.Ts:.2f})"
    )
    print(
        f"nonlinear simulation:    λ_max ∈ [{found.lam_stable:.0f}, {found.lam_unstable:.0f}] "
        f"rad/s, ≈ {found.lam_limit:.0f} (λ·Ts = {found.lam_limit * scenario.Ts:.2f}), "
        f"{elapsed:.0f} s"
    )
    print(f"relative difference:     {(predicted - found.lam_limit) / found.lam_limit:+.1%}")
    print(
        f"2-joint frozen loop at home with viscous friction, at the simulated limit: "
        f"ρ = {cert.spectral_radius:.5f}"
    )


if __name__ == "__main__":
    main()
