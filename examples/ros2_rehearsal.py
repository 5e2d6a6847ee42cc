"""ROS 2 rehearsal without a launch file: a simulated arm and the controller node over DDS.

Starts ``lumptrack ros2 sim`` and ``lumptrack ros2 controller`` as two processes on a
DDS domain of their own (from this process's id), with discovery limited to this
machine, lets the controller track the built-in reference for ``--duration`` seconds (it
then stops by itself and writes its log), ends the simulated robot with SIGTERM (as a
launch system would) and prints what the controller logged: the achieved period, the
take-over and the RMS joint error. The controller runs its defaults: the tuner's gains
for the rate. ``--lockstep`` makes the simulated robot wait for each command (the same
experiment on a loaded machine, only slower). Needs the ``ros`` extra (``pip install
"lumptrack[ros]"``). Run::

    python examples/ros2_rehearsal.py --robot ur5 --duration 5
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    """Run the rehearsal and print its report; 0 when both nodes ended cleanly."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="ur5", help="registry name or URDF path")
    parser.add_argument("--duration", type=float, default=5.0, help="control time [s]")
    parser.add_argument("--rate", type=float, default=200.0, help="joint-state rate [Hz]")
    parser.add_argument("--lockstep", action="store_true",
                        help="the simulated robot waits for each command")  # fmt: skip
    args = parser.parse_args(argv)
    settings = ["--set", f"Ts={1.0 / args.rate}"]  # the tuner's gains for this period
    env = dict(os.environ, ROS_DOMAIN_ID=str(1 + os.getpid() % 100),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")  # fmt: skip
    folder = Path(tempfile.mkdtemp(prefix="lumptrack-ros2-"))
    out = folder / "controller.npz"
    lumptrack = [sys.executable, "-m", "lumptrack", "ros2"]
    sim = subprocess.Popen(
        [*lumptrack, "sim", "--robot", args.robot, "--set", f"rate={args.rate}",
         "--set", f"lockstep={str(args.lockstep).lower()}"], env=env,
    )  # fmt: skip
    controller = subprocess.Popen(
        [*lumptrack, "controller", "--robot", args.robot, "--out", str(out),
         "--duration", str(args.duration), *settings], env=env,
    )  # fmt: skip
    try:
        controller.wait(timeout=300 + args.duration)  # loading, then the run
    finally:
        for process in (controller, sim):
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        codes = [process.wait(timeout=30) for process in (controller, sim)]
    print(f"exit codes: controller {codes[0]} (0: ran its duration), simulated robot "
          f"{codes[1]} (143: ended by SIGTERM)")  # fmt: skip
    if not out.exists():
        print("the controller made no update: did the simulated robot start?")
        return 1
    from lumptrack.sim.simulate import SimulationResult

    run = SimulationResult.load(out)
    period = np.diff(run.t)
    error = run.q[run.t > 1.0] - run.q_ref[run.t > 1.0]
    print(f"{len(run)} updates over {run.t[-1]:.2f} s; period median {np.median(period) * 1e3:.2f}"
          f" ms, max {period.max() * 1e3:.1f} ms")  # fmt: skip
    print(f"take-over: first command {np.round(run.tau_command[0], 3).tolist()} N·m, held "
          f"effort {np.round(run.tau[0], 3).tolist()} N·m")  # fmt: skip
    if error.size:
        rms = np.sqrt(np.mean(error**2, axis=0)) * 1e3
        print(f"RMS joint error after 1 s [mrad]: {np.round(rms, 2).tolist()}")
    print(f"the run is in {out}: `lumptrack plot {out}` draws it")
    return 0 if codes == [0, 143] else 1


if __name__ == "__main__":
    sys.exit(main())
