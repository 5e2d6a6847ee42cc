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

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from lumptrack import _kernels as kernels
from lumptrack._compat import deprecated, missing, positional_settings
from lumptrack.control.estimator import EstimatorGains, HighGainEstimator, check_period
from lumptrack.errors import SettingsError
from lumptrack.model._configuration import ConfigurationSpace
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
            value = np.atleast_1d(np.asarray(getattr(self, name), dtype=float))
            if value.ndim != 1 or not np.all(np.isfinite(value)) or np.any(value <= 0):
                raise SettingsError(f"tracking gain {name} must be finite and > 0, got {value}")
            object.__setattr__(self, name, value)

    @classmethod
    def from_bandwidth(cls, omega_c: float | np.ndarray) -> TrackingGains:
        """Critically damped gains K1 = ω_c², K2 = 2 ω_c for bandwidth ω_c [rad/s]."""
        omega = np.atleast_1d(np.asarray(omega_c, dtype=float))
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
    A_e = np.asarray(A_e, dtype=float)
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
    Minv = pin.computeMinverse(model, data, q)
    Minv = np.triu(Minv) + np.triu(Minv, 1).T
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
        name: Name in tables.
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
        name: str = "robust",
    ):
        settings = positional_settings(
            "RobustTrackingController", args, ("A_e", "estimator_gains", "tracking_gains", "Ts"),
            {"A_e": A_e, "estimator_gains": estimator_gains, "tracking_gains": tracking_gains,
             "Ts": Ts},
        )  # fmt: skip
        missing("RobustTrackingController", settings)
        A_e, estimator_gains, tracking_gains, Ts = settings.values()
        model = robot_model("RobustTrackingController", robot)
        self.nv = nv = model.nv
        self.nq = model.nq
        self.Ts = check_period(Ts)
        self._A_e = _frozen(check_A_e(A_e, nv))
        self._A_e_inv = _frozen(np.linalg.inv(self._A_e))
        self._K1, self._K2 = (_frozen(K) for K in tracking_gains.for_joints(nv))
        self.estimator = HighGainEstimator(model, estimator_gains, self.Ts, hold)
        self._use_eta = bool(use_eta)
        self._estimate_limits = estimate_limits
        self.name = name
        self.law_parameters = _frozen(law_parameters(self))
        estimator = self.estimator
        # what robust_update takes after the run's vectors, fixed at construction
        self._law = (
            self.law_parameters,
            estimator.coefficients,
            self._A_e[None],
            self._A_e_inv[None],
            estimator.layout,
        )
        self._started = False
        self._tau_prev = np.zeros(nv)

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

    def reset(self) -> None:
        """Restart the estimator from the next measurement (bumpless)."""
        self._started = False
        self._tau_prev = np.zeros(self.nv)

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
        self, estimator_workspace: np.ndarray, positions: np.ndarray, last_command: np.ndarray
    ) -> None:
        """Take the state :meth:`update` would have reached, computed elsewhere.

        The compiled loop of :mod:`lumptrack.sim._robust_loop` runs the same kernel as
        :meth:`update`; this leaves the controller as if :meth:`update` had run.

        Args:
            estimator_workspace: The estimator's kernel workspace, ``(ESTIMATOR_ROWS, nv)``.
            positions: ẑ1 and the last measurement, ``(2, nq)``.
            last_command: The last torque returned [N·m], ``(nv,)``.
        """
        self.estimator.load_state(estimator_workspace, positions)
        self._tau_prev = np.array(last_command, dtype=float)
        self._started = True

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

        One compiled call (:func:`lumptrack._kernels.robust_update`) advances the
        estimator with the applied torque and evaluates the law.
        """
        if len(reference) != 3:
            raise SettingsError("the reference sample must be (q_r, q̇_r, q̈_r)")
        q_r, v_r, a_r = reference
        tau_in = self._tau_prev if applied_torque is None else applied_torque
        vectors = (y, q_r, v_r, a_r, tau_in)
        if not _float_vectors(vectors):
            vectors = self._checked(vectors)  # lists, ints, matrices: convert or refuse
        estimator = self.estimator
        tau = np.empty(self.nv)
        first = not self._started
        if not kernels.robust_update(
            estimator.workspace, estimator.positions, *vectors, *self._law, first, tau
        ):
            self._checked(vectors)  # a vector of the wrong size: say which
        if not self._started:
            estimator.reset(y)  # what the kernel did: ẑ1 = y, ẑ2 = η̂ = 0
            self._started = True
        self._tau_prev = tau
        return tau


_FLOAT = np.dtype(float)


def _float_vectors(arrays: tuple) -> bool:
    """Whether every entry is a 1-D float64 array (what the kernel was compiled for)."""
    for x in arrays:
        if type(x) is not np.ndarray or x.dtype is not _FLOAT or x.ndim != 1:
            return False
    return True


def _frozen(array: np.ndarray) -> np.ndarray:
    """``array``, made read-only (a setting the compiled law has taken)."""
    array.flags.writeable = False
    return array


def law_parameters(controller: RobustTrackingController) -> np.ndarray:
    """The robust law's per-joint settings as the rows of :mod:`lumptrack._kernels`.

    Returns:
        ``(LAW_ROWS, nv)``: K1, K2, the anti-peaking bounds (inf for none) and 1 or 0
        for cancelling η̂.
    """
    P = np.empty((kernels.LAW_ROWS, controller.nv))
    P[kernels.K1], P[kernels.K2] = controller.K1, controller.K2
    if controller.estimate_limits is None:
        P[kernels.V_MAX] = P[kernels.ETA_MAX] = np.inf
    else:
        P[kernels.V_MAX], P[kernels.ETA_MAX] = controller.estimate_limits.for_joints(controller.nv)
    P[kernels.USE_ETA] = 1.0 if controller.use_eta else 0.0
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
