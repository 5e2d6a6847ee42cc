"""The robust controller's closed loop on the compiled kernels, for one arm or a batch.

:func:`~lumptrack.sim.simulate.simulate` runs this loop when the controller, the plant and
the sensor declare that it may (the robust law, lumptrack's plant, an exact sensor);
:func:`~lumptrack.sim.batch.simulate_batch` runs it for ``B`` cases at once. A period is
its ``aba`` calls and one kernel call after each: the RK4 stages, then one call that
finishes the period, checks and records it, and runs the next period's controller update
and the start of its RK4 step (:mod:`lumptrack._kernels`, "the robust closed loop").
Where the native dynamics is available (:mod:`lumptrack.sim._native`), one kernel call,
:func:`lumptrack._kernels.loop_run`, runs all those periods, calling Pinocchio's ``aba``
itself. Python runs only every :data:`DISTURBANCE_CHUNK` periods, at a progress report
or at a switch of the true model. The kernels are those the controller's ``update`` and the
plant's ``step`` call — the law is :func:`lumptrack._kernels.law_update`, sample guard
included, fed each period's measured period and sample (the true configuration, or moved
by a faults-only sensor's faults) — so the general loop of
:func:`~lumptrack.sim.simulate.simulate` gives the same bits (tested).

Arrays of all arms are stacked along one axis (see :mod:`lumptrack._kernels`); the
records are arm-major, one block per case.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from lumptrack import _kernels as kernels
from lumptrack.control.controllers import RobustTrackingController, law_parameters
from lumptrack.errors import NativeBuildError
from lumptrack.sim import _native
from lumptrack.sim.disturbances import torques_at
from lumptrack.sim.plant import ABA_CONVENTION, AbaDynamics, Plant, stage_times

DISTURBANCE_CHUNK = 1000
"""Periods whose disturbance torques at the RK4 stages (and reference samples) are
prepared in one call."""

DIVERGENCE_SPEED = 1e3
"""A joint faster than this [rad/s or m/s] is taken as a diverged run."""

Dynamics = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class LoopRecords:
    """What the loop recorded, arm-major: ``x[b, k]`` is arm ``b`` at ``t_k``.

    The arrays are views of one block (an arm's are contiguous unless ``nv < nq``).

    Attributes:
        q: Configuration, ``(B, N, nq)``.
        v: Velocity [rad/s], ``(B, N, nv)``.
        tau: Applied (saturated) torque [N·m], ``(B, N, nv)``.
        command: Torque command [N·m], ``(B, N, nv)``.
        qdd: Acceleration at the sample [rad/s²], ``(B, N, nv)``.
        v_hat: ẑ2 [rad/s], ``(B, N, nv)``.
        eta_hat: η̂ [rad/s²], ``(B, N, nv)``.
        estimator: Final estimator workspace (:data:`lumptrack._kernels.ESTIMATOR_ROWS`
            rows) and configurations ``(ẑ1, last y)``.
        guard: Final rest of the law's state (:data:`lumptrack._kernels.GUARD_ROWS` rows).
    """

    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    command: np.ndarray
    qdd: np.ndarray
    v_hat: np.ndarray
    eta_hat: np.ndarray
    estimator: tuple[np.ndarray, np.ndarray]
    guard: np.ndarray


class TooManyBadSamples(Exception):
    """Raised inside the loop when an arm's sample guard ends the run.

    Attributes:
        period: Index of the sample [-].
        guard: The law's state besides the estimator then, ``(GUARD_ROWS, B·nv)``.
        sample: The samples then, ``(B·nq,)``.
        estimator: The estimator's workspace and configurations then.
        command: The command of that sample [N·m], ``(B·nv,)``.
    """

    def __init__(self, period, guard, sample, estimator, command):
        super().__init__("too many bad samples")
        self.period, self.guard, self.sample = period, guard, sample.copy()
        self.estimator, self.command = estimator, command.copy()


class Diverged(Exception):
    """Raised inside the loop; the caller turns it into its own error message.

    Attributes:
        what: ``"command"`` (a non-finite torque command) or ``"state"``.
        time: Time of the bad value [s].
        q_last: Configuration at the period start, ``(B·nq,)``.
        values: The bad command or velocity, ``(B·nv,)``.
        model_time: Time at which the true model was taken [s].
    """

    def __init__(self, what, time, q_last, values, model_time):
        super().__init__(what)
        self.what, self.time, self.model_time = what, time, model_time
        self.q_last, self.values = q_last.copy(), values.copy()


def trip_time(guard: np.ndarray, t: np.ndarray) -> float:
    """Time [s] of the monitor's trip in one arm's law state after a whole compiled run.

    The law ran at every sample ``t``; ``guard[TRIP_UPDATES]`` counts those after the
    trip (any value when the arm has not tripped).
    """
    since = int(guard[kernels.TRIP_UPDATES, 0])
    return float(t[max(0, t.size - 1 - since)])


def run_robust_loop(
    controllers: Sequence[RobustTrackingController],
    plants: Sequence[Plant],
    t: np.ndarray,
    Ts: float,
    references: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
    q0: np.ndarray,
    v0: np.ndarray,
    dynamics_at: Callable[[float], Dynamics],
    progress: Callable[[float], None] | None = None,
    sensors: Sequence | None = None,
) -> LoopRecords:
    """Run ``B`` robust closed loops on the same arm, stepped together.

    Args:
        controllers: The robust controller of each arm (settings only; their state is
            not touched).
        plants: The true plant of each arm, same robot and substeps.
        t: Sample times [s], ``(N,)``.
        Ts: Control period [s] (the controllers' own).
        references: ``(q_r, q̇_r, q̈_r)`` of each arm, ``(N, nq)``, ``(N, nv)``, ``(N, nv)``.
        q0: Initial configurations, ``(B·nq,)``.
        v0: Initial velocities [rad/s], ``(B·nv,)``.
        dynamics_at: Time [s] → ``(q, v, τ) → q̈`` of all arms with the true models in
            force then; asked again only when some plant's model changes.
        progress: Called with the fraction done (0–1) about every 2 % of the run.
        sensors: Per arm ``None`` (exact) or a sensor whose samples are the true
            positions with faults (:func:`sample_faults`); none at the first sample.

    Returns:
        The :class:`LoopRecords`.

    Raises:
        Diverged: A command was not finite, or a state was not finite or too fast.
        TooManyBadSamples: An arm's sample guard reached its ``max_consecutive``.
    """
    loop = prepare_loop(controllers, plants, t, Ts, references, q0, v0)
    faulty = sensors is not None and any(s is not None for s in sensors)
    if faulty:
        loop.expect_faults()
    n, nv, substeps = t.size, v0.size // len(plants), plants[0].substeps
    qs, vs, total = loop.stage_inputs
    R, D, address = loop.R, loop.D, loop.address
    switches = sorted({c.time for p in plants for c in p.changes if c.time > 0.0})
    switch_periods = sorted({int(np.searchsorted(t, time, side="left")) for time in switches})
    report_every = max(1, n // 50) if progress is not None else n
    stages = range(4 * substeps - 1)
    aba, convention = pin.aba, ABA_CONVENTION
    dynamics = dynamics_at(t[0])
    direct, native = _take(dynamics, loop)
    stage = kernels.compiled(kernels.loop_stage, address, 0)
    finish = kernels.compiled(kernels.loop_period, address, 0)
    acceleration = loop.acceleration
    library = _native.library()
    aba_native = 0 if library is None else library.aba_address
    if progress is not None:
        progress(0.0)
    k = 0
    while k < n:
        stop = min(n, (k // DISTURBANCE_CHUNK + 1) * DISTURBANCE_CHUNK)
        stop = min(stop, (k // report_every + 1) * report_every)
        while switch_periods and switch_periods[0] <= k:
            switch_periods.pop(0)
            dynamics = dynamics_at(t[k])
            direct, native = _take(dynamics, loop)
        if switch_periods:
            stop = min(stop, switch_periods[0])
        if k % DISTURBANCE_CHUNK == 0:  # a new chunk: the loop begins its first period here
            times = t[k : k + DISTURBANCE_CHUNK]
            _stage_disturbances(plants, times, Ts, D[: times.size])
            _load_measurements(loop.M, t, k, times.size, Ts, sensors if faulty else None, nv)
            status = kernels.loop_begin(address, k)
            if status != kernels.LOOP_OK:
                _diverged(status, k, t, Ts, R, nv, loop=loop)
        if native is not None:  # the dynamics called from the compiled code
            status, k = kernels.loop_run(address, k, stop, aba_native, native)
            if status == kernels.LOOP_DYNAMICS_FAILED:
                raise NativeBuildError(
                    f"the native dynamics failed at t = {t[k]:g} s; run with "
                    "LUMPTRACK_NATIVE=off (pin.aba from Python) and report it"
                )
            if status:
                _diverged(status, k, t, Ts, R, nv, finishing=True, loop=loop)
        elif not direct:
            for k in range(k, stop):  # noqa: B020 (k is the loop's period counter)
                for s in stages:
                    acceleration[:] = dynamics(qs, vs, total)
                    stage(address, s)
                acceleration[:] = dynamics(qs, vs, total)
                status = finish(address, k)
                if status:  # not LOOP_OK (0)
                    _diverged(status, k, t, Ts, R, nv, finishing=True, loop=loop)
        else:
            model, data = dynamics.model, dynamics.data
            for k in range(k, stop):  # noqa: B020
                for s in stages:
                    aba(model, data, qs, vs, total, convention)
                    stage(address, s)
                aba(model, data, qs, vs, total, convention)
                status = finish(address, k)
                if status:  # not LOOP_OK (0)
                    _diverged(status, k, t, Ts, R, nv, finishing=True, loop=loop)
        k = stop
        if progress is not None and k < n and k % report_every == 0:
            progress(k / n)
    if progress is not None:
        progress(1.0)
    rows = [R[kernels.R_Q, :, :n]] + [R[row, :, :n, :nv] for row in range(1, kernels.R_Q_REF)]
    return LoopRecords(*rows, loop.estimator, loop.guard)


def _stage_disturbances(
    plants: Sequence[Plant], times: np.ndarray, Ts: float, out: np.ndarray
) -> None:
    """τ_d of every plant at the RK4 stages of the periods at ``times`` [N·m], into ``out``.

    ``out`` is ``(N, 3 substeps, B·nv)``: each plant's block gets its
    :meth:`~lumptrack.sim.plant.Plant.disturbance_at_stages`, to the bit; the stage times
    are computed once and sines shared between plants (:func:`torques_at`).
    """
    own = any(type(p).disturbance_at_stages is not Plant.disturbance_at_stages for p in plants)
    if len(plants) == 1 or own:  # a plant with its own stage disturbances: ask each
        out[...] = np.concatenate([p.disturbance_at_stages(times, Ts) for p in plants], 2)
        return
    substeps = plants[0].substeps  # a batch shares them
    stages = stage_times(times, Ts / substeps, substeps)
    column = 0
    for d, p in zip(torques_at([p.disturbance for p in plants], stages.reshape(-1)), plants,
                    strict=True):  # fmt: skip
        out[:, :, column : column + p.nv] = d.reshape(*stages.shape, p.nv)
        column += p.nv


def prepare_loop(
    controllers: Sequence[RobustTrackingController],
    plants: Sequence[Plant],
    t: np.ndarray,
    Ts: float,
    references: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
    q0: np.ndarray,
    v0: np.ndarray,
) -> kernels.LoopBuffers:
    """The :class:`~lumptrack._kernels.LoopBuffers` of :func:`run_robust_loop`, loaded.

    Settings, references and the initial state are in place; the disturbance samples
    are not (the loop fills them a chunk at a time). Arguments as :func:`run_robust_loop`.
    """
    B, n = len(plants), t.size
    nq, nv = q0.size // B, v0.size // B
    substeps = plants[0].substeps
    layout = kernels.joint_layout(plants[0].robot.model)
    S = kernels.plant_workspace(
        np.concatenate([p.stepper.friction_coefficients for p in plants], axis=1),
        np.concatenate([p.stepper.friction_sharpness for p in plants], axis=1),
        substeps,
    )
    loop = kernels.LoopBuffers(
        S,
        np.concatenate([law_parameters(c) for c in controllers], axis=1),
        np.concatenate([c.estimator.coefficients for c in controllers], axis=2),
        np.stack([c.A_e for c in controllers]),
        np.stack([c.A_e_inv for c in controllers]),
        np.concatenate([p.torque_limits for p in plants]),
        layout,
        substeps,
        Ts / substeps,
        DIVERGENCE_SPEED,
        n,
        DISTURBANCE_CHUNK,
    )
    R = loop.R
    R[kernels.R_Q, :, 0], R[kernels.R_V, :, 0, :nv] = q0.reshape(B, nq), v0.reshape(B, nv)
    loop.G[kernels.Q], loop.F[kernels.V] = q0, v0  # where the first period starts
    loop.M[:, 0] = Ts  # the measured periods, until the loop loads each chunk's own
    for b, arm in enumerate(references):
        for row, values in zip(
            (kernels.R_Q_REF, kernels.R_V_REF, kernels.R_A_REF), arm, strict=True
        ):
            R[row, b, :n, : values.shape[1]] = values
    return loop


def sample_faults(sensor, times: np.ndarray, nv: int) -> np.ndarray | None:
    """A sensor's faults at ``times`` [s], ``(N, nv)`` [rad or m; NaN: a dropout]; or None.

    ``None`` for an exact sensor (or none); the faults of a sensor that declares
    ``faults_only`` (its samples are the true positions moved by them).
    """
    if sensor is None or getattr(sensor, "exact", False):
        return None
    offsets = np.asarray(sensor.faults(times), dtype=float)
    if offsets.shape != (times.size, nv):
        raise ValueError(f"sensor faults must have shape {(times.size, nv)}")
    return offsets


def measured_samples(sensor, t: np.ndarray, Q: np.ndarray, layout: np.ndarray):
    """The samples a faults-only sensor gave in a run, and its dropouts.

    The same samples the loop's law read: the true configurations ``Q`` ``(N, nq)``
    moved by the sensor's faults, a dropped-out joint holding its last sample.

    Returns:
        ``(y, dropouts, dropouts_per_joint)``: ``(N, nq)``, the samples with any
        dropout, and per joint.
    """
    nv = layout.shape[0]
    y = np.array(Q, dtype=float)
    offsets = sample_faults(sensor, t, nv)
    if offsets is None:
        return y, 0, np.zeros(nv, dtype=int)
    for k in np.flatnonzero(np.any(offsets != 0.0, axis=1)):
        if k > 0:
            y[k] = y[k - 1]  # the held coordinates; faulty_sample writes the others
        kernels.faulty_sample(np.ascontiguousarray(Q[k]), offsets[k], y[k], layout, k > 0)
    dropped = np.isnan(offsets)
    return y, int(np.count_nonzero(dropped.any(axis=1))), dropped.sum(axis=0)


def compiled_sensor(sensor, t0: float, nv: int) -> bool:
    """Whether the compiled loop takes ``sensor``: exact, or faults only (none at ``t0``)."""
    if sensor is None or getattr(sensor, "exact", False):
        return True
    if not getattr(sensor, "faults_only", False):
        return False
    return bool(np.all(np.isfinite(sample_faults(sensor, np.array([t0]), nv))))


def _load_measurements(M, t, k, size, Ts, sensors, nv) -> None:
    """Row ``i`` of ``M`` ← period ``k + i``: its measured period and its sample faults."""
    previous = t[k - 1 : k - 1 + size] if k > 0 else np.r_[t[0] - Ts, t[: size - 1]]
    M[:size, 0] = t[k : k + size] - previous  # as the controller measures it
    if sensors is None:
        return
    M[:size, 1:] = 0.0
    for b, sensor in enumerate(sensors):
        offsets = sample_faults(sensor, t[k : k + size], nv)
        if offsets is not None:
            M[:size, 2 + b * nv : 2 + (b + 1) * nv] = offsets
    M[:size, 1] = np.any(M[:size, 2:] != 0.0, axis=1)


def _take(dynamics: Dynamics, loop: kernels.LoopBuffers) -> tuple[bool, np.ndarray | None]:
    """Point ``loop`` at where ``dynamics`` leaves q̈; (calls ``pin.aba`` directly, segments).

    The segments are those of :func:`lumptrack._kernels.loop_run` where the native
    dynamics takes ``dynamics``, else ``None``.
    """
    direct = isinstance(dynamics, AbaDynamics)  # pin.aba leaves q̈ in data.ddq
    segments = getattr(dynamics, "native_segments", None)
    native = None if segments is None else segments()
    loop.read_acceleration_from(
        dynamics.data.ddq if direct and native is None else loop.acceleration
    )
    return direct, native


def _diverged(status, k, t, Ts, R, nv, *, finishing=False, loop=None):
    """Raise :class:`Diverged` for what a loop kernel reported at period ``k``.

    ``finishing``: the status is :func:`lumptrack._kernels.loop_period`'s, whose bad
    command is that of the next period.
    """
    if status == kernels.LOOP_TOO_MANY_BAD:
        j = k + 1 if finishing else k
        sample = loop.G[kernels.SAMPLE_ROW] if loop.has_faults else R[kernels.R_Q, :, j].ravel()
        command = R[kernels.R_COMMAND, :, j, :nv].ravel()
        raise TooManyBadSamples(j, loop.guard, sample, loop.estimator, command)
    if status == kernels.LOOP_BAD_STATE:
        q, v = R[kernels.R_Q, :, k].ravel(), R[kernels.R_V, :, k + 1, :nv].ravel()
        raise Diverged("state", t[k] + Ts, q, v, t[k])
    j = k + 1 if finishing else k
    q, command = R[kernels.R_Q, :, j].ravel(), R[kernels.R_COMMAND, :, j, :nv].ravel()
    raise Diverged("command", t[j], q, command, t[j])
