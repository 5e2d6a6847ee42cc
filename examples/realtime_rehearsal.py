"""Real-time rehearsal: the robust controller at 1 kHz against a plant in another process.

The controller process runs a fixed-rate loop on the monotonic clock (``time.monotonic``,
system-wide on Linux, so both processes stamp on the same clock). Each period it wakes at
its deadline, takes the newest measurement the plant has sent, computes the torque with
``update`` at the measurement's own time stamp, and sends it back. The plant process (the
RR arm of the paper, friction and disturbance included) integrates its dynamics over the
wall-clock time that really elapsed, holding the last torque it received, and answers each
torque with a fresh measurement. They talk over UDP on the loopback interface
(127.0.0.1 only). The controller reads every packet that arrived since its last period,
in order, and updates on each new one: a bad sample is never skipped unseen. The plant
ends with its controller, even on a SIGKILL: on Linux the kernel signals it when its parent
dies (set before the plant even starts importing), and it also watches its parent every
``PARENT_POLL``. At ``--nan-at`` seconds the plant sends a burst of
``--nan-samples`` measurements that are all NaN (an encoder glitch); the controller's
sample guard replaces them by the estimator's prediction and the run goes on.

The report gives the controller's compute time per update (and the whole work of a
period: socket, reference, update, logging), the wake-up jitter against
the deadlines, the deadline misses (an update finished after the next deadline),
measurements lost or late, the bad samples replaced, and the RMS workspace tracking error
seen by the controller. It ends with a verdict against stated bounds (``--max-rms-mm``,
``--max-miss-fraction``): ``PASS`` and exit 0, or ``FAIL`` with each bound that was broken
and exit 1. A run that stopped (a measurement the guard refused), a plant that did not end
cleanly or a non-finite torque always fails.

This is a rehearsal of the code path, not a real-time system: a general-purpose OS and a
Python interpreter give no timing guarantee, so jitter and misses here are what this
machine happened to do. Run::

    python examples/realtime_rehearsal.py                 # 30 s
    python examples/realtime_rehearsal.py --duration 2 --json report.json
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time
import warnings

import numpy as np

HOST = "127.0.0.1"
STOP, READY, START = -1.0, -2.0, -3.0


PARENT_POLL = 0.1
"""How often the plant checks that its controller still runs [s]."""
PLANT_SILENCE = 2.0
"""No torque for this long and the plant stops [s]."""
MAX_RMS_MM = 20.0
"""Default bound on the RMS workspace error seen by the controller [mm]. The paper's RR run
tracks at a few mm when the periods are kept; a stalled or diverging loop is far above."""
MAX_MISS_FRACTION = 0.05
"""Default bound on the fraction of periods whose deadline was missed."""

TORQUE_LIMIT = 30.0
"""The drives' limit [N·m] (the paper's run peaks near 8 N·m): a stalled loop cannot
command the arm into a runaway."""


def _scenario(duration: float):
    """The paper's RR scenario with actuator limits, as both processes build it."""
    import dataclasses

    from lumptrack.studies.paper import paper_scenario

    scenario = paper_scenario(duration=duration + 1.0)
    plant = dataclasses.replace(scenario.plant, torque_limits=np.full(2, TORQUE_LIMIT))
    return dataclasses.replace(scenario, plant=plant)


def _reference_table(reference, duration: float, Ts: float):
    """The reference on a grid of ``Ts`` (evaluated once), for cheap interpolation."""
    t = np.arange(int(duration / Ts) + 3) * Ts
    return t, reference.evaluate(t)


def _interpolate(table, t: float, Ts: float):
    from lumptrack.control.controllers import ReferenceSample

    times, (q, v, a) = table
    i = min(max(int(t / Ts), 0), times.size - 2)
    w = min(max((t - times[i]) / Ts, 0.0), 1.0)
    return ReferenceSample(
        (1 - w) * q[i] + w * q[i + 1], (1 - w) * v[i] + w * v[i + 1], (1 - w) * a[i] + w * a[i + 1]
    )


def _stats(seconds: np.ndarray) -> dict:
    """Median, 99th percentile and maximum [µs] (NaN for no sample)."""
    if seconds.size == 0:
        return dict.fromkeys(("median", "p99", "max"), float("nan"))
    return {
        "median": float(np.median(seconds) * 1e6),
        "p99": float(np.percentile(seconds, 99) * 1e6),
        "max": float(seconds.max() * 1e6),
    }


# -- the plant process ------------------------------------------------------------------------


def _end_with_parent() -> None:
    """Ask the kernel to end this (forked, not yet exec'd) plant when its parent dies.

    Linux's ``PR_SET_PDEATHSIG`` survives the exec, so it covers the plant's start-up too
    (importing and compiling take seconds on a loaded machine), before its own parent
    check runs; elsewhere the plant's parent check alone ends it.
    """
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # 1: PR_SET_PDEATHSIG


def _receive_while_parent_lives(sock, parent: int, patience: float) -> bytes | None:
    """The next datagram, or None once the parent is gone or after ``patience`` [s]."""
    sock.settimeout(PARENT_POLL)
    waited = 0.0
    while waited < patience:
        try:
            return sock.recv(64)
        except TimeoutError:
            if os.getppid() != parent:  # reparented: the controller died
                return None
            waited += PARENT_POLL
    return None


def plant_main(args) -> int:
    """The plant process: integrate over real elapsed time, answer torques with samples."""
    parent = args.controller_pid or os.getppid()  # not getppid alone: it may have died already
    if os.getppid() != parent:
        return 1
    scenario = _scenario(args.duration)
    plant = scenario.plant
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((HOST, 0))
    controller = (HOST, args.controller_port)
    q, v = scenario.q0.copy(), scenario.v0.copy()
    tau = np.zeros(2)
    plant.step(0.0, q, v, tau, scenario.Ts)  # compile before the clock starts
    sock.sendto(struct.pack("<3d", READY, 0.0, 0.0), controller)
    data = _receive_while_parent_lives(sock, parent, 60.0)
    if data is None:
        return 1
    seq, t0, _ = struct.unpack("<3d", data)
    if seq != START:
        return 1
    t_sim = 0.0  # plant time since t0 [s]
    nan_first, nan_last = args.nan_at, None
    sent = 0

    def send(seq: float, stamp: float, y: np.ndarray) -> None:
        sock.sendto(struct.pack("<4d", seq, stamp, *y), controller)

    send(0.0, t0, q)  # the sample at the start, so the controller knows this address
    while True:
        data = _receive_while_parent_lives(sock, parent, PLANT_SILENCE)
        if data is None:  # the controller died or fell silent: stop
            return 1
        seq, *command = struct.unpack("<3d", data)
        if seq == STOP:
            return 0
        now = time.monotonic() - t0
        while t_sim < now - 1e-9:  # the torque held so far, over the real elapsed time
            dt = min(now - t_sim, scenario.Ts)
            q, v, _ = plant.step(t_sim, q, v, tau, dt)
            t_sim += dt
        tau = plant.saturate(np.asarray(command))
        y = q.copy()
        if nan_first is not None and t_sim >= nan_first:
            if nan_last is None:
                nan_last = sent + args.nan_samples
            if sent < nan_last:
                y[:] = np.nan
        send(seq, t0 + t_sim, y)
        sent += 1


# -- the controller process -------------------------------------------------------------------


def controller_main(args) -> dict:
    """The controller process: the 1 kHz loop, then the report."""
    from lumptrack.errors import ControlPeriodWarning, MeasurementError
    from lumptrack.model.rr_arm import PAPER_RR, forward_kinematics

    warnings.simplefilter("ignore", ControlPeriodWarning)  # counted in the report instead
    scenario = _scenario(args.duration)
    Ts = scenario.Ts
    controller = scenario.robust()
    table = _reference_table(scenario.reference, args.duration + 0.5, Ts)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((HOST, 0))
    port = sock.getsockname()[1]
    plant = subprocess.Popen(
        [sys.executable, __file__, "--role", "plant", "--controller-port", str(port),
         "--controller-pid", str(os.getpid()),
         "--duration", repr(args.duration), "--nan-at", repr(args.nan_at),
         "--nan-samples", str(args.nan_samples)],
        preexec_fn=_end_with_parent,
    )  # fmt: skip
    report: dict = {"plant_pid": plant.pid}
    print(f"controller pid {os.getpid()}, plant pid {plant.pid}", flush=True)
    try:
        sock.settimeout(60.0)  # the plant imports lumptrack and compiles first
        data, plant_address = sock.recvfrom(64)
        if struct.unpack("<3d", data)[0] != READY:
            raise RuntimeError("the plant process did not report ready")
        warm = scenario.robust()  # warm the compiled update on a throwaway controller
        for k in range(3):
            warm.update(k * Ts, scenario.q0, _interpolate(table, 0.0, Ts))
        start = time.monotonic() + 0.1  # the clock origin of both processes
        sock.sendto(struct.pack("<3d", START, start, 0.0), plant_address)
        sock.settimeout(5.0)
        pending = [sock.recv(64)]  # the plant's sample at the start
        sock.setblocking(False)
        n = int(round(args.duration / Ts))
        compute, lateness, errors = np.zeros(n), np.zeros(n), []
        update_time = []  # per update [s]
        misses = lost = long_periods = stale = samples = 0
        stopped = None
        tau = np.zeros(2)
        last_stamp = None
        k = m = 0
        while k < n:
            deadline = start + k * Ts
            while True:  # sleep most of the way, spin the rest
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                if remaining > 2e-4:
                    time.sleep(remaining - 1.5e-4)
            lateness[m] = time.monotonic() - deadline
            begin = time.perf_counter()
            packets = pending
            pending = []
            while True:  # drain the socket: every measurement since the last period, in order
                try:
                    packets.append(sock.recv(64))
                except BlockingIOError:
                    break
            fresh = 0
            for packet in packets:
                _, stamp, *values = struct.unpack("<4d", packet)
                if last_stamp is not None and stamp <= last_stamp:
                    stale += 1  # a duplicate or out-of-order sample: not fed to the estimator
                    continue
                fresh += 1
                y = np.array(values)
                t = stamp - start
                ref = _interpolate(table, t, Ts)
                applied = scenario.plant.saturate(tau)
                gap = last_stamp is not None and stamp - last_stamp > controller.max_period
                long_periods += gap
                tick = time.perf_counter()
                try:
                    if last_stamp is None:
                        tau = controller.update(t, y, ref)
                    elif gap and args.after_gap == "activate" and np.all(np.isfinite(y)):
                        # the estimate is stale: take over again from this sample, bumplessly
                        tau = controller.activate(t, y, ref, applied_torque=applied)
                    else:
                        tau = controller.update(t, y, ref, applied_torque=applied)
                except MeasurementError as exc:  # the robot must stop: so does the rehearsal
                    stopped = f"{exc} (at t = {t:.3f} s)"
                    break
                update_time.append(time.perf_counter() - tick)
                if np.all(np.isfinite(y)) and t >= min(2.0, args.duration / 2):
                    errors.append(
                        forward_kinematics(y[None], PAPER_RR)[0]
                        - forward_kinematics(ref.q[None], PAPER_RR)[0]
                    )
                last_stamp = stamp
            if stopped:
                break
            samples += fresh
            lost += fresh == 0  # no new measurement this period: the command is held
            if not np.all(np.isfinite(tau)):
                raise RuntimeError(f"non-finite torque {tau} at period {k}")
            sock.sendto(struct.pack("<3d", float(k + 1), *tau), plant_address)
            compute[m] = time.perf_counter() - begin
            m += 1
            k += 1
            behind = int((time.monotonic() - start) / Ts)  # the period we are in now
            if behind >= k:  # finished after the next deadline: skip to the next one ahead
                misses += 1
                k = behind + 1
        compute, lateness = compute[:m], lateness[:m]
        update_time = np.array(update_time)
        errors = np.array(errors).reshape(-1, 2)
        report.update(
            duration_s=args.duration,
            periods=n,
            update_us=_stats(update_time),
            period_work_us=_stats(compute),
            jitter_us=_stats(lateness),
            updates=int(m),
            stopped=stopped,
            deadline_misses=int(misses),
            periods_longer_than_max_period=int(long_periods),
            after_gap=args.after_gap,
            periods_without_new_sample=int(lost),
            samples_received=int(samples),
            stale_samples=int(stale),
            bad_samples=controller.bad_samples.tolist(),
            torques_finite=True,
            rms_workspace_error_mm=(
                float(np.sqrt(np.mean(np.sum(errors**2, axis=1))) * 1e3) if len(errors) else None
            ),
        )
    finally:
        try:
            if "plant_address" in locals():
                sock.sendto(struct.pack("<3d", STOP, 0.0, 0.0), plant_address)
            plant.wait(timeout=30.0)  # a plant behind on a loaded machine reads its queue first
        except subprocess.TimeoutExpired:
            plant.kill()
            plant.wait(timeout=5.0)
        finally:
            if plant.poll() is None:
                plant.kill()
                plant.wait()
            sock.close()
    report["plant_exit_code"] = plant.returncode
    return report


def verdict(report: dict, max_rms_mm: float, max_miss_fraction: float) -> list[str]:
    """Each pass criterion the run broke, in words; an empty list is a pass.

    Args:
        report: The controller's report.
        max_rms_mm: Bound on the RMS workspace error seen by the controller [mm].
        max_miss_fraction: Bound on the fraction of periods whose deadline was missed.
    """
    failures = []
    if report["stopped"]:
        failures.append(f"stopped: {report['stopped']}")
    if report["plant_exit_code"] != 0:
        failures.append(f"the plant process exited with code {report['plant_exit_code']}")
    rms = report["rms_workspace_error_mm"]
    if rms is None or not rms <= max_rms_mm:
        failures.append(f"RMS workspace error {rms} mm above the bound {max_rms_mm:g} mm")
    misses = report["deadline_misses"] / report["periods"]
    if not misses <= max_miss_fraction:
        failures.append(
            f"{report['deadline_misses']} deadline misses ({misses:.1%} of the periods) above "
            f"the bound {max_miss_fraction:.1%}"
        )
    return failures


def main(argv=None) -> int:
    """Command line: run the rehearsal, print (and optionally save) the report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="run time [s] (default 30)")
    parser.add_argument("--nan-at", type=float, default=None,
                        help="plant time of the NaN burst [s] (default: half the run)")  # fmt: skip
    parser.add_argument("--nan-samples", type=int, default=10, help="length of the NaN burst")
    parser.add_argument("--json", help="also write the report to this file")
    parser.add_argument(
        "--max-rms-mm",
        type=float,
        default=MAX_RMS_MM,
        help=f"pass bound on the RMS workspace error [mm] (default {MAX_RMS_MM:g})",
    )
    parser.add_argument("--max-miss-fraction", type=float, default=MAX_MISS_FRACTION,
                        help="pass bound on the fraction of missed deadlines "
                        f"(default {MAX_MISS_FRACTION:g})")  # fmt: skip
    parser.add_argument(
        "--after-gap", choices=("update", "activate"), default="update",
        help="after a measured period longer than max_period: advance the estimate through "
        "the gap (default) or take over again bumplessly from the new sample",
    )  # fmt: skip
    parser.add_argument("--role", default="controller", choices=("controller", "plant"),
                        help=argparse.SUPPRESS)  # fmt: skip
    parser.add_argument("--controller-port", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--controller-pid", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == "plant":
        return plant_main(args)
    if args.nan_at is None:
        args.nan_at = args.duration / 2
    report = controller_main(args)
    print(f"{report['periods']} periods of 1 ms over {report['duration_s']:g} s, pid {os.getpid()}")
    for key, label in (("update_us", "controller.update"), ("period_work_us", "work per period"),
                       ("jitter_us", "wake-up lateness")):  # fmt: skip
        x = report[key]
        print(f"{label:<18} [us]: median {x['median']:8.1f}, p99 {x['p99']:8.1f}, "
              f"max {x['max']:8.1f}")  # fmt: skip
    print(f"{report['updates']} updates; deadline misses (finished after the next deadline, "
          f"the missed periods skipped): {report['deadline_misses']}; periods without a new "
          f"sample: {report['periods_without_new_sample']}; measured periods longer than "
          f"max_period: {report['periods_longer_than_max_period']}")  # fmt: skip
    if report["stopped"]:
        print(f"STOPPED: {report['stopped']}")
    print(f"samples received: {report['samples_received']} (stale, not fed: "
          f"{report['stale_samples']}); bad samples replaced (NaN burst of "
          f"{args.nan_samples}): {report['bad_samples']}")  # fmt: skip
    if report["rms_workspace_error_mm"] is not None:
        print(
            f"RMS workspace error seen by the controller: {report['rms_workspace_error_mm']:.3f} mm"
        )
    print(f"plant process exited with code {report['plant_exit_code']}")
    failures = verdict(report, args.max_rms_mm, args.max_miss_fraction)
    report.update(passed=not failures, failures=failures)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
    if failures:
        for failure in failures:
            print(f"FAIL: {failure}")
        return 1
    print(f"PASS: RMS error within {args.max_rms_mm:g} mm, deadline misses within "
          f"{args.max_miss_fraction:.1%}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
