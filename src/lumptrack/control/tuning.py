r"""Gain design and stability certificates for the sampled robust controller.

Everything here is about one object, the *frozen, linearized, sampled closed loop*
(``docs/theory/sampled-loop.md``): the plant :math:`\ddot q = B\tau` with a constant input matrix
:math:`B = M^{-1}(q)` at a frozen configuration (gravity, Coriolis, friction and the
disturbance are exogenous and drop out of the stability question), the torque held over
each period (zero-order hold), an optional delay of whole samples on the measurement,
and the controller exactly as :class:`~lumptrack.control.controllers.RobustTrackingController`
runs it: at sample :math:`t_{k+1}` the estimator advances over :math:`[t_k, t_{k+1}]`
with :math:`y_k`, :math:`y_{k+1}` and :math:`A_e\tau_k`, through the very matrices of
:func:`lumptrack.control.estimator.discretize`, and then
:math:`\tau_{k+1} = A_e^{-1}(-\hat\eta_{k+1} - K_1 y_{k+1} - K_2\hat z_{2,k+1})`.
The loop is stable iff the spectral radius of its transition matrix is below 1.

For one joint the loop depends on :math:`B` and :math:`A_e` only through their ratio
:math:`g = b/\hat b`; :func:`joint_spectral_radius`, :func:`lambda_limit` and
:func:`gain_window` answer the per-joint questions, :func:`design_gains` turns a
control period and a bandwidth into checked gains, and :func:`certify_A_e` checks an
``A_e`` for a whole arm over sampled configurations. :func:`propose_diagonal_A_e`
chooses a diagonal ``A_e`` from a nominal model that maximizes the margin.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pinocchio as pin
import scipy.linalg
import scipy.optimize

from lumptrack._deprecations import positional_kept
from lumptrack.control.controllers import RobustLawSettings, TrackingGains, check_A_e
from lumptrack.control.estimator import (
    DEFAULT_KAPPA,
    MEASUREMENT_HOLDS,
    EstimatorGains,
    check_kappa,
    check_period,
    discretize,
)
from lumptrack.control.old_forms import OBJECTS, law_settings_kept
from lumptrack.errors import SampledStabilityWarning, SettingsError
from lumptrack.model.robots import Robot

STABILITY_MARGIN = 1.0 - 1e-9
"""A loop counts as stable when its spectral radius is below this (1 less round-off)."""

LAMBDA_TS_SEARCH = (1e-3, 50.0)
"""Range of λ·Ts searched for the stability limit."""

GAIN_RATIO_SEARCH = (1e-4, 1e4)
"""Range of g = b/b̂ searched for the stable window."""


def _check_delay(delay: int) -> int:
    if int(delay) != delay or delay < 0:
        raise SettingsError(f"delay must be a whole number of samples ≥ 0, got {delay}")
    return int(delay)


# -- the frozen loop -----------------------------------------------------------------------


def _unpacked(settings: RobustLawSettings) -> tuple:
    """``(A_e, lam, K1, K2, Ts)`` and ``{kappa, hold}`` of the settings, for the loop matrices."""
    gains = settings.estimator_gains
    tracking = settings.tracking_gains
    return (settings.A_e, gains.lam, tracking.K1, tracking.K2, settings.Ts), {
        "kappa": gains.kappa, "hold": settings.hold}  # fmt: skip


@law_settings_kept("closed_loop_matrix", at=1, new="B, settings")
def closed_loop_matrix(
    B: np.ndarray,
    settings: RobustLawSettings,
    *,
    delay: int = 0,
    damping: np.ndarray | None = None,
) -> np.ndarray:
    r"""Transition matrix of the frozen, linearized, sampled closed loop of ``n`` joints.

    The state at sample k (just after :math:`\tau_k` is computed) is
    ``(q_k, v_k, q_{k-1}, …, q_{k-d}, ẑ1_k, ẑ2_k, η̂_k)``, each block ``(n,)``; the
    measurement is :math:`y_k = q_{k-d}`.

    The old form ``closed_loop_matrix(B, A_e, lam, K1, K2, Ts, kappa=..., hold=...)``
    still works, with a :class:`DeprecationWarning`.

    Args:
        B: Frozen plant input matrix M⁻¹(q) [1/(kg·m²)], ``(n, n)``.
        settings: The law's settings (A_e, λ and κ, K1 and K2, Ts, hold): a
            :class:`~lumptrack.control.controllers.RobustLawSettings` for ``n`` joints.
        delay: Measurement delay d [samples], ≥ 0.
        damping: Linear friction D [N·m·s/rad], ``(n, n)`` or ``(n,)`` for a diagonal,
            making the plant q̈ = B (τ − D q̇); default none. The estimator lumps
            friction into η, but its damping still acts on the loop's fast modes.

    Returns:
        The ``((5 + d) n, (5 + d) n)`` matrix mapping the state at k to the state at k + 1.
    """
    law, options = _unpacked(settings)
    return _loop_matrix(B, *law, delay=delay, damping=damping, **options)


def _loop_matrix(
    B: np.ndarray,
    A_e: np.ndarray,
    lam: np.ndarray,
    K1: np.ndarray,
    K2: np.ndarray,
    Ts: float,
    *,
    kappa: tuple[float, float, float] | np.ndarray = DEFAULT_KAPPA,
    delay: int = 0,
    hold: str = "linear",
    damping: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`closed_loop_matrix` of the settings unpacked (the form the searches use)."""
    B = np.atleast_2d(np.asarray(B, dtype=float))
    n = B.shape[0]
    if B.shape != (n, n) or not np.all(np.isfinite(B)):
        raise SettingsError(f"B = M⁻¹(q) must be a finite square matrix, got shape {B.shape}")
    A_e = check_A_e(A_e, n)
    try:
        lam, K1, K2 = (np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in (lam, K1, K2))
    except ValueError as exc:
        raise SettingsError(f"λ, K1 and K2 must have 1 or {n} entries") from exc
    kappa = check_kappa(kappa)
    d = _check_delay(delay)
    Ts = check_period(Ts)
    A_e_inv = np.linalg.inv(A_e)
    mats = [_discretized(float(lam[j]), tuple(kappa), Ts, hold) for j in range(n)]
    Phi = np.array([m[0] for m in mats])  # (n, 3, 3)
    Gamma = np.array([m[1] for m in mats])  # (n, 3, 3)

    dim = (5 + d) * n
    Z = np.eye(dim)  # columns: unit states, propagated through one linear step
    q, v = Z[:n], Z[n : 2 * n]
    hist = [Z[(2 + i) * n : (3 + i) * n] for i in range(d)]  # q_{k-1}, ..., q_{k-d}
    x = Z[(2 + d) * n :].reshape(3, n, dim)  # (ẑ1, ẑ2, η̂) blocks
    y_k = q if d == 0 else hist[d - 1]
    # the law of RobustTrackingController.update with a zero reference
    tau = A_e_inv @ (-x[2] - K1[:, None] * y_k - K2[:, None] * x[1])
    # zero-order hold of τ over the period: exact discretization of q̈ = B (τ − D q̇)
    P = _plant_step(B, damping, Ts)
    q_next = P[:n, :n] @ q + P[:n, n : 2 * n] @ v + P[:n, 2 * n :] @ tau
    v_next = P[n : 2 * n, :n] @ q + P[n : 2 * n, n : 2 * n] @ v + P[n : 2 * n, 2 * n :] @ tau
    hist_next = ([q] + hist[:-1]) if d > 0 else []
    y_next = q_next if d == 0 else hist_next[d - 1]
    u = A_e @ tau
    inputs = np.stack([y_k, y_next - y_k, u])  # (3, n, dim)
    x_next = np.einsum("jab,bjm->ajm", Phi, x) + np.einsum("jab,bjm->ajm", Gamma, inputs)
    return np.vstack([q_next, v_next, *hist_next, x_next.reshape(3 * n, dim)])


@law_settings_kept("frozen_loops", at=1, new="B, settings")
def frozen_loops(
    B: np.ndarray,
    settings: RobustLawSettings,
    *,
    delay: int = 0,
    damping: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`closed_loop_matrix` for many frozen input matrices ``B`` ``(N, n, n)`` at once.

    Without damping the loop is affine in B (the torque enters the plant step through B
    only, and the plant step feeds the estimator linearly): ``A(B) = A(0) + C B T`` with T
    the law's map from the state to τ, so two evaluations give every loop.

    Args:
        B: Frozen input matrices M⁻¹(q) [1/(kg·m²)], ``(N, n, n)`` (or one ``(n, n)``).
        settings: The law's settings (:class:`~lumptrack.control.controllers.RobustLawSettings`).
        delay: Measurement delay [samples].
        damping: Linear friction D [N·m·s/rad] (see :func:`closed_loop_matrix`).

    Returns:
        The transition matrices, ``(N, (5 + d) n, (5 + d) n)``.
    """
    law, options = _unpacked(settings)
    return _frozen_loops(B, *law, delay=delay, damping=damping, **options)


def _frozen_loops(
    B, A_e, lam, K1, K2, Ts, *, kappa=DEFAULT_KAPPA, delay=0, hold="linear", damping=None
) -> np.ndarray:
    """:func:`frozen_loops` of the settings unpacked."""
    B = np.asarray(B, dtype=float)
    if B.ndim == 2:
        B = B[None]
    options = {"kappa": kappa, "delay": delay, "hold": hold}
    if damping is not None or len(B) <= B.shape[1] + 2:  # damped, or fewer than it costs
        return np.array(
            [_loop_matrix(b, A_e, lam, K1, K2, Ts, damping=damping, **options) for b in B]
        )
    zero, C, T = loop_factors(B.shape[1], A_e, lam, K1, K2, Ts, **options)
    return zero[None] + np.einsum("an,knm,mb->kab", C, B, T, optimize=True)


def loop_factors(
    n: int,
    A_e: np.ndarray,
    lam: np.ndarray,
    K1: np.ndarray,
    K2: np.ndarray,
    Ts: float,
    *,
    kappa: tuple[float, float, float] | np.ndarray = DEFAULT_KAPPA,
    delay: int = 0,
    hold: str = "linear",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The undamped frozen loop as ``A(B) = A0 + C B T`` (see :func:`frozen_loops`).

    Built once (``n + 2`` loop matrices) and reused for any number of input matrices B:
    ``A0 + C @ B @ T`` is :func:`closed_loop_matrix` of B without damping.

    Returns:
        ``A0`` ``(m, m)``, ``C`` ``(m, n)`` and ``T`` ``(n, m)``, with m = (5 + delay) n.
    """
    options = {"kappa": kappa, "delay": delay, "hold": hold}
    zero = _loop_matrix(np.zeros((n, n)), A_e, lam, K1, K2, Ts, **options)
    unit = _loop_matrix(np.eye(n), A_e, lam, K1, K2, Ts, **options)
    # τ = T x (the law, read off the first plant row block: q⁺ − q⁰⁺ = ½Ts² B τ at B = I)
    T = (unit[:n] - zero[:n]) / (0.5 * Ts**2)
    C = np.zeros((zero.shape[0], n))
    for j in range(n):  # the response of the loop to a unit B e_j eᵀ_j… column by column
        Bj = np.zeros((n, n))
        Bj[j, j] = 1.0
        Cj = _loop_matrix(Bj, A_e, lam, K1, K2, Ts, **options) - zero
        C[:, j] = Cj @ np.linalg.pinv(T[j : j + 1]).ravel()
    return zero, C, T


@lru_cache(maxsize=4096)
def _discretized(lam: float, kappa: tuple, Ts: float, hold: str) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~lumptrack.control.estimator.discretize`, memoized for the many searches here."""
    return discretize(lam, np.asarray(kappa), Ts, hold)


def _plant_step(B: np.ndarray, damping: np.ndarray | None, Ts: float) -> np.ndarray:
    """``[q⁺; v⁺] = P [q; v; τ]`` for q̈ = B (τ − D q̇) with τ held, ``(2n, 3n)``.

    With B symmetric positive definite and D symmetric (friction), ``A = −B D`` is similar
    to the symmetric ``−K = −S D S`` (S = B^½), so the step is in closed form through the
    eigenvalues k of K: ``e^{A Ts} = S V e^{−k Ts} Vᵀ S⁻¹``, ``q⁺ = q + Ts φ1 v + Ts² φ2 B τ``
    and ``v⁺ = e^{A Ts} v + Ts φ1 B τ`` with φ1(z) = (e^z − 1)/z, φ2(z) = (e^z − 1 − z)/z²
    of A Ts. Otherwise the matrix exponential of the augmented system.
    """
    n = B.shape[0]
    eye = np.eye(n)
    if damping is None:  # the double integrator in closed form
        return np.block([[eye, Ts * eye, 0.5 * Ts**2 * B], [0 * eye, eye, Ts * B]])
    D = np.asarray(damping, dtype=float)
    if D.ndim == 1:
        D = np.diag(np.broadcast_to(D, (n,)))
    b_values, b_vectors = np.linalg.eigh(B)
    if np.allclose(B, B.T, rtol=0, atol=1e-12 * np.abs(B).max()) and np.allclose(D, D.T) \
            and b_values.min() > 0:  # fmt: skip
        S = (b_vectors * np.sqrt(b_values)) @ b_vectors.T
        S_inv = (b_vectors / np.sqrt(b_values)) @ b_vectors.T
        k, V = np.linalg.eigh(S @ D @ S)
        z = -k * Ts
        small = np.abs(z) < 1e-4  # series: φ1 = 1 + z/2 + z²/6, φ2 = 1/2 + z/6 + z²/24
        safe = np.where(small, 1.0, z)
        phi1 = np.where(small, 1 + z / 2 + z**2 / 6, np.expm1(safe) / safe)
        phi2 = np.where(small, 0.5 + z / 6 + z**2 / 24, (np.expm1(safe) - safe) / safe**2)
        left, right = S @ V, V.T @ S_inv
        E, F1, F2 = ((left * f) @ right for f in (np.exp(z), phi1, phi2))
        return np.block([[eye, Ts * F1, Ts**2 * F2 @ B], [0 * eye, E, Ts * F1 @ B]])
    F = np.zeros((3 * n, 3 * n))
    F[:n, n : 2 * n] = np.eye(n)
    F[n : 2 * n, n : 2 * n] = -B @ D
    F[n : 2 * n, 2 * n :] = B
    return scipy.linalg.expm(F * Ts)[: 2 * n]


def spectral_radius(matrix: np.ndarray) -> float:
    """Largest eigenvalue modulus of a square matrix."""
    return float(np.max(np.abs(np.linalg.eigvals(matrix))))


def joint_spectral_radius(
    g: float,
    lam: float,
    K1: float,
    K2: float,
    Ts: float,
    *,
    kappa: tuple[float, float, float] | np.ndarray = DEFAULT_KAPPA,
    delay: int = 0,
    hold: str = "linear",
) -> float:
    """Spectral radius of one joint's sampled loop with gain ratio ``g = b/b̂``.

    Args:
        g: True input gain over the controller's estimate, b/A_e[k, k] [-].
        lam: Estimator gain λ [rad/s].
        K1: Position gain [1/s²].
        K2: Velocity gain [1/s].
        Ts: Control period [s].
        kappa: Estimator polynomial.
        delay: Measurement delay [samples].
        hold: Measurement hold of the estimator.
    """
    return spectral_radius(
        _loop_matrix([[g]], [[1.0]], [lam], [K1], [K2], Ts, kappa=kappa, delay=delay, hold=hold)
    )


def geometric_bisection(
    stable, lo: float, hi: float, *, rel_tol: float = 2e-3
) -> tuple[float, float]:
    """Bisect geometrically between a stable ``lo`` and an unstable ``hi`` (both > 0).

    Returns:
        The last stable and unstable values, within a factor ``1 + rel_tol``.
    """
    while hi / lo > 1.0 + rel_tol:
        mid = np.sqrt(lo * hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def _boundary(stable, lo: float, hi: float) -> float:
    """The last stable value of :func:`geometric_bisection`."""
    return geometric_bisection(stable, lo, hi)[0]


def lambda_limit(
    Ts: float,
    *,
    K1: float,
    K2: float,
    g: float = 1.0,
    kappa: tuple[float, float, float] | np.ndarray = DEFAULT_KAPPA,
    delay: int = 0,
    hold: str = "linear",
    lam_min: float | None = None,
) -> float:
    """Largest λ [rad/s] for which one joint's sampled loop is stable.

    The search starts at ``lam_min`` (default ``3 √K1``, an estimator three times faster
    than the tracking loop), which must itself be stable, walks up in λ·Ts until the
    loop becomes unstable (up to λ·Ts = 50) and bisects that boundary to 0.2 %.

    Returns:
        The limit λ_max [rad/s]; ``inf`` if the loop stays stable up to λ·Ts = 50.

    Raises:
        SettingsError: The loop is already unstable at ``lam_min``.
    """
    Ts = check_period(Ts)
    lam_min = 3.0 * np.sqrt(K1) if lam_min is None else float(lam_min)

    def stable(lam: float) -> bool:
        rho = joint_spectral_radius(g, lam, K1, K2, Ts, kappa=kappa, delay=delay, hold=hold)
        return rho < STABILITY_MARGIN

    if not stable(lam_min):
        raise SettingsError(
            f"the sampled loop is unstable already at λ = {lam_min:.4g} rad/s (Ts = {Ts:g} s, "
            f"K1 = {K1:g}, K2 = {K2:g}, g = {g:g}, delay {delay}): lower the tracking "
            "bandwidth ω_c or the control period"
        )
    grid = np.geomspace(lam_min, LAMBDA_TS_SEARCH[1] / Ts, 30)
    prev = lam_min
    for lam in grid[1:]:
        if not stable(lam):
            return _boundary(stable, prev, lam)
        prev = lam
    return np.inf


def gain_window(
    lam: float,
    K1: float,
    K2: float,
    Ts: float,
    *,
    kappa: tuple[float, float, float] | np.ndarray = DEFAULT_KAPPA,
    delay: int = 0,
    hold: str = "linear",
    rel_tol: float = 2e-3,
) -> tuple[float, float]:
    """Stable window ``(g_lo, g_hi)`` of the gain ratio g = b/b̂ around g = 1 for one joint.

    Returns ``(nan, nan)`` when the loop is unstable even at g = 1; an end that is not
    reached within 10⁻⁴ … 10⁴ is reported as that bound. ``rel_tol`` is the relative
    accuracy of each end (the last stable value is returned, so the window is inner).

    The joint's loop is affine in g (:func:`frozen_loops`), ``A(g) = A(0) + g (A(1) − A(0))``:
    two loop matrices are built once, each trial is one small eigenvalue problem, the
    coarse grid is one batch, and the answer is memoized (the tuner and the diagnosis ask
    the same windows again and again).
    """
    Ts = check_period(Ts)
    delay = _check_delay(delay)
    kappa = tuple(float(k) for k in check_kappa(kappa))
    return _gain_window(float(lam), float(K1), float(K2), Ts, kappa, delay, hold, float(rel_tol))


@lru_cache(maxsize=4096)
def _joint_loop(lam, K1, K2, Ts, kappa, delay, hold) -> tuple[np.ndarray, np.ndarray]:
    """One joint's loop as ``A(g) = zero + g · slope`` (it is affine in g = b/b̂)."""
    options = {"kappa": kappa, "delay": delay, "hold": hold}
    zero = _loop_matrix([[0.0]], [[1.0]], [lam], [K1], [K2], Ts, **options)
    slope = _loop_matrix([[1.0]], [[1.0]], [lam], [K1], [K2], Ts, **options) - zero
    return zero, slope


def modal_radii(
    minv: np.ndarray,
    A_e: np.ndarray,
    lam: np.ndarray,
    K1: np.ndarray,
    K2: np.ndarray,
    Ts: float,
    *,
    kappa: tuple[float, float, float] | np.ndarray = DEFAULT_KAPPA,
    delay: int = 0,
    hold: str = "linear",
) -> np.ndarray | None:
    """Spectral radii of the undamped frozen loops of ``minv`` ``(N, n, n)``, mode by mode.

    With the same λ, K1, K2 on every joint the joints' loops differ only through
    G = M⁻¹ A_e⁻¹, and with M⁻¹ and A_e symmetric positive definite G is similar to a
    symmetric positive definite matrix: in its eigenvector coordinates the loop is ``n``
    one-joint loops with g the eigenvalues of G. The radius of the whole loop is the
    largest of theirs, from ``n`` small eigenvalue problems instead of one of size
    (5 + d) n.

    Returns:
        The radii ``(N,)``, or ``None`` when the gains differ between joints or A_e is
        not symmetric positive definite (use :func:`frozen_loops`).
    """
    lam, K1, K2 = (np.atleast_1d(np.asarray(x, dtype=float)) for x in (lam, K1, K2))
    if any(np.ptp(x) > 0 for x in (lam, K1, K2)):
        return None
    if not np.allclose(A_e, A_e.T, rtol=1e-12, atol=0) or np.linalg.eigvalsh(A_e).min() <= 0:
        return None
    kappa = tuple(float(k) for k in check_kappa(kappa))
    zero, slope = _joint_loop(float(lam[0]), float(K1[0]), float(K2[0]), check_period(Ts),
                              kappa, _check_delay(delay), hold)  # fmt: skip
    # eig(M⁻¹ A_e⁻¹) = eig(R M⁻¹ Rᵀ) with A_e⁻¹ = Rᵀ R: symmetric, so real
    R = np.linalg.cholesky(np.linalg.inv(A_e)).T
    g = np.linalg.eigvalsh(R @ minv @ R.T)  # (N, n)
    loops = zero + g.reshape(-1)[:, None, None] * slope
    return np.max(np.abs(np.linalg.eigvals(loops)), axis=1).reshape(g.shape).max(axis=1)


@lru_cache(maxsize=4096)
def _gain_window(lam, K1, K2, Ts, kappa, delay, hold, rel_tol) -> tuple[float, float]:
    zero, slope = _joint_loop(lam, K1, K2, Ts, kappa, delay, hold)

    def radii(g: np.ndarray) -> np.ndarray:
        return np.max(np.abs(np.linalg.eigvals(zero + g[:, None, None] * slope)), axis=1)

    def stable(g: float) -> bool:
        return bool(radii(np.array([g]))[0] < STABILITY_MARGIN)

    if not stable(1.0):
        return (np.nan, np.nan)
    lo_bound, hi_bound = GAIN_RATIO_SEARCH
    ends = []
    for direction in (-1, 1):
        prev = 1.0
        end = lo_bound if direction < 0 else hi_bound
        grid = np.geomspace(1.0, end, 41)[1:]
        inside = radii(grid) < STABILITY_MARGIN
        for g, ok in zip(grid, inside, strict=True):
            if not ok:
                if direction > 0:
                    end = geometric_bisection(stable, prev, g, rel_tol=rel_tol)[0]
                else:  # bisect in 1/g so that the stable side is the lower one
                    inverse = geometric_bisection(
                        lambda r: stable(1.0 / r), 1.0 / prev, 1.0 / g, rel_tol=rel_tol
                    )[0]
                    end = 1.0 / inverse
                break
            prev = g
        ends.append(end)
    return (ends[0], ends[1])


# -- gain design ---------------------------------------------------------------------------


@dataclass(frozen=True)
class GainDesign:
    """Gains for a control period, checked on each joint's sampled loop.

    Attributes:
        estimator_gains: λ per joint and κ.
        tracking_gains: K1 = ω_c², K2 = 2 ω_c per joint.
        Ts: Control period [s].
        delay: Measurement delay [samples] the check assumed.
        hold: Measurement hold of the estimator.
        lam_max: Largest stable λ per joint for this Ts at g = 1 [rad/s], ``(nv,)``.
        spectral_radius: Spectral radius of each joint's loop at g = 1, ``(nv,)``.
        gain_window: Stable window of g = b/b̂ per joint, ``(nv, 2)``.
    """

    estimator_gains: EstimatorGains
    tracking_gains: TrackingGains
    Ts: float
    delay: int
    hold: str
    lam_max: np.ndarray
    spectral_radius: np.ndarray
    gain_window: np.ndarray

    @property
    def stable(self) -> bool:
        """Every joint's sampled loop is stable at g = 1."""
        return bool(np.all(self.spectral_radius < STABILITY_MARGIN))

    def summary(self) -> str:
        """A few readable lines."""
        lam = self.estimator_gains.lam
        lines = [f"gain design at Ts = {self.Ts:g} s, delay {self.delay}, hold {self.hold!r}"]
        for k in range(self.lam_max.size):
            lk = lam[k] if lam.size > 1 else lam[0]
            K1 = self.tracking_gains.K1[k if self.tracking_gains.K1.size > 1 else 0]
            lines.append(
                f"  joint {k}: ω_c = {np.sqrt(K1):.4g} rad/s, λ = {lk:.4g} rad/s "
                f"(λ·Ts = {lk * self.Ts:.3g}), λ_max = {self.lam_max[k]:.4g} rad/s, "
                f"ρ = {self.spectral_radius[k]:.4f}, stable for "
                f"{self.gain_window[k, 0]:.3g} < b/b̂ < {self.gain_window[k, 1]:.3g}"
            )
        return "\n".join(lines)


def design_gains(
    Ts: float,
    *,
    omega_c: float | np.ndarray,
    lam: float | np.ndarray | None = None,
    lam_ratio: float | None = None,
    nv: int = 1,
    kappa: tuple[float, float, float] = DEFAULT_KAPPA,
    delay: int = 0,
    hold: str = "linear",
    on_unstable: str = "raise",
) -> GainDesign:
    """K1, K2, κ and λ per joint from a control period and the wished bandwidths.

    K1 = ω_c², K2 = 2 ω_c (critically damped tracking) and λ either given or
    ``lam_ratio · ω_c`` (default ratio 10). The checks: κ Hurwitz; λ·Ts finite and the
    estimator's exact discretization computable (:func:`~lumptrack.control.estimator.discretize`);
    and each joint's frozen sampled loop (double integrator, estimator with b̂ = A_e[k, k]
    and b = b̂, the law, ZOH, ``delay``) stable, with the largest stable λ reported.

    Args:
        Ts: Control period [s].
        omega_c: Tracking bandwidth ω_c [rad/s], scalar or ``(nv,)``.
        lam: Estimator gain λ [rad/s], scalar or ``(nv,)``; exclusive with ``lam_ratio``.
        lam_ratio: λ / ω_c [-] when ``lam`` is not given (default 10).
        nv: Number of joints (when all inputs are scalars).
        kappa: Estimator polynomial (κ1, κ2, κ3).
        delay: Measurement delay [samples] to design for.
        hold: Measurement hold of the estimator.
        on_unstable: ``"raise"`` (:class:`SettingsError`) or ``"warn"``
            (:class:`SampledStabilityWarning`) when a joint's loop is unstable.

    Returns:
        The :class:`GainDesign`.
    """
    Ts = check_period(Ts)
    kappa = tuple(check_kappa(kappa))
    delay = _check_delay(delay)
    if hold not in MEASUREMENT_HOLDS:
        raise SettingsError(f"measurement hold must be one of {MEASUREMENT_HOLDS}, got {hold!r}")
    if on_unstable not in ("raise", "warn"):
        raise SettingsError(f"on_unstable must be 'raise' or 'warn', got {on_unstable!r}")
    if lam is not None and lam_ratio is not None:
        raise SettingsError("give either lam or lam_ratio, not both")
    omega = np.atleast_1d(np.asarray(omega_c, dtype=float))
    tracking = TrackingGains.from_bandwidth(omega)
    if lam is None:
        ratio = 10.0 if lam_ratio is None else float(lam_ratio)
        if not (np.isfinite(ratio) and ratio > 0):
            raise SettingsError(f"lam_ratio must be finite and > 0, got {ratio}")
        lam_arr = ratio * omega
    else:
        lam_arr = np.atleast_1d(np.asarray(lam, dtype=float))
    estimator = EstimatorGains(lam_arr, kappa)
    n = max(nv, omega.size, lam_arr.size)
    K1, K2 = tracking.for_joints(n)
    lam_j = estimator.for_joints(n)
    for k in range(n):
        Phi, Gamma = discretize(lam_j[k], np.asarray(kappa), Ts, hold)
        if not (np.all(np.isfinite(Phi)) and np.all(np.isfinite(Gamma))):
            raise SettingsError(
                f"the estimator cannot be discretized at λ·Ts = {lam_j[k] * Ts:.3g} on joint "
                f"{k}: lower λ or Ts"
            )
    rho = np.empty(n)
    lam_max = np.empty(n)
    window = np.empty((n, 2))
    for k in range(n):
        rho[k] = joint_spectral_radius(
            1.0, lam_j[k], K1[k], K2[k], Ts, kappa=kappa, delay=delay, hold=hold
        )
        try:
            lam_max[k] = lambda_limit(
                Ts, K1=K1[k], K2=K2[k], kappa=kappa, delay=delay, hold=hold,
                lam_min=min(lam_j[k], 3.0 * np.sqrt(K1[k])),
            )  # fmt: skip
        except SettingsError:
            lam_max[k] = np.nan
        window[k] = gain_window(lam_j[k], K1[k], K2[k], Ts, kappa=kappa, delay=delay, hold=hold)
    design = GainDesign(estimator, tracking, Ts, delay, hold, lam_max, rho, window)
    bad = np.flatnonzero(rho >= STABILITY_MARGIN)
    if bad.size:
        k = int(bad[0])
        message = (
            f"joint {k}: λ = {lam_j[k]:.4g} rad/s with ω_c = {np.sqrt(K1[k]):.4g} rad/s at "
            f"Ts = {Ts:g} s (delay {delay}) gives an unstable sampled loop (spectral radius "
            f"{rho[k]:.4f} ≥ 1); the largest stable λ for this Ts is {lam_max[k]:.4g} rad/s "
            f"(λ·Ts = {lam_max[k] * Ts:.3g})"
        )
        if on_unstable == "raise":
            raise SettingsError(message + ": lower λ, raise the sampling rate or lower ω_c")
        warnings.warn(message, SampledStabilityWarning, stacklevel=2)
    return design


# -- the A_e certificate -------------------------------------------------------------------


def _inverse_inertia(model: pin.Model, data: pin.Data, q: np.ndarray) -> np.ndarray:
    from lumptrack.model.mimic import inverse_mass_matrix  # mimic joints too

    return inverse_mass_matrix(model, data, q)


def sample_configurations(
    robot: Robot, samples: int, *, seed: int = 0, include_home: bool = True
) -> np.ndarray:
    """Configurations drawn uniformly within the joint limits, ``(samples, nq)``.

    Joints without limits (continuous joints, or none in the URDF) are drawn over
    [−π, π]; the home pose comes first when ``include_home``.
    """
    if int(samples) != samples or samples < 1:
        raise SettingsError(f"samples must be a whole number ≥ 1, got {samples}")
    rng = np.random.default_rng(seed)
    lower = np.where(np.isfinite(robot.lower_limits), robot.lower_limits, -np.pi)
    upper = np.where(np.isfinite(robot.upper_limits), robot.upper_limits, np.pi)
    theta = rng.uniform(lower, upper, size=(int(samples), robot.nv))
    if include_home:
        theta[0] = robot.home_theta
    return np.array([robot.configuration(row) for row in theta])


GLOBAL_REGION = "the whole joint space (global)"
"""How a certificate over uniformly sampled joint limits names its region."""


@dataclass(frozen=True, eq=False)
class TaskRegion:
    """The configurations a certificate is taken over, and what they stand for.

    Attributes:
        configurations: The configurations checked, ``(N, nq)``.
        description: What they are (``"the reference's 400 samples widened by ±0.05 rad"``,
            ``"the box …"``, :data:`GLOBAL_REGION`).
    """

    configurations: np.ndarray
    description: str

    @property
    def is_global(self) -> bool:
        """The region is the whole joint space (sampled uniformly within the limits)."""
        return self.description == GLOBAL_REGION


def global_region(robot: Robot, samples: int = 200, *, seed: int = 0) -> TaskRegion:
    """The whole joint space: :func:`sample_configurations` within the joint limits."""
    return TaskRegion(sample_configurations(robot, samples, seed=seed), GLOBAL_REGION)


def _clip_to_limits(robot: Robot, theta: np.ndarray) -> np.ndarray:
    lower = np.where(np.isfinite(robot.lower_limits), robot.lower_limits, -np.inf)
    upper = np.where(np.isfinite(robot.upper_limits), robot.upper_limits, np.inf)
    return np.clip(theta, lower, upper)


def _joint_coordinates(robot: Robot, configurations: np.ndarray) -> np.ndarray:
    """Joint coordinates θ of configurations ``(N, nq)`` (from the neutral pose)."""
    neutral = pin.neutral(robot.model)
    return np.array([pin.difference(robot.model, neutral, q) for q in configurations])


def _as_configurations(robot: Robot, points, what: str) -> np.ndarray:
    """Configurations ``(N, nq)`` from configurations or joint coordinates ``(N, nv)``."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    if points.ndim != 2 or points.shape[1] not in (robot.nq, robot.nv) or not len(points):
        raise SettingsError(
            f"{what} must be configurations (N, {robot.nq}) or joint coordinates "
            f"(N, {robot.nv}), got shape {points.shape}"
        )
    if not np.all(np.isfinite(points)):
        raise SettingsError(f"{what} must be finite")
    if points.shape[1] == robot.nq:
        return points
    return np.array([robot.configuration(row) for row in points])


def reference_region(
    robot: Robot,
    reference,
    *,
    allowance: float | np.ndarray = 0.05,
    samples: int = 80,
    duration: float = 10.0,
    seed: int = 0,
) -> TaskRegion:
    """The configurations a task visits: the reference's samples widened by an error allowance.

    Args:
        robot: The robot.
        reference: A :class:`~lumptrack.references.trajectories.Reference` (sampled over
            ``duration``), or its configurations ``(N, nq)`` or joint coordinates ``(N, nv)``.
        allowance: Tracking-error allowance per joint [rad or m]: each sample is also
            checked displaced by up to ± this (uniformly, within the joint limits).
        samples: Reference samples kept (evenly spread); as many displaced copies again.
        duration: Horizon over which a ``Reference`` is sampled [s].
        seed: Seed of the displacements.

    Returns:
        The :class:`TaskRegion` (the undisplaced samples first).
    """
    if int(samples) != samples or samples < 1:
        raise SettingsError(f"samples must be a whole number ≥ 1, got {samples}")
    if hasattr(reference, "evaluate"):
        horizon = getattr(reference, "duration", None)
        horizon = duration if horizon is None else min(float(horizon), duration)
        t = np.linspace(0.0, horizon, int(samples))
        q = np.asarray(reference.evaluate(t)[0], dtype=float)
        source = f"the reference's {len(t)} samples over {t[-1]:g} s"
    else:
        q = _as_configurations(robot, reference, "the reference")
        picks = np.unique(np.linspace(0, len(q) - 1, min(int(samples), len(q))).astype(int))
        q = q[picks]
        source = f"{len(picks)} of the reference's samples"
    theta = _joint_coordinates(robot, q)
    width = np.broadcast_to(np.asarray(allowance, dtype=float), (robot.nv,))
    if not (np.all(np.isfinite(width)) and np.all(width >= 0)):
        raise SettingsError(f"allowance must be finite and ≥ 0 [rad or m], got {allowance}")
    rng = np.random.default_rng(seed)
    displaced = _clip_to_limits(robot, theta + rng.uniform(-1, 1, theta.shape) * width)
    points = np.vstack([theta, displaced]) if np.any(width > 0) else theta
    configurations = np.array([robot.configuration(row) for row in points])
    widened = f" widened by ±{float(np.max(width)):.3g} rad" if np.any(width > 0) else ""
    return TaskRegion(configurations, source + widened)


def box_region(robot: Robot, lower, upper, *, samples: int = 200, seed: int = 0) -> TaskRegion:
    """A box of joint ranges [rad or m], ``(nv,)`` each: its corners' centre and uniform samples."""
    lower = np.broadcast_to(np.asarray(lower, dtype=float), (robot.nv,))
    upper = np.broadcast_to(np.asarray(upper, dtype=float), (robot.nv,))
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower <= upper)):
        raise SettingsError(f"a joint box needs finite lower ≤ upper, got {lower} and {upper}")
    if int(samples) != samples or samples < 1:
        raise SettingsError(f"samples must be a whole number ≥ 1, got {samples}")
    rng = np.random.default_rng(seed)
    theta = rng.uniform(lower, upper, size=(int(samples), robot.nv))
    theta[0] = 0.5 * (lower + upper)
    configurations = np.array([robot.configuration(row) for row in theta])
    return TaskRegion(
        configurations,
        f"the joint box {np.round(lower, 3).tolist()} … {np.round(upper, 3).tolist()}",
    )


def as_region(robot: Robot, region, *, samples: int = 200, seed: int = 0) -> TaskRegion:
    """A :class:`TaskRegion` from what a user gives.

    Args:
        robot: The robot.
        region: A ``TaskRegion``; ``"global"``; a joint box ``(lower, upper)`` [rad or m];
            or configurations ``(N, nq)`` / joint coordinates ``(N, nv)``.
        samples: Samples drawn for ``"global"`` and a box.
        seed: Their seed.
    """
    if isinstance(region, TaskRegion):
        return region
    if isinstance(region, str):
        if region != "global":
            raise SettingsError(f"region must be 'global', a box or configurations, got {region!r}")
        return global_region(robot, samples, seed=seed)
    if isinstance(region, tuple) and len(region) == 2:
        return box_region(robot, region[0], region[1], samples=samples, seed=seed)
    q = _as_configurations(robot, region, "region")
    return TaskRegion(q, f"{len(q)} given configurations")


@dataclass(frozen=True)
class AECertificate:
    """What the sampled configurations say about one A_e.

    Attributes:
        A_e: The A_e checked, ``(nv, nv)``.
        Ts: Control period [s].
        delay: Measurement delay [samples].
        samples: Number of configurations checked.
        sign_consistent: sign(A_e) = sign(M⁻¹(q)) entry by entry at every sample
            (entries of A_e that are exactly 0 are not checked: no sign claimed).
        sign_violations: Number of samples with at least one violated sign.
        worst_sign_q: A configuration with a violated sign, ``(nq,)``, or ``None``.
        g_window: Intersection over joints of the per-joint stable windows of g = b/b̂.
        g_min: Smallest real part of an eigenvalue of G(q) = M⁻¹(q) A_e⁻¹ found.
        g_min_q: Its configuration, ``(nq,)``.
        g_max: Largest modulus of an eigenvalue of G(q) found.
        g_max_q: Its configuration, ``(nq,)``.
        spectral_radius: Largest spectral radius of the frozen sampled loop found.
        worst_q: Its configuration, ``(nq,)``.
        region: What the configurations stand for (:data:`GLOBAL_REGION` for the whole
            joint space).
        worst_joint: The joint that moves most in the loop's slowest (or unstable) mode at
            ``worst_q`` (velocity index).
    """

    A_e: np.ndarray
    Ts: float
    delay: int
    samples: int
    sign_consistent: bool
    sign_violations: int
    worst_sign_q: np.ndarray | None
    g_window: tuple[float, float]
    g_min: float
    g_min_q: np.ndarray
    g_max: float
    g_max_q: np.ndarray
    spectral_radius: float
    worst_q: np.ndarray
    region: str = GLOBAL_REGION
    worst_joint: int = 0

    @property
    def is_global(self) -> bool:
        """The certificate is over the whole joint space, not a task's region."""
        return self.region == GLOBAL_REGION

    @property
    def g_margin(self) -> float:
        """Factor by which every M⁻¹(q) may be off and G still lie in the window [-].

        ``min(g_min / g_lo, g_hi / g_max)``: above 1 the eigenvalues of G are inside
        the per-joint window, 2 means the inertia may be twice or half the model's.
        """
        lo, hi = self.g_window
        if not (self.g_min > 0 and np.isfinite(lo) and np.isfinite(hi)):
            return 0.0
        return float(min(self.g_min / lo, hi / self.g_max))

    def decay_rate(self) -> float:
        """Slowest decay rate of the frozen loop, −ln ρ / Ts [1/s] (< 0: it grows)."""
        return float(-np.log(max(self.spectral_radius, 1e-300)) / self.Ts)

    @property
    def stable(self) -> bool:
        """The frozen sampled loop is stable at every sampled configuration (decisive)."""
        return self.spectral_radius < STABILITY_MARGIN

    @property
    def in_window(self) -> bool:
        """Every eigenvalue of G found lies inside the per-joint stable window."""
        lo, hi = self.g_window
        return bool(self.g_min > lo and self.g_max < hi)

    @property
    def margin(self) -> float:
        """1 − worst spectral radius: > 0 is stable, larger is safer."""
        return 1.0 - self.spectral_radius

    def summary(self) -> str:
        """A readable report."""
        verdict = "STABLE" if self.stable else "UNSTABLE"
        lo, hi = self.g_window
        sign = (
            "consistent"
            if self.sign_consistent
            else f"VIOLATED at {self.sign_violations} of {self.samples} samples "
            f"(e.g. q = {np.round(self.worst_sign_q, 3).tolist()})"
        )
        return "\n".join(
            [
                f"A_e certificate: {verdict} over {self.samples} configurations of "
                f"{self.region} (Ts = {self.Ts:g} s, delay {self.delay})",
                f"  A_e = {np.round(self.A_e, 4).tolist()}",
                f"  signs of A_e vs M⁻¹(q): {sign}",
                f"  eigenvalues of G = M⁻¹A_e⁻¹: {self.g_min:.4g} … {self.g_max:.4g}; "
                f"per-joint stable window {lo:.3g} … {hi:.3g} "
                f"({'inside' if self.in_window else 'OUTSIDE'})",
                f"  worst spectral radius of the frozen sampled loop {self.spectral_radius:.5f} "
                f"(margin 1 − ρ = {self.margin:.3g}, decay rate {self.decay_rate():.3g} 1/s) "
                f"at q = {np.round(self.worst_q, 3).tolist()}, mostly joint {self.worst_joint}",
                f"  inertia margin: G stays in the window if M⁻¹ is off by up to "
                f"×{self.g_margin:.3g}",
            ]
        )


def _friction_damping(friction, nv: int) -> np.ndarray | None:
    """Viscous slope of a :class:`~lumptrack.sim.friction.JointFriction` [N·m·s/rad]."""
    if friction is None:
        return None
    return np.asarray(friction.for_joints(nv).viscous, dtype=float)


@law_settings_kept("certify_A_e", at=1, names=OBJECTS, new="robot, settings")
def certify_A_e(
    robot: Robot,
    settings: RobustLawSettings,
    *,
    model: pin.Model | None = None,
    friction=None,
    delay: int = 0,
    samples: int = 200,
    seed: int = 0,
    configurations: np.ndarray | None = None,
    region=None,
    inertia_scale: float = 1.0,
    window: bool = True,
) -> AECertificate:
    """Check an A_e for a whole arm over a task's region, or over the whole joint space.

    Without ``region`` or ``configurations`` the configurations are drawn uniformly within
    the joint limits and the certificate says it is global (:attr:`AECertificate.is_global`):
    it then answers for poses the task may never visit, and is rarely stable for a whole
    arm. A task's region (:func:`reference_region`, :func:`box_region`, configurations)
    answers for the task.

    The old form, the settings unpacked (``A_e=..., estimator_gains=...,
    tracking_gains=..., Ts=..., hold=...``, by name or in that order), still works with a
    :class:`DeprecationWarning`.

    Args:
        robot: The robot (joint limits, configuration space).
        settings: The law's settings (A_e, λ and κ, K1 and K2, Ts, hold):
            :class:`~lumptrack.control.controllers.RobustLawSettings`, e.g.
            ``tune(...).settings`` or ``controller.settings``.
        model: Model whose M(q) is used (the true one if known, else the nominal);
            default ``robot.model``.
        friction: Optional :class:`~lumptrack.sim.friction.JointFriction`; its viscous
            slope damps the frozen plant (default: none, the conservative choice).
        delay: Measurement delay [samples].
        samples: Random configurations to check (the home pose is the first).
        seed: Seed of the configuration sampler.
        configurations: Explicit configurations ``(N, nq)`` instead of random ones.
        region: The task's region: a :class:`TaskRegion`, ``"global"``, a joint box
            ``(lower, upper)`` or configurations (see :func:`as_region`); exclusive with
            ``configurations``.
        inertia_scale: Factor on the model's inertia M(q) [-] (e.g. 1.2: the true arm is
            20 % heavier), to check the loop with a mistaken model.
        window: Also find the per-joint stable window of g (``g_window``, ``g_margin``,
            ``in_window``); ``False`` skips that search (``g_window`` is then NaN).

    Returns:
        The :class:`AECertificate`, with the worst configuration of each test, its margin
        and its region.
    """
    # the settings are checked (RobustLawSettings); here only their fit to the robot
    nv = robot.nv
    A_e = check_A_e(settings.A_e, nv)
    estimator_gains, tracking_gains = settings.estimator_gains, settings.tracking_gains
    Ts, hold = settings.Ts, settings.hold
    delay = _check_delay(delay)
    model = robot.model if model is None else model
    if model.nv != nv or model.nq != robot.nq:
        raise SettingsError(f"model has nv = {model.nv}; robot '{robot.name}' has nv = {nv}")
    if configurations is not None and region is not None:
        raise SettingsError("give either configurations or region, not both")
    if configurations is not None:
        described = f"{len(np.atleast_2d(configurations))} given configurations"
    else:
        task = as_region(robot, "global" if region is None else region, samples=samples,
                         seed=seed)  # fmt: skip
        configurations, described = task.configurations, task.description
    scale = float(inertia_scale)
    if not (np.isfinite(scale) and scale > 0):
        raise SettingsError(f"inertia_scale must be finite and > 0, got {inertia_scale}")
    configurations = np.atleast_2d(np.asarray(configurations, dtype=float))
    if configurations.shape[1] != robot.nq:
        raise SettingsError(
            f"configurations must have {robot.nq} columns, got shape {configurations.shape}"
        )
    lam = estimator_gains.for_joints(nv)
    kappa = estimator_gains.kappa
    K1, K2 = tracking_gains.for_joints(nv)
    damping = _friction_damping(friction, nv)
    unique = {}  # joints with the same gains share one window
    for k in range(nv if window else 0):
        key = (float(lam[k]), float(K1[k]), float(K2[k]))
        if key not in unique:
            unique[key] = gain_window(*key, Ts, kappa=kappa, delay=delay, hold=hold)
    if window:
        windows = np.array([unique[(float(lam[k]), float(K1[k]), float(K2[k]))] for k in range(nv)])
        g_window = (float(np.max(windows[:, 0])), float(np.min(windows[:, 1])))
    else:
        g_window = (np.nan, np.nan)
    data = model.createData()
    minv = np.array([_inverse_inertia(model, data, q) for q in configurations]) / scale
    return _certificate(
        A_e, minv, configurations, described, lam, K1, K2, Ts, kappa=kappa, delay=delay,
        hold=hold, damping=damping, g_window=g_window,
    )  # fmt: skip


def _certificate(
    A_e, minv, configurations, described, lam, K1, K2, Ts, *, kappa, delay, hold,
    damping=None, g_window=(np.nan, np.nan), radii=None,
) -> AECertificate:  # fmt: skip
    """The certificate from the inverse inertias ``minv`` ``(N, n, n)`` of ``configurations``.

    ``radii``: the frozen loops' spectral radii when already known (the tuner's check).
    """
    nv = A_e.shape[0]
    A_e_inv = np.linalg.inv(A_e)
    sign_of = np.sign(A_e)
    checked = sign_of != 0
    signs = np.sign(minv)[:, checked] != sign_of[checked]
    bad_sign = np.flatnonzero(np.any(signs, axis=1))
    violations = int(bad_sign.size)
    sign_q = configurations[bad_sign[0]] if violations else None
    eig = np.linalg.eigvals(minv @ A_e_inv)
    low, high = eig.real.min(axis=1), np.abs(eig).max(axis=1)
    i_min, i_max = int(np.argmin(low)), int(np.argmax(high))
    g_min, g_min_q = float(low[i_min]), configurations[i_min]
    g_max, g_max_q = float(high[i_max]), configurations[i_max]
    options = {"kappa": kappa, "delay": delay, "hold": hold, "damping": damping}
    if radii is None and damping is None:
        radii = modal_radii(minv, A_e, lam, K1, K2, Ts, kappa=kappa, delay=delay, hold=hold)
    if radii is None:
        loops = _frozen_loops(minv, A_e, lam, K1, K2, Ts, **options)
        radii = np.max(np.abs(np.linalg.eigvals(loops)), axis=1)
    worst = int(np.argmax(radii))
    worst_loop = _loop_matrix(minv[worst], A_e, lam, K1, K2, Ts, **options)
    rho_max, worst_q = float(radii[worst]), configurations[worst]
    return AECertificate(
        A_e=A_e, Ts=Ts, delay=delay, samples=len(configurations),
        sign_consistent=violations == 0, sign_violations=violations, worst_sign_q=sign_q,
        g_window=g_window, g_min=g_min, g_min_q=g_min_q, g_max=g_max, g_max_q=g_max_q,
        spectral_radius=rho_max, worst_q=worst_q, region=described,
        worst_joint=_mode_joint(worst_loop, nv),
    )  # fmt: skip


def _mode_joint(loop: np.ndarray | None, nv: int) -> int:
    """The joint whose position moves most in the loop's largest-modulus mode."""
    if loop is None:
        return 0
    values, vectors = np.linalg.eig(loop)
    mode = vectors[:, int(np.argmax(np.abs(values)))]
    return int(np.argmax(np.abs(mode[:nv])))


@positional_kept("propose_diagonal_A_e", ("estimator_gains", "tracking_gains", "Ts"), after=1)
def propose_diagonal_A_e(
    robot: Robot,
    *,
    estimator_gains: EstimatorGains,
    tracking_gains: TrackingGains,
    Ts: float,
    model: pin.Model | None = None,
    friction=None,
    delay: int = 0,
    hold: str = "linear",
    samples: int = 50,
    seed: int = 0,
) -> tuple[np.ndarray, AECertificate]:
    """A positive diagonal A_e from a nominal model, chosen to maximize the margin.

    The shape is the geometric mean of diag M⁻¹(q) over the sampled configurations
    (each joint's typical inverse inertia); one common scale factor, searched over
    1/30 … 30, then minimizes the worst spectral radius of the frozen sampled loop.

    Returns:
        ``(A_e, certificate)``: the proposal ``(nv, nv)`` and its certificate on the
        same configurations.
    """
    model = robot.model if model is None else model
    configurations = sample_configurations(robot, samples, seed=seed)
    data = model.createData()
    diag = np.array([np.diag(_inverse_inertia(model, data, q)) for q in configurations])
    shape = np.exp(np.mean(np.log(diag), axis=0))

    def certificate(log_scale: float) -> AECertificate:
        settings = RobustLawSettings(
            A_e=np.exp(log_scale) * shape, estimator_gains=estimator_gains,
            tracking_gains=tracking_gains, Ts=Ts, hold=hold,
        )  # fmt: skip
        return certify_A_e(
            robot, settings, model=model, friction=friction, delay=delay,
            configurations=configurations,
        )  # fmt: skip

    grid = np.linspace(np.log(1 / 30), np.log(30), 25)
    radii = [certificate(s).spectral_radius for s in grid]
    best = int(np.argmin(radii))
    lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, grid.size - 1)]
    result = scipy.optimize.minimize_scalar(
        lambda s: certificate(s).spectral_radius, bounds=(lo, hi), method="bounded",
        options={"xatol": 1e-3},
    )  # fmt: skip
    scale = result.x if result.fun <= radii[best] else grid[best]
    cert = certificate(scale)
    return cert.A_e, cert
