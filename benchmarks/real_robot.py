"""Figures of the controller on a real robot: timing faults, take-over, update cost, C update.

Run ``python benchmarks/real_robot.py`` (about a minute; ``--short`` for a smoke run). It
prints:

1. The RR paper scenario driven by a plain loop that calls ``update`` with the true
   time (:mod:`lumptrack.studies.timing`): RMS workspace error after 2 s against the
   same loop at a fixed 1 ms, for ±20 % jitter with one missed period in five and for
   three lost samples in a row one period in ten, with the measured periods and with
   ``t`` ignored (what the controller did before it measured periods).
2. The bumpless take-over of the RR arm moving at 1 rad/s with 3 N·m applied.
3. The Python update's cost per call, at the nominal period and at measured periods.
4. The exported C update's cost per call for n = 2 and n = 6, compiled with ``cc -O2``, at
   the nominal period and with a clock that jitters by ±0.1 %, ±1 %, ±5 % and ±20 %.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from lumptrack import load_robot
from lumptrack.control.c_export import export_c
from lumptrack.control.controllers import (
    ReferenceSample,
    RobustTrackingController,
    TrackingGains,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import ControlPeriodWarning
from lumptrack.studies.timing import activation_run, sample_times, timing_run

TS = 1e-3


def timing_figures(duration: float) -> None:
    print(f"\n== timing faults: RR paper scenario, {duration:g} s, RMS after 2 s ==")
    fixed = timing_run(sample_times("fixed", duration, TS)).rms_workspace_error_mm
    print(f"fixed 1 ms: {fixed:.3f} mm")
    bounds = {"jitter": 1.10, "gap": 1.20}
    labels = {
        "jitter": "±20 % jitter, 1 missed period in 5",
        "gap": "3 lost samples, 1 period in 10",
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ControlPeriodWarning)
        for schedule in ("jitter", "gap"):
            for seed in (0, 1, 2):
                t = sample_times(schedule, duration, TS, seed=seed)
                measured = timing_run(t).rms_workspace_error_mm
                ignored = timing_run(t, measured_periods=False).rms_workspace_error_mm
                print(
                    f"{labels[schedule]:<36} seed {seed}: measured periods {measured:.3f} mm "
                    f"({measured / fixed:.3f}x, bound {bounds[schedule]:.2f}x); t ignored "
                    f"{ignored:.3f} mm ({ignored / fixed:.3f}x)"
                )
                if schedule == "gap":
                    break  # the gap schedule has no randomness


def activation_figures(duration: float) -> None:
    print("\n== bumpless take-over: RR arm at 1 rad/s holding 3 N·m ==")
    for give_velocity in (True, False):
        run = activation_run(duration=duration, give_velocity=give_velocity)
        label = "velocity given" if give_velocity else "velocity unknown"
        print(
            f"{label:<17}: |τ_0 − τ_applied| = {run.first_command_error:.2e} N·m, peak |τ| "
            f"{run.peak_torque:.3f} N·m vs steady {run.steady_peak_torque:.3f} N·m, max joint "
            f"error {np.abs(run.error).max() * 1e3:.2f} mrad, within 0.1 mrad of the steady run "
            f"after {run.settling_time(1e-4) * 1e3:.0f} ms"
        )


def _controller(name: str) -> RobustTrackingController:
    robot = load_robot(name)
    return RobustTrackingController(
        robot, A_e=nominal_diagonal_A_e(robot),
        estimator_gains=EstimatorGains(400.0), tracking_gains=TrackingGains.from_bandwidth(20.0),
        Ts=TS,
    )  # fmt: skip


def best_of(repeats, fn) -> float:
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def update_cost(calls: int, repeats: int) -> None:
    print("\n== Python update cost per call (best of repeats) ==")
    for name in ("rr", "ur5"):
        c = _controller(name)
        robot = load_robot(name)
        y = robot.home()
        ref = ReferenceSample(y.copy(), np.zeros(c.nv), np.zeros(c.nv))
        tau = np.zeros(c.nv)
        rng = np.random.default_rng(0)
        for label, periods in (
            ("nominal period", np.full(calls, TS)),
            ("measured ±20 %", TS * (1 + rng.uniform(-0.2, 0.2, calls))),
        ):
            t = np.cumsum(periods)

            def loop(c=c, t=t, y=y, ref=ref, tau=tau):
                c.reset()
                for k in range(calls):
                    c.update(t[k], y, ref, applied_torque=tau)

            wall = best_of(repeats, loop)
            print(f"{name:>4} n = {c.nv}: {label:<15} {wall / calls * 1e6:6.2f} us/call")


TIMER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "ctl.h"
#define MODES 5
static const double JITTER[MODES] = {0.0, 0.001, 0.01, 0.05, 0.2};  /* relative, uniform +- */
int main(void) {
    ctl_state s;
    double y[CTL_NQ] = {0}, q_r[CTL_NQ] = {0}, v_r[CTL_NV] = {0}, a_r[CTL_NV] = {0};
    double tau[CTL_NV] = {0}, applied[CTL_NV] = {0};
    long n = CALLS;
    double best[MODES];
    for (int mode = 0; mode < MODES; ++mode) best[mode] = 1e300;
    for (int r = 0; r < 7; ++r)  /* the modes take turns, so a noisy spell hits all */
        for (int mode = 0; mode < MODES; ++mode) {
            ctl_init(&s);
            struct timespec a, b;
            clock_gettime(CLOCK_THREAD_CPUTIME_ID, &a);
            double t = 0.0;
            for (long k = 0; k < n; ++k) {
                t += 1e-3 * (1.0 + JITTER[mode] * ((k * 7919) % 101 - 50) / 50.0);
                y[0] = 1e-3 * (k % 17);
                ctl_update(&s, t, y, q_r, v_r, a_r, applied, tau);
                applied[0] = tau[0];
            }
            clock_gettime(CLOCK_THREAD_CPUTIME_ID, &b);
            double cpu = (b.tv_sec - a.tv_sec) + 1e-9 * (b.tv_nsec - a.tv_nsec);
            if (cpu < best[mode]) best[mode] = cpu;
        }
    for (int mode = 0; mode < MODES; ++mode) printf("%.6g ", best[mode] / n * 1e9);
    printf("%g\n", tau[0]);
    return 0;
}
"""

JITTERS = ("±0.1 %", "±1 %", "±5 %", "±20 %")


def c_update_cost(calls: int) -> None:
    """The exported update's cost per call: nominal period, and clocks that jitter.

    The jitter is uniform over the stated range (a deterministic sequence). Within the
    controller's near-nominal band (printed: ±12 % of Ts here, λ = 400 rad/s) a period
    costs a Taylor polynomial; beyond it, a 6 × 6 matrix exponential.
    """
    print("\n== exported C update cost per call (cc -O2 -ffp-contract=off, CPU time, best of 7) ==")
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        print("no C compiler on PATH")
        return
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        for name in ("rr", "ur5"):
            c = _controller(name)
            export_c(c, folder, prefix="ctl")
            (folder / "timer.c").write_text(TIMER.replace("CALLS", str(calls)))
            exe = folder / "timer"
            subprocess.run(
                [cc, "-std=c99", "-O2", "-ffp-contract=off", "-o", str(exe),
                 str(folder / "timer.c"), str(folder / "ctl.c"), "-lm"],
                check=True,
            )  # fmt: skip
            *costs, _ = subprocess.run(
                [str(exe)], check=True, capture_output=True, text=True
            ).stdout.split()
            nominal, *jittered = (float(x) for x in costs)
            print(
                f"{name:>4} n = {c.nv}: nominal period {nominal:7.1f} ns/call "
                f"(near-nominal band ±{c.near_nominal_band / c.Ts:.1%} of Ts)"
            )
            for label, cost in zip(JITTERS, jittered, strict=True):
                print(
                    f"{'':>4} n = {c.nv}: jitter {label:>7} {cost:7.1f} ns/call, "
                    f"{cost / nominal:5.2f}x nominal"
                )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--short", action="store_true", help="smoke run (short horizons)")
    args = parser.parse_args(argv)
    timing_figures(3.0 if args.short else 10.0)
    activation_figures(0.3 if args.short else 1.0)
    update_cost(2000 if args.short else 20000, 2 if args.short else 5)
    c_update_cost(10_000 if args.short else 200_000)


if __name__ == "__main__":
    main()
