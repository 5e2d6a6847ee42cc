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
plant's ``step`` call, so the general loop of :func:`~lumptrack.sim.simulate.simulate`
gives the same bits (tested).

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
    """

    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    command: np.ndarray
    qdd: np.ndarray
    v_hat: np.ndarray
    eta_hat: np.ndarray
    estimator: tuple[np.ndarray, np.ndarray]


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

    Returns:
        The :class:`LoopRecords`.

    Raises:
        Diverged: A command was not finite, or a state was not finite or too fast.
    """
    loop = prepare_loop(controllers, plants, t, Ts, references, q0, v0)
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
            status = kernels.loop_begin(address, k)
            if status != kernels.LOOP_OK:
                _diverged(status, k, t, Ts, R, nv)
        if native is not None:  # the dynamics called from the compiled code
            status, k = kernels.loop_run(address, k, stop, aba_native, native)
            if status == kernels.LOOP_DYNAMICS_FAILED:
                raise NativeBuildError(
                    f"the native dynamics failed at t = {t[k]:g} s; run with "
                    "LUMPTRACK_NATIVE=off (pin.aba from Python) and report it"
                )
            if status:
                _diverged(status, k, t, Ts, R, nv, finishing=True)
        elif not direct:
            for k in range(k, stop):  # noqa: B020 (k is the loop's period counter)
                for s in stages:
                    acceleration[:] = dynamics(qs, vs, total)
                    stage(address, s)
                acceleration[:] = dynamics(qs, vs, total)
                status = finish(address, k)
                if status:  # not LOOP_OK (0)
                    _diverged(status, k, t, Ts, R, nv, finishing=True)
        elif substeps == 1:  # pin.aba and the compiled code, nothing else
            model, data = dynamics.model, dynamics.data
            for k in range(k, stop):  # noqa: B020
                aba(model, data, qs, vs, total, convention)
                stage(address, 0)
                aba(model, data, qs, vs, total, convention)
                stage(address, 1)
                aba(model, data, qs, vs, total, convention)
                stage(address, 2)
                aba(model, data, qs, vs, total, convention)
                status = finish(address, k)
                if status:  # not LOOP_OK (0)
                    _diverged(status, k, t, Ts, R, nv, finishing=True)
        else:
            model, data = dynamics.model, dynamics.data
            for k in range(k, stop):  # noqa: B020
                for s in stages:
                    aba(model, data, qs, vs, total, convention)
                    stage(address, s)
                aba(model, data, qs, vs, total, convention)
                status = finish(address, k)
                if status:  # not LOOP_OK (0)
                    _diverged(status, k, t, Ts, R, nv, finishing=True)
        k = stop
        if progress is not None and k < n and k % report_every == 0:
            progress(k / n)
    if progress is not None:
        progress(1.0)
    rows = [R[kernels.R_Q, :, :n]] + [R[row, :, :n, :nv] for row in range(1, kernels.R_Q_REF)]
    return LoopRecords(*rows, loop.estimator)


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
    for b, arm in enumerate(references):
        for row, values in zip(
            (kernels.R_Q_REF, kernels.R_V_REF, kernels.R_A_REF), arm, strict=True
        ):
            R[row, b, :n, : values.shape[1]] = values
    return loop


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


def _diverged(status, k, t, Ts, R, nv, *, finishing=False):
    """Raise :class:`Diverged` for what a loop kernel reported at period ``k``.

    ``finishing``: the status is :func:`lumptrack._kernels.loop_period`'s, whose bad
    command is that of the next period.
    """
    if status == kernels.LOOP_BAD_STATE:
        q, v = R[kernels.R_Q, :, k].ravel(), R[kernels.R_V, :, k + 1, :nv].ravel()
        raise Diverged("state", t[k] + Ts, q, v, t[k])
    j = k + 1 if finishing else k
    q, command = R[kernels.R_Q, :, j].ravel(), R[kernels.R_COMMAND, :, j, :nv].ravel()
    raise Diverged("command", t[j], q, command, t[j])
