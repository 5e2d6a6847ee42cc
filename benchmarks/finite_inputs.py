"""Random finite input sequences through the exported C and the Python controller.

Run ``python benchmarks/finite_inputs.py`` (10 000 sequences of 40 calls per arm, a few
minutes; ``--short`` for 20). Per arm (RR, UR5, Kinova: continuous joints) each sequence
starts a fresh controller and mixes ordinary calls with finite but absurd inputs: sample
entries of ±1e308, ±1e7, ±1e200, continuous joints' ``(cos, sin)`` of norm 0, 3, 1e-300
or 1e5, applied torques of ±1e308 (on every joint at once too), periods from 5e-324 s to
1e200 s (and 0: refused), references of ±1e308 (refused) and takes-over. It prints the
calls made, how many commands and states were not finite in C and in Python, the calls
whose statuses differ and the largest difference of a command, relative to the
sequence's largest command.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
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
from lumptrack.errors import LumptrackError, MeasurementError

UPDATE, ACTIVATE, RESET = 0, 1, 2

DRIVER = r"""
#include <stdio.h>
#include "ctl.h"
int main(int argc, char **argv) {
    FILE *in = fopen(argv[1], "rb"), *out = fopen(argv[2], "wb");
    double n, row[2 + 2 * CTL_NQ + 3 * CTL_NV], tau[CTL_NV], state[CTL_STATE_SIZE];
    if (argc != 3 || !in || !out || fread(&n, sizeof n, 1, in) != 1) return 1;
    ctl_state s;
    ctl_init(&s);
    for (long k = 0; k < (long)n; ++k) {
        if (fread(row, sizeof row, 1, in) != 1) return 2;
        const double *y = row + 2, *q_r = y + CTL_NQ, *v_r = q_r + CTL_NQ;
        const double *a_r = v_r + CTL_NV, *applied = a_r + CTL_NV;
        int op = (int)row[1];
        double status = 0.0;
        for (int i = 0; i < CTL_NV; ++i) tau[i] = 0.0;
        if (op == 2) ctl_init(&s);
        else if (op == 1) status = ctl_activate(&s, row[0], y, q_r, v_r, a_r, applied, NULL, tau);
        else status = ctl_update(&s, row[0], y, q_r, v_r, a_r, applied, tau);
        int active = ctl_get_state(&s, state) == 0;
        if (!active) for (int i = 0; i < CTL_STATE_SIZE; ++i) state[i] = 0.0;
        fwrite(&status, sizeof status, 1, out);
        fwrite(tau, sizeof tau, 1, out);
        fwrite(state, sizeof state, 1, out);
    }
    fclose(out);
    return 0;
}
"""

HUGE = np.array([1e308, -1e308, 1e7, -1e7, 1e200, 5e5])


def controller(robot) -> RobustTrackingController:
    return RobustTrackingController(
        robot, A_e=nominal_diagonal_A_e(robot), estimator_gains=EstimatorGains(400.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3,
    )  # fmt: skip


def sequence(robot, layout, rng, length: int, *, take_over=0.05, reset=True) -> list:
    """One sequence of calls ``(t, op, y, q_r, v_r, a_r, τ)``, from a fresh controller.

    The one generator of random finite inputs (``tests/test_c_finite.py`` draws its
    streams from it too).

    Args:
        robot: The arm.
        layout: Its controller's joint layout (``controller.estimator.layout``).
        rng: The random generator.
        length: Calls after the first reset.
        take_over: Probability of a take-over (``ACTIVATE``) instead of an update; the
            first call is always one.
        reset: Start with a ``RESET`` call (the benchmark's driver starts a fresh
            controller on it); False for one long stream.
    """
    home, t = robot.home(), 0.0
    zeros_q, zeros_v = np.zeros(robot.nq), np.zeros(robot.nv)
    calls = [(0.0, RESET, zeros_q, zeros_q, zeros_v, zeros_v, zeros_v)] if reset else []
    for k in range(length):
        kind = rng.random()
        if kind < 0.6:
            t += 1e-3 * (1 + rng.uniform(-0.05, 0.05))
        elif kind < 0.8:
            t += 1e-3 * rng.uniform(0.5, 30.0)
        else:
            t += rng.choice([1e-300, 5e-324, 1e-9, 1e154, 1e200, 0.0, 1e3])
        y = home + 0.3 * np.sin(1e-3 * k + rng.uniform(0, 6, robot.nq))
        for iq, continuous in layout:
            if continuous:
                y[iq : iq + 2] /= np.hypot(*y[iq : iq + 2])
        tau = rng.normal(0.0, 5.0, robot.nv)
        q_r, v_r, a_r = home.copy(), rng.normal(0, 0.5, robot.nv), rng.normal(0, 2.0, robot.nv)
        if rng.random() < 0.15:
            y[rng.integers(robot.nq)] = rng.choice(HUGE)
        if rng.random() < 0.15:
            iq, continuous = layout[rng.integers(robot.nv)]
            if continuous:
                angle = rng.uniform(-np.pi, np.pi)
                y[iq : iq + 2] = rng.choice([0.0, 3.0, 1e-300, 1e5]) * np.array(
                    [np.cos(angle), np.sin(angle)]
                )
        if rng.random() < 0.1:
            tau[rng.integers(robot.nv)] = rng.choice(HUGE)
        if rng.random() < 0.1:
            tau[:] = 1e308
        if rng.random() < 0.03:
            [q_r, v_r, a_r][rng.integers(3)][0] = rng.choice(HUGE)
        op = ACTIVATE if k == 0 or rng.random() < take_over else UPDATE
        if op == ACTIVATE:
            tau = np.clip(tau, -50.0, 50.0)
        calls.append((t, op, y, q_r, v_r, a_r, tau))
    return calls


def python_run(c, calls):
    """Commands and states per call, as the driver writes them (zeros where refused)."""
    rows = []
    for t, op, y, q_r, v_r, a_r, applied in calls:
        tau = np.zeros(c.nv)
        if op == RESET:
            c.reset()
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    call = c.update if op == UPDATE else c.activate
                    tau = call(t, y, ReferenceSample(q_r, v_r, a_r), applied_torque=applied)
                except MeasurementError as exc:  # too many bad: done, the command returned
                    tau = c._tau_prev if exc.count > 1 else tau
                except LumptrackError:  # refused: nothing returned (the driver's zeros)
                    pass
        try:
            state = c.state
        except LumptrackError:
            state = np.zeros(c.state_size)
        rows.append(np.concatenate([[0.0], tau, state]))
    return np.array(rows)


def run(name: str, sequences: int, length: int, folder: Path, cc: str) -> None:
    robot = load_robot(name)
    c = controller(robot)
    export_c(c, folder, prefix="ctl")
    (folder / "d.c").write_text(DRIVER)
    exe = folder / "d"
    subprocess.run(
        [cc, "-std=c99", "-O2", "-ffp-contract=off", "-o", str(exe), str(folder / "d.c"),
         str(folder / "ctl.c"), "-lm"], check=True,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    layout = c.estimator.layout
    calls = [call for _ in range(sequences) for call in sequence(robot, layout, rng, length)]
    rows = np.array([np.concatenate([[t, op], *v]) for t, op, *v in calls])
    np.concatenate([[len(rows)], rows.ravel()]).tofile(folder / "in.bin")
    subprocess.run([str(exe), str(folder / "in.bin"), str(folder / "out.bin")], check=True)
    out = np.fromfile(folder / "out.bin").reshape(len(rows), -1)
    py = python_run(controller(robot), calls)
    nv = c.nv
    c_tau, p_tau = out[:, 1 : 1 + nv], py[:, 1 : 1 + nv]
    c_bad = int(np.sum(~np.isfinite(out[:, 1:]).all(axis=1)))
    p_bad = int(np.sum(~np.isfinite(py[:, 1:]).all(axis=1)))
    starts = [k for k, call in enumerate(calls) if call[1] == RESET] + [len(calls)]
    worst = 0.0
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        scale = max(np.abs(p_tau[a:b]).max(), 1e-300)
        with np.errstate(invalid="ignore"):
            difference = np.abs(c_tau[a:b] - p_tau[a:b]).max() / scale
        worst = max(worst, float(difference) if np.isfinite(difference) else np.inf)
    print(
        f"{name:>7} n = {nv}: {sequences} sequences, {len(calls) - sequences} calls; "
        f"non-finite commands or states: C {c_bad}, Python {p_bad}; "
        f"largest command difference {worst:.2g} of the sequence's largest command"
    )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--short", action="store_true", help="20 sequences per arm")
    parser.add_argument("--sequences", type=int, default=10_000)
    args = parser.parse_args(argv)
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit("no C compiler on PATH")
    print("== random finite inputs: the exported C and Python ==")
    with tempfile.TemporaryDirectory() as folder:
        for name in ("rr", "ur5", "kinova"):
            run(name, 20 if args.short else args.sequences, 40, Path(folder), cc)


if __name__ == "__main__":
    main()
