r"""Cheap checks that name the likely cause of a diverged closed-loop run.

When a run blows up the simulator knows the last finite state, the true model in force
and the controller's settings. Two checks cost almost nothing there (DESIGN.md §3, §6):

- the *gain ratio* :math:`G = M^{-1}(q)\,A_e^{-1}` with the **true** inertia at the last
  finite state. The estimator closes a loop through G; for one joint the sampled loop
  (ω_c = 40 rad/s, λ = 500 rad/s, Ts = 1 ms) is stable for roughly
  :data:`GAIN_RATIO_WINDOW` = 0.1 < g < 3 (DESIGN.md §3). An eigenvalue above the window
  means A_e is too small for the real robot (the usual cause of a fast blow-up), below
  it A_e is far too large (a sluggish, drifting loop). This is a frozen,
  one-configuration version of the A_e certificate of ``lumptrack.tuning``;
- the *sampling ratio* λ·Ts per joint. Exact discretization keeps the estimator itself
  stable for any λ·Ts, but above :data:`LAMBDA_TS_LIMIT` the closed loop tolerates far
  less error in A_e.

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
) -> tuple[str, ...]:
    """Likely causes of a divergence from the cheap checks, most likely first.

    Args:
        model: True model in force at the failure.
        q: Last finite configuration, shape ``(nq,)``.
        joint_names: Joint names in velocity order.
        A_e: The controller's A_e ``(nv, nv)``, if it has one.
        lam: The estimator's λ per joint [rad/s], ``(nv,)``, if it has one.
        Ts: Control period [s].

    Returns:
        One sentence per cause found; a single fallback sentence when no check flags.
    """
    causes = []
    lo, hi = GAIN_RATIO_WINDOW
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
                f"state are {_fmt(g)}, outside the window {lo:g} < g < {hi:g} ({side}); "
                "bring A_e closer to M⁻¹ of the real robot (e.g. nominal_diagonal_A_e of a "
                "heavier model) and check it with the A_e certificate"
            )
    if lam is not None and Ts is not None:
        ratio = np.asarray(lam, dtype=float) * Ts
        worst = int(np.argmax(ratio))
        if ratio[worst] > LAMBDA_TS_LIMIT:
            causes.append(
                f"λ·Ts = {ratio[worst]:.3g} on joint '{joint_names[worst]}' is above "
                f"{LAMBDA_TS_LIMIT:g}, where the sampled loop tolerates little error in A_e: "
                f"lower λ below {LAMBDA_TS_LIMIT / Ts:.4g} rad/s or the period Ts"
            )
    if not causes:
        causes.append(
            "neither cheap check flags a cause (gain ratio inside the window, λ·Ts ≤ "
            f"{LAMBDA_TS_LIMIT:g}): suspect tracking gains K1, K2 too high for Ts, torque "
            "saturation, or a true plant far from the model the gains were chosen for"
        )
    return tuple(causes)


def _fmt(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in values) + "]"
