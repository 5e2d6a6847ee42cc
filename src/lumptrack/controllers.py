r"""Tracking controllers: the paper's robust law and the baselines it is compared with.

Every controller is called once per control period the way a real robot calls it::

    tau = controller.update(t, y, reference_sample, applied_torque=tau_applied_last)

``y`` is the measured configuration, ``reference_sample`` the reference ``(q_r, q̇_r, q̈_r)``
at ``t`` and ``applied_torque`` the torque the actuators really applied over the previous
period (after saturation), so the estimator is fed what the plant felt.

The robust law (DESIGN.md §5, paper eq. 11 / 22–23) is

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

from lumptrack.configuration import ConfigurationSpace
from lumptrack.errors import SettingsError
from lumptrack.estimator import EstimatorGains, HighGainEstimator, check_period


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
    cond = np.linalg.cond(A_e)
    if not np.isfinite(cond) or cond > 1e12:
        raise SettingsError(
            f"A_e is singular (condition number {cond:.3g}); the law needs A_e⁻¹: give an "
            "invertible estimate of M⁻¹, e.g. positive_diagonal_A_e(...)"
        )
    return A_e


def matvec(A: np.ndarray, x: np.ndarray, diagonal: np.ndarray | None = None) -> np.ndarray:
    """``A x`` as row sums of ``A * x``, for one ``(nv, nv)`` matrix or a batch.

    Unlike ``A @ x`` (BLAS, whose summation order depends on the shapes), each row is
    summed the same way alone and in a batch, so batched runs match single runs to the
    bit. For a diagonal ``A`` the row sum is its one product, so ``diagonal * x`` gives
    the same numbers in one operation.

    Args:
        A: ``(..., nv, nv)``.
        x: ``(..., nv)``.
        diagonal: The diagonal of ``A``, ``(..., nv)``, given only if ``A`` is diagonal.

    Returns:
        ``(..., nv)``.
    """
    if diagonal is not None:
        return diagonal * x
    return np.add.reduce(A * x[..., None, :], axis=-1)


def diagonal_of(A: np.ndarray) -> np.ndarray | None:
    """The diagonal of ``A`` ``(..., nv, nv)`` if every off-diagonal entry is 0, else ``None``."""
    d = np.diagonal(A, axis1=-2, axis2=-1).copy()
    return d if np.array_equal(A, d[..., None] * np.eye(A.shape[-1])) else None


def positive_diagonal_A_e(values: np.ndarray) -> np.ndarray:
    """A diagonal A_e from positive entries [1/(kg·m²)], the common choice for arms."""
    values = np.atleast_1d(np.asarray(values, dtype=float))
    if values.ndim != 1 or not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise SettingsError(f"diagonal entries of A_e must be finite and > 0, got {values}")
    return np.diag(values)


def nominal_diagonal_A_e(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """Positive diagonal A_e = diag(M⁻¹(q)) of a *nominal* model at configuration ``q``.

    The diagonal of the inverse of a positive definite matrix is positive, so the result
    is always a valid positive diagonal A_e; it is sign-consistent with M⁻¹ on the
    diagonal. Use the nominal URDF, never the true plant, to stay honest.
    """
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
    """

    name: str = "controller"
    requires_true_state: bool = False
    nv: int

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


class RobustTrackingController(Controller):
    """The paper's high-gain-estimator controller (DESIGN.md §4–§5).

    Args:
        model: Any Pinocchio model of the robot; only its configuration space is used
            (joint kinds), never its inertias.
        A_e: Constant estimate of M⁻¹, ``(nv, nv)`` or its diagonal ``(nv,)``.
        estimator_gains: λ per joint [rad/s] and κ.
        tracking_gains: K1 [1/s²], K2 [1/s].
        Ts: Control period [s].
        use_eta: Cancel η̂ in the law (the paper). ``False`` is the ablation that shows
            what the lumped state buys: the estimator still runs, its η̂ is not used.
        hold: Measurement hold of the estimator's discretization (see
            :class:`~lumptrack.estimator.HighGainEstimator`).
        name: Name in tables.
    """

    def __init__(
        self,
        model: pin.Model,
        A_e: np.ndarray,
        estimator_gains: EstimatorGains,
        tracking_gains: TrackingGains,
        Ts: float,
        *,
        use_eta: bool = True,
        hold: str = "linear",
        name: str = "robust",
    ):
        self.nv = model.nv
        self.nq = model.nq
        self.Ts = check_period(Ts)
        self.A_e = check_A_e(A_e, self.nv)
        self.A_e_inv = np.linalg.inv(self.A_e)
        self._diagonals = diagonal_of(self.A_e), diagonal_of(self.A_e_inv)
        self.K1, self.K2 = tracking_gains.for_joints(self.nv)
        self.estimator = HighGainEstimator(model, estimator_gains, self.Ts, hold)
        self.space = ConfigurationSpace(model)
        self.use_eta = bool(use_eta)
        self.name = name
        self._y_prev: np.ndarray | None = None
        self._tau_prev = np.zeros(self.nv)

    def reset(self) -> None:
        """Restart the estimator from the next measurement (bumpless)."""
        self._y_prev = None
        self._tau_prev = np.zeros(self.nv)

    @property
    def velocity_estimate(self) -> np.ndarray:
        """ẑ2 [rad/s] used by the last :meth:`update`."""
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
        """τ = A_e⁻¹(−η̂ + q̈_r + ν) [N·m] from the measured configuration ``y``."""
        estimator = self.estimator
        if self._y_prev is None:
            if np.shape(y) != (self.nq,):
                raise SettingsError(
                    f"measurement y must have shape ({self.nq},), got {np.shape(y)}"
                )
            _check_reference(reference, self.nq, self.nv)
            estimator.reset(y)
        else:
            tau = self._tau_prev if applied_torque is None else applied_torque
            estimator.advance(self._y_prev, y, matvec(self.A_e, tau, self._diagonals[0]))
        q_r, v_r, a_r = reference
        nu = -self.K1 * self.space.difference(q_r, y) - self.K2 * (estimator.velocity - v_r)
        demand = a_r + nu - estimator.eta if self.use_eta else a_r + nu
        tau = matvec(self.A_e_inv, demand, self._diagonals[1])
        self._y_prev = y
        self._tau_prev = tau
        return tau


class PerfectController(Controller):
    """The paper's full-knowledge baseline (eq. 7), with true model, velocity and τ_d.

    τ = M(q)(q̈_r − K1 e − K2 ė) + C q̇ + G + B(q̇) − τ_d, computed with RNEA on the
    plant's true model in force at ``t``.

    Args:
        plant: The true plant (model, friction, disturbance).
        tracking_gains: K1 [1/s²], K2 [1/s].
    """

    requires_true_state = True

    def __init__(self, plant, tracking_gains: TrackingGains, *, name: str = "perfect"):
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
