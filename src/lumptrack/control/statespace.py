r"""The sampled estimator and the frozen sampled loop as python-control ``StateSpace`` objects.

Requires the optional extra ``lumptrack[control]`` (``pip install control``); the package
is imported when one of these functions is called, never when lumptrack is imported.

- :func:`estimator_statespace`: one joint's high-gain estimator exactly as the
  controller runs it, inputs ``(y, A_e τ)``, outputs ``(ẑ1, ẑ2, η̂)``. With the linear
  measurement hold its update reads ``y_{k+1}``; the state ``x̃_k = x_k − Γ_Δ y_k``
  (``Γ_Δ`` the column of the increment ``y_{k+1} − y_k``) makes it causal, with the
  feed-through ``D = [Γ_Δ, 0]``.
- :func:`controller_statespace`: one joint's whole controller (estimator and law, the
  estimator fed the controller's own command), input ``y`` [rad], output ``τ`` [N·m].
- :func:`plant_statespace`: one joint's frozen plant ``q̈ = b τ`` with the torque held
  over the period (and ``delay`` samples on the measurement).
- :func:`loop_transfer`: the loop broken at the plant input, ``L = −K P``, whose margins
  and Bode plot a control engineer reads (``control.margin(L)``,
  ``control.bode_plot(L)``); closing it, ``control.feedback(L, 1)``, gives the poles of
  :func:`lumptrack.control.tuning.closed_loop_matrix`.
- :func:`frozen_loop_statespace`: the ``n``-joint frozen loop of
  :func:`~lumptrack.control.tuning.closed_loop_matrix`, input a torque disturbance at
  the plant [N·m] (through the plant and, by the measurement, into the estimator),
  output the joint positions [rad].

All are discrete with ``dt = Ts``; the reference is zero (the loop's stability and
margins do not depend on it).
"""

from __future__ import annotations

import importlib

import numpy as np

from lumptrack.control.controllers import RobustLawSettings
from lumptrack.control.estimator import DEFAULT_KAPPA, check_period, discretize
from lumptrack.control.old_forms import law_settings_kept
from lumptrack.control.tuning import _plant_step, closed_loop_matrix
from lumptrack.errors import MissingDependencyError, SettingsError


def _control():
    try:
        return importlib.import_module("control")
    except ImportError:
        raise MissingDependencyError(
            "the python-control views need the package 'control': pip install 'lumptrack[control]'"
        ) from None


def _scalar(x, name: str) -> float:
    x = float(x)
    if not (np.isfinite(x) and x > 0):
        raise SettingsError(f"{name} must be finite and > 0, got {x}")
    return x


def _estimator_matrices(lam, kappa, Ts, hold):
    Phi, Gamma = discretize(_scalar(lam, "λ"), np.asarray(kappa, dtype=float), Ts, hold)
    g_y, g_dy, g_u = Gamma[:, :1], Gamma[:, 1:2], Gamma[:, 2:3]
    B = np.hstack([Phi @ g_dy + g_y - g_dy, g_u])
    D = np.hstack([g_dy, np.zeros((3, 1))])
    return Phi, B, np.eye(3), D


def estimator_statespace(
    lam: float,
    Ts: float,
    *,
    kappa: tuple[float, float, float] = DEFAULT_KAPPA,
    hold: str = "linear",
):
    """One joint's sampled estimator: inputs ``(y [rad], A_e τ [rad/s²])``, outputs ``(ẑ1, ẑ2, η̂)``.

    Args:
        lam: Estimator gain λ [rad/s].
        Ts: Control period [s].
        kappa: Estimator polynomial (κ1, κ2, κ3).
        hold: Measurement hold (``"linear"`` or ``"zero"``).

    Returns:
        ``control.StateSpace`` with ``dt = Ts``; its poles are the eigenvalues of the
        estimator's transition matrix Φ.
    """
    control = _control()
    Ts = check_period(Ts)
    A, B, C, D = _estimator_matrices(lam, kappa, Ts, hold)
    return control.ss(A, B, C, D, dt=Ts, inputs=["y", "u"], outputs=["z1", "z2", "eta"], states=3)


def controller_statespace(
    a_e: float,
    lam: float,
    K1: float,
    K2: float,
    Ts: float,
    *,
    kappa: tuple[float, float, float] = DEFAULT_KAPPA,
    hold: str = "linear",
):
    """One joint's controller, ``y`` [rad] → ``τ`` [N·m], with a zero reference.

    ``τ_k = a_e⁻¹ (−η̂_k − K1 y_k − K2 ẑ2_k)``, the estimator fed ``a_e τ`` (its own
    command), as :class:`~lumptrack.control.controllers.RobustTrackingController` runs it.

    Args:
        a_e: The joint's entry of A_e [1/(kg·m²)].
        lam: Estimator gain λ [rad/s].
        K1: Position gain [1/s²].
        K2: Velocity gain [1/s].
        Ts: Control period [s].
        kappa: Estimator polynomial.
        hold: Measurement hold.
    """
    control = _control()
    Ts = check_period(Ts)
    a_e, K1, K2 = _scalar(a_e, "a_e"), _scalar(K1, "K1"), _scalar(K2, "K2")
    Phi, B, _, D = _estimator_matrices(lam, kappa, Ts, hold)
    b_y, b_u, d_y = B[:, :1], B[:, 1:], D[:, :1]
    C_tau = np.array([[0.0, -K2, -1.0]]) / a_e  # τ from (ẑ1, ẑ2, η̂)
    D_tau = C_tau @ d_y - K1 / a_e  # τ from y through the feed-through of x and K1
    A = Phi + a_e * b_u @ C_tau
    Bc = b_y + a_e * b_u @ D_tau
    return control.ss(A, Bc, C_tau, D_tau, dt=Ts, inputs=["y"], outputs=["tau"], states=3)


def plant_statespace(b: float, Ts: float, *, delay: int = 0):
    """One joint's frozen plant ``q̈ = b τ``, torque held over the period: ``τ`` → ``y``.

    Args:
        b: The joint's entry of M⁻¹(q) [1/(kg·m²)].
        Ts: Control period [s].
        delay: Measurement delay [samples], ≥ 0.
    """
    control = _control()
    Ts = check_period(Ts)
    b = _scalar(b, "b")
    if int(delay) != delay or delay < 0:
        raise SettingsError(f"delay must be a whole number of samples ≥ 0, got {delay}")
    P = _plant_step(np.array([[b]]), None, Ts)
    plant = control.ss(P[:, :2], P[:, 2:], [[1.0, 0.0]], [[0.0]], dt=Ts)
    for _ in range(int(delay)):
        plant = control.series(plant, control.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], dt=Ts))
    return plant


def loop_transfer(
    g: float,
    lam: float,
    K1: float,
    K2: float,
    Ts: float,
    *,
    kappa: tuple[float, float, float] = DEFAULT_KAPPA,
    hold: str = "linear",
    delay: int = 0,
):
    """The joint loop broken at the plant input, ``L = −K P`` (negative-feedback convention).

    Args:
        g: Gain ratio b/â of the true input gain to the controller's estimate [-] (the
            loop depends on ``b`` and ``â`` only through it, as in
            :func:`~lumptrack.control.tuning.joint_spectral_radius`).
        lam: Estimator gain λ [rad/s].
        K1: Position gain [1/s²].
        K2: Velocity gain [1/s].
        Ts: Control period [s].
        kappa: Estimator polynomial.
        hold: Measurement hold.
        delay: Measurement delay [samples].

    Returns:
        ``control.StateSpace``: ``control.margin(L)`` gives the gain and phase margins,
        and the closed loop ``control.feedback(L, 1)`` has the poles of the toolkit's
        frozen loop.
    """
    _control()
    K = controller_statespace(1.0, lam, K1, K2, Ts, kappa=kappa, hold=hold)
    P = plant_statespace(g, Ts, delay=delay)
    return -(K * P)


@law_settings_kept("frozen_loop_statespace", at=1, new="B, settings")
def frozen_loop_statespace(
    B: np.ndarray,
    settings: RobustLawSettings,
    *,
    delay: int = 0,
    damping: np.ndarray | None = None,
):
    """The frozen sampled loop of :func:`~lumptrack.control.tuning.closed_loop_matrix`.

    Input: a torque disturbance at the plant [N·m], ``(n,)``, held over the period. It
    moves the plant; the estimator is fed the command, not the disturbance, and sees the
    disturbance only through the measurement: with no measurement delay its update at
    sample k reads ``y_{k+1}`` (the linear hold's increment), which the disturbance of
    period k has already moved. Output: the joint positions [rad].

    The old form ``frozen_loop_statespace(B, A_e, lam, K1, K2, Ts, kappa=..., hold=...)``
    still works, with a :class:`DeprecationWarning`.

    Args:
        B: Frozen M⁻¹(q) [1/(kg·m²)], ``(n, n)``.
        settings: The law's settings (A_e, λ and κ, K1 and K2, Ts, hold):
            :class:`~lumptrack.control.controllers.RobustLawSettings`.
        delay: Measurement delay [samples].
        damping: Linear friction of the frozen plant (see ``closed_loop_matrix``).

    Returns:
        ``control.StateSpace`` with ``dt = Ts``; its poles' largest modulus is the
        loop's spectral radius. A constant disturbance has a zero static gain (η̂ takes
        it up), as in the controller itself.
    """
    control = _control()
    A = closed_loop_matrix(B, settings, delay=delay, damping=damping)
    Ts = settings.Ts
    B = np.atleast_2d(np.asarray(B, dtype=float))
    n = B.shape[0]
    P = _plant_step(B, damping, Ts)
    Bd = np.zeros((A.shape[0], n))
    Bd[: 2 * n] = P[:, 2 * n :]  # q_{k+1}, v_{k+1}
    if delay == 0:  # the estimator's y_{k+1} − y_k includes the disturbance
        lam = np.broadcast_to(settings.estimator_gains.lam, (n,))
        kappa = np.asarray(settings.estimator_gains.kappa)
        hold = settings.hold
        increment = np.array([discretize(float(x), kappa, Ts, hold)[1][:, 1] for x in lam])
        estimator = Bd[2 * n :].reshape(3, n, n)  # rows (ẑ1, ẑ2, η̂) × joint
        estimator += increment.T[:, :, None] * P[None, :n, 2 * n :]
    C = np.zeros((n, A.shape[0]))
    C[:, :n] = np.eye(n)
    return control.ss(A, Bd, C, np.zeros((n, n)), dt=Ts)
