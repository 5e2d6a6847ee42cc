"""Closed-loop speed against the floor the dynamics set, measured in the same run.

Usage::

    PYTHONPATH=src python benchmarks/bench.py            # the full figures (a few minutes)
    PYTHONPATH=src python benchmarks/bench.py --short    # quick look (used by the tests)
    PYTHONPATH=src python benchmarks/bench.py --page docs/guide/performance.md  # and its table

The peer loop (a user's MuJoCo ``mj_step`` plus lumptrack's ``update``) needs the
optional ``bench`` extra (``pip install -e ".[bench]"``); without MuJoCo its section says
so and the rest runs.

Every figure is the best of ``--repeats`` measurements and is printed next to its floor:
a bare loop making the same ``pin.aba`` calls (same model, same frame convention,
``lumptrack.sim.plant.ABA_CONVENTION``) and nothing else.
Single-process figures are CPU time of this process (``time.process_time``): on a
shared machine wall time mostly measures the neighbours; figures that use several
processes are wall time. The targets are printed with each figure.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import os
import re
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numba
import numpy as np
import pinocchio as pin

from lumptrack import _kernels as kernels
from lumptrack.control.controllers import ReferenceSample, RobustTrackingController
from lumptrack.model.robots import load_robot
from lumptrack.references.trajectories import SinusoidalJointReference
from lumptrack.sim import _native
from lumptrack.sim._native import library as native_library
from lumptrack.sim._native import status as native_status
from lumptrack.sim._robust_loop import prepare_loop
from lumptrack.sim.batch import BatchCase, ForestDynamics, simulate_batch
from lumptrack.sim.disturbances import SinusoidalDisturbance
from lumptrack.sim.friction import JointFriction
from lumptrack.sim.plant import ABA_CONVENTION, Plant, perturbed_model
from lumptrack.sim.simulate import simulate
from lumptrack.studies.paper import SUBSTEPS as PAPER_SUBSTEPS
from lumptrack.studies.paper import paper_scenario
from lumptrack.studies.scenarios import arm_tracking_scenario

TS = 1e-3  # [s]
SUBSTEPS = 2
FIGURES: dict[str, object] = {}
"""What the run measured, for :func:`page_table`."""


def timings(repeats: int, *fns, clock=time.process_time, warm: bool = False) -> list[list[float]]:
    """Times [s] on ``clock`` of ``repeats`` calls of each of ``fns``, one list per function.

    The functions take turns (A B A B …), so a run and its floor see the same state of
    a shared machine. A function may be a pair ``(prepare, run)``: ``prepare()`` runs
    untimed before every timed ``run(prepared)`` (a fresh controller for each repeat).
    With ``warm`` each timed call follows an untimed one of the same function: a bare
    ``aba`` loop on a 20-joint chain right after a simulation was seen to run at half
    its speed for a whole 0.15 s measurement.
    """
    times = [[] for _ in fns]
    for _ in range(repeats):
        for fn, spent in zip(fns, times, strict=True):
            prepare, run = fn if isinstance(fn, tuple) else (None, fn)
            if warm:
                run() if prepare is None else run(prepare())
            if prepare is None:
                start = clock()
                run()
            else:
                prepared = prepare()
                start = clock()
                run(prepared)
            spent.append(clock() - start)
    return times


def best_of(
    repeats: int, *fns, clock=time.process_time, warm: bool = False
) -> float | tuple[float, ...]:
    """Smallest time [s] of ``repeats`` calls of each of ``fns``, taken in turns (:func:`timings`).

    One function gives one time, several a tuple.
    """
    best = tuple(min(spent) for spent in timings(repeats, *fns, clock=clock, warm=warm))
    return best[0] if len(fns) == 1 else best


def best_and_median(repeats: int, *fns, clock=time.process_time) -> list[tuple[float, float]]:
    """``(best, median)`` time [s] of each of ``fns`` over ``repeats`` calls in turns."""
    return [(min(spent), float(np.median(spent))) for spent in timings(repeats, *fns, clock=clock)]


def load_average() -> str:
    """The machine's load average over 1, 5 and 15 min (what shares the cores)."""
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def aba_floor(model: pin.Model, q: np.ndarray, calls: int):
    """A function making ``calls`` bare ``pin.aba`` calls on ``model``: the floor of a run."""
    data = model.createData()
    v, tau = np.full(model.nv, 0.1), np.ones(model.nv)

    def loop():
        for _ in range(calls):
            pin.aba(model, data, q, v, tau, ABA_CONVENTION)

    return loop


def batch_aba_floor(model: pin.Model, q: np.ndarray, batch: int, calls: int):
    """A function making the bare ``pin.aba`` calls a batch of ``batch`` copies makes.

    The batch splits its cases over forests of at most ``FOREST_JOINTS`` joints, one
    ``aba`` call each per stage; so does this floor.
    """
    forest = ForestDynamics([model] * batch, batch, model.nq, model.nv)
    inputs = [
        (m, d, np.tile(q, j - i), np.full(m.nv, 0.1), np.ones(m.nv))
        for (i, j), m, d in zip(forest.groups, forest.models, forest.datas, strict=True)
    ]

    def loop():
        for _ in range(calls):
            for m, d, qf, vf, tf in inputs:
                pin.aba(m, d, qf, vf, tf, ABA_CONVENTION)

    return loop


# -- the experiments -------------------------------------------------------------------------


def rr_paper_plant(robot, mass_scale: float = 1.2, disturbance_scale: float = 1.0) -> Plant:
    """The RR plant of the paper scenario: literal friction, the paper's disturbance."""
    paper = SinusoidalDisturbance.paper()
    return Plant(
        robot,
        model=perturbed_model(robot, mass_scale=mass_scale),
        friction=JointFriction.paper("literal"),
        disturbance=SinusoidalDisturbance(disturbance_scale * paper.amplitude, frequency=1.0),
        substeps=PAPER_SUBSTEPS["literal"],
    )


def single_run_setup(name: str):
    """(robot, plant, controller, reference, q0): the paper scenario itself for ``"rr"``."""
    if name == "rr":
        s = paper_scenario(duration=65.0)
        return s.robot, s.plant, s.robust(), s.reference, s.q0
    robot = load_robot(name)
    sc = arm_tracking_scenario(robot, substeps=SUBSTEPS, Ts=TS)
    ctrl = RobustTrackingController(
        robot,
        A_e=sc.A_e,
        estimator_gains=sc.estimator_gains,
        tracking_gains=sc.tracking_gains,
        Ts=TS,
    )
    return robot, sc.plant, ctrl, sc.reference, None


def bench_single(names, duration: float, repeats: int) -> None:
    print(f"\n== single run: {duration:g} s at Ts = 1 ms, the scenario's RK4 substeps ==")
    print("target: RR RTF >= 20 and <= 2x the aba floor; UR5 <= 1.5x")
    print(
        f"{'robot':>8} {'nv':>3} {'sub':>3} {'us/period':>10} {'RTF':>6} {'floor us':>9} "
        f"{'ratio':>6}  (CPU)"
    )
    periods = int(round(duration / TS))
    for name in names:
        robot, plant, ctrl, ref, q0 = single_run_setup(name)
        wall, floor = best_of(
            repeats,
            lambda: simulate(plant, ctrl, ref, duration=duration, q0=q0),  # noqa: B023
            aba_floor(plant.model, robot.home(), periods * 4 * plant.substeps),
        )
        FIGURES[f"single/{name}"] = (plant.substeps, wall / periods * 1e6, floor / periods * 1e6)
        print(
            f"{name:>8} {robot.nv:>3} {plant.substeps:>3} {wall / periods * 1e6:>10.1f} "
            f"{duration / wall:>6.1f} "
            f"{floor / periods * 1e6:>9.1f} {wall / floor:>6.2f}"
        )


def mujoco_model(robot, Ts: float = TS):
    """MuJoCo's model of the robot's URDF: RK4 at ``Ts``, contacts off, meshes dropped.

    Joint damping, friction and armature are zero on these URDFs, as on lumptrack's plant
    model; the comparison is of the cost of a period, not of the two trajectories.
    """
    import mujoco

    xml = re.sub(r"<\?xml.*?\?>", "", robot.urdf_xml)
    xml = re.sub(r"<(visual|collision|gazebo|transmission)\b.*?</\1>", "", xml, flags=re.S)
    compiler = '<mujoco><compiler discardvisual="true" fusestatic="false"/></mujoco>'
    xml = re.sub(r"(<robot\b[^>]*>)", r"\1" + compiler, xml, count=1)
    model = mujoco.MjModel.from_xml_string(xml)
    names = [model.joint(i).name for i in range(model.njnt)]
    if names != robot.joint_names or model.nq != robot.nq:
        raise SystemExit(f"MuJoCo's joints {names} are not lumptrack's {robot.joint_names}")
    model.opt.timestep = Ts
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return model


def mujoco_loop(robot, make_controller, reference, q0, periods: int, *,
                with_reference: bool = False, model=None):  # fmt: skip
    """The loop a user writes around MuJoCo with lumptrack's controller.

    Returns ``(prepare, run)`` for :func:`timings`: ``prepare()`` builds a fresh
    controller (untimed), ``run(controller)`` the loop. With ``with_reference`` the run
    also evaluates the reference on the sample grid and builds the samples (work
    ``simulate`` does inside its own figure); otherwise they are made once, before any
    timing. ``model``: the MuJoCo model to step (default :func:`mujoco_model`).
    """
    import mujoco

    model = mujoco_model(robot) if model is None else model
    data = mujoco.MjData(model)
    times = np.arange(periods) * TS

    def reference_samples():
        q_r, v_r, a_r = reference.evaluate(times)
        return [ReferenceSample(q_r[k], v_r[k], a_r[k]) for k in range(periods)]

    prepared = reference_samples()
    start = prepared[0].q if q0 is None else q0
    step = mujoco.mj_step

    def run(ctrl):
        samples = reference_samples() if with_reference else prepared
        mujoco.mj_resetData(model, data)
        data.qpos[:] = start
        ctrl.reset()
        tau = np.zeros(robot.nv)
        for k in range(periods):
            tau = ctrl.update(k * TS, data.qpos, samples[k], applied_torque=tau)
            data.qfrc_applied[:] = tau
            step(model, data)

    return make_controller, run


RIGID = "-rigid"
"""Suffix of a peer case whose true plant has the MuJoCo model's physics: the arm's
rigid-body dynamics alone, without the scenario's friction and disturbance."""


def peer_setup(name: str):
    """(robot, plant, make_controller, reference, q0), one RK4 step per period as MuJoCo's.

    ``make_controller()`` builds a fresh controller. ``name + RIGID``: the same, the
    plant without friction and disturbance.
    """
    if name.endswith(RIGID):
        robot, plant, make, ref, q0 = peer_setup(name.removesuffix(RIGID))
        return robot, dataclasses.replace(plant, friction=None, disturbance=None), make, ref, q0
    if name == "rr":
        s = paper_scenario(duration=65.0)  # the paper scenario takes one substep
        return s.robot, s.plant, s.robust, s.reference, s.q0
    robot = load_robot(name)
    sc = arm_tracking_scenario(robot, substeps=1, Ts=TS)

    def make():
        return RobustTrackingController(
            robot, A_e=sc.A_e, estimator_gains=sc.estimator_gains,
            tracking_gains=sc.tracking_gains, Ts=TS,
        )  # fmt: skip

    return robot, sc.plant, make, sc.reference, None


def simulation(plant, make_controller, reference, q0, duration: float):
    """``(prepare, run)`` for :func:`timings`: ``simulate`` with a fresh controller."""

    def run(ctrl):
        simulate(plant, ctrl, reference, duration=duration, q0=q0)

    return make_controller, run


def bench_peer(names, duration: float, repeats: int) -> None:
    print(f"\n== versus MuJoCo: {duration:g} s runs at Ts = 1 ms, one RK4 step per period ==")
    print("target: strict ratio <= 0.8x (UR5), 0.7x (RR); <= 2x the four-aba floor (RR), 1.5x")
    print("(taken in turns, a fresh controller per repeat; best and median of the repeats;")
    print(" MuJoCo: the reference precomputed; MuJoCo+ref: evaluated inside, as simulate does;")
    print(" strict = median of lumptrack / median of MuJoCo+ref)")
    try:
        import mujoco
    except ImportError:
        print("MuJoCo is not installed (pip install -e '.[bench]'): peer loop skipped")
        mujoco = None
    print(f"load {load_average()}")
    print(
        f"{'robot':>9} {'lumptrack':>9} {'median':>7} {'MuJoCo':>7} {'median':>7} {'ratio':>6} "
        f"{'floor':>7} {'ratio':>6} {'MuJoCo+ref':>10} {'median':>7} {'strict':>6}"
        "  (CPU us per period)"
    )
    periods = int(round(duration / TS))
    nan = (float("nan"), float("nan"))
    for name in names:
        robot, plant, make, ref, q0 = peer_setup(name)
        assert plant.substeps == 1
        runs = [
            simulation(plant, make, ref, q0, duration),
            aba_floor(plant.model, robot.home(), periods * 4),
        ]
        if mujoco is not None:
            runs.append(mujoco_loop(robot, make, ref, q0, periods))
            runs.append(mujoco_loop(robot, make, ref, q0, periods, with_reference=True))
        times = [(b / periods * 1e6, m / periods * 1e6) for b, m in best_and_median(repeats, *runs)]
        ours, floor = times[:2]
        peer, peer_ref = times[2:] if mujoco is not None else (nan, nan)
        FIGURES[f"peer/{name}"] = (ours, peer, floor, peer_ref)
        print(
            f"{name:>9} {ours[0]:>9.2f} {ours[1]:>7.2f} {peer[0]:>7.2f} {peer[1]:>7.2f} "
            f"{ours[0] / peer[0]:>6.2f} {floor[0]:>7.2f} {ours[0] / floor[0]:>6.2f} "
            f"{peer_ref[0]:>10.2f} {peer_ref[1]:>7.2f} {ours[1] / peer_ref[1]:>6.2f}"
        )


def bench_mujoco_plant(names, duration: float, repeats: int) -> None:
    print(f"\n== MuJoCo plant: {duration:g} s simulate on MujocoPlant(robot, joint_limits=False,"
          " substeps=1) ==")  # fmt: skip
    print("target: <= 0.8x the Python loop of mj_step and update on the plant's own MuJoCo model")
    print("(in turns, a fresh controller per repeat; best and median; strict = median of")
    print(" simulate / median of the loop evaluating the reference, as simulate does)")
    try:
        import copy

        from lumptrack.sim.mujoco_plant import MujocoPlant
    except ImportError:
        print("MuJoCo is not installed (pip install -e '.[bench]'): section skipped")
        return
    print(f"load {load_average()}")
    print(
        f"{'robot':>9} {'simulate':>9} {'median':>7} {'loop':>7} {'median':>7} {'ratio':>6} "
        f"{'loop+ref':>8} {'median':>7} {'strict':>6}  loop run  (CPU us per period)"
    )
    periods = int(round(duration / TS))
    for name in names:
        robot, _, make, ref, q0 = peer_setup(name)
        plant = MujocoPlant(robot, joint_limits=False, substeps=1)
        model = copy.deepcopy(plant.mujoco_model())
        model.opt.timestep = TS
        probe = simulate(plant, make(), ref, duration=0.01, q0=q0)
        kind = probe.info.get("loop", "general").split(":")[0]  # which loop simulate runs
        runs = [
            simulation(plant, make, ref, q0, duration),
            mujoco_loop(robot, make, ref, q0, periods, model=model),
            mujoco_loop(robot, make, ref, q0, periods, with_reference=True, model=model),
        ]
        times = [(b / periods * 1e6, m / periods * 1e6) for b, m in best_and_median(repeats, *runs)]
        ours, loop, loop_ref = times
        FIGURES[f"mjplant/{name}"] = (ours, loop, loop_ref)
        print(
            f"{name:>9} {ours[0]:>9.2f} {ours[1]:>7.2f} {loop[0]:>7.2f} {loop[1]:>7.2f} "
            f"{ours[0] / loop[0]:>6.2f} {loop_ref[0]:>8.2f} {loop_ref[1]:>7.2f} "
            f"{ours[1] / loop_ref[1]:>6.2f}  {kind}"
        )


def kernel_calls(plant, ctrl, ref, q0, periods: int, *, native: bool = False):
    """A function running the compiled loop's periods on its own buffers.

    Without ``native``: the kernel calls the Python loop makes (three RK4 stages and the
    period's end), no ``aba``, a fixed zero acceleration standing in for the one
    ``pin.aba`` leaves. With ``native``: :func:`lumptrack._kernels.loop_run`, the periods
    with the native ``aba`` called from compiled code (what the loop runs where it can).
    """
    t = np.arange(periods) * TS
    refs = ref.evaluate(t)
    q = refs[0][0] if q0 is None else q0
    loop = prepare_loop([ctrl], [plant], t, TS, [refs], q, np.zeros(plant.nv))
    address = loop.address  # the kernels read q̈ from loop.acceleration
    stage = kernels.compiled(kernels.loop_stage, address, 0)
    finish = kernels.compiled(kernels.loop_period, address, 0)
    if native:
        segments = plant._dynamics[id(plant.model)].native_segments()
        function = native_library().aba_address
        chunk = loop.D.shape[0]

    def calls(loop=loop):  # the buffers live as long as this function
        if native:
            for k in range(0, periods, chunk):
                kernels.loop_begin(address, k)
                kernels.loop_run(address, k, min(periods, k + chunk), function, segments)
            return
        kernels.loop_begin(address, 0)
        for k in range(periods):
            stage(address, 0)
            stage(address, 1)
            stage(address, 2)
            finish(address, k)

    return calls


@numba.njit
def _native_aba_calls(function, handle, q, v, tau, out, calls):
    for _ in range(calls):
        kernels._call_dynamics(function, handle, q, v, tau, out)


def native_aba_floor(model: pin.Model, q: np.ndarray, calls: int):
    """``calls`` native ``aba`` calls from compiled code (the floor of the native loop)."""
    native = _native.native_model(model)
    function = native_library().aba_address
    v, tau, out = np.full(model.nv, 0.1), np.ones(model.nv), np.empty(model.nv)
    q = np.ascontiguousarray(q)
    addresses = [x.ctypes.data for x in (q, v, tau, out)]

    def loop(keep=(native, q, v, tau, out)):
        _native_aba_calls(function, native.handle, *addresses, calls)

    return loop


def bench_breakdown(names, duration: float, repeats: int) -> None:
    native = native_library() is not None
    print(f"\n== where a period goes: {duration:g} s runs, one RK4 step per period ==")
    print("(each part timed alone, in turns; rest = simulate minus the compiled periods and")
    print(" the reference: checks, the result arrays, the disturbance samples, the Python)")
    periods_label = "periods" if native else "kernels"
    print(
        f"{'robot':>8} {'simulate':>9} {'4 pin.aba':>9} {'4 native':>9} {periods_label:>8} "
        f"{'reference':>10} {'rest':>6}  (CPU us per period)"
    )
    periods = int(round(duration / TS))
    for name in names:
        robot, plant, make, ref, q0 = peer_setup(name)
        ctrl = make()
        times = np.arange(periods) * TS
        runs = [
            lambda: simulate(plant, ctrl, ref, duration=duration, q0=q0),  # noqa: B023
            aba_floor(plant.model, robot.home(), periods * 4),
            kernel_calls(plant, ctrl, ref, q0, periods, native=native),
            lambda: ref.evaluate(times),  # noqa: B023
        ]
        if native:
            runs.append(native_aba_floor(plant.model, robot.home(), periods * 4))
        parts = [x / periods * 1e6 for x in best_of(repeats, *runs)]
        total, floor, calls, reference = parts[:4]
        native_floor = parts[4] if native else float("nan")
        rest = total - calls - reference - (0.0 if native else floor)
        FIGURES[f"breakdown/{name}"] = (total, floor, native_floor, calls, reference, rest)
        print(
            f"{name:>8} {total:>9.2f} {floor:>9.2f} {native_floor:>9.2f} {calls:>8.2f} "
            f"{reference:>10.2f} {rest:>6.2f}"
        )


def bench_late_slowdown(duration: float, window: float) -> None:
    print(f"\n== late slowdown: RR paper run of {duration:g} s, first vs last {window:g} s ==")
    robot, plant, ctrl, ref, q0 = single_run_setup("rr")
    marks = []
    simulate(
        plant, ctrl, ref, duration=duration, q0=q0,
        progress=lambda f: marks.append((f * duration, time.process_time())),
    )  # fmt: skip
    t, w = np.array(marks).T
    first = np.interp(window, t, w) - w[0]
    last = w[-1] - np.interp(duration - window, t, w)
    print(f"first {first:.3f} s, last {last:.3f} s of CPU time: ratio {last / first:.2f}")
    FIGURES["late"] = last / first
    print("(a ratio near 1 means no slowdown; see tests/test_lean_loop.py for the subnormal case)")


def bench_update(names, calls: int, repeats: int) -> None:
    print("\n== controller update alone (estimator + law) ==")
    print("target: <= 15 us/call for n = 6")
    for name in names:
        robot, _, ctrl, ref, _ = single_run_setup(name)
        t = np.arange(calls) * TS
        q_r, v_r, a_r = ref.evaluate(t)
        samples = [ReferenceSample(q_r[k], v_r[k], a_r[k]) for k in range(calls)]
        ys = [q_r[k] + 1e-3 for k in range(calls)]
        tau = np.zeros(robot.nv)

        def loop(ctrl=ctrl, t=t, ys=ys, samples=samples, tau=tau):
            ctrl.reset()
            for k in range(calls):
                ctrl.update(t[k], ys[k], samples[k], applied_torque=tau)

        wall = best_of(repeats, loop)
        print(f"{name:>8} n = {robot.nv:>2}: {wall / calls * 1e6:6.2f} us/call")
        FIGURES[f"update/{robot.nv}"] = wall / calls * 1e6


# -- Monte Carlo -------------------------------------------------------------------------------


def rr_cases(indices, seed: int = 0) -> list[BatchCase]:
    """RR paper cases with random true masses, disturbance sizes, gains and references."""
    robot = load_robot("rr")
    sc = arm_tracking_scenario(robot, substeps=SUBSTEPS, Ts=TS)
    cases = []
    for i in indices:
        rng = np.random.default_rng([seed, i])
        plant = rr_paper_plant(robot, rng.uniform(0.8, 1.4), rng.uniform(0.5, 1.5))
        ctrl = RobustTrackingController(
            robot,
            A_e=sc.A_e,
            estimator_gains=sc.estimator_gains.__class__(rng.uniform(300.0, 500.0)),
            tracking_gains=sc.tracking_gains,
            Ts=TS,
        )
        ref = SinusoidalJointReference(
            robot, [0.25, 0.15], [1.3, 2.9], phases=rng.uniform(0, np.pi, 2),
            center=robot.home_theta,
        )  # fmt: skip
        cases.append(BatchCase(plant, ctrl, ref))
    return cases


def _sequential(indices, duration: float) -> int:
    for case in rr_cases(indices):
        simulate(case.plant, case.controller, case.reference, duration=duration)
    return len(indices)


def _batched(indices, duration: float) -> int:
    simulate_batch(rr_cases(indices), duration=duration)
    return len(indices)


_POOLS: dict[int, ProcessPoolExecutor] = {}
"""Worker pools kept for the whole run (warm: forked after the kernels were loaded)."""


def warm_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes kept across measurements, each worker warmed.

    The workers are forked from this process after :func:`warm_up`, so they hold its
    compiled kernels and native library; a small batch on each loads what is left
    before anything is timed. Every measurement then reuses the same workers.
    """
    pool = _POOLS.get(workers)
    if pool is None:
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"))
        list(pool.map(_batched, [range(2)] * 2 * workers, [0.01] * 2 * workers))
        _POOLS[workers] = pool
    return pool


def _on_workers(fn, runs: int, duration: float, workers: int) -> None:
    chunks = [list(c) for c in np.array_split(np.arange(runs), workers)]
    pool = warm_pool(workers)
    assert sum(pool.map(fn, chunks, [duration] * workers)) == runs


def bench_monte_carlo(runs: int, duration: float, repeats: int, sequential_runs: int) -> None:
    print(f"\n== Monte Carlo: {runs} RR paper runs of {duration:g} s ==")
    print("target: >= 700 simulated s per wall s on 2 workers with the batched mode;")
    print("        batched >= 85 % of its aba floor (CPU); 2 workers >= 1.7x one process (wall)")
    print("(one warm pool of 2 workers for the whole run; 1 process and 2 workers in turns,")
    print(" the batch and its floor in turns; best of the repeats, and their medians below)")
    print(f"load {load_average()}")
    warm_pool(2)
    total = runs * duration
    seq = min(runs, sequential_runs)
    wall = time.perf_counter
    sequential, sequential_2 = best_of(
        1,
        lambda: _sequential(range(seq), duration),
        lambda: _on_workers(_sequential, 2 * seq, duration, 2),
        clock=wall,
    )
    one, two = best_and_median(
        repeats,
        lambda: _batched(range(runs), duration),
        lambda: _on_workers(_batched, runs, duration, 2),
        clock=wall,
    )
    rows = [
        (f"sequential ({seq} runs)", seq * duration, sequential),
        (f"sequential, 2 workers ({2 * seq} runs)", 2 * seq * duration, sequential_2),
        ("batched, 1 process", total, one[0]),
        ("batched, 2 workers", total, two[0]),
    ]
    robot = load_robot("rr")
    periods = int(round(duration / TS))
    model = perturbed_model(robot, mass_scale=1.2)
    calls = periods * 4 * PAPER_SUBSTEPS["literal"]  # the substeps of rr_paper_plant
    cpu, floor = best_and_median(
        repeats,
        lambda: _batched(range(runs), duration),
        batch_aba_floor(model, robot.home(), runs, calls),
    )
    for label, simulated, spent in rows:
        print(f"{label:>34}: {simulated / spent:8.1f} simulated s / wall s")
        FIGURES[f"mc/{label}"] = simulated / spent
    FIGURES["mc/floor"] = total / floor[0]
    FIGURES["mc/cpu"] = total / cpu[0]
    FIGURES["mc/share"] = floor[0] / cpu[0]
    FIGURES["mc/speedup"] = one[0] / two[0]
    print(f"{'batched, 1 process':>34}: {total / cpu[0]:8.1f} simulated s / CPU s")
    label = "floor: the batch's aba calls alone"
    print(f"{label:>34}: {total / floor[0]:8.1f} simulated s / CPU s (1 core)")
    print(
        f"batched at {floor[0] / cpu[0]:.0%} of its floor (medians: {floor[1] / cpu[1]:.0%}); "
        f"2 workers {one[0] / two[0]:.2f}x one process (medians: {one[1] / two[1]:.2f}x)"
    )


# -- scaling with the number of joints ---------------------------------------------------------


def chain_urdf(n: int) -> str:
    """A hanging serial chain of ``n`` revolute joints (axes alternating y and x), 0.1 m links.

    It hangs straight down at q = 0, so the gravity torque there is zero and the
    equilibrium stable, whatever ``n``.
    """
    links = ['<link name="base"/>']
    joints = []
    for i in range(n):
        axis = "0 1 0" if i % 2 == 0 else "1 0 0"
        links.append(
            f'<link name="l{i}"><inertial><origin xyz="0 0 -0.05"/><mass value="1.0"/>'
            '<inertia ixx="0.01" iyy="0.01" izz="0.005" ixy="0" ixz="0" iyz="0"/>'
            "</inertial></link>"
        )
        parent = "base" if i == 0 else f"l{i - 1}"
        joints.append(
            f'<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin xyz="0 0 {0.0 if i == 0 else -0.1}"/><axis xyz="{axis}"/>'
            '<limit lower="-3" upper="3" effort="10000" velocity="10"/></joint>'
        )
    return f'<robot name="chain{n}">{"".join(links)}{"".join(joints)}</robot>'


def bench_scaling(sizes, duration: float, repeats: int, batch: int) -> None:
    print(f"\n== cost per control period on a synthetic chain ({duration:g} s runs) ==")
    print("target: the cost grows no faster than the aba floor (the ratio must not grow)")
    print(
        f"{'n':>3} {'single us':>10} {'floor us':>9} {'ratio':>6} | "
        f"{'batch us/case':>13} {'floor us':>9} {'ratio':>6}"
    )
    periods = int(round(duration / TS))
    with tempfile.TemporaryDirectory() as folder:
        for n in sizes:
            path = Path(folder) / f"chain{n}.urdf"
            path.write_text(chain_urdf(n))
            robot = load_robot(path, end_effector=f"l{n - 1}")
            # about the chain's own (straight, singular) home: a cost figure, not a task
            sc = arm_tracking_scenario(
                robot, substeps=SUBSTEPS, Ts=TS, amplitude=0.05, home=robot.home_theta
            )
            # the scenario's viscous friction 2 M_ii/s is stiff for RK4 on a long chain (its
            # light distal modes see the base's large coefficient): a plain 0.1 N·m·s/rad
            f = sc.plant.friction
            friction = JointFriction(
                0.1, f.coulomb, f.coulomb_sharpness, f.stribeck, f.stribeck_sharpness
            )
            plant = Plant(
                robot, model=sc.plant.model, friction=friction,
                disturbance=sc.plant.disturbance, substeps=SUBSTEPS,
            )  # fmt: skip
            ctrl = RobustTrackingController(
                robot,
                A_e=sc.A_e,
                estimator_gains=sc.estimator_gains,
                tracking_gains=sc.tracking_gains,
                Ts=TS,
            )

            def single(plant=plant, ctrl=ctrl, ref=sc.reference):
                simulate(plant, ctrl, ref, duration=duration)

            cases = [BatchCase(plant, ctrl, sc.reference)] * batch

            def batched(cases=cases):
                simulate_batch(cases, duration=duration)

            calls = periods * 4 * SUBSTEPS
            wall, floor, bwall, bfloor = best_of(
                repeats,
                single,
                aba_floor(plant.model, robot.home(), calls),
                batched,
                batch_aba_floor(plant.model, robot.home(), batch, calls),
                warm=True,  # short measurements: the first after another workload is slow
            )
            per = 1e6 / periods
            FIGURES[f"chain/{n}"] = (
                wall * per,
                floor * per,
                bwall * per / batch,
                bfloor * per / batch,
            )
            print(
                f"{n:>3} {wall * per:>10.1f} {floor * per:>9.1f} {wall / floor:>6.2f} | "
                f"{bwall * per / batch:>13.2f} {bfloor * per / batch:>9.2f} {bwall / bfloor:>6.2f}"
            )


def warm_up() -> None:
    """Load the compiled kernels (numba's cache) before anything is timed."""
    robot, plant, ctrl, ref, q0 = single_run_setup("rr")
    simulate(plant, ctrl, ref, duration=0.01, q0=q0)
    simulate_batch(rr_cases(range(2)), duration=0.01)


def today() -> str:
    """The date of the run, UTC (the page says when its figures were measured)."""
    return time.strftime("%Y-%m-%d", time.gmtime())


def machine() -> str:
    """The machine the figures were measured on: processor, cores, memory, Python."""
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
        memory_text = f", {memory:.0f} GiB"
    except (ValueError, OSError, AttributeError):
        memory_text = ""
    return (
        f"{cpu} ({os.cpu_count()} cores{memory_text}), {platform.system()}, "
        f"Python {platform.python_version()}"
    )


TABLE_START = "<!-- bench.py --page: start -->"
TABLE_END = "<!-- bench.py --page: end -->"


def page_table(repeats: int, load: str, when: str, machine: str) -> str:
    """The guide's performance figures from :data:`FIGURES` (what this run measured)."""
    dynamics = (
        "the native dynamics in use"
        if FIGURES.get("native")
        else "without the native dynamics (`pin.aba` called from Python)"
    )
    rows = [
        f"Measured on {when} by one `benchmarks/bench.py --repeats {repeats} --page "
        f"docs/guide/performance.md` run on {machine}, {dynamics} (best of {repeats}; "
        f"machine load {load}). CPU µs per 1 ms period of 20 s runs.",
        "",
        "| 20 s run, Ts = 1 ms | RK4 steps / period | lumptrack `simulate` (median) | MuJoCo "
        "`mj_step` + lumptrack `update` (median) | ratio of bests | four-`pin.aba` floor | "
        "ratio to floor (target) | MuJoCo loop + `reference.evaluate` (median) | **strict "
        "ratio** (medians, reference charged to both) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    titles = {
        "rr": "RR paper scenario (`paper_scenario()`)",
        "ur5": "UR5, `arm_tracking_scenario`",
        "ur5" + RIGID: "UR5, the same without friction and disturbance (the MuJoCo model's "
        "physics)",
    }
    for name, target in (("rr", 2.0), ("ur5", 1.5), ("ur5" + RIGID, 1.5)):
        if f"peer/{name}" in FIGURES:
            ours, peer, floor, peer_ref = FIGURES[f"peer/{name}"]
            rows.append(
                f"| {titles[name]} | 1 | {ours[0]:.2f} ({ours[1]:.2f}) | {peer[0]:.2f} "
                f"({peer[1]:.2f}) | {ours[0] / peer[0]:.2f}× | {floor[0]:.2f} | "
                f"{ours[0] / floor[0]:.2f}× (≤ {target:g}×) | {peer_ref[0]:.2f} "
                f"({peer_ref[1]:.2f}) | **{ours[1] / peer_ref[1]:.2f}×** |"
            )
    breakdown = [(k.split("/")[1], v) for k, v in FIGURES.items() if k.startswith("breakdown/")]
    singles = [(k.split("/")[1], v) for k, v in FIGURES.items() if k.startswith("single/")]
    for name, (substeps, ours, floor) in singles:
        if substeps == 1:
            continue  # the rows above
        label = {"ur5": "UR5", "panda": "Panda (n = 7)"}.get(name, name)
        rows.append(
            f"| {label}, `arm_tracking_scenario` | {substeps} | {ours:.2f} | — | — | "
            f"{floor:.2f} ({4 * substeps} `aba`) | {ours / floor:.2f}× | — | — |"
        )
    plants = [(k.split("/")[1], v) for k, v in FIGURES.items() if k.startswith("mjplant/")]
    if plants:
        rows += [
            "",
            "`simulate` on `MujocoPlant(robot, joint_limits=False, substeps=1)` against the "
            "Python loop of `mj_step` and `update` on the plant's own MuJoCo model (CPU µs "
            "per period, best and median):",
            "",
            "| 20 s run | `simulate` | loop | ratio of bests (target ≤ 0.8) | loop + "
            "`reference.evaluate` | strict ratio (medians) |",
            "|---|---|---|---|---|---|",
        ]
        for name, (ours, loop, loop_ref) in plants:
            rows.append(
                f"| {titles.get(name, name)} | {ours[0]:.2f} ({ours[1]:.2f}) | {loop[0]:.2f} "
                f"({loop[1]:.2f}) | {ours[0] / loop[0]:.2f}× | {loop_ref[0]:.2f} "
                f"({loop_ref[1]:.2f}) | {ours[1] / loop_ref[1]:.2f}× |"
            )
    if breakdown:
        rows += [
            "",
            "Where a period of `simulate` goes (each part timed alone, in turns, CPU µs; "
            + (
                "the compiled periods are `loop_run` on the loop's own buffers, the native "
                "`aba` calls included"
                if FIGURES.get("native")
                else "the kernel calls are the loop's own, a fixed acceleration in place of "
                "`pin.aba`'s"
            )
            + "; the rest is the checks, the result arrays, the disturbance samples and the "
            "loop's own Python):",
            "",
            "| 20 s run, one RK4 step | `simulate` | four `pin.aba` from Python | four native "
            "`aba` from compiled code | "
            + ("compiled periods" if FIGURES.get("native") else "kernel calls")
            + " | `reference.evaluate` | rest |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, (total, floor, native_floor, calls, reference, rest) in breakdown:
            rows.append(
                f"| {titles.get(name, name)} | {total:.2f} | {floor:.2f} | "
                f"{'—' if np.isnan(native_floor) else f'{native_floor:.2f}'} "
                f"| {calls:.2f} | {reference:.2f} | {rest:.2f} |"
            )
    updates = [(int(k.split("/")[1]), v) for k, v in FIGURES.items() if k.startswith("update/")]
    if updates or "late" in FIGURES:
        rows.append("")
    if updates:
        each = ", ".join(f"{us:.1f} µs for n = {n}" for n, us in updates)
        rows.append(f"Controller `update` alone (estimator + law, one compiled call): {each}.")
    if "late" in FIGURES:
        rows.append(
            f"Late slowdown: the last 10 s of a 60 s RR run cost {FIGURES['late']:.2f}× its "
            "first 10 s."
        )
    if "mc/batched, 2 workers" in FIGURES:
        rows += [
            "",
            "| 64 × 20 s RR Monte Carlo (random masses, disturbances, λ, phases) | simulated s "
            "per wall s |",
            "|---|---|",
        ]
        for key, value in FIGURES.items():
            if key.startswith("mc/") and key not in (
                "mc/floor",
                "mc/cpu",
                "mc/share",
                "mc/speedup",
            ):
                label = key[3:]
                if label == "batched, 2 workers":
                    rows.append(f"| **{label}** (target ≥ 700) | **{value:.0f}** |")
                else:
                    rows.append(f"| {label} | {value:.0f} |")
        rows.append(f"| batched, 1 process, per CPU s | {FIGURES['mc/cpu']:.0f} |")
        rows.append(
            f"| floor: the batch's `aba` calls alone, per CPU s | {FIGURES['mc/floor']:.0f} |"
        )
        if "mc/share" in FIGURES:
            rows.append(
                f"| batched share of its floor (target ≥ 85 %) | {FIGURES['mc/share']:.0%} |"
            )
            rows.append(
                f"| 2 workers / 1 process, wall (target ≥ 1.7×) | {FIGURES['mc/speedup']:.2f}× |"
            )
    chains = [(int(k.split("/")[1]), v) for k, v in FIGURES.items() if k.startswith("chain/")]
    if chains:
        rows += [
            "",
            "Cost per period on a hanging n-joint chain (2 s runs, two RK4 steps per period; "
            "single run, and a batch of 16 per case; CPU µs):",
            "",
            "| n | single | floor | ratio | batch / case | floor | ratio |",
            "|---|---|---|---|---|---|---|",
        ]
        for n, (single, floor, batch, bfloor) in chains:
            rows.append(
                f"| {n} | {single:.1f} | {floor:.1f} | {single / floor:.2f} | {batch:.2f} | "
                f"{bfloor:.2f} | {batch / bfloor:.2f} |"
            )
    return "\n".join(rows)


def write_page(path: Path, table: str) -> None:
    """Replace the text between the table markers of ``path`` with ``table``."""
    text = path.read_text()
    if TABLE_START not in text or TABLE_END not in text:
        raise SystemExit(f"{path} has no '{TABLE_START}' … '{TABLE_END}' block to rewrite")
    head, rest = text.split(TABLE_START, 1)
    tail = rest.split(TABLE_END, 1)[1]
    path.write_text(f"{head}{TABLE_START}\n{table}\n{TABLE_END}{tail}")
    print(f"\nwrote the table into {path}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--short", action="store_true", help="short horizons, for a quick look")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many")
    parser.add_argument(
        "--page", type=Path, help="rewrite the performance table of this page "
        "(docs/guide/performance.md)",
    )  # fmt: skip
    names = ("peer", "mujoco-plant", "breakdown", "single", "update", "late", "mc", "scaling")
    parser.add_argument("--only", choices=names, nargs="*", help="run only these sections")
    args = parser.parse_args(argv)
    if args.short:
        duration, repeats, runs, seq, mc, late, window = 0.2, 1, 4, 1, 0.2, 0.5, 0.1
        sizes, scale_duration, scale_batch, calls = (2, 5), 0.1, 4, 200
    else:
        duration, repeats, runs, seq, mc, late, window = 20.0, args.repeats, 64, 8, 20.0, 60.0, 10.0
        sizes, scale_duration, scale_batch, calls = (2, 5, 10, 20, 35, 50), 2.0, 16, 2000
    blas = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    print(f"machine: {machine()}")
    print(
        f"pinocchio {pin.__version__}, numpy {np.__version__}; {repeats} repeats in turns; "
        f"load {load_average()} (1, 5, 15 min); OPENBLAS_NUM_THREADS={blas}"
    )
    print(f"native dynamics: {native_status()} (LUMPTRACK_NATIVE=off to time the fallback)")
    FIGURES["native"] = native_library() is not None
    warm_up()
    sections = {
        "peer": lambda: bench_peer(("rr", "ur5", "ur5" + RIGID), duration, repeats),
        "mujoco-plant": lambda: bench_mujoco_plant(("rr", "ur5"), duration, repeats),
        "breakdown": lambda: bench_breakdown(("rr", "ur5"), duration, repeats),
        "single": lambda: bench_single(("rr", "ur5", "panda"), duration, repeats),
        "update": lambda: bench_update(("rr", "ur5", "panda"), calls, repeats),
        "late": lambda: bench_late_slowdown(late, window),
        "mc": lambda: bench_monte_carlo(runs, mc, repeats, seq),
        "scaling": lambda: bench_scaling(sizes, scale_duration, repeats, batch=scale_batch),
    }
    for name, section in sections.items():
        if args.only is None or name in args.only:
            section()
    for pool in _POOLS.values():
        pool.shutdown()
    _POOLS.clear()
    if args.page is not None:
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
        table = page_table(repeats, f"{load} at the end (1, 5, 15 min)", today(), machine())
        write_page(args.page, table)


if __name__ == "__main__":
    if "OPENBLAS_NUM_THREADS" not in os.environ:
        # One BLAS thread per process: the loop is sequential and the Monte Carlo scales
        # over processes; a threaded OpenBLAS spins its threads on the estimator's 3×3
        # matrix exponentials (building a controller took 10 ms instead of 1 ms on this
        # shared machine). Set before numpy loads, so the script restarts itself.
        os.execve(sys.executable, [sys.executable, *sys.argv],
                  {**os.environ, "OPENBLAS_NUM_THREADS": "1"})  # fmt: skip
    main()
