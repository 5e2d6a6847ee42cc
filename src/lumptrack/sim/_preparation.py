"""What a closed-loop run checks and computes before its first period, and how it fails.

:func:`~lumptrack.sim.simulate.simulate` and :func:`~lumptrack.sim.batch.simulate_batch`
both go through :func:`prepare_run` (a batch once per case), so they accept and refuse the
same inputs, warn alike, report the same ``info`` keys (:func:`run_info`) and name a
divergence the same way (:func:`raise_diverged`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from lumptrack import _deprecations
from lumptrack._numbers import real_number
from lumptrack.control.controllers import Controller, RobustLawSettings, check_A_e
from lumptrack.control.estimator import check_period
from lumptrack.errors import (
    JointLimitWarning,
    ReferenceJumpWarning,
    ReferenceTrackingError,
    SettingsError,
    SimulationDivergedError,
    TorqueLimitWarning,
)
from lumptrack.references.trajectories import Reference
from lumptrack.sim._memory import check_fits
from lumptrack.sim._robust_loop import DIVERGENCE_SPEED
from lumptrack.sim.diagnosis import divergence_causes, seconds
from lumptrack.sim.plant import SampledPlant, stage_times

REFERENCE_JUMP_POSITION = 0.2
"""Initial |q0 ⊖ q_r(0)| [rad or m] on any joint above which a warning is given (11°: a
start deliberately off the reference, like the paper scenario's 0.05 rad, stays quiet)."""

LIMIT_TOLERANCE = 1e-9
"""Slack [rad or m] allowed on the joint limits when checking a reference."""

LIMIT_WARNING_MARGIN = 0.05
"""How far [rad or m] the true state may leave a joint's limits before a
:class:`~lumptrack.errors.JointLimitWarning` (a tracking overshoot stays quiet)."""


@dataclass(frozen=True)
class PreparedRun:
    """A run's checked inputs.

    Attributes:
        Ts: Control period [s].
        t: Sample times [s], ``(N,)``.
        references: ``(q_r, q̇_r, q̈_r)`` on the samples, ``(N, nq)``, ``(N, nv)``, ``(N, nv)``.
        q0: Initial configuration ``(nq,)``.
        v0: Initial velocity ``(nv,)``.
        A_e: The A_e that reports the true η = q̈ − A_e τ, ``(nv, nv)``, or ``None``.
    """

    Ts: float
    t: np.ndarray
    references: tuple[np.ndarray, np.ndarray, np.ndarray]
    q0: np.ndarray
    v0: np.ndarray
    A_e: np.ndarray | None


def check_plant(plant) -> None:
    """Refuse anything that is not a lumptrack plant, by type."""
    if not isinstance(plant, SampledPlant):
        raise SettingsError(
            f"the plant must be a lumptrack plant (Plant, MujocoPlant, or a subclass of "
            f"lumptrack.sim.plant.SampledPlant that implements _advance), got "
            f"{type(plant).__name__}"
        )


def run_period(
    controller: Controller, Ts: float | None, *, where: str = "simulate", stacklevel: int = 3
) -> float:
    """The run's period [s]: the controller's own; ``Ts`` only for a controller without one.

    The one place a run's period is checked: a robust controller's period was checked by
    its settings (:class:`~lumptrack.control.controllers.RobustLawSettings`), so it is
    taken as it is; any other controller's, or a ``Ts`` given, is checked here. ``Ts``
    given for a controller with a period of its own is the deprecated redundant form
    (honoured when equal, with a :class:`DeprecationWarning`; refused when different).

    Args:
        controller: The run's controller (or the first case's, in a batch).
        Ts: The ``Ts=`` the caller gave, or ``None``.
        where: The caller, for messages.
        stacklevel: Of the warning, counted from this function's caller.
    """
    own = getattr(controller, "Ts", None)
    if Ts is None:
        if own is None:
            raise SettingsError(
                f"controller '{controller.name}' has no period of its own: give Ts=... [s]"
            )
        if isinstance(getattr(controller, "settings", None), RobustLawSettings):
            return own  # checked once, by the settings
        return check_period(own)
    Ts = check_period(Ts)
    if own is not None:
        if not np.isclose(own, Ts, rtol=1e-9, atol=0.0):
            raise SettingsError(
                f"{where}(Ts={Ts:g}): controller '{controller.name}' was discretized for "
                f"Ts = {own:g} s, and a run takes its controller's period: leave Ts out, or "
                f"build the controller with Ts = {Ts:g}"
            )
        _deprecations.warn("simulate-Ts", where=where, stacklevel=stacklevel + 1)
    return Ts


def bytes_per_sample(nq: int, nv: int, arms: int = 1) -> int:
    """Memory a run needs per sample [bytes].

    The result's 15 arrays, the loop's records and the temporaries of evaluating the
    reference, friction and disturbance on the grid: about twice the result itself
    (``tests/test_up_front_checks.py`` measures it against this figure).
    """
    return 8 * arms * (2 + 6 * nq + 24 * nv)


def sample_times(duration, Ts: float, *, sample_bytes: int = 0) -> np.ndarray:
    """The sample grid ``k·Ts`` of a run of ``duration`` [s], checked.

    Args:
        duration: Simulated time [s].
        Ts: Control period [s].
        sample_bytes: Memory the run needs per sample (:func:`bytes_per_sample`); a run
            that cannot fit in the available memory is refused before anything is
            allocated, with the figure.
    """
    duration = real_number(duration, "duration [s]")
    if not (np.isfinite(duration) and duration > 0):
        raise SettingsError(f"duration must be finite and > 0 [s], got {duration}")
    if duration < Ts * (1 - 1e-9):
        raise SettingsError(
            f"duration {duration:g} s is shorter than one control period Ts = {Ts:g} s; "
            "give a duration of at least Ts"
        )
    n = max(1, round(duration / Ts))
    check_fits(
        float(n) * max(sample_bytes, 8),
        f"a run of {duration:g} s at Ts = {Ts:g} s ({n:.4g} samples)",
        "shorten the run or lengthen Ts, or run it in pieces (the end state of one is the "
        "q0, v0 of the next)",
    )
    return np.arange(n) * Ts


def prepare_run(
    plant,
    controller: Controller,
    reference: Reference,
    *,
    t: np.ndarray,
    Ts: float,
    q0: np.ndarray | None,
    v0: np.ndarray | None,
    A_e: np.ndarray | None,
    stacklevel: int,
) -> PreparedRun:
    """Check one run's inputs on the sample grid ``t``, evaluate its reference.

    Raises:
        SettingsError: A shape or setting is wrong, or the controller was built for
            another robot or another period.
        ReferenceTrackingError: The reference is non-finite or leaves the joint limits.

    Warns:
        ReferenceJumpWarning: ``q0`` is more than :data:`REFERENCE_JUMP_POSITION` from the
            reference's start on some joint.
    """
    check_plant(plant)
    robot = plant.robot
    n, nq, nv = t.size, robot.nq, robot.nv
    q_ref, v_ref, a_ref = reference.evaluate(t)
    if q_ref.shape != (n, nq) or v_ref.shape != (n, nv) or a_ref.shape != (n, nv):
        raise SettingsError(
            f"reference gives shapes {q_ref.shape}, {v_ref.shape}, {a_ref.shape}; robot "
            f"'{robot.name}' needs ({n}, {nq}), ({n}, {nv}), ({n}, {nv})"
        )
    _check_reference_path(robot, t, q_ref, v_ref, a_ref)
    _check_controller(controller, robot, Ts)
    if A_e is None:
        A_e = getattr(controller, "A_e", None)
    A_e = None if A_e is None else check_A_e(A_e, nv)
    q = robot.check_configuration(q_ref[0] if q0 is None else q0, "q0")
    v = np.zeros(nv) if v0 is None else robot.check_velocity_vector(v0, "v0")
    _warn_if_reference_jumps(robot, plant, q, q_ref[0], stacklevel + 1)
    _warn_if_torque_cannot_hold(plant, q, stacklevel + 1)
    return PreparedRun(Ts, t, (q_ref, v_ref, a_ref), q, v, A_e)


def run_info(
    nv: int,
    *,
    dropouts_per_joint=None,
    dropouts: int = 0,
    startup_samples: int = 0,
    batch_index: int | None = None,
) -> dict:
    """A result's ``info``: the same keys from every loop (``batch_index`` in a batch)."""
    per_joint = [0] * nv if dropouts_per_joint is None else [int(x) for x in dropouts_per_joint]
    info = {"dropouts": int(dropouts), "dropouts_per_joint": per_joint,
            "startup_samples": int(startup_samples)}  # fmt: skip
    if batch_index is not None:
        info["batch_index"] = batch_index
    return info


def first_bad(values: np.ndarray) -> np.ndarray:
    """Where ``values`` are non-finite or at least :data:`DIVERGENCE_SPEED`, elementwise."""
    return ~np.isfinite(values) | (np.abs(np.nan_to_num(values, nan=np.inf)) >= DIVERGENCE_SPEED)


def raise_diverged(
    plant,
    controller,
    time: float,
    q_last,
    values: np.ndarray,
    what: str,
    *,
    model_time=None,
    Ts: float,
    dropouts: tuple[np.ndarray, int] | None = None,
) -> None:
    """Raise the :class:`SimulationDivergedError` of a run, with its time, joint and causes.

    Args:
        plant: The run's plant.
        controller: The run's controller (its gains feed the diagnosis).
        time: When the bad value appeared [s].
        q_last: The last finite configuration ``(nq,)``.
        values: The vector that went bad (torque [N·m] or velocity [rad/s]), ``(nv,)``.
        what: What ``values`` is, for the message.
        model_time: When to read the true model; default ``time``.
        Ts: The run's control period [s].
        dropouts: Held samples per joint ``(nv,)`` and samples run, for the diagnosis.
    """
    robot = plant.robot
    bad = first_bad(values)
    index = int(np.flatnonzero(bad)[0]) if np.any(bad) else 0
    joint = robot.joint_names[index] if index < robot.nv else None
    estimator = getattr(controller, "estimator", None)
    gains = getattr(estimator, "gains", None)
    start = time if model_time is None else model_time
    recent = np.arange(max(0, round(start / Ts) - 4), round(start / Ts) + 1) * Ts
    stages = stage_times(recent, Ts / plant.substeps, plant.substeps).reshape(-1)
    slope = np.abs(plant.friction.slope(np.zeros(plant.nv)))  # the tanh terms peak at rest
    settings = getattr(controller, "settings", None)
    law = {"settings": settings} if isinstance(settings, RobustLawSettings) else {
        "A_e": getattr(controller, "A_e", None), "lam": getattr(estimator, "lam", None),
        "Ts": getattr(controller, "Ts", None), "K1": getattr(controller, "K1", None),
        "K2": getattr(controller, "K2", None),
        "kappa": None if gains is None else tuple(gains.kappa),
        "hold": getattr(estimator, "hold", "linear"),
    }  # fmt: skip
    causes = divergence_causes(
        plant.model_at(time if model_time is None else model_time),
        q_last,
        robot.joint_names,
        **law,
        disturbance=(stages, np.asarray(plant.disturbance.torque(stages), dtype=float)),
        dropouts=dropouts,
        friction_slope=slope,
        substep=Ts / plant.substeps,
    )
    raise SimulationDivergedError(
        f"simulation diverged at t = {seconds(time)} s: {what} of joint '{joint}' is "
        f"{values[index]:.4g}; likely cause: " + "; also ".join(causes),
        time=time,
        joint=joint,
        causes=causes,
    )


def _check_reference_path(robot, t, q_ref, v_ref, a_ref) -> None:
    """Refuse a reference that is non-finite or leaves the joint limits, with its first time."""
    for name, values in (("q_r", q_ref), ("q̇_r", v_ref), ("q̈_r", a_ref)):
        bad = ~np.isfinite(values)
        if np.any(bad):
            k, i = np.argwhere(bad)[0]
            raise ReferenceTrackingError(
                f"the reference is not finite: {name} = {values[k, i]} at t = {t[k]:.4f} s "
                f"(coordinate {i}); fix the reference before running"
            )
    for joint in robot.joints:
        if joint.kind == "continuous":
            continue
        theta = q_ref[:, joint.idx_q]
        outside = (theta < joint.lower - LIMIT_TOLERANCE) | (theta > joint.upper + LIMIT_TOLERANCE)
        if np.any(outside):
            k = int(np.argmax(outside))
            raise ReferenceTrackingError(
                f"the reference leaves the workspace at t = {t[k]:.4f} s: joint '{joint.name}' "
                f"at {theta[k]:.4g} is outside its limits [{joint.lower:.4g}, {joint.upper:.4g}]"
                "; shrink the reference or move its centre"
            )


def _check_controller(controller: Controller, robot, Ts: float) -> None:
    nv = getattr(controller, "nv", robot.nv)
    if nv != robot.nv:
        raise SettingsError(
            f"controller '{controller.name}' is built for {nv} joints; robot '{robot.name}' "
            f"has {robot.nv} ({', '.join(robot.joint_names)})"
        )
    period = getattr(controller, "Ts", None)  # a batch's other cases against the first's
    if period is not None and period != Ts and not np.isclose(period, Ts, rtol=1e-9, atol=0.0):
        raise SettingsError(
            f"controller '{controller.name}' was discretized for Ts = {period:g} s but the run "
            f"uses Ts = {Ts:g} s; its estimator would be wrong: build it with Ts = {Ts:g}"
        )


def _warn_if_reference_jumps(robot, plant, q, q_r0, stacklevel: int) -> None:
    offset = plant.space.difference(q_r0, q)
    k = int(np.argmax(np.abs(offset)))
    if abs(offset[k]) > REFERENCE_JUMP_POSITION:
        warnings.warn(
            f"the reference starts {abs(offset[k]):.4g} rad (or m) away from the initial "
            f"state on joint '{robot.joint_names[k]}' (q0 ⊖ q_r(0) = "
            f"{np.round(offset, 4).tolist()}, warning above {REFERENCE_JUMP_POSITION:g}); the "
            "run starts with a step of that size: start the reference at q0, or blend into it",
            ReferenceJumpWarning,
            stacklevel=stacklevel + 1,
        )


def _warn_if_torque_cannot_hold(plant, q, stacklevel: int) -> None:
    """Warn when a torque limit is below the gravity torque at the start (the arm falls)."""
    import pinocchio as pin

    limits = np.asarray(plant.torque_limits, dtype=float)
    if np.all(np.isinf(limits)):
        return
    model = plant.model_at(0.0)
    gravity = pin.computeGeneralizedGravity(model, model.createData(), q)
    short = np.abs(gravity) > limits
    if np.any(short):
        k = int(np.flatnonzero(short)[np.argmax(np.abs(gravity[short]) / limits[short])])
        warnings.warn(
            f"the torque limit of joint '{plant.robot.joint_names[k]}', {limits[k]:.4g} N·m "
            f"(or N), cannot hold the arm against gravity at the start, which needs "
            f"{abs(gravity[k]):.4g}: the arm will fall whatever the controller does; raise "
            "torque_limits or start where gravity is within them",
            TorqueLimitWarning,
            stacklevel=stacklevel + 1,
        )


def warn_if_limits_left(robot, t: np.ndarray, Q: np.ndarray, stacklevel: int) -> None:
    """Warn when the true configurations ``Q`` ``(N, nq)`` leave a joint's limits.

    Checked once after the run (not in the loop), with :data:`LIMIT_WARNING_MARGIN`; the
    warning names the joint, the first time and the farthest excursion.
    """
    for joint in robot.joints:
        if not (np.isfinite(joint.lower) and np.isfinite(joint.upper)):
            continue
        theta = Q[:, joint.idx_q]
        excess = np.maximum(joint.lower - theta, theta - joint.upper)
        outside = excess > LIMIT_WARNING_MARGIN
        if not np.any(outside):
            continue
        k = int(np.argmax(outside))
        worst = int(np.nanargmax(excess))
        warnings.warn(
            f"joint '{joint.name}' left its limits [{joint.lower:.4g}, {joint.upper:.4g}] by "
            f"more than {LIMIT_WARNING_MARGIN:g} at t = {t[k]:.4f} s (q = {theta[k]:.4g}; "
            f"farthest {theta[worst]:.4g} at t = {t[worst]:.4f} s): the plant has no end "
            "stops unless Plant(hard_stops=True); the run is not physical past a real arm's "
            "stops",
            JointLimitWarning,
            stacklevel=stacklevel + 1,
        )
        return
