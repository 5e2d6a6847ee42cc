"""The sampled-data closed loop and its time-major result.

Every ``Ts`` the controller reads the measured configuration (the true position at the
sample instant) and returns a torque; the torque is saturated and held (zero-order hold)
while the plant integrates its RK4 substeps. The torque actually applied is handed back
to the controller at the next sample, so its estimator sees what the plant felt.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from lumptrack.controllers import Controller, ReferenceSample, TrueState, check_A_e
from lumptrack.errors import ResultFileError, SettingsError, SimulationDivergedError
from lumptrack.estimator import check_period
from lumptrack.io import FORMAT_VERSION, atomic_write, check_version
from lumptrack.plant import Plant
from lumptrack.references import Reference
from lumptrack.sensors import IdealSensor, Sensor

DIVERGENCE_SPEED = 1e3
"""A joint faster than this [rad/s or m/s] is taken as a diverged run."""


@dataclass(eq=False)
class SimulationResult:
    """Everything a closed-loop run recorded, one row per sample instant ``t_k = k Ts``.

    Attributes:
        t: Sample times [s], ``(N,)``.
        q: True configuration, ``(N, nq)``.
        v: True velocity [rad/s], ``(N, nv)``.
        q_ref: Reference configuration, ``(N, nq)``.
        v_ref: Reference velocity [rad/s], ``(N, nv)``.
        a_ref: Reference acceleration [rad/s²], ``(N, nv)``.
        tau: Torque applied over ``[t_k, t_k + Ts)`` after saturation [N·m], ``(N, nv)``.
        tau_command: Torque the controller asked for [N·m], ``(N, nv)``.
        v_hat: Velocity the controller used (ẑ2) [rad/s], ``(N, nv)``; NaN if none.
        eta_hat: Lumped-state estimate η̂ [rad/s²], ``(N, nv)``; NaN if none.
        eta: True lumped state η = q̈ − A_e τ [rad/s²], ``(N, nv)``; NaN without A_e.
        qdd: True acceleration at the sample [rad/s²], ``(N, nv)``.
        friction: Friction torque B(q̇) [N·m], ``(N, nv)``.
        disturbance: Disturbance torque τ_d [N·m], ``(N, nv)``.
        y: Measurement the controller received, ``(N, nq)``.
        Ts: Control period [s].
        robot: Robot name.
        controller: Controller name.
        joint_names: Joint names in velocity order.
        info: Free-form metadata (JSON-serializable).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    q_ref: np.ndarray
    v_ref: np.ndarray
    a_ref: np.ndarray
    tau: np.ndarray
    tau_command: np.ndarray
    v_hat: np.ndarray
    eta_hat: np.ndarray
    eta: np.ndarray
    qdd: np.ndarray
    friction: np.ndarray
    disturbance: np.ndarray
    y: np.ndarray
    Ts: float
    robot: str
    controller: str
    joint_names: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)

    _ARRAYS = (
        "t", "q", "v", "q_ref", "v_ref", "a_ref", "tau", "tau_command",
        "v_hat", "eta_hat", "eta", "qdd", "friction", "disturbance", "y",
    )  # fmt: skip

    def __len__(self) -> int:
        return self.t.size

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the result to a ``.npz`` file atomically (no half-written file is left)."""
        meta = {
            "format_version": FORMAT_VERSION,
            "Ts": self.Ts,
            "robot": self.robot,
            "controller": self.controller,
            "joint_names": list(self.joint_names),
            "info": self.info,
        }
        arrays = {name: getattr(self, name) for name in self._ARRAYS}
        with atomic_write(path) as file:
            np.savez_compressed(file, meta=np.array(json.dumps(meta)), **arrays)
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SimulationResult:
        """Read a result written by :meth:`save`.

        Raises:
            ResultFileError: Missing, corrupt, or written by another format version.
        """
        path = Path(path)
        if not path.is_file():
            raise ResultFileError(f"result file '{path}' does not exist")
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                arrays = {name: np.array(data[name]) for name in cls._ARRAYS}
        except (OSError, ValueError, KeyError, EOFError) as exc:
            raise ResultFileError(
                f"result file '{path}' is corrupt or not a lumptrack result: {exc}"
            ) from exc
        check_version(meta, path)
        names = {f.name for f in fields(cls)}
        kwargs = {k: v for k, v in meta.items() if k in names}
        return cls(**arrays, **kwargs)


def simulate(
    plant: Plant,
    controller: Controller,
    reference: Reference,
    *,
    duration: float,
    Ts: float,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    A_e: np.ndarray | None = None,
    sensor: Sensor | None = None,
    progress: Callable[[float], None] | None = None,
) -> SimulationResult:
    """Run the sampled-data closed loop.

    Args:
        plant: The true plant.
        controller: Called once per period; it only sees the measured positions unless
            it declares ``requires_true_state``.
        reference: The reference, evaluated on the sample grid before the run.
        duration: Simulated time [s], > 0.
        Ts: Control period [s], > 0.
        q0: Initial configuration ``(nq,)``; default the reference at t = 0.
        v0: Initial velocity [rad/s] ``(nv,)``; default zero.
        A_e: The A_e used to report the true η = q̈ − A_e τ; default the controller's.
        sensor: Position measurement model; default exact positions. A non-finite
            measurement (a dropout) is replaced by the last good one and counted in
            ``result.info["dropouts"]``.
        progress: Called with the fraction done (0–1) about every 2 % of the run.

    Returns:
        The :class:`SimulationResult`.

    Raises:
        SimulationDivergedError: The state became non-finite or a joint exceeded
            :data:`DIVERGENCE_SPEED`; the message names the time and the joint.
    """
    robot = plant.robot
    nq, nv = robot.nq, robot.nv
    Ts = check_period(Ts)
    duration = float(duration)
    if not (np.isfinite(duration) and duration > 0):
        raise SettingsError(f"duration must be finite and > 0 [s], got {duration}")
    n = max(1, int(round(duration / Ts)))
    t = np.arange(n) * Ts
    q_ref, v_ref, a_ref = reference.evaluate(t)
    if q_ref.shape != (n, nq) or v_ref.shape != (n, nv) or a_ref.shape != (n, nv):
        raise SettingsError(
            f"reference gives shapes {q_ref.shape}, {v_ref.shape}, {a_ref.shape}; robot "
            f"'{robot.name}' needs ({n}, {nq}), ({n}, {nv}), ({n}, {nv})"
        )
    if A_e is None:
        A_e = getattr(controller, "A_e", None)
    A_e = None if A_e is None else check_A_e(A_e, nv)

    q = robot.check_configuration(q_ref[0] if q0 is None else q0, "q0")
    v = np.zeros(nv) if v0 is None else robot.check_velocity_vector(v0, "v0")
    Q, V = np.empty((n, nq)), np.empty((n, nv))
    TAU, CMD, QDD = np.empty((n, nv)), np.empty((n, nv)), np.empty((n, nv))
    VHAT, EHAT = np.full((n, nv), np.nan), np.full((n, nv), np.nan)
    controller.reset()
    sensor = IdealSensor() if sensor is None else sensor
    sensor.reset()
    measured = np.empty((n, nq))
    last_good = q.copy()
    dropouts = 0
    applied = None
    wants_state = controller.requires_true_state
    report_every = max(1, n // 50)
    for k in range(n):
        tk = t[k]
        ref = ReferenceSample(q_ref[k], v_ref[k], a_ref[k])
        y = sensor.measure(tk, q)
        if np.isfinite(y).all():
            last_good = y
        else:
            y = last_good
            dropouts += 1
        measured[k] = y
        command = controller.update(
            tk, y, ref, applied_torque=applied,
            true_state=TrueState(q.copy(), v.copy()) if wants_state else None,
        )  # fmt: skip
        if not np.isfinite(command).all():
            _diverged(robot, tk, command, "the controller's torque command")
        applied = plant.saturate(command)
        Q[k], V[k], CMD[k], TAU[k] = q, v, command, applied
        vh, eh = controller.velocity_estimate, controller.eta_estimate
        if vh is not None:
            VHAT[k] = vh
        if eh is not None:
            EHAT[k] = eh
        q, v, QDD[k] = plant.step(tk, q, v, applied, Ts)
        if not (np.isfinite(q).all() and (np.abs(v) < DIVERGENCE_SPEED).all()):
            _diverged(robot, tk + Ts, v, "the joint velocity")
        if progress is not None and k % report_every == 0:
            progress(k / n)
    if progress is not None:
        progress(1.0)
    eta = QDD - TAU @ A_e.T if A_e is not None else np.full((n, nv), np.nan)
    return SimulationResult(
        t=t, q=Q, v=V, q_ref=q_ref, v_ref=v_ref, a_ref=a_ref, tau=TAU, tau_command=CMD,
        v_hat=VHAT, eta_hat=EHAT, eta=eta, qdd=QDD,
        friction=plant.friction.torque(V), disturbance=plant.disturbance.torque(t),
        y=measured, Ts=Ts, robot=robot.name, controller=controller.name,
        joint_names=robot.joint_names, info={"dropouts": dropouts},
    )  # fmt: skip


def _diverged(robot, time: float, values: np.ndarray, what: str) -> None:
    bad = ~np.isfinite(values) | (np.abs(np.nan_to_num(values, nan=np.inf)) >= DIVERGENCE_SPEED)
    index = int(np.flatnonzero(bad)[0]) if np.any(bad) else 0
    joint = robot.joint_names[index] if index < robot.nv else None
    raise SimulationDivergedError(
        f"simulation diverged at t = {time:.4f} s: {what} of joint '{joint}' is "
        f"{values[index]:.4g}; likely causes: estimator gain λ too large for the period "
        "(λ·Ts beyond the sampled stability limit), A_e too far from M⁻¹ (check it with the "
        "A_e certificate), or tracking gains too high",
        time=time,
        joint=joint,
    )
