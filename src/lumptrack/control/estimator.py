r"""The high-gain estimator (paper eq. 10 / 21; ``docs/theory/estimator.md``), for n joints.

For joint k, with measured position :math:`y_k` and :math:`e_k = y_k - \hat z_{1,k}`:

.. math::

    \dot{\hat z}_{1,k} &= \hat z_{2,k} + \lambda_k \kappa_1 e_k \\
    \dot{\hat z}_{2,k} &= \hat\eta_k + (A_e \tau)_k + \lambda_k^2 \kappa_2 e_k \\
    \dot{\hat\eta}_k   &= \lambda_k^3 \kappa_3 e_k

:math:`\hat z_2` estimates :math:`\dot q` and :math:`\hat\eta` the lumped uncertainty η.
The error dynamics have poles :math:`\lambda_k` times the roots of
:math:`s^3 + \kappa_1 s^2 + \kappa_2 s + \kappa_3` (Hurwitz iff all κ > 0 and
κ1 κ2 > κ3); the default κ = (3, 3, 1) puts a triple pole at :math:`-\lambda_k`.

In sampled time the estimator is linear in its own state and is discretized *exactly*
(one matrix exponential at construction), never by forward Euler, which is unstable for
λ·Ts ≥ 2. The torque is held over each period, as the actuator holds it. The
measurement is by default interpolated linearly between consecutive samples, which the
estimator can do causally because its state at ``t_k`` is needed only once ``y_k`` is in:
holding ``y`` instead (``hold="zero"``) feeds the estimator a staircase whose steps it
reads, at λ·Ts ~ 0.4, as a bias in η̂ proportional to the joint speed (tens of rad/s² on
the RR arm at 5 rad/s) and adds one sample of lag. Positions live on the
configuration manifold: :math:`\hat z_1` is a configuration and the innovation is
``pin.difference``; the update is written in coordinates centred on :math:`\hat z_1`,
which is exact because the dynamics are invariant to a common shift of y and ẑ1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import scipy.linalg

from lumptrack import _kernels as kernels
from lumptrack._numbers import real_array, real_number
from lumptrack.errors import SettingsError

DEFAULT_KAPPA = (3.0, 3.0, 1.0)


def check_kappa(kappa: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    """Return κ as an array or raise :class:`SettingsError` if it is not Hurwitz."""
    kappa = real_array(kappa, "kappa")
    if kappa.shape != (3,) or not np.all(np.isfinite(kappa)):
        raise SettingsError(f"kappa must be three finite numbers (κ1, κ2, κ3), got {kappa}")
    k1, k2, k3 = kappa
    if not (k1 > 0 and k2 > 0 and k3 > 0 and k1 * k2 > k3):
        raise SettingsError(
            f"kappa = ({k1:g}, {k2:g}, {k3:g}) is not Hurwitz: s³ + κ1 s² + κ2 s + κ3 needs "
            f"κ1, κ2, κ3 > 0 and κ1·κ2 > κ3 (here κ1·κ2 = {k1 * k2:g}); the default "
            "(3, 3, 1) gives a triple pole at −λ"
        )
    return kappa


def check_period(Ts: float) -> float:
    """Return the control period [s] or raise :class:`SettingsError`."""
    Ts = real_number(Ts, "the control period Ts [s]")
    if not (np.isfinite(Ts) and Ts > 0):
        raise SettingsError(f"the control period Ts must be finite and > 0 [s], got {Ts}")
    return Ts


def continuous_matrices(lam: float, kappa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint continuous-time estimator ``x' = A x + B [y, u]`` with ``x = (ẑ1, ẑ2, η̂)``.

    Args:
        lam: Estimator gain λ [rad/s].
        kappa: (κ1, κ2, κ3).

    Returns:
        ``A`` of shape ``(3, 3)`` and ``B`` of shape ``(3, 2)``; ``u = (A_e τ)_k``.
    """
    k1, k2, k3 = kappa
    gains = np.array([lam * k1, lam**2 * k2, lam**3 * k3])
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    A[:, 0] = -gains
    B = np.column_stack([gains, [0.0, 1.0, 0.0]])
    return A, B


MEASUREMENT_HOLDS = ("linear", "zero")


def discretize(
    lam: float, kappa: np.ndarray, Ts: float, hold: str = "linear"
) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretization of :func:`continuous_matrices` over one period.

    The torque is held over the period (it is: the actuator holds it). The measurement
    between two samples is either interpolated linearly (``hold="linear"``, the default)
    or held at the first sample (``hold="zero"``, the literal reading of the paper).

    Returns:
        ``Phi`` ``(3, 3)`` and ``Gamma`` ``(3, 3)`` with
        ``x⁺ = Phi x + Gamma [y_k, y_{k+1} − y_k, u_k]``; for ``hold="zero"`` the middle
        column is zero.
    """
    if hold not in MEASUREMENT_HOLDS:
        raise SettingsError(f"measurement hold must be one of {MEASUREMENT_HOLDS}, got {hold!r}")
    A, B = continuous_matrices(lam, kappa)
    # augmented state (x, w, ẇ, u): x' = A x + B_y w + B_u u, w' = ẇ, ẇ' = 0, u' = 0
    F = np.zeros((6, 6))
    F[:3, :3] = A
    F[:3, 3] = B[:, 0]
    F[:3, 5] = B[:, 1]
    F[3, 4] = 1.0
    E = scipy.linalg.expm(F * Ts)
    Gamma = np.column_stack([E[:3, 3], E[:3, 4] / Ts, E[:3, 5]])
    if hold == "zero":
        Gamma[:, 1] = 0.0
    return E[:3, :3], Gamma


@dataclass(frozen=True)
class EstimatorGains:
    """Gains of the high-gain estimator.

    Attributes:
        lam: λ per joint [rad/s], shape ``(nv,)`` (a scalar is repeated).
        kappa: (κ1, κ2, κ3), Hurwitz.
    """

    lam: np.ndarray
    kappa: tuple[float, float, float] = DEFAULT_KAPPA

    def __post_init__(self):
        lam = np.atleast_1d(real_array(self.lam, "estimator gain λ"))
        if lam.ndim != 1 or not np.all(np.isfinite(lam)) or np.any(lam <= 0):
            raise SettingsError(f"estimator gain λ must be finite and > 0 [rad/s], got {lam}")
        object.__setattr__(self, "lam", lam)
        object.__setattr__(self, "kappa", tuple(check_kappa(self.kappa)))

    def for_joints(self, nv: int) -> np.ndarray:
        """λ as an array of shape ``(nv,)``."""
        if self.lam.size == 1:
            return np.full(nv, self.lam[0])
        if self.lam.size != nv:
            raise SettingsError(f"λ has {self.lam.size} entries for a robot with {nv} joints")
        return self.lam


class HighGainEstimator:
    """Sampled high-gain estimator of positions, velocities and the lumped state η.

    It is fed the measured positions and the torque actually applied, nothing else.

    Args:
        model: Pinocchio model defining the configuration space (any model of the robot).
        gains: λ per joint and κ.
        Ts: Sample period [s].
        hold: How the measurement is taken between samples: ``"linear"`` (interpolated
            between consecutive samples; no bias on ramps, no sample of lag) or ``"zero"``
            (held; its staircase biases η̂ in proportion to the velocity).
    """

    def __init__(self, model: pin.Model, gains: EstimatorGains, Ts: float, hold: str = "linear"):
        self.nv = nv = model.nv
        self.Ts = check_period(Ts)
        self.gains = gains
        self.lam = gains.for_joints(nv)
        kappa = np.asarray(gains.kappa)
        self.hold = hold
        self.coefficients = estimator_coefficients(self.lam, kappa, self.Ts, hold)
        self.layout = kernels.joint_layout(model)
        self.workspace = np.zeros((kernels.ESTIMATOR_ROWS, nv))
        self.positions = np.zeros((2, model.nq))  # ẑ1, and the controller's last y
        self.velocity = self.workspace[kernels.Z2]
        """ẑ2 [rad/s], ``(nv,)`` (a view of the state: copy it to keep it)."""
        self.eta = self.workspace[kernels.ETA]
        """η̂ [rad/s²], ``(nv,)`` (a view of the state: copy it to keep it)."""
        self._started = False

    @property
    def position(self) -> np.ndarray | None:
        """ẑ1, the estimated configuration ``(nq,)``; ``None`` before :meth:`reset`."""
        return self.positions[kernels.Z1] if self._started else None

    @property
    def poles(self) -> np.ndarray:
        """Continuous-time estimator poles [rad/s], shape ``(nv, 3)``."""
        roots = np.roots([1.0, *self.gains.kappa])
        return self.lam[:, None] * roots[None, :]

    def reset(self, y0: np.ndarray) -> None:
        """Bumpless start: ẑ1 = y(0), ẑ2 = 0, η̂ = 0."""
        self.positions[kernels.Z1] = y0
        self.workspace[kernels.Z2] = 0.0
        self.workspace[kernels.ETA] = 0.0
        self._started = True

    def load_state(self, workspace: np.ndarray, positions: np.ndarray) -> None:
        """Take a state computed by :func:`lumptrack._kernels.estimator_advance` elsewhere.

        Args:
            workspace: ``(ESTIMATOR_ROWS, nv)`` kernel workspace (ẑ2 and η̂ among its rows).
            positions: ``(2, nq)``: ẑ1 and the last measurement.
        """
        self.workspace[:] = workspace
        self.positions[:] = positions
        self._started = True

    def advance(self, y_start: np.ndarray, y_end: np.ndarray, u: np.ndarray) -> None:
        """Propagate the estimate over one period.

        Args:
            y_start: Measured configuration at the start of the period, ``(nq,)``.
            y_end: Measured configuration at its end, ``(nq,)`` (unused by ``hold="zero"``).
            u: ``A_e τ`` with the torque applied over the period [rad/s²], ``(nv,)``.
        """
        if not self._started:
            raise SettingsError("reset the estimator with a first measurement before advancing")
        nq = self.positions.shape[1]
        self.workspace[kernels.INPUT] = kernels.vector(u, self.nv, "u = A_e τ")
        kernels.estimator_advance(
            self.workspace,
            self.positions,
            kernels.vector(y_start, nq, "y_start"),
            kernels.vector(y_end, nq, "y_end"),
            self.coefficients,
            self.layout,
        )


def estimator_coefficients(lam: np.ndarray, kappa: np.ndarray, Ts: float, hold: str) -> np.ndarray:
    """The exact discrete update of every joint as per-joint coefficients.

    In coordinates centred on ẑ1 the update of joint k is
    ``(δẑ1, ẑ2, η̂)⁺ = Σ_b C[b, :, k] X[b, k]`` with the inputs
    ``X = (ẑ2, η̂, y_k ⊖ ẑ1, y_{k+1} ⊖ y_k, (A_e τ)_k)``.

    Args:
        lam: λ per joint [rad/s], shape ``(nv,)``.
        kappa: (κ1, κ2, κ3).
        Ts: Sample period [s].
        hold: Measurement hold (see :func:`discretize`).

    Returns:
        ``C`` of shape ``(5, 3, nv)``.
    """
    C = np.zeros((5, 3, lam.size))
    for k, lam_k in enumerate(lam):
        Phi, Gamma = discretize(lam_k, kappa, Ts, hold)
        C[:, :, k] = (Phi[:, 1], Phi[:, 2], Gamma[:, 0], Gamma[:, 1], Gamma[:, 2])
    return C
