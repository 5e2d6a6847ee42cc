r"""Cheap checks that name the likely cause of a diverged closed-loop run.

When a run blows up the simulator knows the last finite state, the true model in force
and the controller's settings. Two checks cost almost nothing there
(``docs/theory/sampled-loop.md``):

- the *gain ratio* :math:`G = M^{-1}(q)\,A_e^{-1}` with the **true** inertia at the last
  finite state. The estimator closes a loop through G; for one joint the sampled loop
  (ω_c = 40 rad/s, λ = 500 rad/s, Ts = 1 ms) is stable for roughly
  :data:`GAIN_RATIO_WINDOW` = 0.1 < g < 3
  (``docs/theory/sampled-loop.md``). An eigenvalue above the window
  means A_e is too small for the real robot (the usual cause of a fast blow-up), below
  it A_e is far too large (a sluggish, drifting loop). This is a frozen,
  one-configuration version of the A_e certificate of ``lumptrack.control.tuning``;
- the *sampling ratio* λ·Ts per joint against the largest stable λ of the frozen sampled
  per-joint loop with the controller's own gains (:func:`lumptrack.control.tuning.lambda_limit`);
  without the gains, against :data:`LAMBDA_TS_LIMIT`.

With the controller's gains known, the window of the gain ratio is that of the frozen
sampled loop with those gains (:func:`lumptrack.control.tuning.gain_window`) instead of the
generic one.

Measured on the RR arm (ω_c = 10 rad/s, Ts = 1 ms, 1 s runs; ``diag M⁻¹(home)`` has
g = 0.30 and 1.70 at home): A_e three times too small (largest g = 5.1) still tracks to
0.7 mrad at λ = 300 rad/s; five times (8.5) survives with errors near 1 rad for
λ·Ts = 0.3 to 1 but diverges within 30 ms at λ·Ts = 2; eight times (13.6) diverges at
every λ tried. The window is therefore a conservative indicator at lower bandwidths.
With the nominal diagonal A_e alone, λ·Ts up to 3 stayed stable.

Neither check is a proof; both are stated with their numbers so the user can act.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from lumptrack.control.tuning import gain_window, lambda_limit
from lumptrack.errors import SettingsError

GAIN_RATIO_WINDOW = (0.1, 3.0)
"""Eigenvalues g of M⁻¹(q) A_e⁻¹ inside which the sampled loop is expected stable."""

LAMBDA_TS_LIMIT = 1.0
"""λ·Ts above which the sampled loop's tolerance of A_e errors shrinks quickly."""


def gain_ratio_eigenvalues(model: pin.Model, q: np.ndarray, A_e: np.ndarray) -> np.ndarray:
    """Eigenvalues of G = M⁻¹(q) A_e⁻¹, sorted by real part.

    Args:
        model: The model whose inertia is used (the *true* plant's, for a diagnosis).
        q: Configuration, shape ``(nq,)``.
        A_e: The controller's constant estimate of M⁻¹, shape ``(nv, nv)``.

    Returns:
        Eigenvalues, shape ``(nv,)``; real and positive for a positive diagonal A_e.
    """
    data = model.createData()
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    G = np.linalg.solve(M, np.linalg.inv(A_e))
    eig = np.linalg.eigvals(G)
    eig = np.real_if_close(eig, tol=1e6)
    return eig[np.argsort(np.real(eig))]


def divergence_causes(
    model: pin.Model,
    q: np.ndarray,
    joint_names: list[str],
    *,
    A_e: np.ndarray | None = None,
    lam: np.ndarray | None = None,
    Ts: float | None = None,
    K1: np.ndarray | None = None,
    K2: np.ndarray | None = None,
    kappa: tuple[float, float, float] | None = None,
    hold: str = "linear",
) -> tuple[str, ...]:
    """Likely causes of a divergence from the cheap checks, most likely first.

    With the controller's gains (λ, K1, K2, κ, Ts) the window of the gain ratio is the
    stable window of the frozen sampled per-joint loop for *those* gains, and λ is compared
    with that loop's largest stable λ (:mod:`lumptrack.control.tuning`); without them the generic
    :data:`GAIN_RATIO_WINDOW` and :data:`LAMBDA_TS_LIMIT` stand in.

    Args:
        model: True model in force at the failure.
        q: Last finite configuration, shape ``(nq,)``.
        joint_names: Joint names in velocity order.
        A_e: The controller's A_e ``(nv, nv)``, if it has one.
        lam: The estimator's λ per joint [rad/s], ``(nv,)``, if it has one.
        Ts: Control period [s].
        K1: Position gains [1/s²], ``(nv,)``.
        K2: Velocity gains [1/s], ``(nv,)``.
        kappa: Estimator polynomial (κ1, κ2, κ3).
        hold: The estimator's measurement hold.

    Returns:
        One sentence per cause found; a single fallback sentence when no check flags.
    """
    windows, limits = _sampled_windows(lam, Ts, K1, K2, kappa, hold)
    if windows is not None:
        K1, K2 = np.asarray(K1, dtype=float), np.asarray(K2, dtype=float)
    if windows is not None and np.all(limits > 0):
        lo, hi = float(np.max(windows[:, 0])), float(np.min(windows[:, 1]))
        source = "the stable window of the sampled per-joint loop with these gains"
    else:
        lo, hi = GAIN_RATIO_WINDOW
        source = "the typical window of a sampled loop (docs/theory/sampled-loop.md)"
    causes = []
    if A_e is not None and np.all(np.isfinite(q)):
        g = gain_ratio_eigenvalues(model, q, A_e)
        if np.any(np.iscomplex(g)) or np.any(np.real(g) > hi) or np.any(np.real(g) < lo):
            side = (
                "A_e is too small for the real robot"
                if np.max(np.real(g)) > hi
                else "A_e is far too large or of the wrong sign"
            )
            causes.append(
                f"A_e certificate violated: the eigenvalues of M⁻¹(q)A_e⁻¹ at the last finite "
                f"state are {_fmt(g)}, outside {lo:.3g} < g < {hi:.3g} ({source}; {side}); "
                "bring A_e closer to M⁻¹ of the real robot (e.g. nominal_diagonal_A_e of a "
                "heavier model) and check it with lumptrack.control.tuning.certify_A_e"
            )
    if lam is not None and Ts is not None:
        lam = np.asarray(lam, dtype=float)
        if limits is not None and np.any(limits == 0.0):
            worst = int(np.argmin(limits))
            causes.insert(
                0,
                f"tracking gains K1 = {K1[worst]:.4g}, K2 = {K2[worst]:.4g} on joint "
                f"'{joint_names[worst]}' are too high for Ts = {Ts:g} s: its sampled loop is "
                "unstable for every λ; lower the bandwidth ω_c or the period",
            )
        elif limits is not None:
            over = lam / limits
            worst = int(np.argmax(over))
            if over[worst] >= 1.0:
                causes.append(
                    f"λ = {lam[worst]:.4g} rad/s (λ·Ts = {lam[worst] * Ts:.3g}) on joint "
                    f"'{joint_names[worst]}' is beyond the largest stable λ of its sampled "
                    f"loop, {limits[worst]:.4g} rad/s: lower λ or the period Ts"
                )
        elif lam.max() * Ts > LAMBDA_TS_LIMIT:
            worst = int(np.argmax(lam))
            causes.append(
                f"λ·Ts = {lam[worst] * Ts:.3g} on joint '{joint_names[worst]}' is above "
                f"{LAMBDA_TS_LIMIT:g}, where the sampled loop tolerates little error in A_e: "
                f"lower λ below {LAMBDA_TS_LIMIT / Ts:.4g} rad/s or the period Ts"
            )
    if not causes:
        causes.append(
            f"neither cheap check flags a cause (gain ratio inside {lo:.3g} < g < {hi:.3g}, "
            "λ within the sampled limit): suspect tracking gains K1, K2 too high for Ts, "
            "torque saturation, or a true plant far from the model the gains were chosen for"
        )
    return tuple(causes)


def _sampled_windows(lam, Ts, K1, K2, kappa, hold):
    """Per-joint stable windows ``(nv, 2)`` and λ limits ``(nv,)``, or ``(None, None)``."""
    if lam is None or Ts is None or K1 is None or K2 is None or kappa is None:
        return None, None

    lam, K1, K2 = (np.asarray(x, dtype=float) for x in (lam, K1, K2))
    windows, limits = [], []
    for k in range(lam.size):
        window = gain_window(lam[k], K1[k], K2[k], Ts, kappa=kappa, hold=hold)
        windows.append((0.0, 0.0) if np.isnan(window[0]) else window)  # unstable even at g=1
        try:
            limits.append(lambda_limit(Ts, K1=K1[k], K2=K2[k], kappa=kappa, hold=hold))
        except SettingsError:  # the PD loop is unstable whatever λ
            limits.append(0.0)
    return np.array(windows), np.array(limits)


def _fmt(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in values) + "]"
