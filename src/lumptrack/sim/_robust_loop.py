"""The robust controller's closed loop on the compiled kernels, for one arm or a batch.

:func:`~lumptrack.sim.simulate.simulate` runs this loop when the controller is the robust
law (:class:`~lumptrack.control.controllers.RobustTrackingController`) and the sensor is exact,
the common case; :func:`~lumptrack.sim.batch.simulate_batch` runs it for ``B`` cases at once.
Each period makes one kernel call for the law (estimator, anti-peaking, A_e⁻¹), one to
saturate the command and start the RK4 period, one between consecutive ``aba`` calls
and one to finish and check the period; the interpreter runs nothing else but the loop.
The kernels are those the controller's ``update`` and the plant's ``step`` call, so the
general loop of :func:`~lumptrack.sim.simulate.simulate` gives the same bits (tested).

Arrays of all arms are stacked along one axis (see :mod:`lumptrack._kernels`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from lumptrack import _kernels as kernels
from lumptrack.control.controllers import RobustTrackingController, law_parameters
from lumptrack.sim.plant import Plant, RK4Stepper

DISTURBANCE_CHUNK = 1000
"""Periods whose disturbance torques at the RK4 stages (and reference samples) are
prepared in one call."""

DIVERGENCE_SPEED = 1e3
"""A joint faster than this [rad/s or m/s] is taken as a diverged run."""

Dynamics = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class LoopRecords:
    """What the loop recorded, time-major: row ``k`` holds every arm at ``t_k``.

    Attributes:
        q: Configuration, ``(N, B·nq)``.
        v: Velocity [rad/s], ``(N, B·nv)``.
        tau: Applied (saturated) torque [N·m], ``(N, B·nv)``.
        command: Torque command [N·m], ``(N, B·nv)``.
        qdd: Acceleration at the sample [rad/s²], ``(N, B·nv)``.
        v_hat: ẑ2 [rad/s], ``(N, B·nv)``.
        eta_hat: η̂ [rad/s²], ``(N, B·nv)``.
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
    references: tuple[np.ndarray, np.ndarray, np.ndarray],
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
        references: ``(q_r, q̇_r, q̈_r)`` of all arms, ``(N, B·nq)``, ``(N, B·nv)``.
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
    B, n = len(plants), t.size
    nq, nv = q0.size // B, v0.size // B
    substeps = plants[0].substeps
    layout = kernels.joint_layout(plants[0].robot.model)
    law = np.concatenate([law_parameters(c) for c in controllers], axis=1)
    C = np.concatenate([c.estimator.coefficients for c in controllers], axis=2)  # (5, 3, B·nv)
    A_e = np.stack([c.A_e for c in controllers])
    A_e_inv = np.stack([c.A_e_inv for c in controllers])
    limits = np.concatenate([p.torque_limits for p in plants])
    stepper = RK4Stepper(
        np.concatenate([p.stepper.friction_coefficients for p in plants], axis=1),
        np.concatenate([p.stepper.friction_sharpness for p in plants], axis=1),
        layout,
        substeps,
        B,
    )
    switches = sorted({c.time for p in plants for c in p.changes if c.time > 0.0})
    q_ref, v_ref, a_ref = references
    Q, V = np.empty((n + 1, B * nq)), np.empty((n + 1, B * nv))  # the plant writes row k + 1
    TAU, CMD, QDD = np.empty((n, B * nv)), np.empty((n, B * nv)), np.empty((n, B * nv))
    VHAT, EHAT = np.empty((n, B * nv)), np.empty((n, B * nv))
    estimates, positions = np.zeros((kernels.ESTIMATOR_ROWS, B * nv)), np.zeros((2, B * nq))
    h = Ts / substeps
    report_every = max(1, n // 50)
    applied = np.zeros(B * nv)
    Q[0], V[0] = q0, v0
    dynamics = dynamics_at(t[0])
    for k in range(n):
        q, v = Q[k], V[k]
        if k % DISTURBANCE_CHUNK == 0:
            times = t[k : k + DISTURBANCE_CHUNK]
            disturbance = np.concatenate([p.disturbance_at_stages(times, Ts) for p in plants], 2)
        if switches and t[k] >= switches[0]:
            while switches and t[k] >= switches[0]:
                switches.pop(0)
            dynamics = dynamics_at(t[k])
        command = CMD[k]
        kernels.robust_update(
            estimates, positions, q, q_ref[k], v_ref[k], a_ref[k], applied, law, C, A_e,
            A_e_inv, layout, k == 0, command,
        )  # fmt: skip
        applied = TAU[k]
        if not stepper.period(
            dynamics, q, v, command, limits, disturbance[k % DISTURBANCE_CHUNK], h,
            (Q[k + 1], V[k + 1], QDD[k]), applied, DIVERGENCE_SPEED,
        ):  # fmt: skip
            if not kernels.all_finite(command):
                raise Diverged("command", t[k], q, command, t[k])
            raise Diverged("state", t[k] + Ts, q, V[k + 1], t[k])
        VHAT[k], EHAT[k] = estimates[kernels.Z2], estimates[kernels.ETA]
        if progress is not None and k % report_every == 0:
            progress(k / n)
    if progress is not None:
        progress(1.0)
    return LoopRecords(Q[:n], V[:n], TAU, CMD, QDD, VHAT, EHAT, (estimates, positions))
