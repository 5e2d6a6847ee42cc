"""Tracking, estimation and effort metrics of a :class:`~lumptrack.sim.simulate.SimulationResult`.

All metrics except the peaks skip an initial transient window; the estimation metrics
are ``None`` for controllers that keep no estimate.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin

from lumptrack.errors import SettingsError
from lumptrack.model._configuration import ConfigurationSpace
from lumptrack.model.robots import Robot
from lumptrack.sim.simulate import SimulationResult


@dataclass(frozen=True)
class TrackingMetrics:
    """Summary of one run after the transient.

    Attributes:
        rms_joint_error: RMS of q ⊖ q_r per joint [rad or m], ``(nv,)``.
        max_joint_error: Max of |q ⊖ q_r| per joint [rad or m], ``(nv,)``.
        rms_ee_error: RMS end-effector position error [m].
        max_ee_error: Max end-effector position error [m].
        rms_velocity_error: RMS of v̂ − v per joint [rad/s], or ``None``.
        rms_eta_error: RMS of η̂ − η per joint [rad/s²], or ``None``.
        rms_torque: RMS applied torque per joint [N·m], ``(nv,)``.
        peak_torque: Max |τ| per joint over the whole run [N·m], ``(nv,)``.
        transient: Window skipped [s].
    """

    rms_joint_error: np.ndarray
    max_joint_error: np.ndarray
    rms_ee_error: float
    max_ee_error: float
    rms_velocity_error: np.ndarray | None
    rms_eta_error: np.ndarray | None
    rms_torque: np.ndarray
    peak_torque: np.ndarray
    transient: float

    def as_dict(self) -> dict:
        """JSON-friendly dictionary (arrays as lists)."""
        return {
            k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(self).items()
        }


def joint_errors(result: SimulationResult, robot: Robot) -> np.ndarray:
    """Q ⊖ q_r at every sample [rad or m], ``(N, nv)`` (``pin.difference`` on the manifold)."""
    space = ConfigurationSpace(robot.model)
    if space.is_vector_space:
        return result.q - result.q_ref
    return np.array([space.difference(r, q) for q, r in zip(result.q, result.q_ref, strict=True)])


def frame_positions(robot: Robot, q: np.ndarray, frame: str | None = None) -> np.ndarray:
    """World positions [m] of a frame along a path of configurations ``(N, nq)`` → ``(N, 3)``."""
    model = robot.model
    data = model.createData()
    frame_id = robot.frame_id(frame or robot.end_effector)
    out = np.empty((len(q), 3))
    for i, qi in enumerate(q):
        pin.forwardKinematics(model, data, qi)
        out[i] = pin.updateFramePlacement(model, data, frame_id).translation
    return out


def _rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=0))


def tracking_metrics(
    result: SimulationResult, robot: Robot, *, transient: float = 2.0, frame: str | None = None
) -> TrackingMetrics:
    """Metrics of a run.

    Args:
        result: The run.
        robot: The nominal robot (its kinematics give the end-effector error).
        transient: Initial window skipped by the RMS and max errors [s], ≥ 0 and shorter
            than the run.
        frame: Frame for the Cartesian error; default the robot's end effector.

    Examples:
        >>> import lumptrack as lt
        >>> from lumptrack.studies.scenarios import arm_tracking_scenario
        >>> s = arm_tracking_scenario(lt.load_robot("rr"))
        >>> result = lt.simulate(s.plant, s.robust(), s.reference, duration=0.5, Ts=s.Ts)
        >>> metrics = lt.tracking_metrics(result, s.robot, transient=0.2)
        >>> bool(metrics.rms_ee_error < 0.01)  # [m]
        True
    """
    if not (np.isfinite(transient) and 0 <= transient < result.t[-1] + result.Ts):
        raise SettingsError(
            f"transient must be ≥ 0 and shorter than the run ({result.t[-1] + result.Ts:g} s), "
            f"got {transient}"
        )
    keep = result.t >= transient - 1e-12
    err = joint_errors(result, robot)[keep]
    ee = frame_positions(robot, result.q[keep], frame) - frame_positions(
        robot, result.q_ref[keep], frame
    )
    ee_norm = np.linalg.norm(ee, axis=1)
    has_v = np.all(np.isfinite(result.v_hat[keep]))
    has_eta = np.all(np.isfinite(result.eta_hat[keep])) and np.all(np.isfinite(result.eta[keep]))
    return TrackingMetrics(
        rms_joint_error=_rms(err),
        max_joint_error=np.max(np.abs(err), axis=0),
        rms_ee_error=float(np.sqrt(np.mean(ee_norm**2))),
        max_ee_error=float(np.max(ee_norm)),
        rms_velocity_error=_rms(result.v_hat[keep] - result.v[keep]) if has_v else None,
        rms_eta_error=_rms(result.eta_hat[keep] - result.eta[keep]) if has_eta else None,
        rms_torque=_rms(result.tau[keep]),
        peak_torque=np.max(np.abs(result.tau), axis=0),
        transient=float(transient),
    )
