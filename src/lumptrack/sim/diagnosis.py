r"""Cheap checks that name the likely cause of a diverged closed-loop run, by evidence.

When a run blows up the simulator knows the last finite state, the true model in force,
the disturbance it applied, the dropouts it held and the controller's settings. The checks
run in this order, each named in its sentence, and a cause is reported only by a check
that ran and found it:

1. *disturbance*: a non-finite τ_d near the failure (the plant was fed NaN or inf);
2. *λ limit*: λ against the largest stable λ of the frozen sampled per-joint loop with
   the controller's own gains (:func:`lumptrack.control.tuning.lambda_limit`); tracking
   gains with no stable λ at all at this Ts; without the gains, λ·Ts against
   :data:`LAMBDA_TS_LIMIT`;
3. *dropouts*: joints whose measurement was held (non-finite samples) often;
4. *A_e signs and definiteness*: A_e must estimate M⁻¹, which is symmetric positive
   definite; a negative diagonal entry or an indefinite symmetric part is named as such;
5. *gain ratio*: the eigenvalues g of :math:`G = M^{-1}(q)\,A_e^{-1}` with the **true**
   inertia at the last finite state, against the stable window of the sampled loop with
   these gains (:func:`lumptrack.control.tuning.gain_window`), or the generic
   :data:`GAIN_RATIO_WINDOW` without them. Above the window A_e is too small for the real
   robot; below, far too large. The test is skipped, and says so, when the window is
   empty (λ beyond its limit: no g is stable);
6. *RK4 step*: the plant's substep h against the stiffest friction slope seen through
   the lightest inertia, k = max eig(M⁻¹ ∂B/∂q̇); classic RK4 is unstable on a decaying
   mode when h·k > :data:`RK4_STABILITY_LIMIT`.

The sampled loop behind checks 2 and 5 is described in ``docs/theory/sampled-loop.md``.

The window is a conservative indicator at low tracking bandwidths, where an A_e several
times too small can still track (``docs/theory/sampled-loop.md``).

For runs that finish, the evidence helpers at the end (:func:`error_envelope`,
:func:`saturation_onset`, :func:`saturation_evidence`) take the run in time order: an
error that grows before any torque is clipped is the gains, not the limits. The verdict
of :func:`lumptrack.sim.metrics.tracking_verdict` and the
:class:`~lumptrack.errors.SaturationWarning` are built on them.

No check is a proof; each is stated with its numbers so the user can act. The checks
are guarded against overflow (λ = 1e200, Ts = 1e300): a check that cannot be evaluated
is reported as not run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from lumptrack import _deprecations
from lumptrack.control.controllers import RobustLawSettings
from lumptrack.control.tuning import gain_window, lambda_limit
from lumptrack.errors import SettingsError

GAIN_RATIO_WINDOW = (0.1, 3.0)
"""Eigenvalues g of M⁻¹(q) A_e⁻¹ inside which the sampled loop is expected stable
(ω_c = 40 rad/s, λ = 500 rad/s, Ts = 1 ms, one joint), used without the gains."""

LAMBDA_TS_LIMIT = 1.0
"""λ·Ts above which the sampled loop's tolerance of A_e errors shrinks quickly."""

RK4_STABILITY_LIMIT = 2.785
"""h·k beyond which classic RK4 amplifies the mode ẋ = −k x (its real stability bound)."""

DROPOUT_SHARE = 0.01
"""Share of samples with a held measurement on a joint above which dropouts are named."""

_CHECK_ERRORS = (ArithmeticError, ValueError, np.linalg.LinAlgError, SettingsError)


def gain_ratio_eigenvalues(model: pin.Model, q: np.ndarray, A_e: np.ndarray) -> np.ndarray:
    """Eigenvalues of G = M⁻¹(q) A_e⁻¹, sorted by real part.

    Args:
        model: The model whose inertia is used (the *true* plant's, for a diagnosis).
        q: Configuration, shape ``(nq,)``.
        A_e: The controller's constant estimate of M⁻¹, shape ``(nv, nv)``.

    Returns:
        Eigenvalues, shape ``(nv,)``; real and positive for a positive diagonal A_e.
    """
    M = _inertia(model, q)
    G = np.linalg.solve(M, np.linalg.inv(A_e))
    eig = np.linalg.eigvals(G)
    eig = np.real_if_close(eig, tol=1e6)
    return eig[np.argsort(np.real(eig))]


def _inertia(model: pin.Model, q: np.ndarray) -> np.ndarray:
    M = pin.crba(model, model.createData(), q)
    return np.triu(M) + np.triu(M, 1).T


def divergence_causes(
    model: pin.Model,
    q: np.ndarray,
    joint_names: list[str],
    *,
    settings: RobustLawSettings | None = None,
    A_e: np.ndarray | None = None,
    lam: np.ndarray | None = None,
    Ts: float | None = None,
    K1: np.ndarray | None = None,
    K2: np.ndarray | None = None,
    kappa: tuple[float, float, float] | None = None,
    hold: str = "linear",
    disturbance: tuple[np.ndarray, np.ndarray] | None = None,
    dropouts: tuple[np.ndarray, int] | None = None,
    friction_slope: np.ndarray | None = None,
    substep: float | None = None,
) -> tuple[str, ...]:
    """Likely causes of a divergence, most likely first, by the checks of the module.

    Args:
        model: True model in force at the failure.
        q: Last finite configuration, shape ``(nq,)``.
        joint_names: Joint names in velocity order.
        settings: The robust law's settings (:class:`RobustLawSettings`): A_e, λ, Ts,
            K1, K2, κ and the hold at once. Exclusive with the separate ones below,
            which are for a controller that has only some of them (a computed-torque
            baseline has K1, K2 and Ts).
        A_e: The controller's A_e ``(nv, nv)``, if it has one.
        lam: The estimator's λ per joint [rad/s], ``(nv,)``, if it has one.
        Ts: Control period [s].
        K1: Position gains [1/s²], ``(nv,)``.
        K2: Velocity gains [1/s], ``(nv,)``.
        kappa: Estimator polynomial (κ1, κ2, κ3).
        hold: The estimator's measurement hold.
        disturbance: ``(times [s] (N,), τ_d [N·m] (N, nv))`` near the failure.
        dropouts: ``(held samples per joint (nv,), samples run)``.
        friction_slope: Largest ∂B/∂q̇ per joint [N·m·s/rad], ``(nv,)``.
        substep: The plant's RK4 step h [s].

    Returns:
        One sentence per cause found; when no check flags, one sentence naming the
        checks that ran and those that could not.
    """
    if settings is not None:
        separate = (A_e, lam, Ts, K1, K2, kappa)
        if not isinstance(settings, RobustLawSettings) or any(x is not None for x in separate):
            raise SettingsError(
                "divergence_causes: give settings=RobustLawSettings(...) or the separate "
                "A_e, lam, Ts, K1, K2, kappa, not both"
            )
        nv = settings.nv
        A_e, Ts, hold = settings.A_e, settings.Ts, settings.hold
        lam = settings.estimator_gains.for_joints(nv)
        kappa = tuple(settings.estimator_gains.kappa)
        K1, K2 = settings.tracking_gains.for_joints(nv)
    causes: list[str] = []
    ran: list[str] = []
    skipped: list[str] = []

    def attempt(name: str, check) -> None:
        try:
            with np.errstate(all="ignore"):
                found = check()
        except _CHECK_ERRORS as exc:
            skipped.append(f"{name} (could not be evaluated: {type(exc).__name__})")
            return
        if isinstance(found, str) and found.startswith("skip:"):
            skipped.append(f"{name} ({found[5:].strip()})")
            return
        ran.append(name)
        if found:
            causes.append(found)

    q_ok = q is not None and bool(np.all(np.isfinite(q)))
    # 1. the disturbance fed to the plant
    attempt("disturbance", lambda: _disturbance_cause(disturbance, joint_names))
    # 2. λ against the sampled limit, and gains with no stable λ
    limits: list[np.ndarray | None] = [None]
    attempt("λ limit", lambda: _lambda_cause(lam, Ts, K1, K2, kappa, hold, joint_names, limits))
    # 3. held measurements
    attempt("dropouts", lambda: _dropout_cause(dropouts, joint_names))
    # 4. A_e signs and definiteness
    attempt("A_e signs and definiteness", lambda: _definiteness_cause(A_e, joint_names))
    # 5. gain ratio, in the window of the sampled loop (skipped when it is empty)
    attempt(
        "gain ratio M⁻¹A_e⁻¹",
        lambda: _gain_ratio_cause(
            model, q if q_ok else None, A_e, lam, Ts, K1, K2, kappa, hold, limits[0]
        ),  # fmt: skip
    )
    # 6. RK4 step against the stiffest friction through the lightest inertia
    attempt(
        "RK4 step",
        lambda: _rk4_cause(model, q if q_ok else None, friction_slope, substep, joint_names),
    )
    if not causes:
        could_not = f"; not run: {', '.join(skipped)}" if skipped else ""
        causes.append(
            f"no check found a cause (ran: {', '.join(ran) or 'none'}{could_not}): suspect "
            "tracking gains K1, K2 too high for Ts, torque saturation, or a true plant far "
            "from the model the gains were chosen for"
        )
    return tuple(causes)


def _disturbance_cause(disturbance, joint_names) -> str | None:
    if disturbance is None:
        return "skip: no disturbance given"
    times, values = (np.asarray(x, dtype=float) for x in disturbance)
    bad = ~np.isfinite(values)
    if not np.any(bad):
        return None
    k, j = np.argwhere(bad)[0]
    return (
        f"the disturbance is not finite: τ_d = {values[k, j]} on joint '{joint_names[j]}' at "
        f"t = {seconds(times[k])} s; fix the disturbance model (a NaN or inf torque poisons the "
        "state whatever the controller does)"
    )


def _lambda_cause(lam, Ts, K1, K2, kappa, hold, joint_names, limits_out) -> str | None:
    if lam is None or Ts is None:
        return "skip: the controller has no estimator λ or period"
    lam = np.asarray(lam, dtype=float)
    Ts = float(Ts)
    if K1 is None or K2 is None or kappa is None:
        product = lam * Ts
        worst = int(np.argmax(product))
        if not product[worst] > LAMBDA_TS_LIMIT:
            return None
        return (
            f"λ limit: λ·Ts = {product[worst]:.3g} on joint '{joint_names[worst]}' is above "
            f"{LAMBDA_TS_LIMIT:g}, where the sampled loop tolerates little error in A_e: lower "
            f"λ below {LAMBDA_TS_LIMIT / Ts:.4g} rad/s or the period Ts"
        )
    K1, K2 = np.asarray(K1, dtype=float), np.asarray(K2, dtype=float)
    limits = np.empty(lam.size)
    for k in range(lam.size):
        try:
            limits[k] = lambda_limit(Ts, K1=K1[k], K2=K2[k], kappa=kappa, hold=hold)
        except SettingsError:  # the PD loop is unstable whatever λ
            limits[k] = 0.0
        except ArithmeticError:  # the sampled loop overflows (Ts = 1e300): the generic test
            return _lambda_cause(lam, Ts, None, None, None, hold, joint_names, limits_out)
    limits_out[0] = limits
    if np.any(limits == 0.0):
        worst = int(np.argmin(limits))
        return (
            f"tracking gains K1 = {K1[worst]:.4g}, K2 = {K2[worst]:.4g} on joint "
            f"'{joint_names[worst]}' are too high for Ts = {Ts:g} s: its sampled loop is "
            "unstable for every λ; lower the bandwidth ω_c or the period"
        )
    over = lam / limits
    worst = int(np.argmax(over))
    if not over[worst] >= 1.0:
        return None
    return (
        f"λ limit: λ = {lam[worst]:.4g} rad/s (λ·Ts = {lam[worst] * Ts:.3g}) on joint "
        f"'{joint_names[worst]}' is beyond the largest stable λ of its sampled loop, "
        f"{limits[worst]:.4g} rad/s: lower λ below it, or the period Ts"
    )


def _dropout_cause(dropouts, joint_names) -> str | None:
    if dropouts is None:
        return "skip: no sensor dropout count"
    held, samples = dropouts
    held = np.asarray(held, dtype=int)
    if samples <= 0:
        return None
    share = held / samples
    flagged = [j for j in range(held.size) if share[j] >= DROPOUT_SHARE]
    if not flagged:
        return None
    parts = ", ".join(
        f"'{joint_names[j]}' {held[j]} of {samples} ({share[j]:.0%})" for j in flagged
    )
    return (
        f"sensor dropouts: the measurement was held on joints {parts}; the controller "
        "acted on stale positions: fix the sensor, or lower the gains for a sparse one"
    )


def _definiteness_cause(A_e, joint_names) -> str | None:
    if A_e is None:
        return "skip: the controller has no A_e"
    A = np.asarray(A_e, dtype=float)
    diagonal = np.diag(A)
    negative = [joint_names[j] for j in range(diagonal.size) if not diagonal[j] > 0]
    eig = np.linalg.eigvalsh(0.5 * (A + A.T))
    if not negative and eig[0] > 0:
        return None
    if negative:
        what = f"its diagonal is not positive on joints {negative} ({_fmt(diagonal)})"
    else:
        what = f"its symmetric part is indefinite (eigenvalues {_fmt(eig)})"
    return (
        f"A_e signs: {what}; A_e estimates M⁻¹, which is symmetric positive definite: flip "
        "the sign or use nominal_diagonal_A_e"
    )


def _gain_ratio_cause(model, q, A_e, lam, Ts, K1, K2, kappa, hold, limits) -> str | None:
    if A_e is None:
        return "skip: the controller has no A_e"
    if q is None:
        return "skip: no finite configuration"
    have_gains = not (lam is None or Ts is None or K1 is None or K2 is None or kappa is None)
    if have_gains:
        lam_ = np.asarray(lam, dtype=float)
        if limits is not None and np.any(lam_ >= limits):
            return "skip: λ beyond its limit leaves no stable window"
        windows = []
        for k in range(lam_.size):
            window = gain_window(lam_[k], K1[k], K2[k], float(Ts), kappa=kappa, hold=hold)
            if math.isnan(window[0]):
                return "skip: the sampled loop is unstable even at g = 1, no stable window"
            windows.append(window)
        windows = np.array(windows)
        lo, hi = float(np.max(windows[:, 0])), float(np.min(windows[:, 1]))
        if not lo < hi:
            return "skip: the stable windows of the joints do not overlap"
        source = "the stable window of the sampled per-joint loop with these gains"
    else:
        lo, hi = GAIN_RATIO_WINDOW
        source = "a typical window; give the controller's gains for its own"
    g = gain_ratio_eigenvalues(model, q, A_e)
    real = np.real(g)
    if not (np.any(np.iscomplex(g)) or np.any(real > hi) or np.any(real < lo)):
        return None
    if np.any(np.iscomplex(g)) or np.any(real <= 0):
        side = "A_e is of the wrong sign or shape for the real robot"
    elif np.max(real) > hi:
        side = "A_e is too small for the real robot"
    else:
        side = "A_e is far too large for the real robot"
    return (
        f"A_e certificate violated: the eigenvalues of M⁻¹(q)A_e⁻¹ at the last finite state "
        f"are {_fmt(g)}, outside {lo:.3g} < g < {hi:.3g} ({source}; {side}); bring A_e "
        "closer to M⁻¹ of the real robot (e.g. nominal_diagonal_A_e of a heavier model) and "
        "check it with lumptrack.control.tuning.certify_A_e"
    )


def _rk4_cause(model, q, slope, h, joint_names) -> str | None:
    if slope is None or h is None:
        return "skip: no friction slope or RK4 step given"
    if q is None:
        return "skip: no finite configuration"
    slope = np.abs(np.asarray(slope, dtype=float))
    if not np.any(slope > 0):
        return None
    Minv = np.linalg.inv(_inertia(model, q))
    root = np.sqrt(slope)
    k = float(np.max(np.linalg.eigvalsh(root[:, None] * Minv * root[None, :])))
    if not h * k > RK4_STABILITY_LIMIT:
        return None
    stiff = int(np.argmax(slope))
    light = int(np.argmax(np.diag(Minv)))
    needed = h * k / (0.5 * RK4_STABILITY_LIMIT)
    needed = f"{math.ceil(needed)}" if needed < 1e6 else f"{needed:.3g}"
    return (
        f"RK4 step too long: h = {h:.3g} s against the fastest friction mode k = "
        f"max eig(M⁻¹ ∂B/∂q̇) = {k:.4g} 1/s gives h·k = {h * k:.3g} > "
        f"{RK4_STABILITY_LIMIT:g}, where RK4 is unstable (stiffest friction slope "
        f"{slope[stiff]:.4g} N·m·s/rad on joint '{joint_names[stiff]}', lightest joint "
        f"'{joint_names[light]}' with M⁻¹ = {Minv[light, light]:.4g}); use about {needed}× "
        "the plant's substeps, or a smoother friction"
    )


def seconds(t: float) -> str:
    """A time [s] for a message: 4 decimals, or 4 digits when it is huge (Ts = 1e300)."""
    return f"{t:.4f}" if abs(t) < 1e9 else f"{t:.4g}"


def _fmt(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in values) + "]"


# -- evidence in time order, for runs that finish --------------------------------------------

RELATIVE_TOLERANCE = 0.1
"""RMS joint error over the reference's own amplitude above which an arm did not track [-]."""

AMPLITUDE_FLOOR = 1e-2
"""Smallest reference amplitude the relative error is taken against [rad or m]."""

ENVELOPE_WINDOW = 0.2
"""Length of the windows over which the error envelope is taken [s]."""

GROWTH_FACTOR = 3.0
"""Rise of the error envelope over its earlier minimum that counts as a growing error [-]."""


def saturation_onset(t: np.ndarray, tau: np.ndarray, command: np.ndarray) -> float | None:
    """First time [s] at which the applied torque differs from the command (clipped).

    Args:
        t: Sample times [s], ``(N,)``.
        tau: Applied torque [N·m], ``(N, nv)``.
        command: Commanded torque [N·m], ``(N, nv)``.

    Returns:
        The time of the first clipped sample, or ``None`` when none was clipped.
    """
    clipped = np.abs(command - tau) > 1e-9 * np.maximum(1.0, np.abs(command))
    rows = np.flatnonzero(np.any(clipped, axis=1))
    return float(t[rows[0]]) if rows.size else None


@dataclass(frozen=True)
class ErrorEnvelope:
    """The tracking error's envelope in windows, relative to the reference's own amplitude.

    Attributes:
        times: Start of each window [s], ``(W,)``.
        envelope: Largest |q ⊖ q_r| / amplitude over the joints in each window [-], ``(W,)``.
        exceeded_at: Start of the first window whose envelope exceeds the tolerance [s],
            or ``None``.
        growth: Envelope at its largest over its smallest before it [-] (1 for none).
        growth_onset: Start of the first window whose envelope is ``GROWTH_FACTOR``
            times an earlier one and above the tolerance [s], or ``None``.
    """

    times: np.ndarray
    envelope: np.ndarray
    exceeded_at: float | None
    growth: float
    growth_onset: float | None

    @property
    def growing(self) -> bool:
        """The error rose by at least ``GROWTH_FACTOR`` to above the tolerance."""
        return self.growth_onset is not None


def error_envelope(
    t: np.ndarray, errors: np.ndarray, amplitude: np.ndarray, *, tolerance: float
) -> ErrorEnvelope:
    """The envelope of the relative tracking error, and when it grew or became too large.

    Args:
        t: Sample times [s], ``(N,)``.
        errors: Joint errors q ⊖ q_r [rad or m], ``(N, nv)``.
        amplitude: The reference's own amplitude per joint [rad or m], ``(nv,)``, > 0.
        tolerance: Relative error that counts as not tracking [-].

    Returns:
        The :class:`ErrorEnvelope`.
    """
    t = np.asarray(t, dtype=float)
    rel = np.max(np.abs(np.asarray(errors, dtype=float)) / amplitude, axis=1)
    rel = np.where(np.isfinite(rel), rel, np.inf)
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    width = max(1, int(round(ENVELOPE_WINDOW / dt)))
    starts = np.arange(0, t.size, width)
    env = np.array([np.max(rel[s : s + width]) for s in starts])
    times = t[starts]
    over = np.flatnonzero(env > tolerance)
    exceeded = float(times[over[0]]) if over.size else None
    running_min = np.minimum.accumulate(np.maximum(env, 1e-12))
    ratio = np.ones_like(env)
    ratio[1:] = env[1:] / running_min[:-1]
    grown = np.flatnonzero((ratio >= GROWTH_FACTOR) & (env > tolerance))
    onset = float(times[grown[0]]) if grown.size else None
    growth = float(np.max(ratio)) if ratio.size else 1.0
    return ErrorEnvelope(times, env, exceeded, growth, onset)


def lambda_beyond_limit(settings: RobustLawSettings, *old) -> tuple[int, float] | None:
    """The first joint whose λ is at or beyond the largest stable λ of its sampled loop.

    Args:
        settings: The law's settings (:class:`RobustLawSettings`; its λ, K1, K2, κ, Ts
            and hold are read). The old form ``lambda_beyond_limit(lam, Ts, K1, K2,
            kappa, hold)`` still works, with a :class:`DeprecationWarning`.
        *old: The old form's ``Ts, K1, K2, kappa[, hold]`` (``settings`` is then λ).

    Returns:
        ``(joint index, largest stable λ [rad/s])``, the limit 0 when the tracking gains
        have no stable λ at all; ``None`` when every λ is below its limit.
    """
    if isinstance(settings, RobustLawSettings) and not old:
        nv = settings.nv
        lam = settings.estimator_gains.for_joints(nv)
        K1, K2 = settings.tracking_gains.for_joints(nv)
        Ts, kappa, hold = settings.Ts, tuple(settings.estimator_gains.kappa), settings.hold
    else:  # the old form (no A_e in it: the numbers are used as given)
        if not 4 <= 1 + len(old) <= 6:
            raise SettingsError(
                "lambda_beyond_limit takes settings=RobustLawSettings(...) (or, the old form, "
                "lam, Ts, K1, K2, kappa[, hold])"
            )
        _deprecations.warn(
            "unpacked-law", where="lambda_beyond_limit", old="lam, Ts, K1, K2, kappa, hold",
            new="settings",
        )  # fmt: skip
        lam, Ts, K1, K2, kappa, hold = (settings, *old, "linear")[:6]
    return _lambda_beyond(lam, Ts, K1, K2, kappa, hold)


def _lambda_beyond(lam, Ts, K1, K2, kappa, hold) -> tuple[int, float] | None:
    """:func:`lambda_beyond_limit` of the numbers unpacked."""
    lam = np.asarray(lam, dtype=float)
    for k in range(lam.size):
        try:
            limit = lambda_limit(Ts, K1=float(K1[k]), K2=float(K2[k]), kappa=kappa, hold=hold)
        except SettingsError:
            return k, 0.0
        if lam[k] >= limit:
            return k, float(limit)
    return None


def saturation_evidence(
    t: np.ndarray,
    errors: np.ndarray | None,
    amplitude: np.ndarray | None,
    tau: np.ndarray,
    command: np.ndarray,
    *,
    tolerance: float,
    lam_limit: tuple[str, float, float] | None = None,
) -> str:
    """Who is at fault in a saturated run, by evidence in time order (one sentence).

    Args:
        t: Sample times [s].
        errors: Joint errors [rad or m], ``(N, nv)``, or ``None`` if unknown.
        amplitude: The reference's amplitude per joint [rad or m], or ``None``.
        tau: Applied torque [N·m].
        command: Commanded torque [N·m].
        tolerance: Relative error that counts as not tracking [-].
        lam_limit: ``(joint name, λ, largest stable λ)`` when λ is beyond its limit.

    Returns:
        The sentence: λ beyond its limit; an error that grew before the first clipping
        (the gains); or the clipping came first (the limits); or, without the errors, a
        pointer to the run's verdict.
    """
    onset = saturation_onset(t, tau, command)
    if lam_limit is not None:
        name, lam, limit = lam_limit
        return (
            f"λ = {lam:.4g} rad/s on joint '{name}' is beyond the largest stable λ of its "
            f"sampled loop ({limit:.4g} rad/s): the controller is unstable and the clipping "
            "follows from it, not the limits; lower λ (lumptrack.tune chooses one)"
        )
    if errors is None or amplitude is None or onset is None:
        return (
            "the run's verdict (tracking_metrics(...).verdict) says whether the limits are at "
            "fault; if they are: lower the reference's speed, or raise torque_limits"
        )
    env = error_envelope(t, errors, amplitude, tolerance=tolerance)
    if env.growth_onset is not None and env.growth_onset < onset:
        return (
            f"the tracking error was already growing from t = {seconds(env.growth_onset)} s "
            f"(×{env.growth:.3g}), before the first clipping at t = {seconds(onset)} s: the "
            "gains are unstable for this arm, not the limits; lumptrack.tune chooses gains "
            "that are certified for it"
        )
    return (
        f"the clipping began at t = {seconds(onset)} s and the tracking error did not grow "
        "before it: the limits are the likely cause of any tracking error: lower the "
        "reference's speed, or raise torque_limits"
    )


def run_saturation_evidence(
    robot, t: np.ndarray, q: np.ndarray, q_ref: np.ndarray, tau, command, controller=None
) -> str:
    """:func:`saturation_evidence` for a finished run (its configurations and controller).

    Args:
        robot: The nominal robot.
        t: Sample times [s], ``(N,)``.
        q: Configurations ``(N, nq)``.
        q_ref: Reference configurations ``(N, nq)``.
        tau: Applied torque [N·m], ``(N, nv)``.
        command: Commanded torque [N·m], ``(N, nv)``.
        controller: The run's controller (its λ and gains are tested), if known.
    """
    from lumptrack.model.configuration import ConfigurationSpace

    space = ConfigurationSpace(robot.model)
    if space.is_vector_space:
        errors, offsets = q - q_ref, q_ref - q_ref[0]
    else:
        errors = np.array([space.difference(r, x) for x, r in zip(q, q_ref, strict=True)])
        offsets = np.array([space.difference(q_ref[0], r) for r in q_ref])
    amplitude = np.maximum(0.5 * np.ptp(offsets, axis=0), AMPLITUDE_FLOOR)
    beyond = None
    estimator = getattr(controller, "estimator", None)
    if estimator is not None and getattr(controller, "K1", None) is not None:
        try:
            settings = getattr(controller, "settings", None)
            found = lambda_beyond_limit(settings) if isinstance(
                settings, RobustLawSettings) else _lambda_beyond(
                estimator.lam, float(controller.Ts), controller.K1, controller.K2,
                tuple(estimator.gains.kappa), estimator.hold,
            )  # fmt: skip
        except _CHECK_ERRORS:
            found = None
        if found is not None:
            k, limit = found
            beyond = (robot.joint_names[k], float(estimator.lam[k]), limit)
    with np.errstate(all="ignore"):
        return saturation_evidence(
            t, errors, amplitude, tau, command, tolerance=RELATIVE_TOLERANCE, lam_limit=beyond
        )
