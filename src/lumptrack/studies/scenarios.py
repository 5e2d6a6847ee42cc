"""Ready-made experiments: the uncertain plant, the reference and the controller settings.

:func:`arm_tracking_scenario` builds, for any arm, a joint-space tracking task with the
kinds of uncertainty the paper lumps into η (friction, a disturbance and a mass error),
each scaled to the size of the joint so that a 4 g wrist and a 12 kg shoulder see
comparable trouble. The numbers and their reasons:

- *torque scale* of joint i: ``s_i = |G_i(home)| + M_ii(home) · 10 rad/s²`` of the
  nominal model [N·m] (what holding the arm and a brisk move cost);
- viscous friction ``B_ν,i = 2 s⁻¹ · M_ii(home)`` (the joint's speed decays at 2 1/s);
  Coulomb and Stribeck terms of ``0.1 s_i`` each with the paper's literal sharpness;
- disturbance ``0.5 s_i sin(t + φ_i)``, phases spread over the joints;
- reference (``reference="sinusoid"``): each joint ``0.3 rad`` (``0.02 m`` if prismatic)
  of two sinusoids about the home pose, clipped inside the joint limits;
- reference (``reference="duffing"``): each joint a copy of the Duffing signal y1, twice
  as fast (time scale 2), shifted in time by 2π i / n and scaled so its largest excursion
  is the same amplitude (at most 90 % of the room to the nearer limit)
  (:class:`~lumptrack.references.trajectories.DuffingJointReference`);
- A_e: ``diag(M⁻¹(home))`` of the *nominal* URDF — the true plant is never consulted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from lumptrack._compat import _UNSET, deprecated
from lumptrack.control.controllers import (
    RobustTrackingController,
    TrackingGains,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import SettingsError
from lumptrack.model.robots import Robot
from lumptrack.references.trajectories import (
    DuffingJointReference,
    Reference,
    SinusoidalJointReference,
)
from lumptrack.sim.disturbances import SinusoidalDisturbance
from lumptrack.sim.friction import PAPER_OMEGA1, PAPER_OMEGA2, JointFriction
from lumptrack.sim.plant import Plant, perturbed_model

REFERENCE_ACCELERATION = 10.0  # [rad/s²] used for the torque scale
REFERENCES = ("sinusoid", "duffing")
DUFFING_TIME_SCALE = 2.0  # Duffing time per second of reference
ROBOT_MATRIX = ("rr", "ur3", "ur5", "ur10", "panda", "kinova", "xarm7", "z1", "so101")
"""The arms every scaling study runs on: the paper's RR and eight from example-robot-data."""


@dataclass(frozen=True, eq=False)
class ArmScenario:
    """A tracking experiment on one arm.

    Attributes:
        robot: Nominal robot (what the controller designer has).
        plant: True plant (mass error, friction, disturbance).
        reference: Joint-space reference.
        A_e: Diagonal estimate of M⁻¹ from the nominal model [1/(kg·m²)], ``(nv, nv)``.
        estimator_gains: λ and κ.
        tracking_gains: K1, K2.
        Ts: Control period [s].
    """

    robot: Robot
    plant: Plant
    reference: Reference
    A_e: np.ndarray
    estimator_gains: EstimatorGains
    tracking_gains: TrackingGains
    Ts: float

    def robust(self, *, name: str = "robust") -> RobustTrackingController:
        """The robust controller with the scenario's settings."""
        return RobustTrackingController(
            self.robot,
            A_e=self.A_e,
            estimator_gains=self.estimator_gains,
            tracking_gains=self.tracking_gains,
            Ts=self.Ts,
            name=name,
        )


def torque_scale(robot: Robot, q: np.ndarray | None = None) -> np.ndarray:
    """Per-joint torque scale ``|G(q)| + diag M(q) · 10 rad/s²`` of the nominal model [N·m]."""
    q = robot.home() if q is None else q
    model = robot.model
    data = model.createData()
    M = pin.crba(model, data, q)
    gravity = pin.computeGeneralizedGravity(model, data, q)
    return np.abs(gravity) + np.diag(M) * REFERENCE_ACCELERATION


def arm_tracking_scenario(
    robot: Robot,
    *,
    mass_scale: float = 1.2,
    lam: float = 400.0,
    omega_c: float = 10.0,
    Ts: float = 1e-3,
    substeps: int = 2,
    amplitude: float = 0.3,
    reference: str = "sinusoid",
    duration: float = 60.0,
    friction_scale: float = 1.0,
    mass_error=_UNSET,
) -> ArmScenario:
    """The standard joint-space tracking experiment for any arm (see module docstring).

    Args:
        robot: The nominal robot.
        mass_scale: True masses and inertias relative to the nominal (1.2: 20 % heavier).
        lam: Estimator gain λ [rad/s], all joints.
        omega_c: Tracking bandwidth ω_c [rad/s] (K1 = ω_c², K2 = 2 ω_c).
        Ts: Control period [s].
        substeps: Plant RK4 steps per period.
        amplitude: Reference amplitude of revolute joints [rad].
        reference: ``"sinusoid"`` or ``"duffing"`` (see module docstring).
        duration: Horizon the Duffing reference is built for [s].
        friction_scale: Factor on every friction coefficient of the true plant (≥ 0).
        mass_error: Deprecated: ``mass_scale = 1 + mass_error``.
    """
    if mass_error is not _UNSET:
        deprecated("arm_tracking_scenario(mass_error=e) is now arm_tracking_scenario("
                   "mass_scale=1 + e)")  # fmt: skip
        mass_scale = 1.0 + float(mass_error)
    if reference not in REFERENCES:
        raise SettingsError(f"reference must be one of {REFERENCES}, got {reference!r}")
    if not (np.isfinite(friction_scale) and friction_scale >= 0):
        raise SettingsError(f"friction_scale must be finite and ≥ 0, got {friction_scale}")
    q_home = robot.home()
    model = robot.model
    M = pin.crba(model, model.createData(), q_home)
    scale = torque_scale(robot, q_home)
    nv = robot.nv
    friction = JointFriction(
        viscous=friction_scale * 2.0 * np.diag(M),
        coulomb=friction_scale * 0.1 * scale,
        coulomb_sharpness=PAPER_OMEGA1,
        stribeck=friction_scale * 0.1 * scale,
        stribeck_sharpness=PAPER_OMEGA2,
    )
    phases = np.linspace(0.0, np.pi, nv, endpoint=False)
    disturbance = SinusoidalDisturbance(amplitude=0.5 * scale, frequency=1.0, phase=phases)
    plant = Plant(
        robot,
        model=perturbed_model(robot, mass_scale=mass_scale),
        friction=friction,
        disturbance=disturbance,
        substeps=substeps,
    )
    prismatic = np.array([j.kind == "prismatic" for j in robot.joints])
    amp = np.where(prismatic, 0.02, amplitude)
    room = np.minimum(robot.home_theta - robot.lower_limits, robot.upper_limits - robot.home_theta)
    if reference == "duffing":
        path: Reference = DuffingJointReference(
            robot,
            amplitude=amp,
            duration=duration,
            time_scale=DUFFING_TIME_SCALE,
            center=robot.home_theta,
        )
    else:
        amp = np.minimum(amp, 0.45 * room)  # two components, each below half the room
        path = SinusoidalJointReference(
            robot,
            np.stack([0.6 * amp, 0.4 * amp]),
            np.stack([np.full(nv, 1.3), np.full(nv, 2.9)]),
            phases=np.stack([phases, 2 * phases]),
            center=robot.home_theta,
        )
    return ArmScenario(
        robot=robot,
        plant=plant,
        reference=path,
        A_e=nominal_diagonal_A_e(model, q_home),
        estimator_gains=EstimatorGains(lam),
        tracking_gains=TrackingGains.from_bandwidth(omega_c),
        Ts=Ts,
    )
