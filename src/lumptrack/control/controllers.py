r"""Tracking controllers: the paper's robust law and the baselines it is compared with.

Every controller is called once per control period the way a real robot calls it::

    tau = controller.update(t, y, reference_sample, applied_torque=tau_applied_last)

``y`` is the measured configuration, ``reference_sample`` the reference ``(q_r, q̇_r, q̈_r)``
at ``t`` and ``applied_torque`` the torque the actuators really applied over the previous
period (after saturation), so the estimator is fed what the plant felt.

The robust law (paper eq. 11 / 22–23; ``docs/theory/control-law.md``) is

.. math::

    \tau = A_e^{-1}\bigl(-\hat\eta + \ddot q_r + \nu\bigr), \qquad
    \nu = -K_1 (y \ominus q_r) - K_2 (\hat z_2 - \dot q_r)

with a constant estimate :math:`A_e` of :math:`M^{-1}`; no nominal model is used.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from lumptrack import _kernels as kernels
from lumptrack._compat import deprecated, missing, positional_settings
from lumptrack._numbers import real_array
from lumptrack.control.estimator import (
    MEASUREMENT_HOLDS,
    EstimatorGains,
    HighGainEstimator,
    check_period,
)
from lumptrack.errors import (
    BadReferenceError,
    ControllerStateError,
    ControlPeriodWarning,
    ControlTimingError,
    MeasurementError,
    SafetyTripError,
    SettingsError,
)
from lumptrack.model.configuration import ConfigurationSpace
from lumptrack.model.mimic import inverse_mass_matrix
from lumptrack.model.robots import Robot


class ReferenceSample(NamedTuple):
    """The reference at one instant.

    Attributes:
        q: Reference configuration, ``(nq,)``.
        v: Reference velocity [rad/s], ``(nv,)``.
        a: Reference acceleration [rad/s²], ``(nv,)``.
    """

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray


class TrueState(NamedTuple):
    """The plant's true state, given only to controllers that declare they need it."""

    q: np.ndarray
    v: np.ndarray


@dataclass(frozen=True)
class TrackingGains:
    """PD gains of the tracking error dynamics ë + K2 ė + K1 e = 0.

    Attributes:
        K1: Position gain per joint [1/s²], shape ``(nv,)`` or scalar.
        K2: Velocity gain per joint [1/s], shape ``(nv,)`` or scalar.
    """

    K1: np.ndarray
    K2: np.ndarray

    def __post_init__(self):
        for name in ("K1", "K2"):
            value = np.atleast_1d(real_array(getattr(self, name), f"tracking gain {name}"))
            if value.ndim != 1 or not np.all(np.isfinite(value)) or np.any(value <= 0):
                raise SettingsError(f"tracking gain {name} must be finite and > 0, got {value}")
            object.__setattr__(self, name, value)

    @classmethod
    def from_bandwidth(cls, omega_c: float | np.ndarray) -> TrackingGains:
        """Critically damped gains K1 = ω_c², K2 = 2 ω_c for bandwidth ω_c [rad/s]."""
        omega = np.atleast_1d(real_array(omega_c, "closed-loop bandwidth ω_c"))
        if not np.all(np.isfinite(omega)) or np.any(omega <= 0):
            raise SettingsError(f"closed-loop bandwidth ω_c must be > 0 [rad/s], got {omega}")
        return cls(K1=omega**2, K2=2.0 * omega)

    def for_joints(self, nv: int) -> tuple[np.ndarray, np.ndarray]:
        """(K1, K2) as arrays of shape ``(nv,)``."""
        out = []
        for name, value in (("K1", self.K1), ("K2", self.K2)):
            if value.size == 1:
                value = np.full(nv, value[0])
            elif value.size != nv:
                raise SettingsError(f"{name} has {value.size} entries for {nv} joints")
            out.append(value)
        return out[0], out[1]


def check_A_e(A_e: np.ndarray, nv: int) -> np.ndarray:
    """Validate a constant estimate of the inverse inertia M⁻¹.

    Args:
        A_e: ``(nv, nv)`` matrix, or ``(nv,)`` for a diagonal.
        nv: Number of joints.

    Returns:
        ``A_e`` as an ``(nv, nv)`` float array.

    Raises:
        SettingsError: Wrong shape, non-finite, or (numerically) singular.
    """
    A_e = real_array(A_e, "A_e")
    if A_e.shape == (nv,):
        A_e = np.diag(A_e)
    if A_e.shape != (nv, nv):
        raise SettingsError(
            f"A_e must be an ({nv}, {nv}) matrix (or {nv} diagonal entries), got shape {A_e.shape}"
        )
    if not np.all(np.isfinite(A_e)):
        raise SettingsError(f"A_e must be finite, got {A_e}")
    diagonal = np.diag(A_e)
    if np.any(diagonal <= 0):
        k = int(np.argmax(diagonal <= 0))
        raise SettingsError(
            f"A_e[{k}, {k}] = {diagonal[k]:g} is not > 0, but every diagonal entry of M⁻¹ is "
            "positive (M is positive definite): this A_e can never be sign-consistent with "
            "M⁻¹; give positive diagonal entries"
        )
    cond = np.linalg.cond(A_e)
    if not np.isfinite(cond) or cond > 1e12:
        raise SettingsError(
            f"A_e is singular (condition number {cond:.3g}); the law needs A_e⁻¹: give an "
            "invertible estimate of M⁻¹, e.g. positive_diagonal_A_e(...)"
        )
    return A_e


def positive_diagonal_A_e(values: np.ndarray) -> np.ndarray:
    """A diagonal A_e from positive entries [1/(kg·m²)], the common choice for arms."""
    values = np.atleast_1d(np.asarray(values, dtype=float))
    if values.ndim != 1 or not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise SettingsError(f"diagonal entries of A_e must be finite and > 0, got {values}")
    return np.diag(values)


def nominal_diagonal_A_e(model: Robot | pin.Model, q: np.ndarray | None = None) -> np.ndarray:
    """Positive diagonal A_e = diag(M⁻¹(q)) of a *nominal* model at configuration ``q``.

    The diagonal of the inverse of a positive definite matrix is positive, so the result
    is always a valid positive diagonal A_e; it is sign-consistent with M⁻¹ on the
    diagonal. Use the nominal URDF, never the true plant, to stay honest.

    Args:
        model: The nominal model: a :class:`Robot` (its URDF model) or a ``pin.Model``.
        q: Configuration ``(nq,)``; default the robot's home pose (a Robot only).
    """
    if isinstance(model, Robot):
        model, q = model.model, model.home() if q is None else q
    elif q is None:
        raise SettingsError("nominal_diagonal_A_e(pin.Model, q) needs the configuration q")
    data = model.createData()
    Minv = inverse_mass_matrix(model, data, q)  # also for a model with mimic joints
    return np.diag(np.diag(Minv).copy())


class Controller(ABC):
    """A sampled tracking controller for ``nv`` joints.

    Attributes:
        name: Short name used in tables and file names.
        nv: Number of joints.
        requires_true_state: When true the simulator passes ``true_state``.
        runs_compiled: When true the simulator may run the controller's law inside its
            compiled loop instead of calling :meth:`update` (the robust law declares it).
            A subclass that overrides :meth:`update` loses it automatically, unless it
            sets it again itself.
    """

    name: str = "controller"
    requires_true_state: bool = False
    runs_compiled: bool = False
    nv: int

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "update" in cls.__dict__ and "runs_compiled" not in cls.__dict__:
            cls.runs_compiled = False  # a changed update is not the compiled law any more

    @abstractmethod
    def update(
        self,
        t: float,
        y: np.ndarray,
        reference: ReferenceSample,
        *,
        applied_torque: np.ndarray | None = None,
        true_state: TrueState | None = None,
    ) -> np.ndarray:
        """Torque command [N·m], shape ``(nv,)``, for the period starting at ``t`` [s]."""

    def reset(self) -> None:  # noqa: B027 - optional hook, stateless controllers keep it
        """Forget the past; the next :meth:`update` starts afresh."""

    @property
    def velocity_estimate(self) -> np.ndarray | None:
        """Velocity the controller used [rad/s], or ``None`` if it uses none."""
        return None

    @property
    def eta_estimate(self) -> np.ndarray | None:
        """η̂ the controller used [rad/s²], or ``None`` if it has no estimate."""
        return None


def _check_reference(reference: ReferenceSample, nq: int, nv: int) -> None:
    q, v, a = reference
    if np.shape(q) != (nq,) or np.shape(v) != (nv,) or np.shape(a) != (nv,):
        raise SettingsError(
            f"reference sample must have q of shape ({nq},) and v, a of shape ({nv},), "
            f"got {np.shape(q)}, {np.shape(v)}, {np.shape(a)}"
        )


@dataclass(frozen=True)
class EstimateLimits:
    """Bounds on the estimates the robust law uses (anti-peaking).

    See ``docs/theory/estimator.md``.

    The estimator itself runs unclipped; only the ẑ2 and η̂ fed to the law are
    saturated, so a high-gain transient (peaking) cannot reach the motors.

    Attributes:
        velocity: Bound on |ẑ2| per joint [rad/s], ``(nv,)``; ``inf`` for none.
        eta: Bound on |η̂| per joint [rad/s²], ``(nv,)``; ``inf`` for none.
    """

    velocity: np.ndarray
    eta: np.ndarray

    def __post_init__(self):
        for name in ("velocity", "eta"):
            value = np.atleast_1d(np.asarray(getattr(self, name), dtype=float))
            if value.ndim != 1 or np.any(np.isnan(value)) or np.any(value <= 0):
                raise SettingsError(
                    f"estimate limit {name} must be > 0 per joint (inf for none), got {value}"
                )
            object.__setattr__(self, name, value)

    def for_joints(self, nv: int) -> tuple[np.ndarray, np.ndarray]:
        """(velocity, eta) bounds as arrays of shape ``(nv,)``."""
        out = []
        for name in ("velocity", "eta"):
            value = getattr(self, name)
            if value.size not in (1, nv):
                raise SettingsError(
                    f"estimate limit {name} has {value.size} entries for {nv} joints"
                )
            out.append(np.broadcast_to(value, (nv,)).copy())
        return out[0], out[1]

    @classmethod
    def from_limits(
        cls,
        robot: Robot,
        A_e: np.ndarray,
        *,
        torque_limits: np.ndarray | None = None,
        velocity_limits: np.ndarray | None = None,
        velocity_margin: float = 1.5,
        eta_margin: float = 1.0,
    ) -> EstimateLimits:
        """Defaults from the actuator limits.

        ``|ẑ2_k| ≤ velocity_margin · v_max,k`` (the joint cannot be faster than its limit)
        and ``|η̂_k| ≤ eta_margin · (|A_e| τ_max)_k``: an η̂ beyond the acceleration that
        the whole torque range accounts for could only drive the law into saturation.

        Args:
            robot: The robot; its URDF velocity and effort limits are the defaults.
            A_e: The controller's A_e, ``(nv, nv)`` or ``(nv,)``.
            torque_limits: τ_max [N·m], ``(nv,)``; default the model's effort limits.
            velocity_limits: v_max [rad/s], ``(nv,)``; default the model's.
            velocity_margin: Factor on v_max, ≥ 1.
            eta_margin: Factor on the η̂ bound, > 0.

        A limit that is not given (0 or inf in the URDF) leaves that estimate unclipped.
        """
        model = robot_model("EstimateLimits.from_limits", robot)
        nv = model.nv
        A_e = check_A_e(A_e, nv)
        if not (velocity_margin >= 1.0 and eta_margin > 0):
            raise SettingsError(
                f"velocity_margin must be ≥ 1 and eta_margin > 0, got {velocity_margin}, "
                f"{eta_margin}"
            )
        tau = model.effortLimit if torque_limits is None else torque_limits
        vel = model.velocityLimit if velocity_limits is None else velocity_limits
        tau = np.broadcast_to(np.asarray(tau, dtype=float), (nv,))
        vel = np.broadcast_to(np.asarray(vel, dtype=float), (nv,))
        tau = np.where(tau > 0, tau, np.inf)
        vel = np.where(vel > 0, vel, np.inf)
        with np.errstate(invalid="ignore"):
            eta = np.abs(A_e) @ tau  # inf where any contributing limit is missing
        eta = np.where(np.isnan(eta), np.inf, eta)
        return cls(velocity=velocity_margin * vel, eta=eta_margin * eta)


JUMP_ACCELERATION_MARGIN = 2.0
"""Default factor of :meth:`SampleGuard.from_robot` on the torque range's acceleration."""


@dataclass(frozen=True)
class SampleGuard:
    """What the robust controller does with a measurement it cannot believe.

    The rule, per joint and per sample: the estimator predicts the sample from its own
    state, ``ŷ = ẑ1 ⊕ (ẑ2 dt + ½ (η̂ + A_e τ) dt²)``. A sample that is not finite, or
    differs from ``ŷ`` by more than ``jump_speed · T + ½ jump_acceleration · T²`` (``T``
    the time since that joint's last good sample, at least one period) is a *bad sample*:
    no physical motion within ``T`` can explain it. The prediction's error over ``T`` is
    its velocity error times ``T`` plus its acceleration error times ``T²/2``; the first
    term is bounded by ``jump_speed`` (the estimate's velocity error stays below it when
    the joint's speed does), the second by ``jump_acceleration`` (what the torque range
    can do to the joint, against what the estimate assumed). Without the second term a
    joint that truly moves faster than ``jump_speed`` for a while (an untuned start that
    lets a heavy joint fall) is taken for a broken encoder: coasting on its prediction,
    the estimate falls further behind each period. A bad sample is replaced by ``ŷ``
    (the estimator runs on its own prediction) and counted; the first good sample ends
    the run of bad ones. ``max_consecutive`` bad samples in a row on one joint raise
    :class:`~lumptrack.errors.MeasurementError`: the robot should stop.

    Attributes:
        jump_speed: Per joint [rad/s or m/s], ``(nv,)`` or scalar; ``inf`` checks only
            finiteness.
        max_consecutive: Bad samples in a row that end in the error, ≥ 1.
        jump_acceleration: Per joint [rad/s² or m/s²], ``(nv,)`` or scalar, ≥ 0; 0 (the
            default) for a check on the speed alone.
    """

    jump_speed: np.ndarray = np.inf
    max_consecutive: int = 20
    jump_acceleration: np.ndarray = 0.0

    def __post_init__(self):
        speed = np.atleast_1d(np.asarray(self.jump_speed, dtype=float))
        if speed.ndim != 1 or np.any(np.isnan(speed)) or np.any(speed <= 0):
            raise SettingsError(
                f"jump_speed must be > 0 per joint [rad/s] (inf for no jump check), got {speed}"
            )
        acceleration = np.atleast_1d(real_array(self.jump_acceleration, "jump_acceleration"))
        acceleration = acceleration.astype(float)
        if acceleration.ndim != 1 or not np.all(np.isfinite(acceleration) & (acceleration >= 0)):
            raise SettingsError(
                f"jump_acceleration must be finite and ≥ 0 per joint [rad/s²] (0 for none), "
                f"got {acceleration}"
            )
        object.__setattr__(self, "jump_acceleration", acceleration)
        count = self.max_consecutive
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
            raise SettingsError(f"max_consecutive must be an integer ≥ 1, got {count!r}")
        object.__setattr__(self, "jump_speed", speed)
        object.__setattr__(self, "max_consecutive", int(count))

    @classmethod
    def from_robot(
        cls,
        robot: Robot | pin.Model,
        *,
        margin: float = 2.0,
        max_consecutive: int = 20,
        acceleration_margin: float = JUMP_ACCELERATION_MARGIN,
    ) -> SampleGuard:
        """The guard from the description's velocity and effort limits.

        ``jump_speed = margin ×`` the URDF velocity limits (no jump check without one).

        ``jump_acceleration = acceleration_margin × |M⁻¹(q_0)| τ_max`` per joint
        (:func:`torque_range_acceleration`): the acceleration the whole torque range gives
        the joint at the neutral configuration by the description's inertia (``|·|``
        entrywise, so every joint's torque adds up). It bounds the true acceleration and
        the one the estimate predicts (η̂ + A_e τ); their difference, the prediction's
        acceleration error, is within twice it (the default margin), up to the inertia's
        change away from ``q_0``. A joint whose sum needs a missing effort limit gets 0
        (the speed alone).

        Args:
            robot: The robot (or its Pinocchio model).
            margin: Factor on the velocity limits, ≥ 1 (the estimate's own velocity error
                and the joint's acceleration within the period need room).
            max_consecutive: See the class.
            acceleration_margin: Factor on the torque range's acceleration, ≥ 0 (0: the
                speed alone, the check before it had an acceleration term).
        """
        if not (np.isfinite(margin) and margin >= 1.0):
            raise SettingsError(f"margin must be finite and ≥ 1, got {margin}")
        if not (np.isfinite(acceleration_margin) and acceleration_margin >= 0.0):
            raise SettingsError(
                f"acceleration_margin must be finite and ≥ 0, got {acceleration_margin}"
            )
        model = robot.model if isinstance(robot, Robot) else robot
        limit = np.asarray(model.velocityLimit, dtype=float)
        speed = np.where(np.isfinite(limit) & (limit > 0), margin * limit, np.inf)
        return cls(
            jump_speed=speed, max_consecutive=max_consecutive,
            jump_acceleration=acceleration_margin * torque_range_acceleration(model),
        )  # fmt: skip

    def for_joints(self, nv: int) -> np.ndarray:
        """``jump_speed`` as ``(nv,)``."""
        if self.jump_speed.size not in (1, nv):
            raise SettingsError(f"jump_speed has {self.jump_speed.size} entries for {nv} joints")
        return np.broadcast_to(self.jump_speed, (nv,)).copy()

    def acceleration_for_joints(self, nv: int) -> np.ndarray:
        """``jump_acceleration`` as ``(nv,)``."""
        if self.jump_acceleration.size not in (1, nv):
            raise SettingsError(
                f"jump_acceleration has {self.jump_acceleration.size} entries for {nv} joints"
            )
        return np.broadcast_to(self.jump_acceleration, (nv,)).copy()


def torque_range_acceleration(model: pin.Model) -> np.ndarray:
    """``|M⁻¹(q_0)| τ_max`` per joint [rad/s² or m/s²] at the neutral configuration ``q_0``.

    0 where an effort limit it needs is missing (zero, negative or not finite).

    Args:
        model: The Pinocchio model.
    """
    effort = np.asarray(model.effortLimit, dtype=float)
    known = np.isfinite(effort) & (effort > 0)
    M_inv = np.abs(inverse_mass_matrix(model, model.createData(), pin.neutral(model)))
    reach = M_inv @ np.where(known, effort, 0.0)
    needs_unknown = (M_inv > 0) @ (~known).astype(float) > 0
    return np.where(needs_unknown, 0.0, reach)


@dataclass(frozen=True)
class CommandLimits:
    """Limits on the robust law's torque command, applied inside the law.

    Every update limits the law's torque first by rate, then by size (see
    ``docs/design/the-law.md``): ``τ ← clip(τ, τ_last − rate·dt, τ_last + rate·dt)``,
    then ``τ ← clip(τ, −torque, torque)``, where ``τ_last`` is the last command and
    ``dt`` the measured period. The first command after a (re)start is only clipped by
    size (the torque the drives held before is unknown; :meth:`RobustTrackingController.activate`
    takes over without a jump). The estimator is fed the torque actually applied (the
    anti-windup): η̂ does not absorb the clipping.

    Attributes:
        torque: Bound on ``|τ|`` per joint [N·m], ``(nv,)`` or scalar; ``inf`` for none.
        rate: Bound on ``|dτ/dt|`` per joint [N·m/s], ``(nv,)`` or scalar; ``inf`` for
            none (the default: a description states no torque rate, and a rate limit
            adds a lag inside the loop that the gain window does not account for, so it
            must be chosen for the drive).
        anti_windup: Feed the estimator the applied torque (True, always on a robot);
            False feeds it the law's torque before the limits, so η̂ absorbs the
            clipping — kept only to show what the anti-windup buys.
    """

    torque: np.ndarray = np.inf
    rate: np.ndarray = np.inf
    anti_windup: bool = True

    def __post_init__(self):
        for name, unit in (("torque", "N·m"), ("rate", "N·m/s")):
            value = np.atleast_1d(real_array(getattr(self, name), f"command limit {name}"))
            if value.ndim != 1 or np.any(np.isnan(value)) or np.any(value <= 0):
                raise SettingsError(
                    f"command limit {name} must be > 0 per joint [{unit}] (inf for none), "
                    f"got {value}"
                )
            object.__setattr__(self, name, value)
        if not isinstance(self.anti_windup, (bool, np.bool_)):
            raise SettingsError(f"anti_windup must be True or False, got {self.anti_windup!r}")
        object.__setattr__(self, "anti_windup", bool(self.anti_windup))

    @classmethod
    def from_robot(
        cls, robot: Robot, *, rate: float | np.ndarray = np.inf, margin: float = 1.0
    ) -> CommandLimits:
        """``torque = margin ×`` the description's effort limits, ``rate`` as given.

        A joint whose effort limit is missing, zero or not finite gets no torque limit
        (``inf``): a description that states none cannot be guessed from. Pass
        ``CommandLimits(torque=...)`` to bound such a joint.

        Args:
            robot: The robot (its description's effort limits).
            rate: Torque-rate bound [N·m/s], scalar or ``(nv,)``; inf for none.
            margin: Factor on the effort limits, > 0.
        """
        if not (np.isfinite(margin) and margin > 0):
            raise SettingsError(f"margin must be finite and > 0, got {margin}")
        model = robot.model if isinstance(robot, Robot) else robot
        effort = np.asarray(model.effortLimit, dtype=float)
        torque = np.where(np.isfinite(effort) & (effort > 0), margin * effort, np.inf)
        return cls(torque=torque, rate=rate)

    def for_joints(self, nv: int) -> tuple[np.ndarray, np.ndarray]:
        """(torque, rate) as arrays of shape ``(nv,)``."""
        out = []
        for name in ("torque", "rate"):
            value = getattr(self, name)
            if value.size not in (1, nv):
                raise SettingsError(
                    f"command limit {name} has {value.size} entries for {nv} joints"
                )
            out.append(np.broadcast_to(value, (nv,)).copy())
        return out[0], out[1]

    @property
    def off(self) -> bool:
        """Whether no limit is set (and the anti-windup is on)."""
        return bool(np.all(np.isinf(self.torque)) and np.all(np.isinf(self.rate)))


class TripReason(enum.IntEnum):
    """Why the safety monitor tripped, in the order its checks run.

    The exported C numbers its ``<PREFIX>_TRIP_*`` reasons alike (the kernel's
    ``lumptrack._kernels.TRIP_*``).
    """

    NONE = kernels.TRIP_NONE
    REFERENCE_OUT_OF_LIMITS = kernels.TRIP_REFERENCE
    """The reference position left ``reference_bounds`` [rad or m]."""
    NO_GOOD_SAMPLE = kernels.TRIP_NO_GOOD_SAMPLE
    """No good sample of the joint for longer than ``no_good_sample`` [s]."""
    BAD_SAMPLE_RUN = kernels.TRIP_BAD_SAMPLE_RUN
    """The sample guard's ``max_consecutive`` bad samples in a row (value and bound: counts)."""
    POSITION_OUT_OF_BOUNDS = kernels.TRIP_POSITION
    """The sample's position left ``position_bounds`` [rad or m]."""
    FOLLOWING_ERROR = kernels.TRIP_FOLLOWING
    """``|y ⊖ q_r|`` beyond ``following_error`` [rad or m]."""
    VELOCITY_OUT_OF_BOUNDS = kernels.TRIP_VELOCITY
    """``|ẑ2|`` beyond ``velocity_estimate`` [rad/s]."""
    ESTIMATE_OUT_OF_BOUNDS = kernels.TRIP_ETA
    """``|η̂|`` beyond ``eta_estimate`` [rad/s²]."""


class Trip(NamedTuple):
    """A trip of the safety monitor.

    Attributes:
        reason: Why (:class:`TripReason`).
        joint: Name of the joint whose check failed.
        time: Time of the sample that tripped it [s].
        value: The value checked (units of the reason: rad or m, s, rad/s, rad/s², or
            a count of samples).
        bound: The bound it broke (same units).
    """

    reason: TripReason
    joint: str
    time: float
    value: float
    bound: float

    def to_dict(self) -> dict:
        """JSON-ready: the reason by name."""
        return {"reason": self.reason.name, "joint": self.joint, "time": self.time,
                "value": self.value, "bound": self.bound}  # fmt: skip

    def describe(self) -> str:
        """One sentence: what tripped, where, when, with the numbers."""
        return (
            f"the safety monitor tripped at t = {self.time:g} s: {self.reason.name} on joint "
            f"'{self.joint}' (value {self.value:.6g}, bound {self.bound:.6g})"
        )


ON_TRIP = ("command", "raise")
"""What :meth:`RobustTrackingController.update` does on a trip: return the safe command,
or raise :class:`~lumptrack.errors.SafetyTripError` (carrying it)."""

SAFE_DECAY = 0.05
"""Default time constant of the safe command's decay to zero [s]."""


@dataclass(frozen=True)
class SafetyMonitor:
    """Bounds whose breach stops the robust law, and the command it gives then.

    The monitor runs inside the compiled law, after the command limits, on every path
    (``update``, the compiled loops, the batch, the MuJoCo loop, the exported C). Its
    checks, in order (see ``docs/design/the-law.md``): the reference position within
    ``reference_bounds``, the time since a joint's last good sample within
    ``no_good_sample``, the sample guard's run of bad samples below its
    ``max_consecutive`` (with a monitor the run trips it instead of raising
    :class:`~lumptrack.errors.MeasurementError`), the sample's position within
    ``position_bounds``, the following error ``|y ⊖ q_r|`` (``y`` the sample the law
    used, a bad one replaced by the prediction) within ``following_error``, ``|ẑ2|``
    within ``velocity_estimate`` and ``|η̂|`` within ``eta_estimate``. The first check
    that fails trips it (a NaN fails every check).

    After a trip the law returns the **safe command** until the controller is
    activated again: the torque applied over the last period decaying to zero,
    ``τ ← τ_applied · exp(−dt / decay)`` per update, within the command limits. A step to
    zero torque would drop a loaded arm at once and jolt it; the decay gives the
    brakes or a supervisor ``decay`` seconds to take over while the torque falls off
    from one the law had already commanded within its limits. ``decay = 0`` gives zero
    torque at once.

    Every bound is per joint (or a scalar for all), ``None`` or ``inf`` for none.

    Attributes:
        following_error: Bound on ``|y ⊖ q_r|`` [rad or m].
        no_good_sample: Longest time without a good sample of a joint [s].
        velocity_estimate: Bound on ``|ẑ2|`` [rad/s].
        eta_estimate: Bound on ``|η̂|`` [rad/s²].
        reference_bounds: ``(lower, upper)`` on the reference position [rad or m]; a
            continuous joint has none.
        position_bounds: ``(lower, upper)`` on the sampled position [rad or m]; a
            continuous joint has none.
        decay: Time constant of the safe command [s], finite, ≥ 0.
        on_trip: ``"command"`` (return the safe command, the default: nothing raises
            inside a real-time loop) or ``"raise"``
            (:class:`~lumptrack.errors.SafetyTripError`, which carries it).
    """

    following_error: np.ndarray | float | None = None
    no_good_sample: np.ndarray | float | None = None
    velocity_estimate: np.ndarray | float | None = None
    eta_estimate: np.ndarray | float | None = None
    reference_bounds: tuple | None = None
    position_bounds: tuple | None = None
    decay: float = SAFE_DECAY
    on_trip: str = "command"

    def __post_init__(self):
        for name, unit in (("following_error", "rad or m"), ("no_good_sample", "s"),
                           ("velocity_estimate", "rad/s"), ("eta_estimate", "rad/s²")):  # fmt: skip
            value = getattr(self, name)
            value = np.inf if value is None else value
            value = np.atleast_1d(real_array(value, f"monitor bound {name}")).astype(float)
            if value.ndim != 1 or np.any(np.isnan(value)) or np.any(value <= 0):
                raise SettingsError(
                    f"monitor bound {name} must be > 0 per joint [{unit}] (None or inf for "
                    f"none), got {value}"
                )
            object.__setattr__(self, name, value)
        for name in ("reference_bounds", "position_bounds"):
            value = getattr(self, name)
            if value is None:
                value = (-np.inf, np.inf)
            if not (isinstance(value, (tuple, list)) and len(value) == 2):
                raise SettingsError(
                    f"monitor {name} must be (lower, upper) [rad or m] or None, got {value!r}"
                )
            lower, upper = (np.atleast_1d(real_array(x, f"monitor {name}")).astype(float)
                            for x in value)  # fmt: skip
            if (
                lower.ndim != 1
                or upper.ndim != 1
                or np.any(np.isnan(lower))
                or np.any(np.isnan(upper))
            ):
                raise SettingsError(f"monitor {name} must be numbers per joint, got {value!r}")
            if lower.size == upper.size and np.any(lower >= upper):
                raise SettingsError(f"monitor {name} need lower < upper per joint, got {value!r}")
            object.__setattr__(self, name, (lower, upper))
        decay = self.decay
        if isinstance(decay, bool) or not isinstance(decay, (int, float, np.floating)):
            raise SettingsError(f"monitor decay must be a number [s], got {decay!r}")
        if not (np.isfinite(decay) and decay >= 0):
            raise SettingsError(f"monitor decay must be finite and ≥ 0 [s], got {decay!r}")
        object.__setattr__(self, "decay", float(decay))
        if self.on_trip not in ON_TRIP:
            raise SettingsError(f"on_trip must be one of {ON_TRIP}, got {self.on_trip!r}")

    @classmethod
    def from_robot(
        cls,
        robot: Robot,
        *,
        reference_margin: float = 0.0,
        position_margin: float | None = 0.05,
        velocity_margin: float | None = 2.0,
        following_error: np.ndarray | float | None = None,
        no_good_sample: float | None = None,
        eta_estimate: np.ndarray | float | None = None,
        decay: float = SAFE_DECAY,
        on_trip: str = "command",
    ) -> SafetyMonitor:
        """Bounds from the description: its joint limits and velocity limits.

        The reference must stay within the joint limits widened by ``reference_margin``,
        the sample within them widened by ``position_margin``, and ``|ẑ2|`` within
        ``velocity_margin ×`` the velocity limits. A joint whose description states no
        limit (or a continuous joint) gets no bound from it.

        Args:
            robot: The robot.
            reference_margin: Widening of the limits for the reference [rad or m], ≥ 0.
            position_margin: Widening for the sample [rad or m], ≥ 0; ``None``: no
                position bound.
            velocity_margin: Factor on the velocity limits, ≥ 1; ``None``: no ẑ2 bound.
            following_error: See the class; default none.
            no_good_sample: See the class [s]; default none.
            eta_estimate: See the class; default none (no description states one).
            decay: See the class [s].
            on_trip: See the class.
        """
        model = robot_model("SafetyMonitor.from_robot", robot)
        for name, margin, least in (("reference_margin", reference_margin, 0.0),
                                    ("position_margin", position_margin, 0.0),
                                    ("velocity_margin", velocity_margin, 1.0)):  # fmt: skip
            if margin is not None and not (np.isfinite(margin) and margin >= least):
                raise SettingsError(f"{name} must be finite and ≥ {least:g}, got {margin!r}")
        if not isinstance(robot, Robot):
            raise SettingsError("SafetyMonitor.from_robot needs a Robot (its joint limits)")
        lower = np.array([j.lower for j in robot.joints], dtype=float)
        upper = np.array([j.upper for j in robot.joints], dtype=float)
        speed = np.asarray(model.velocityLimit, dtype=float)
        speed = np.where(np.isfinite(speed) & (speed > 0), speed, np.inf)
        return cls(
            following_error=following_error,
            no_good_sample=no_good_sample,
            velocity_estimate=None if velocity_margin is None else velocity_margin * speed,
            eta_estimate=eta_estimate,
            reference_bounds=(lower - reference_margin, upper + reference_margin),
            position_bounds=None if position_margin is None else (
                lower - position_margin, upper + position_margin),
            decay=decay,
            on_trip=on_trip,
        )  # fmt: skip

    def for_joints(self, nv: int) -> dict[str, np.ndarray]:
        """Every bound as ``(nv,)``: the kernel's ``P`` rows by name."""

        def joints(value, name):
            if value.size not in (1, nv):
                raise SettingsError(f"monitor {name} has {value.size} entries for {nv} joints")
            return np.broadcast_to(value, (nv,)).astype(float)

        out = {name: joints(getattr(self, name), name) for name in (
            "following_error", "no_good_sample", "velocity_estimate", "eta_estimate")}  # fmt: skip
        for name in ("reference_bounds", "position_bounds"):
            lower, upper = getattr(self, name)
            out[name] = (joints(lower, name), joints(upper, name))
            if np.any(out[name][0] >= out[name][1]):
                raise SettingsError(f"monitor {name} need lower < upper per joint")
        return out

    def to_dict(self) -> dict:
        """JSON-ready numbers (``inf`` as ``"inf"``)."""
        out = {name: _json_numbers(getattr(self, name)) for name in (
            "following_error", "no_good_sample", "velocity_estimate", "eta_estimate")}  # fmt: skip
        for name in ("reference_bounds", "position_bounds"):
            out[name] = [_json_numbers(x) for x in getattr(self, name)]
        out["decay"], out["on_trip"] = self.decay, self.on_trip
        return out

    @classmethod
    def from_dict(cls, data: dict) -> SafetyMonitor:
        """The monitor :meth:`to_dict` wrote."""
        return cls(
            **{name: _from_json(data[name]) for name in (
                "following_error", "no_good_sample", "velocity_estimate", "eta_estimate")},
            **{name: tuple(_from_json(x) for x in data[name])
               for name in ("reference_bounds", "position_bounds")},
            decay=float(data["decay"]), on_trip=data["on_trip"],
        )  # fmt: skip


@dataclass(frozen=True, eq=False)
class RobustLawSettings:
    """Every setting of the robust law, checked once, as one object.

    What the controller takes (``settings=``) and reports (``controller.settings``),
    and what a result saves (``to_dict``).

    Attributes:
        A_e: Constant estimate of M⁻¹ [1/(kg·m²)], ``(nv, nv)`` or its diagonal ``(nv,)``.
        estimator_gains: λ per joint [rad/s] and κ.
        tracking_gains: K1 [1/s²], K2 [1/s] (``TrackingGains.from_bandwidth(ω_c)``).
        Ts: Control period [s], > 0.
        hold: Measurement hold of the estimator's discretization, ``"linear"`` or
            ``"zero"``.
        use_eta: Cancel η̂ in the law (the paper); False is the ablation.
        estimate_limits: Anti-peaking bounds on ẑ2 and η̂ (:class:`EstimateLimits`), or
            ``None`` for none.
        sample_guard: Bad-sample rule (:class:`SampleGuard`); ``None``: the robot's
            default (``SampleGuard.from_robot``).
        command_limits: Torque and torque-rate limits (:class:`CommandLimits`), or
            ``None`` for none.
        max_period: Longest measured period before a warning [s]; ``None``:
            ``MAX_PERIOD_RATIO · Ts``.
        monitor: The safety monitor (:class:`SafetyMonitor`), or ``None`` for none (a run
            of bad samples then raises :class:`~lumptrack.errors.MeasurementError`).
    """

    A_e: np.ndarray
    estimator_gains: EstimatorGains
    tracking_gains: TrackingGains
    Ts: float
    hold: str = "linear"
    use_eta: bool = True
    estimate_limits: EstimateLimits | None = None
    sample_guard: SampleGuard | None = None
    command_limits: CommandLimits | None = None
    max_period: float | None = None
    monitor: SafetyMonitor | None = None

    def __post_init__(self):
        A_e = real_array(self.A_e, "A_e")
        object.__setattr__(self, "A_e", check_A_e(A_e, A_e.shape[0] if A_e.ndim else 0))
        object.__setattr__(self, "Ts", check_period(self.Ts))
        for name, kind in (("estimator_gains", EstimatorGains),
                           ("tracking_gains", TrackingGains)):  # fmt: skip
            if not isinstance(getattr(self, name), kind):
                raise SettingsError(
                    f"{name} must be {kind.__name__}, got {type(getattr(self, name)).__name__}"
                )
        for name, kind in (("estimate_limits", EstimateLimits), ("sample_guard", SampleGuard),
                           ("command_limits", CommandLimits),
                           ("monitor", SafetyMonitor)):  # fmt: skip
            value = getattr(self, name)
            if value is not None and not isinstance(value, kind):
                raise SettingsError(f"{name} must be {kind.__name__} or None, got {value!r}")
        if self.hold not in MEASUREMENT_HOLDS:
            raise SettingsError(
                f"measurement hold must be one of {MEASUREMENT_HOLDS}, got {self.hold!r}"
            )
        if self.max_period is not None:
            period = self.max_period
            if isinstance(period, bool) or not isinstance(period, (int, float, np.floating)):
                raise SettingsError(f"max_period must be a number [s], got {period!r}")
            if not period >= self.Ts:
                raise SettingsError(f"max_period must be ≥ Ts = {self.Ts} [s], got {period!r}")
            object.__setattr__(self, "max_period", float(period))
        object.__setattr__(self, "use_eta", bool(self.use_eta))

    @property
    def nv(self) -> int:
        """Number of joints (the size of ``A_e``)."""
        return int(self.A_e.shape[0])

    def replace(self, **changes) -> RobustLawSettings:
        """A copy with ``changes`` (checked again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """The settings as JSON-ready numbers (saved with results)."""

        def listed(x):
            return None if x is None else np.asarray(x, dtype=float).tolist()

        limits, guard, command = self.estimate_limits, self.sample_guard, self.command_limits
        return {
            "A_e": listed(self.A_e),
            "lam": listed(self.estimator_gains.lam),
            "kappa": list(self.estimator_gains.kappa),
            "K1": listed(self.tracking_gains.K1),
            "K2": listed(self.tracking_gains.K2),
            "Ts": self.Ts,
            "hold": self.hold,
            "use_eta": self.use_eta,
            "estimate_limits": None if limits is None else {
                "velocity": _json_numbers(limits.velocity), "eta": _json_numbers(limits.eta)},
            "sample_guard": None if guard is None else {
                "jump_speed": _json_numbers(guard.jump_speed),
                "max_consecutive": guard.max_consecutive,
                "jump_acceleration": _json_numbers(guard.jump_acceleration)},
            "command_limits": None if command is None else {
                "torque": _json_numbers(command.torque), "rate": _json_numbers(command.rate),
                "anti_windup": command.anti_windup},
            "max_period": self.max_period,
            "monitor": None if self.monitor is None else self.monitor.to_dict(),
        }  # fmt: skip

    @classmethod
    def from_dict(cls, data: dict) -> RobustLawSettings:
        """The settings :meth:`to_dict` wrote."""
        try:
            names = ("estimate_limits", "sample_guard", "command_limits")
            limits, guard, command = (data.get(k) for k in names)
            return cls(
                A_e=np.array(data["A_e"], dtype=float),
                estimator_gains=EstimatorGains(
                    lam=np.array(data["lam"]), kappa=tuple(data["kappa"])
                ),
                tracking_gains=TrackingGains(K1=np.array(data["K1"]), K2=np.array(data["K2"])),
                Ts=float(data["Ts"]),
                hold=data.get("hold", "linear"),
                use_eta=bool(data.get("use_eta", True)),
                estimate_limits=None if limits is None else EstimateLimits(
                    velocity=_from_json(limits["velocity"]), eta=_from_json(limits["eta"])),
                sample_guard=None if guard is None else SampleGuard(
                    jump_speed=_from_json(guard["jump_speed"]),
                    max_consecutive=int(guard["max_consecutive"]),
                    jump_acceleration=_from_json(guard.get("jump_acceleration", 0.0))),
                command_limits=None if command is None else CommandLimits(
                    torque=_from_json(command["torque"]), rate=_from_json(command["rate"]),
                    anti_windup=bool(command["anti_windup"])),
                max_period=data.get("max_period"),
                monitor=None if data.get("monitor") is None else SafetyMonitor.from_dict(
                    data["monitor"]),
            )  # fmt: skip
        except (KeyError, TypeError, ValueError) as exc:
            raise SettingsError(
                f"saved robust-law settings are incomplete or malformed: {exc}"
            ) from None


def _json_numbers(x) -> list:
    """Floats for JSON, ``inf`` as the string ``"inf"``."""
    return [
        v if np.isfinite(v) else ("inf" if v > 0 else "-inf") for v in np.atleast_1d(x).tolist()
    ]


def _from_json(values) -> np.ndarray:
    return np.array([float(v) for v in values])


PERIOD_TOLERANCE = 1e-6
"""Measured periods within this fraction of ``Ts`` use the construction-time coefficients."""

MAX_PERIOD_RATIO = 5.0
"""Default longest measured period, in periods ``Ts``, before a ControlPeriodWarning."""


def _velocity_joint_names(model: pin.Model) -> list[str]:
    names = []
    for joint in model.joints[1:]:
        names.extend([model.names[joint.id]] * joint.nv)
    return names


class RobustTrackingController(Controller):
    """The paper's high-gain-estimator controller.

    The estimator and law are derived in ``docs/theory/estimator.md`` and
    ``docs/theory/control-law.md``.

    Args:
        robot: The robot; only its configuration space is used (joint kinds), never its
            inertias.
        A_e: Constant estimate of M⁻¹, ``(nv, nv)`` or its diagonal ``(nv,)``.
        estimator_gains: λ per joint [rad/s] and κ.
        tracking_gains: K1 [1/s²], K2 [1/s].
        Ts: Control period [s].
        use_eta: Cancel η̂ in the law (the paper). ``False`` is the ablation that shows
            what the lumped state buys: the estimator still runs, its η̂ is not used.
        hold: Measurement hold of the estimator's discretization (see
            :class:`~lumptrack.control.estimator.HighGainEstimator`).
        estimate_limits: Anti-peaking: saturate the ẑ2 and η̂ fed to the law
            (:class:`EstimateLimits`, e.g. ``EstimateLimits.from_limits(...)``); default
            none. The estimator is always fed the applied torque (anti-windup).
        sample_guard: Bad-sample rule (:class:`SampleGuard`); default
            ``SampleGuard.from_robot(model)``.
        command_limits: Torque and torque-rate limits applied to the command inside the
            law (:class:`CommandLimits`, e.g. ``CommandLimits.from_robot(robot,
            rate=...)``); default none.
        monitor: The safety monitor (:class:`SafetyMonitor`, e.g.
            ``SafetyMonitor.from_robot(robot, following_error=...)``); default none. After
            a trip :meth:`update` returns the safe command and :attr:`trip` says why,
            until :meth:`activate`.
        max_period: Longest measured period [s] accepted without a
            :class:`~lumptrack.errors.ControlPeriodWarning`; default
            ``MAX_PERIOD_RATIO · Ts``.
        name: Name in tables.
        settings: All of the above but the name as one :class:`RobustLawSettings`
            (``tune(...).settings``, a saved result's); then give none of them
            separately.

    On a robot, call :meth:`update` once per period with the time ``t`` of the sample
    [s] from a monotonic clock. The estimator advances over the period that really
    elapsed since the previous call, ``dt = t − t_prev``, with the exact discretization
    for ``dt``: the construction-time coefficients when ``|dt − Ts| ≤ PERIOD_TOLERANCE ·
    Ts``, otherwise one 6 × 6 matrix exponential per run of equal λ, computed in the compiled
    update (:func:`lumptrack._kernels.period_coefficients`; its cost per call is in the
    user guide's real-robot page). A period ``dt ≤ 0`` (or a non-finite ``t``) is refused with
    :class:`~lumptrack.errors.ControlTimingError`, state untouched; a period longer than
    ``max_period`` is used as measured (the exact discretization is stable for any
    period) with a :class:`~lumptrack.errors.ControlPeriodWarning`, as the estimate has
    run without measurements for that long.

    Lifecycle: a new or :meth:`reset` controller starts at its first :meth:`update`
    (ẑ1 = y, ẑ2 = η̂ = 0, as in simulations). :meth:`activate` takes over a robot that is
    moving and holding a torque without a jump; :meth:`deactivate` stops it until the
    next :meth:`activate`. :attr:`state` and :meth:`set_state` read and write the whole
    controller state as one vector.

    Examples:
        One period of a real loop: the measured positions in, the torque out [N·m].

        >>> import numpy as np
        >>> import lumptrack as lt
        >>> robot = lt.load_robot("rr")
        >>> controller = lt.RobustTrackingController(
        ...     robot, A_e=lt.nominal_diagonal_A_e(robot),
        ...     estimator_gains=lt.EstimatorGains(lam=400.0),
        ...     tracking_gains=lt.TrackingGains.from_bandwidth(10.0), Ts=1e-3)
        >>> q = robot.home()
        >>> tau = controller.update(0.0, q, lt.ReferenceSample(q, np.zeros(2), np.zeros(2)))
        >>> tau.shape, bool(np.all(np.isfinite(tau)))
        ((2,), True)
    """

    runs_compiled = True

    def __init__(
        self,
        robot: Robot,
        *args,
        A_e: np.ndarray | None = None,
        estimator_gains: EstimatorGains | None = None,
        tracking_gains: TrackingGains | None = None,
        Ts: float | None = None,
        use_eta: bool = True,
        hold: str = "linear",
        estimate_limits: EstimateLimits | None = None,
        sample_guard: SampleGuard | None = None,
        max_period: float | None = None,
        name: str = "robust",
        command_limits: CommandLimits | None = None,
        settings: RobustLawSettings | None = None,
        monitor: SafetyMonitor | None = None,
    ):
        # the settings are checked once, by RobustLawSettings; below only their fit to
        # the robot
        if settings is None:
            given = positional_settings(
                "RobustTrackingController", args,
                ("A_e", "estimator_gains", "tracking_gains", "Ts"),
                {"A_e": A_e, "estimator_gains": estimator_gains,
                 "tracking_gains": tracking_gains, "Ts": Ts},
            )  # fmt: skip
            missing("RobustTrackingController", given)
            settings = RobustLawSettings(
                **given, hold=hold, use_eta=use_eta, estimate_limits=estimate_limits,
                sample_guard=sample_guard, command_limits=command_limits,
                max_period=max_period, monitor=monitor,
            )  # fmt: skip
        else:
            separate = (A_e, estimator_gains, tracking_gains, Ts, estimate_limits,
                        sample_guard, max_period, command_limits, monitor)  # fmt: skip
            if args or any(x is not None for x in separate) or not use_eta or hold != "linear":
                raise SettingsError(
                    "RobustTrackingController: give settings=RobustLawSettings(...) or the "
                    "separate settings (A_e=..., Ts=...), not both"
                )
            if not isinstance(settings, RobustLawSettings):
                raise SettingsError(f"settings must be RobustLawSettings, got {settings!r}")
        model = robot_model("RobustTrackingController", robot)
        self.nv = nv = model.nv
        self.nq = model.nq
        if settings.nv != nv:
            raise SettingsError(
                f"A_e must be an ({nv}, {nv}) matrix (or {nv} diagonal entries), got shape "
                f"{settings.A_e.shape}"
            )
        if settings.sample_guard is None:
            settings = settings.replace(sample_guard=SampleGuard.from_robot(model))
        self._settings = settings
        self.Ts = settings.Ts
        A_e, estimator_gains, tracking_gains = (
            settings.A_e, settings.estimator_gains, settings.tracking_gains)  # fmt: skip
        hold, use_eta, estimate_limits = settings.hold, settings.use_eta, settings.estimate_limits
        sample_guard, command_limits = settings.sample_guard, settings.command_limits
        self.joint_names = _velocity_joint_names(model)
        self._sample_guard = sample_guard
        self._jump_speed = _frozen(sample_guard.for_joints(nv))
        self._jump_acceleration = _frozen(sample_guard.acceleration_for_joints(nv))
        max_period = settings.max_period
        self.max_period = MAX_PERIOD_RATIO * self.Ts if max_period is None else max_period
        self._A_e = _frozen(A_e.copy())
        self._A_e_inv = _frozen(np.linalg.inv(self._A_e))
        self._K1, self._K2 = (_frozen(K) for K in tracking_gains.for_joints(nv))
        self.estimator = HighGainEstimator(model, estimator_gains, self.Ts, hold)
        self._use_eta = bool(use_eta)
        self._estimate_limits = estimate_limits
        if command_limits is None:
            command_limits = CommandLimits()
        if not isinstance(command_limits, CommandLimits):
            raise SettingsError(f"command_limits must be CommandLimits, got {command_limits!r}")
        command_limits.for_joints(nv)
        self._command_limits = command_limits
        self._monitor = settings.monitor
        if self._monitor is not None:
            self._monitor.for_joints(nv)
        self._raise_on_trip = self._monitor is not None and self._monitor.on_trip == "raise"
        self._trip_time = math.nan
        self.name = name
        self.law_parameters = _frozen(law_parameters(self))
        estimator = self.estimator
        self._kappa = _frozen(np.asarray(estimator_gains.kappa, dtype=float))
        self._linear = hold == "linear"
        self._C_period = np.empty_like(estimator.coefficients)
        self._scratch = np.empty((2, self.nq))
        self._guard = np.zeros((kernels.GUARD_ROWS, nv))
        self._mode = _FRESH
        self._t_prev: float | None = None
        self._tau_prev = np.zeros(nv)
        self._period_tolerance = PERIOD_TOLERANCE * self.Ts
        self._near = _frozen(kernels.near_nominal_table(
            estimator.lam, self._kappa, self.Ts, estimator.coefficients, self._linear
        ))  # fmt: skip
        self.near_nominal_band = float(self._near[kernels.NEAR_BAND, 0])
        """Measured periods with ``|dt − Ts|`` up to this [s] take the near-nominal path."""
        self._point_kernel_at_arrays()

    def _point_kernel_at_arrays(self) -> None:
        """Build the table through which the compiled update reaches the fixed arrays.

        The arrays are allocated once and only written in place, so the table stays
        valid for the controller's life; a copy (pickle, deepcopy) builds its own.
        """
        estimator = self.estimator
        self._table, self._table_arrays = kernels.update_table(
            estimator.workspace, estimator.positions, self._scratch, self._guard,
            self.law_parameters, estimator.coefficients, self._C_period, self._A_e,
            self._A_e_inv, self._kappa, estimator.layout, self._linear, self._near,
        )  # fmt: skip
        self._address = int(self._table.ctypes.data)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for name in ("_table", "_table_arrays", "_address"):  # addresses of this process
            del state[name]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._point_kernel_at_arrays()

    # The settings are fixed at construction (the compiled law holds them): build a new
    # controller to change one.
    A_e = property(lambda self: self._A_e, doc="A_e, the estimate of M⁻¹, ``(nv, nv)``.")
    A_e_inv = property(lambda self: self._A_e_inv, doc="A_e⁻¹, ``(nv, nv)``.")
    K1 = property(lambda self: self._K1, doc="Position gain per joint [1/s²], ``(nv,)``.")
    K2 = property(lambda self: self._K2, doc="Velocity gain per joint [1/s], ``(nv,)``.")
    use_eta = property(lambda self: self._use_eta, doc="Whether the law cancels η̂.")
    estimate_limits = property(
        lambda self: self._estimate_limits, doc="Anti-peaking bounds, or ``None``."
    )
    sample_guard = property(lambda self: self._sample_guard, doc="The bad-sample rule.")
    command_limits = property(
        lambda self: self._command_limits, doc="Torque and torque-rate limits of the command."
    )
    settings = property(
        lambda self: self._settings, doc="Every setting of the law (:class:`RobustLawSettings`)."
    )
    monitor = property(lambda self: self._monitor, doc="The safety monitor, or ``None``.")

    @property
    def trip(self) -> Trip | None:
        """The safety monitor's trip (:class:`Trip`), or ``None`` while it has not tripped.

        A trip stays until :meth:`activate` (or :meth:`reset`, :meth:`set_state`).
        """
        return trip_of(self._guard, self.joint_names, self._trip_time)

    @property
    def active(self) -> bool:
        """Whether :meth:`update` may be called (not deactivated)."""
        return self._mode != _INACTIVE

    @property
    def bad_samples(self) -> np.ndarray:
        """Bad measurements replaced by the prediction, per joint since the last start."""
        return self._guard[kernels.BAD_SAMPLES].astype(int)

    @property
    def consecutive_bad_samples(self) -> np.ndarray:
        """Length of the current run of bad measurements, per joint."""
        return self._guard[kernels.CONSECUTIVE_BAD].astype(int)

    @property
    def torque_fallbacks(self) -> np.ndarray:
        """Non-finite applied torques replaced by the last command, per joint."""
        return self._guard[kernels.TORQUE_FALLBACKS].astype(int)

    def reset(self) -> None:
        """Restart the estimator from the next measurement (ẑ2 = η̂ = 0), counters zeroed."""
        self._mode = _FRESH
        self._t_prev = None
        self._tau_prev = np.zeros(self.nv)
        self._guard[:] = 0.0

    def deactivate(self) -> None:
        """Stop: :meth:`update` is refused until the next :meth:`activate`."""
        self._mode = _INACTIVE

    def activate(
        self,
        t: float,
        y: np.ndarray,
        reference: ReferenceSample,
        *,
        applied_torque: np.ndarray,
        velocity: np.ndarray | None = None,
    ) -> np.ndarray:
        """Take over a robot that moves and holds ``applied_torque``, without a jump.

        This call is the controller's first sample: ẑ1 = ``y``, ẑ2 = ``velocity``, and η̂
        is the estimate for which the law returns ``applied_torque``. The returned
        command therefore equals ``applied_torque`` (to rounding, while η̂ stays inside
        the anti-peaking bound and ``use_eta`` is on). Later calls are :meth:`update`.

        Without ``velocity`` the take-over spans two samples: the first :meth:`update`
        after this one starts ẑ2 at the finite difference of the two samples and again
        returns the torque applied then (the one this call returned), so a moving arm
        never meets the high-gain estimator's peaking from a velocity error.

        Args:
            t: Time of the sample [s].
            y: Measured configuration ``(nq,)``.
            reference: The reference at ``t``.
            applied_torque: The torque the actuators hold now [N·m], ``(nv,)``, finite.
            velocity: The joint velocity if known [rad/s], ``(nv,)``.

        It also re-arms the safety monitor: a trip is cleared, and this sample is
        checked again.

        Returns:
            The first torque command [N·m], ``(nv,)``.
        """
        tau = kernels.vector(applied_torque, self.nv, "applied torque τ")
        self._check_finite(tau, "applied torque τ", SettingsError, kernels.TORQUE_LIMIT)
        if velocity is None:
            estimated, velocity = True, np.zeros(self.nv)
        else:
            estimated = False
            velocity = kernels.vector(velocity, self.nv, "velocity")
            self._check_finite(velocity, "velocity", SettingsError, kernels.REFERENCE_LIMIT)
        z2 = self.estimator.workspace[kernels.Z2]
        before = z2.copy()
        trip_before = self._guard[_TRIP_ROWS].copy()
        z2[:] = velocity
        self._guard[_TRIP_ROWS] = 0.0  # the re-arm of the safety monitor
        mode, self._mode = self._mode, _BUMPLESS
        try:
            command = self.update(t, y, reference, applied_torque=tau)
        except SafetyTripError:  # the take-over itself tripped: the trip stands
            self._mode = _ACTIVE
            raise
        except BaseException:  # refused: leave the controller as it was
            self._mode = mode
            z2[:] = before
            self._guard[_TRIP_ROWS] = trip_before
            raise
        if estimated:
            self._mode = _BUMPLESS_AGAIN
        return command

    @property
    def state_size(self) -> int:
        """Length of :attr:`state`: ``2 nq + 3 nv + 1``."""
        return 2 * self.nq + 3 * self.nv + 1

    @property
    def state(self) -> np.ndarray:
        """The controller state as one vector (for logs and hot restarts).

        ``(ẑ1 (nq), ẑ2 (nv), η̂ (nv), y_prev (nq), τ_last (nv), t_prev)``: the estimate,
        the last sample used, the last command [N·m] and the time of the last sample [s]
        (NaN if unknown: the next period is then taken as ``Ts``). Only an active
        controller that has taken a sample has a state.
        """
        if self._mode not in (_ACTIVE, _BUMPLESS_AGAIN):
            raise ControllerStateError("the controller has no state before its first sample")
        E, Z = self.estimator.workspace, self.estimator.positions
        t_prev = np.nan if self._t_prev is None else self._t_prev
        return np.concatenate(
            [Z[kernels.Z1], E[kernels.Z2], E[kernels.ETA], Z[kernels.Y_PREVIOUS],
             self._tau_prev, [t_prev]]
        )  # fmt: skip

    def set_state(self, state: np.ndarray) -> None:
        """Continue from a vector read from :attr:`state` (same robot and settings).

        The next :meth:`update` advances from it. Counters of bad samples are zeroed.

        Raises:
            SettingsError: Wrong size or a non-finite entry (named).
        """
        x = kernels.vector(state, self.state_size, "controller state")
        nq, nv = self.nq, self.nv
        parts = np.split(x, np.cumsum([nq, nv, nv, nq, nv]))
        names = ("ẑ1", "ẑ2", "η̂", "y_prev", "τ_last", "t_prev")
        for part, name in zip(parts[:5], names, strict=False):
            self._check_finite(part, f"state {name}", SettingsError)
        if np.isinf(parts[5][0]):
            raise SettingsError("state t_prev must be finite (or NaN: next period taken as Ts)")
        E, Z = self.estimator.workspace, self.estimator.positions
        Z[kernels.Z1], E[kernels.Z2], E[kernels.ETA], Z[kernels.Y_PREVIOUS] = parts[:4]
        self._tau_prev = parts[4].copy()
        self._t_prev = None if np.isnan(parts[5][0]) else float(parts[5][0])
        self._guard[:] = 0.0
        self.estimator._started = True
        self._mode = _ACTIVE

    def _check_finite(self, x: np.ndarray, what: str, error: type, bound=np.inf) -> None:
        """Raise ``error`` naming the first entry of ``x`` not finite or beyond ``bound``."""
        bad = ~np.isfinite(x) | (np.abs(x) > bound)
        if not np.any(bad):
            return
        i = int(np.argmax(bad))
        joint = self._joint_of(i, x.size)
        within = "" if bound == np.inf else f" and within ±{bound:g}"
        raise error(f"{what} of joint '{joint}' is {x[i]} (entry {i}); it must be finite{within}")

    def _joint_of(self, i: int, size: int) -> str:
        """Name of the joint of entry ``i`` of a configuration or velocity vector."""
        if size == self.nv:
            return self.joint_names[i]
        layout = self.estimator.layout
        k = int(np.searchsorted(layout[:, 0], i, side="right")) - 1
        return self.joint_names[k]

    def _checked(self, vectors: tuple) -> tuple[np.ndarray, ...]:
        """``(y, q_r, q̇_r, q̈_r, τ)`` as float vectors of the right sizes, or SettingsError."""
        nq, nv = self.nq, self.nv
        names = ("measurement y", "reference sample q_r", "reference sample q̇_r",
                 "reference sample q̈_r", "applied torque τ")  # fmt: skip
        sizes = (nq, nq, nv, nv, nv)
        return tuple(
            kernels.vector(x, size, name)
            for x, size, name in zip(vectors, sizes, names, strict=True)
        )

    def load_state(
        self,
        estimator_workspace: np.ndarray,
        positions: np.ndarray,
        last_command: np.ndarray,
        *,
        time: float | None = None,
        guard: np.ndarray | None = None,
        trip_time: float | None = None,
    ) -> None:
        """Take the state :meth:`update` would have reached, computed elsewhere.

        The compiled loop of :mod:`lumptrack.sim._robust_loop` runs the same kernel as
        :meth:`update`; this leaves the controller as if :meth:`update` had run.

        Args:
            estimator_workspace: The estimator's kernel workspace, ``(ESTIMATOR_ROWS, nv)``.
            positions: ẑ1 and the last measurement, ``(2, nq)``.
            last_command: The last torque returned [N·m], ``(nv,)``.
            time: Time of the last sample [s]; ``None``: the next period is taken as ``Ts``.
            guard: The rest of the law's state (bad-sample counters, the command before
                its limits, the monitor's trip), ``(GUARD_ROWS, nv)``; default unchanged.
            trip_time: Time of the monitor's trip [s], if ``guard`` holds one; default
                ``time`` less the updates since the trip times ``Ts``.
        """
        tau_last = kernels.vector(np.array(last_command, dtype=float), self.nv, "last command")
        if guard is not None:
            guard = np.asarray(guard, dtype=float)
            if guard.shape != self._guard.shape:
                raise SettingsError(f"guard must have shape {self._guard.shape}, got {guard.shape}")
            self._guard[:] = guard
        self.estimator.load_state(estimator_workspace, positions)
        self._tau_prev = tau_last
        self._mode = _ACTIVE
        self._t_prev = None if time is None else float(time)
        if trip_time is None:
            since = self._guard[kernels.TRIP_UPDATES, 0]
            trip_time = math.nan if time is None else float(time) - since * self.Ts
        self._trip_time = float(trip_time)

    @property
    def velocity_estimate(self) -> np.ndarray:
        """ẑ2 [rad/s] used by the last :meth:`update` (before anti-peaking clipping)."""
        return self.estimator.velocity

    @property
    def eta_estimate(self) -> np.ndarray:
        """η̂ [rad/s²] held by the estimator at the last :meth:`update`."""
        return self.estimator.eta

    def update(
        self,
        t: float,
        y: np.ndarray,
        reference: ReferenceSample,
        *,
        applied_torque: np.ndarray | None = None,
        true_state: TrueState | None = None,
    ) -> np.ndarray:
        """τ = A_e⁻¹(−η̂ + q̈_r + ν) [N·m] from the measured configuration ``y``.

        One compiled call (:func:`lumptrack._kernels.law_update`, the law every loop runs,
        reached through :func:`lumptrack._kernels.law_update_at` without numba's dispatch) checks
        the sample (the rule of :class:`SampleGuard`), advances the estimator over the
        measured period with the applied torque, evaluates the law and reports a run of
        bad samples that is too long. The returned torque (a new array) and the state
        are always finite. Vectors that are not 1-D float64 ndarrays (lists, ints,
        another dtype) are converted first, at some cost per call.

        Raises:
            BadReferenceError: A non-finite reference entry (state untouched).
            MeasurementError: ``max_consecutive`` bad samples in a row on a joint, or a
                non-finite first sample.
            ControlTimingError: ``t`` not finite or not after the previous sample.
            ControllerStateError: The controller is deactivated.
            SettingsError: A vector of the wrong size.
        """
        mode = self._mode
        if mode == _INACTIVE:
            raise ControllerStateError(
                "the controller is deactivated: call activate(t, y, reference, "
                "applied_torque=...) to take over again"
            )
        if len(reference) != 3:
            raise SettingsError("the reference sample must be (q_r, q̇_r, q̈_r)")
        q_r, v_r, a_r = reference
        tau_last = self._tau_prev  # always a 1-D float64 ndarray: every writer makes one
        tau_in = tau_last if applied_torque is None else applied_torque
        if not (
            type(y) is _ARRAY and y.dtype is _FLOAT and y.ndim == 1
            and type(q_r) is _ARRAY and q_r.dtype is _FLOAT and q_r.ndim == 1
            and type(v_r) is _ARRAY and v_r.dtype is _FLOAT and v_r.ndim == 1
            and type(a_r) is _ARRAY and a_r.dtype is _FLOAT and a_r.ndim == 1
            and type(tau_in) is _ARRAY and tau_in.dtype is _FLOAT and tau_in.ndim == 1
        ):  # fmt: skip
            # lists, ints, matrices: convert or refuse
            y, q_r, v_r, a_r, tau_in = self._checked((y, q_r, v_r, a_r, tau_in))
        t_prev = self._t_prev
        if mode == _ACTIVE and t_prev is not None and isinstance(t, float):
            dt = t - t_prev  # the common case inline: a nominal period
            nominal = abs(dt - self.Ts) <= self._period_tolerance and dt <= self.max_period
            if not nominal:
                t, dt, nominal = self._period(t, mode)
        else:
            t, dt, nominal = self._period(t, mode)
        if mode == _BUMPLESS_AGAIN:
            z2_before = self.estimator.workspace[kernels.Z2].copy()
            mode = self._velocity_from_difference(y, dt)
        tau = np.empty(self.nv)
        status = (_UPDATE or _update_kernel())(
            self._address, y, q_r, v_r, a_r, tau_in, tau_last, mode, dt, nominal, tau
        )
        if status > kernels.TOO_MANY_BAD:  # TRIPPED: the command is the safe one
            if self._guard[kernels.TRIP_UPDATES, 0] == 0.0:
                self._trip_time = float(t)
            if self._raise_on_trip:
                self._t_prev = t
                self._tau_prev = tau
                if mode != _ACTIVE:
                    self.estimator._started = True
                    self._mode = _ACTIVE
                raise self.trip_error(tau)
        elif status != kernels.UPDATED and status != kernels.TOO_MANY_BAD:
            if self._mode == _BUMPLESS_AGAIN:
                self.estimator.workspace[kernels.Z2] = z2_before
            self._refuse(status, (y, q_r, v_r, a_r, tau_in))
        self._t_prev = t
        if mode != _ACTIVE:
            self.estimator._started = True
            self._mode = _ACTIVE
        self._tau_prev = tau
        if status == kernels.TOO_MANY_BAD:
            self._too_many_bad(y)
        return tau

    def _period(self, t, mode) -> tuple[float, float, bool]:
        """``t``, the measured period [s] and whether it is the nominal one; or refuse ``t``."""
        if not isinstance(t, float):
            try:
                t = float(t)
            except (TypeError, ValueError):
                raise ControlTimingError(
                    f"the sample time t must be a number [s], got {t!r}"
                ) from None
        if not math.isfinite(t):
            raise ControlTimingError(f"the sample time t must be finite [s], got {t}")
        if mode in (_FRESH, _BUMPLESS) or self._t_prev is None:
            return t, self.Ts, True
        dt = t - self._t_prev
        if not dt > 0.0:
            raise ControlTimingError(
                f"the sample time t = {t!r} s is not after the previous sample's "
                f"{self._t_prev!r} s (period {dt:g} s): give t from a monotonic clock"
            )
        if dt > self.max_period:
            warnings.warn(
                f"measured control period {dt:g} s is longer than max_period = "
                f"{self.max_period:g} s ({dt / self.Ts:.1f} Ts): the estimate ran without "
                "measurements for that long",
                ControlPeriodWarning,
                stacklevel=3,
            )
        dt = min(dt, kernels.LONGEST_PERIOD * self.Ts)  # the estimate has long converged
        return t, dt, abs(dt - self.Ts) <= PERIOD_TOLERANCE * self.Ts

    def _velocity_from_difference(self, y: np.ndarray, dt: float) -> int:
        """ẑ2 = (y ⊖ y_prev) / dt (within ±REFERENCE_LIMIT) for a take-over's second sample."""
        if not np.all(np.abs(y) <= kernels.SAMPLE_LIMIT):
            return _BUMPLESS  # the kernel refuses it by name
        estimator = self.estimator
        step = np.empty(self.nv)
        kernels.difference(estimator.positions[kernels.Y_PREVIOUS], y, step, estimator.layout)
        with np.errstate(over="ignore"):  # a period of 5e-324 s: cut to the bound below
            velocity = step / dt
        bound = kernels.REFERENCE_LIMIT
        estimator.workspace[kernels.Z2] = np.minimum(np.maximum(velocity, -bound), bound)
        return _BUMPLESS

    def _refuse(self, status: int, vectors: tuple) -> None:
        """Raise the typed error of a refused update (the state is untouched)."""
        if status == kernels.WRONG_SIZE:
            self._checked(vectors)  # a vector of the wrong size: say which
        y, q_r, v_r, a_r, _ = vectors
        if status == kernels.BAD_REFERENCE:
            for x, what in ((q_r, "reference q_r"), (v_r, "reference q̇_r"), (a_r, "reference q̈_r")):
                beyond = ~(np.abs(x) <= kernels.REFERENCE_LIMIT)
                if np.any(beyond):
                    i = int(np.argmax(beyond))
                    joint = self._joint_of(i, x.size)
                    raise BadReferenceError(
                        f"{what} of joint '{joint}' is {x[i]} (entry {i}): the reference "
                        f"must be finite and within ±{kernels.REFERENCE_LIMIT:g}; stop the "
                        "robot and fix the trajectory generator",
                        joint=joint,
                        value=float(x[i]),
                    )
        beyond = ~(np.abs(y) <= kernels.SAMPLE_LIMIT)
        if not np.any(beyond):  # a continuous joint's pair (0, 0)
            layout = self.estimator.layout
            beyond = np.zeros(y.size, dtype=bool)
            for iq, continuous in layout:
                if continuous and y[iq] == 0.0 and y[iq + 1] == 0.0:
                    beyond[iq] = True
        i = int(np.argmax(beyond))
        joint = self._joint_of(i, y.size)
        raise MeasurementError(
            f"the first measurement of joint '{joint}' is {y[i]} (entry {i}): the "
            "controller cannot start without a finite sample of every joint (within "
            f"±{kernels.SAMPLE_LIMIT:g}, a continuous joint's (cos, sin) not (0, 0))",
            joint=joint,
            value=float(y[i]),
            count=1,
        )

    def _too_many_bad(self, y: np.ndarray) -> None:
        raise self.bad_sample_error(y)

    def trip_error(self, command: np.ndarray, trip: Trip | None = None) -> SafetyTripError:
        """The :class:`~lumptrack.errors.SafetyTripError` of a trip.

        Args:
            command: The safe command of the update [N·m], ``(nv,)``.
            trip: The trip; default this controller's (:attr:`trip`).
        """
        trip = self.trip if trip is None else trip
        return SafetyTripError(
            f"{trip.describe()}; the law returns the safe command (the applied torque "
            f"decaying to zero, time constant {self._monitor.decay:g} s) until activate() "
            "again: stop the robot and find the cause",
            reason=trip.reason, joint=trip.joint, time=trip.time, value=trip.value,
            bound=trip.bound, command=np.array(command, dtype=float),
        )  # fmt: skip

    def bad_sample_error(
        self, y: np.ndarray, consecutive: np.ndarray | None = None
    ) -> MeasurementError:
        """The error of a run of bad samples that reached ``max_consecutive``.

        Args:
            y: The last sample ``(nq,)``.
            consecutive: Bad samples in a row per joint; default this controller's.

        Returns:
            The :class:`~lumptrack.errors.MeasurementError` naming the joint, its count,
            its last value and the jump limit (the compiled loop raises it too).
        """
        count = self._guard[kernels.CONSECUTIVE_BAD] if consecutive is None else consecutive
        k = int(np.argmax(count))
        i = int(self.estimator.layout[k, 0])
        joint = self.joint_names[k]
        acceleration = self._jump_acceleration[k]
        allowance = f" plus ½ × {acceleration:g} per second² × its square" if acceleration else ""
        return MeasurementError(
            f"{int(count[k])} consecutive bad samples of joint '{joint}' (last value "
            f"{y[i]!r}, jump limit {self._jump_speed[k]:g} per second since its last good "
            f"sample{allowance}): the controller has run on its own prediction too long; stop the "
            "robot, check the encoder and the link, then activate() again",
            joint=joint,
            value=float(y[i]),
            count=int(count[k]),
        )


_TRIP_ROWS = slice(kernels.TRIP_REASON, kernels.TRIP_UPDATES + 1)


def trip_of(guard: np.ndarray, joint_names, time: float) -> Trip | None:
    """The :class:`Trip` held in one arm's law state, or ``None``.

    Args:
        guard: The rest of the law's state, ``(GUARD_ROWS, nv)``.
        joint_names: The arm's joint per velocity index.
        time: Time of the trip [s].
    """
    reasons = guard[kernels.TRIP_REASON]
    tripped = np.flatnonzero(reasons)
    if tripped.size == 0:
        return None
    k = int(tripped[0])
    return Trip(
        reason=TripReason(int(reasons[k])), joint=joint_names[k], time=float(time),
        value=float(guard[kernels.TRIP_VALUE, k]), bound=float(guard[kernels.TRIP_BOUND, k]),
    )  # fmt: skip


_FRESH, _ACTIVE, _INACTIVE = kernels.START, kernels.ADVANCE, -2
_BUMPLESS = kernels.BUMPLESS
_BUMPLESS_AGAIN = -3  # the second sample of a take-over without a velocity


_FLOAT = np.dtype(float)
_ARRAY = np.ndarray
_UPDATE = None  # law_update_at's machine code for the types update passes


def _update_kernel():
    """:func:`lumptrack._kernels.law_update_at` for any 1-D float64 sample vectors.

    Compiled once for strided read-only vectors, numba's most general 1-D float64 array
    type, so any 1-D float64 ndarray (contiguous or not, writeable or not) is a valid
    argument (the kernel only reads them), and called without numba's dispatch; the
    dispatcher itself if numba cannot hand the machine code out. The caller checks the
    type, the dtype and ``ndim`` (what the machine code cannot check) of each vector.
    """
    global _UPDATE
    if _UPDATE is None:
        any_vector = np.zeros(4)[::2]
        any_vector.flags.writeable = False
        vectors = (any_vector,) * 6
        _UPDATE = kernels.compiled(
            kernels.law_update_at, 0, *vectors, kernels.ADVANCE, 1.0, True, np.empty(1)
        )
    return _UPDATE


def _frozen(array: np.ndarray) -> np.ndarray:
    """``array``, made read-only (a setting the compiled law has taken)."""
    array.flags.writeable = False
    return array


def law_parameters(controller: RobustTrackingController) -> np.ndarray:
    """The robust law's per-joint settings as the rows of :mod:`lumptrack._kernels`.

    Returns:
        ``(LAW_ROWS, nv)``: K1, K2, the anti-peaking bounds (inf for none), 1 or 0 for
        cancelling η̂, the sample guard's jump speed and run of bad samples, λ, the
        command limits (inf for none), 1 where the anti-windup is off, and the safety
        monitor's settings (``P[MONITOR]`` 0 without one).
    """
    nv = controller.nv
    P = np.empty((kernels.LAW_ROWS, nv))
    P[kernels.K1], P[kernels.K2] = controller.K1, controller.K2
    if controller.estimate_limits is None:
        P[kernels.V_MAX] = P[kernels.ETA_MAX] = np.inf
    else:
        P[kernels.V_MAX], P[kernels.ETA_MAX] = controller.estimate_limits.for_joints(nv)
    P[kernels.USE_ETA] = 1.0 if controller.use_eta else 0.0
    P[kernels.JUMP_SPEED] = controller.sample_guard.for_joints(nv)
    P[kernels.JUMP_ACCELERATION] = controller.sample_guard.acceleration_for_joints(nv)
    P[kernels.MAX_BAD] = controller.sample_guard.max_consecutive
    P[kernels.LAM] = controller.estimator.lam
    limits = controller.command_limits
    P[kernels.TAU_MAX], P[kernels.RATE_MAX] = limits.for_joints(nv)
    P[kernels.WINDUP] = 0.0 if limits.anti_windup else 1.0
    monitor = controller.monitor
    if monitor is None:
        P[kernels.MONITOR :] = np.inf
        P[kernels.MONITOR] = P[kernels.DECAY] = 0.0
        P[kernels.REF_LOW] = P[kernels.POS_LOW] = -np.inf
        return P
    bounds = monitor.for_joints(nv)
    P[kernels.MONITOR] = 1.0
    P[kernels.FOLLOW_MAX] = bounds["following_error"]
    P[kernels.GOOD_TIMEOUT] = bounds["no_good_sample"]
    P[kernels.Z2_BOUND] = bounds["velocity_estimate"]
    P[kernels.ETA_BOUND] = bounds["eta_estimate"]
    P[kernels.REF_LOW], P[kernels.REF_HIGH] = bounds["reference_bounds"]
    P[kernels.POS_LOW], P[kernels.POS_HIGH] = bounds["position_bounds"]
    P[kernels.DECAY] = monitor.decay
    return P


class PerfectController(Controller):
    """The paper's full-knowledge baseline (eq. 7), with true model, velocity and τ_d.

    τ = M(q)(q̈_r − K1 e − K2 ė) + C q̇ + G + B(q̇) − τ_d, computed with RNEA on the
    plant's true model in force at ``t``.

    Args:
        plant: The true plant (model, friction, disturbance).
        tracking_gains: K1 [1/s²], K2 [1/s].
    """

    requires_true_state = True

    def __init__(
        self, plant, *args, tracking_gains: TrackingGains | None = None, name: str = "perfect"
    ):
        settings = positional_settings(
            "PerfectController", args, ("tracking_gains",), {"tracking_gains": tracking_gains}
        )
        missing("PerfectController", settings)
        (tracking_gains,) = settings.values()
        self.plant = plant
        self.nv = plant.nv
        self.K1, self.K2 = tracking_gains.for_joints(self.nv)
        self.name = name
        self._datas: dict[int, pin.Data] = {}
        self._v = np.zeros(self.nv)

    @property
    def velocity_estimate(self) -> np.ndarray:
        """The true velocity it was given [rad/s]."""
        return self._v

    def update(
        self,
        t: float,
        y: np.ndarray,
        reference: ReferenceSample,
        *,
        applied_torque: np.ndarray | None = None,
        true_state: TrueState | None = None,
    ) -> np.ndarray:
        """Exact inverse dynamics of the true plant [N·m]."""
        if true_state is None:
            raise SettingsError("the perfect controller needs the true state (q, v)")
        q, v = true_state
        q_r, v_r, a_r = reference
        model = self.plant.model_at(t)
        data = self._datas.setdefault(id(model), model.createData())
        e = self.plant.space.difference(q_r, q)
        a_des = a_r - self.K1 * e - self.K2 * (v - v_r)
        self._v = v
        return (
            pin.rnea(model, data, q, v, a_des)
            + self.plant.friction.torque(v)
            - self.plant.disturbance.torque(t)
        )


class ComputedTorqueController(Controller):
    """Computed torque on a nominal model, velocities by finite differences of positions.

    What a user would write by hand without the paper's estimator:
    τ = M̂(y)(q̈_r − K1 (y ⊖ q_r) − K2 (v̂ − q̇_r)) + Ĉ(y, v̂) v̂ + Ĝ(y), computed with
    RNEA on ``model`` (typically the URDF with a mass error), and
    v̂_k = (y_k ⊖ y_{k−1}) / Ts (zero at the first sample). Friction and disturbances are
    unknown to it.

    Args:
        model: The controller's nominal model (never the true plant): a ``pin.Model``
            (typically the URDF's with a mass error) or a :class:`Robot` for its URDF model.
        tracking_gains: K1 [1/s²], K2 [1/s].
        Ts: Control period [s], the finite-difference step.
        name: Name in tables.
    """

    def __init__(
        self,
        model: pin.Model | Robot,
        *args,
        tracking_gains: TrackingGains | None = None,
        Ts: float | None = None,
        name: str = "computed_torque",
    ):
        settings = positional_settings(
            "ComputedTorqueController", args, ("tracking_gains", "Ts"),
            {"tracking_gains": tracking_gains, "Ts": Ts},
        )  # fmt: skip
        missing("ComputedTorqueController", settings)
        tracking_gains, Ts = settings.values()
        if isinstance(model, Robot):
            model = model.model
        elif not isinstance(model, pin.Model):
            raise SettingsError(
                f"ComputedTorqueController takes a pin.Model or a Robot, got {type(model).__name__}"
            )
        self.model = model
        self.data = model.createData()
        self.nv, self.nq = model.nv, model.nq
        self.Ts = check_period(Ts)
        self.K1, self.K2 = tracking_gains.for_joints(self.nv)
        self.space = ConfigurationSpace(model)
        self.name = name
        self._y_prev: np.ndarray | None = None
        self._v = np.zeros(self.nv)

    def reset(self) -> None:
        """Forget the previous measurement (the next velocity estimate is zero)."""
        self._y_prev = None
        self._v = np.zeros(self.nv)

    @property
    def velocity_estimate(self) -> np.ndarray:
        """The finite-difference velocity v̂ [rad/s] of the last :meth:`update`."""
        return self._v

    def update(
        self,
        t: float,
        y: np.ndarray,
        reference: ReferenceSample,
        *,
        applied_torque: np.ndarray | None = None,
        true_state: TrueState | None = None,
    ) -> np.ndarray:
        """Inverse dynamics of the nominal model at (y, v̂) [N·m]."""
        if self._y_prev is None:
            if np.shape(y) != (self.nq,):
                raise SettingsError(
                    f"measurement y must have shape ({self.nq},), got {np.shape(y)}"
                )
            _check_reference(reference, self.nq, self.nv)
            self._v = np.zeros(self.nv)
        else:
            self._v = self.space.difference(self._y_prev, y) / self.Ts
        self._y_prev = np.array(y, dtype=float)
        q_r, v_r, a_r = reference
        a_des = a_r - self.K1 * self.space.difference(q_r, y) - self.K2 * (self._v - v_r)
        return pin.rnea(self.model, self.data, y, self._v, a_des).copy()


def robot_model(where: str, robot: Robot | pin.Model) -> pin.Model:
    """The Pinocchio model of ``robot``; a bare ``pin.Model`` is the deprecated form."""
    if isinstance(robot, Robot):
        return robot.model
    if isinstance(robot, pin.Model):
        deprecated(
            f"{where}(pin.Model, ...): pass the Robot (load_robot(...)) instead", stacklevel=4
        )
        return robot
    raise SettingsError(f"{where} takes a Robot (load_robot(...)), got {type(robot).__name__}")
