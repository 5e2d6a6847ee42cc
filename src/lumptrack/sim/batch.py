"""Many closed-loop runs of the same arm stepped together, identical to running each alone.

A Monte Carlo sweep runs the same arm hundreds of times with other true masses,
references, gains or disturbances. Run one by one, each period costs a few ``pin.aba``
calls and, between them, a few calls into the compiled kernels of
:mod:`lumptrack._kernels`, all paid once per case. :func:`simulate_batch` steps ``B``
cases at once: the same kernels run over all cases in one call, and the rigid-body
dynamics of all cases is one ``pin.aba`` call per *forest*: a Pinocchio model holding
many of the true arms as independent kinematic trees hanging from the universe (up to
:data:`FOREST_JOINTS` joints each).

Why a forest and not ``pin.abaInParallel``: a ``pin.ModelPool`` holds one model per
*thread* (the batch is split over threads that all run the pool's model), so it cannot
give each case its own true masses. ABA on a forest runs, joint by joint, exactly the
arithmetic of ABA on each tree alone, so the accelerations match to the bit; the
kernels do the same scalar arithmetic for an arm whether it is alone or in a batch, so
each case gets the bits :func:`~lumptrack.sim.simulate.simulate` gives it. Use several
processes (one batch each) to use several cores.

Scope: the robust controller (:class:`~lumptrack.control.controllers.RobustTrackingController`)
with exact position measurements, or exact but for faults known in advance
(:class:`~lumptrack.sim.sensors.GlitchSensor`); cases share
the robot, the plant substeps and the period; anything else may differ per case.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from lumptrack import _kernels as kernels
from lumptrack.control.controllers import RobustTrackingController, trip_of
from lumptrack.errors import SettingsError, SimulationDivergedError
from lumptrack.references.trajectories import Reference
from lumptrack.sim._preparation import (
    bytes_per_sample,
    check_plant,
    first_bad,
    prepare_run,
    raise_diverged,
    run_info,
    run_period,
    sample_times,
    warn_if_limits_left,
)
from lumptrack.sim._robust_loop import (
    Diverged,
    TooManyBadSamples,
    compiled_sensor,
    measured_samples,
    run_robust_loop,
    trip_time,
)
from lumptrack.sim.disturbances import torques_at
from lumptrack.sim.plant import Plant, forward_dynamics
from lumptrack.sim.sensors import Sensor
from lumptrack.sim.simulate import SimulationResult, torque_info

FOREST_JOINTS = 64
"""Most joints in one forest model (one ``aba`` call per forest and RK4 stage): Pinocchio's
``createData`` took 0.56 s for 128 joints and 0.07 s for 64 on the benchmark machine."""


@dataclass(frozen=True, eq=False)
class BatchCase:
    """One closed-loop run of a batch: what :func:`~lumptrack.sim.simulate.simulate` takes.

    Attributes:
        plant: The true plant of this case.
        controller: The robust controller (only its settings are read; its state is
            left untouched).
        reference: The reference.
        q0: Initial configuration ``(nq,)``; default the reference at t = 0.
        v0: Initial velocity [rad/s], ``(nv,)``; default zero.
        A_e: The A_e used to report the true η; default the controller's.
        sensor: ``None`` (exact positions) or a sensor whose samples are the true
            positions with faults known in advance (``faults_only``, e.g.
            :class:`~lumptrack.sim.sensors.GlitchSensor`), with no dropout at the first
            sample.
    """

    plant: Plant
    controller: RobustTrackingController
    reference: Reference
    q0: np.ndarray | None = None
    v0: np.ndarray | None = None
    A_e: np.ndarray | None = None
    sensor: Sensor | None = None


def forest_model(models: Sequence[pin.Model]) -> pin.Model:
    """One Pinocchio model holding the given models as independent trees.

    Args:
        models: Models of the same gravity; their joints are appended in order, so the
            configuration of case ``i`` is the ``i``-th block of ``nq`` entries.

    Returns:
        A new model with ``nq = Σ nq_i`` and ``nv = Σ nv_i``.
    """
    forest = pin.Model()
    forest.gravity = models[0].gravity
    for i, model in enumerate(models):
        if not np.array_equal(model.gravity.vector, forest.gravity.vector):
            raise SettingsError("cases of a batch must share the gravity vector")
        ids = {0: 0}
        for jid in range(1, model.njoints):
            name = f"{i}/{model.names[jid]}"
            new = forest.addJoint(
                ids[model.parents[jid]], model.joints[jid], model.jointPlacements[jid], name
            )
            forest.inertias[new] = model.inertias[jid]
            ids[jid] = new
    forest.armature = np.concatenate([m.armature for m in models])
    return forest


class ForestDynamics:
    """Rigid-body dynamics of ``batch`` arms, stored as forests.

    Pinocchio's ``createData`` grows faster than cubically with the number of joints
    (7 s for 560), so the cases are split into forests of at most
    :data:`FOREST_JOINTS` joints; each costs one ``aba`` call per stage.

    Args:
        models: The true model of each case, same structure.
        batch: Number of cases.
        nq: Configuration size of one arm.
        nv: Velocity size of one arm.

    Attributes:
        groups: ``(first, last + 1)`` case indices held by each forest.
        models: The forest models.
        datas: Their data.
    """

    def __init__(self, models: Sequence[pin.Model], batch: int, nq: int, nv: int):
        per = max(1, FOREST_JOINTS // nv)
        self.groups = [(i, min(i + per, batch)) for i in range(0, batch, per)]
        self.models = [forest_model(models[a:b]) for a, b in self.groups]
        self.datas = [m.createData() for m in self.models]
        self._dynamics = [
            forward_dynamics(m, d) for m, d in zip(self.models, self.datas, strict=True)
        ]
        self._nq, self._nv, self._batch = nq, nv, batch

    @property
    def dynamics(self) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """The dynamics of all cases, for the loop.

        With a single forest, its :class:`~lumptrack.sim.plant.AbaDynamics` (the loop
        calls ``pin.aba`` on it directly); otherwise this object.
        """
        return self._dynamics[0] if len(self._dynamics) == 1 else self

    def __call__(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """:meth:`acceleration`."""
        return self.acceleration(q, v, tau)

    def native_segments(self) -> np.ndarray | None:
        """Every forest in the native library, as :func:`lumptrack._kernels.loop_run` takes it.

        ``None`` where the native dynamics is off or unavailable for some forest.
        """
        natives = [d.native_model() for d in self._dynamics]
        if any(n is None for n in natives):
            return None
        rows = [
            (n.handle, i * self._nq, i * self._nv)
            for n, (i, _) in zip(natives, self.groups, strict=True)
        ]
        return np.array(rows, dtype=np.int64)

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """ABA of every case [rad/s²], ``(batch·nv,)``, from ``(batch·nq,)``, ``(batch·nv,)``."""
        if len(self._dynamics) == 1:
            return self._dynamics[0](q, v, tau)
        a = np.empty(self._batch * self._nv)
        nq, nv = self._nq, self._nv
        for (i, j), dynamics in zip(self.groups, self._dynamics, strict=True):
            a[i * nv : j * nv] = dynamics(
                q[i * nq : j * nq], v[i * nv : j * nv], tau[i * nv : j * nv]
            )
        return a


def simulate_batch(
    cases: Sequence[BatchCase],
    *,
    duration: float,
    Ts: float | None = None,
    progress: Callable[[float], None] | None = None,
) -> list[SimulationResult]:
    """Run every case's closed loop, all stepped together.

    Each result equals what ``simulate(case.plant, case.controller, case.reference,
    duration=duration, Ts=Ts, q0=case.q0, v0=case.v0, A_e=case.A_e, sensor=case.sensor)``
    returns.

    Args:
        cases: The runs, all on the same robot with the same plant substeps.
        duration: Simulated time [s], > 0.
        Ts: Control period [s], > 0.
        progress: Called with the fraction done (0–1) about every 2 % of the run.

    Returns:
        One :class:`~lumptrack.sim.simulate.SimulationResult` per case, in order. Their
        arrays are views into shared ``(B, N, ·)`` blocks. A case whose safety monitor
        tripped ran on with the safe command; its ``info["trip"]`` holds the trip.

    Raises:
        SafetyTripError: A case's monitor tripped with ``on_trip="raise"`` (the message
            names the case).
        SettingsError: The cases do not fit one batch (the message says why).
        SimulationDivergedError: A case diverged; the message names the case.
    """
    cases = list(cases)
    if not cases:
        raise SettingsError("simulate_batch needs at least one case")
    for case in cases:
        check_plant(case.plant)
    robot = cases[0].plant.robot
    nq, nv, B = robot.nq, robot.nv, len(cases)
    _check_cases(cases)
    Ts = run_period(cases[0].controller, Ts)
    t = sample_times(duration, Ts, sample_bytes=bytes_per_sample(nq, nv, arms=B))
    runs = []
    for c in cases:  # a loop, not a comprehension: its frame would shift the warnings' caller
        runs.append(prepare_run(c.plant, c.controller, c.reference, t=t, Ts=Ts, q0=c.q0,
                                v0=c.v0, A_e=c.A_e, stacklevel=2))  # fmt: skip
    plants = [c.plant for c in cases]
    ctrls = [c.controller for c in cases]
    for i, c in enumerate(cases):
        if not compiled_sensor(c.sensor, t[0], nv):
            raise SettingsError(
                f"case {i}: the batch mode takes exact samples, or samples with faults known "
                f"in advance (GlitchSensor) and none dropped at t = 0; got "
                f"{type(c.sensor).__name__}: run it with lumptrack.simulate"
            )
    sensors = [None if c.sensor is None or c.sensor.exact else c.sensor for c in cases]
    for sensor in sensors:
        if sensor is not None:
            sensor.reset()

    # every case's state stacked along one axis: case i holds entries i·nv … (i+1)·nv
    q = np.concatenate([r.q0 for r in runs])
    v = np.concatenate([r.v0 for r in runs])
    forests: dict[tuple[int, ...], ForestDynamics] = {}

    def forest_at(time: float):
        models = [p.model_at(time) for p in plants]
        key = tuple(id(m) for m in models)
        if key not in forests:
            forests[key] = ForestDynamics(models, B, nq, nv)
        return forests[key].dynamics

    try:
        records = run_robust_loop(
            ctrls,
            plants,
            t,
            Ts,
            [r.references for r in runs],
            q,
            v,
            forest_at,
            progress,
            sensors,
        )
    except TooManyBadSamples as bad:
        runs_of_bad = bad.guard[kernels.CONSECUTIVE_BAD].reshape(B, nv)
        most = np.array([[c.sample_guard.max_consecutive] for c in ctrls])
        i = int(np.flatnonzero(np.any(runs_of_bad >= most, axis=1))[0])
        error = ctrls[i].bad_sample_error(_per_case(bad.sample, B)[i], runs_of_bad[i])
        raise type(error)(
            f"batch case {i}: {error}", joint=error.joint, value=error.value, count=error.count
        ) from None
    except Diverged as bad:
        what = "the controller's torque command" if bad.what == "command" else "the joint velocity"
        _batch_diverged(cases, bad.time, _per_case(bad.q_last, B), _per_case(bad.values, B),
                        what, model_time=bad.model_time, Ts=Ts)  # fmt: skip
    Q, V, TAU, CMD, QDD, VHAT, EHAT = (
        x if nv == nq else np.ascontiguousarray(x)  # an arm's rows are then strided
        for x in (records.q, records.v, records.tau, records.command, records.qdd,
                  records.v_hat, records.eta_hat)
    )  # fmt: skip

    layout = kernels.joint_layout(robot.model)
    disturbances = torques_at([c.plant.disturbance for c in cases], t)
    trips = []
    for i, controller in enumerate(ctrls):  # each case's safety monitor
        guard = records.guard[:, i * nv : (i + 1) * nv]
        trip = trip_of(guard, controller.joint_names, trip_time(guard, t))
        trips.append(trip)
        if trip is not None and controller.monitor.on_trip == "raise":
            error = controller.trip_error(CMD[i][int(np.searchsorted(t, trip.time))], trip)
            error.args = (f"batch case {i}: {error}",)
            raise error
    results = []
    for i, case in enumerate(cases):
        A_rep, refs = runs[i].A_e, runs[i].references
        plant = case.plant
        y, dropouts, per_joint = measured_samples(sensors[i], t, Q[i], layout)
        warn_if_limits_left(plant.robot, t, Q[i], stacklevel=2)
        results.append(
            SimulationResult(
                t=t,
                q=Q[i],
                v=V[i],
                q_ref=refs[0],
                v_ref=refs[1],
                a_ref=refs[2],
                tau=TAU[i],
                tau_command=CMD[i],
                v_hat=VHAT[i],
                eta_hat=EHAT[i],
                eta=QDD[i] - TAU[i] @ A_rep.T,
                qdd=QDD[i],
                friction=plant.friction.torque(V[i]),
                disturbance=disturbances[i],
                y=y,
                Ts=Ts,
                robot=robot.name,
                controller=case.controller.name,
                joint_names=robot.joint_names,
                info={
                    **run_info(nv, dropouts=dropouts, dropouts_per_joint=per_joint, batch_index=i),
                    **torque_info(robot, TAU[i], CMD[i], plant.torque_limits),
                    **({} if trips[i] is None else {"trip": trips[i].to_dict()}),
                },
            )  # fmt: skip
        )
    return results


def _check_cases(cases: list[BatchCase]) -> None:
    first = cases[0].plant
    model = first.robot.model
    structure = [j.shortname() for j in model.joints], list(model.parents)
    for i, case in enumerate(cases):
        if not getattr(case.controller, "runs_compiled", False):
            raise SettingsError(
                f"case {i}: the batch mode vectorizes RobustTrackingController only (a "
                "controller with the compiled law), got "
                f"{type(case.controller).__name__}; run it with lumptrack.simulate"
            )
        plant = case.plant
        m = plant.robot.model
        if ([j.shortname() for j in m.joints], list(m.parents)) != structure:
            raise SettingsError(
                f"case {i}: robot '{plant.robot.name}' differs from case 0's "
                f"'{first.robot.name}'; a batch runs one robot (group the cases by robot)"
            )
        if not isinstance(plant, Plant) or not plant.runs_compiled:
            raise SettingsError(
                f"case {i}: the batch mode steps lumptrack.Plant, got {type(plant).__name__}"
            )
        if plant.substeps != first.substeps:
            raise SettingsError(
                f"case {i}: plant substeps {plant.substeps} differ from case 0's "
                f"{first.substeps}; a batch shares the integrator step"
            )
        if case.controller.nv != m.nv:
            raise SettingsError(f"case {i}: the controller is for {case.controller.nv} joints")


def _per_case(x: np.ndarray, batch: int) -> np.ndarray:
    """A flat ``(B·w,)`` array as ``(B, w)``."""
    return x.reshape(batch, -1)


def _batch_diverged(
    cases: list[BatchCase], time: float, q_last: np.ndarray, values: np.ndarray, what: str,
    *, model_time: float | None = None, Ts: float,
) -> None:  # fmt: skip
    """Raise the single-run divergence error of the first diverging case, naming the case."""
    bad = first_bad(values)
    i = int(np.flatnonzero(bad.any(axis=1))[0]) if np.any(bad) else 0
    case = cases[i]
    try:
        raise_diverged(case.plant, case.controller, time, q_last[i], values[i], what,
                       model_time=model_time, Ts=Ts)  # fmt: skip
    except SimulationDivergedError as exc:
        raise SimulationDivergedError(
            f"batch case {i}: {exc}", time=exc.time, joint=exc.joint, causes=exc.causes
        ) from None
