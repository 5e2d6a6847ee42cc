"""Runs of the ROS 2 nodes in their own processes, recorded from the test process.

Each run gets its own DDS domain (from the pid and a counter, so parallel runs of the
suite do not meet) and discovery on this machine only.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import lumptrack

SRC = Path(lumptrack.__file__).resolve().parents[1]
_RUNS = itertools.count()
_LOCK = threading.Lock()
NODE_NAMES = ("lumptrack_sim", "lumptrack_controller")


@dataclass
class Run:
    """What one run left: files, exit codes and what the graph showed after it."""

    folder: Path
    bag: Path
    result: Path
    sim_report: dict
    controller_code: int
    sim_code: int
    controller_pid: int
    sim_pid: int
    recorded: dict
    nodes_left: list
    controller_log: str
    sim_log: str
    robot_name: str = ""


def domain_id() -> int:
    """A DDS domain of its own for each run (1 … 100)."""
    with _LOCK:
        return 1 + (os.getpid() * 7 + next(_RUNS)) % 100


def ros_environment(domain: int) -> dict:
    env = os.environ.copy()
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def run_arms(folder: Path, robots, **options) -> dict:
    """:func:`run_nodes` for several arms at once, each on its own domain: ``{robot: Run}``.

    The runs overlap (their processes load at the same time), which is what saves the
    time; each run's recorder spins in a thread of its own.
    """
    from concurrent.futures import ThreadPoolExecutor

    previous = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # the recorders' discovery
    try:
        with ThreadPoolExecutor(len(robots)) as pool:
            futures = {r: pool.submit(run_nodes, folder / r, r, **options) for r in robots}
            return {r: future.result() for r, future in futures.items()}
    finally:
        if previous is None:
            os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
        else:
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = previous


def run_nodes(folder: Path, robot: str, *, updates: int = 600, sim=(), controller=(),
              startup_timeout: float = 120.0, run_timeout: float = 120.0) -> Run:  # fmt: skip
    """Start the simulated robot and the controller, record, then SIGTERM both.

    Both are stopped once the recorder has ``updates`` of the controller's state rows
    (or after ``run_timeout`` of wall clock): a count of samples, not a wall-clock time,
    so a slow machine runs the same experiment, only slower. The caller sets
    ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` for the recorder (:func:`run_arms` does).
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from lumptrack.ros2.bag import FLOAT64_ARRAY, JOINT_STATE, STRING, BagRecorder

    folder.mkdir(parents=True, exist_ok=True)
    domain = domain_id()
    env = ros_environment(domain)
    command = [sys.executable, "-m", "lumptrack", "ros2"]
    sim_log, ctrl_log = folder / "sim.log", folder / "controller.log"
    result = folder / "controller.npz"
    processes = []
    with open(sim_log, "w") as s_out, open(ctrl_log, "w") as c_out:
        processes.append(subprocess.Popen(
            [*command, "sim", "--robot", robot, "--report", str(folder / "sim.json"), *sim],
            env=env, stdout=s_out, stderr=subprocess.STDOUT,
        ))  # fmt: skip
        processes.append(subprocess.Popen(
            [*command, "controller", "--robot", robot, "--out", str(result), *controller],
            env=env, stdout=c_out, stderr=subprocess.STDOUT,
        ))  # fmt: skip
    sim_process, ctrl_process = processes
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node(f"lumptrack_test_recorder_{robot}", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        bag = folder / "run_bag"
        topics = {"/joint_states": JOINT_STATE,
                  "/effort_controller/commands": FLOAT64_ARRAY,
                  "/effort_controller/lumptrack_state": FLOAT64_ARRAY,
                  "/effort_controller/lumptrack_status": STRING}  # fmt: skip
        with BagRecorder(node, bag, topics, late_joining=["/joint_states"]) as recorder:
            deadline = time.monotonic() + startup_timeout
            state = "/effort_controller/lumptrack_state"
            while recorder.counts[state] == 0:
                if time.monotonic() > deadline or any(p.poll() is not None for p in processes):
                    break
                executor.spin_once(timeout_sec=0.05)
            stop = time.monotonic() + run_timeout
            while (recorder.counts[state] < updates and time.monotonic() < stop
                   and all(p.poll() is None for p in processes)):  # fmt: skip
                executor.spin_once(timeout_sec=0.02)
            for process in processes:
                if process.poll() is None:
                    process.send_signal(signal.SIGTERM)
            codes = []
            for process in processes:
                try:
                    codes.append(process.wait(timeout=30))
                except subprocess.TimeoutExpired:
                    process.kill()
                    codes.append(process.wait())
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.02)
            recorded = dict(recorder.counts)
        left = NODE_NAMES
        end = time.monotonic() + 15.0  # the participants' goodbye may take a while to arrive
        while time.monotonic() < end:
            left = [n for n in node.get_node_names() if n in NODE_NAMES]
            if not left:
                break
            executor.spin_once(timeout_sec=0.1)
        executor.remove_node(node)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        for process in processes:
            if process.poll() is None:
                process.kill()
                process.wait()
    report = folder / "sim.json"
    return Run(
        folder=folder, bag=bag, result=result,
        sim_report=json.loads(report.read_text()) if report.exists() else {},
        controller_code=codes[1], sim_code=codes[0], controller_pid=ctrl_process.pid,
        sim_pid=sim_process.pid, recorded=recorded, nodes_left=list(left),
        controller_log=ctrl_log.read_text(), sim_log=sim_log.read_text(), robot_name=robot,
    )  # fmt: skip
