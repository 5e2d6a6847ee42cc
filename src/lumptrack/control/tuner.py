r"""The tuner: controller settings for one arm and one task, with the certificate behind them.

:func:`tune` chooses the constant A_e, the estimator gain λ and the tracking bandwidth
ω_c (K1 = ω_c², K2 = 2 ω_c) of :class:`~lumptrack.control.controllers.RobustTrackingController`
for a control period Ts, so that the frozen sampled loop
(:func:`~lumptrack.control.tuning.closed_loop_matrix`) is stable on every configuration of
the task's region, also when the arm's inertia is off by a stated factor.

What it maximizes: the tracking bandwidth ω_c. Candidates are tried from the fastest
down; the first that passes is kept. The fastest is bounded by the period (ω_c·Ts ≤
:data:`MAX_OMEGA_TS`), by the user's ``omega_max``, and by the torque limits: the
feedback torque of an error the size of the allowance, ``K1 e / a_e``, stays within half
of each joint's effort limit. For each ω_c, λ is tried as ``ratio · ω_c`` for the ratios
of :data:`LAMBDA_RATIOS` (with λ·Ts ≤ :data:`MAX_LAMBDA_TS`); the candidates are ranked by
the inertia margin the per-joint window gives them (the screen below), and the
:data:`SCREENED` best diagonal ones, then the best full symmetric one, go to the decisive
check; the first that passes is kept.

How A_e is chosen: diagonal by default, each entry the geometric middle of the joint's
diag M⁻¹(q) over the region, then one common scale puts the spread of the eigenvalues
of G(q) = M⁻¹(q) A_e⁻¹ at the log-centre of the stable window of g of the per-joint loop
(:func:`~lumptrack.control.tuning.gain_window`). Where the inertia coupling leaves no
diagonal choice, a full symmetric A_e, the mean of M⁻¹ over the region, is tried.

The screen is ``min(g_min / g_lo, g_hi / g_max)``: how far the eigenvalues of G over the
region stay inside the window ``(g_lo, g_hi)``. It only ranks (the window is conservative
for coupled arms). A candidate passes the decisive check when the full coupled frozen loop
is stable on every configuration of the region with the model's inertia, and with it
scaled by ``inertia_margin`` and by its inverse (the loop of
:func:`~lumptrack.control.tuning.certify_A_e`).

What it refuses: when no candidate passes, :class:`~lumptrack.errors.TuningError`
names the joint and the configuration that prevent the slowest candidate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from lumptrack.control.controllers import (
    RobustLawSettings,
    RobustTrackingController,
    TrackingGains,
    check_A_e,
)
from lumptrack.control.estimator import DEFAULT_KAPPA, EstimatorGains, check_period
from lumptrack.control.tuning import (
    STABILITY_MARGIN,
    AECertificate,
    TaskRegion,
    _certificate,
    _inverse_inertia,
    as_region,
    certify_A_e,
    gain_window,
    loop_factors,
    modal_radii,
    reference_region,
)
from lumptrack.errors import SettingsError, TuningError
from lumptrack.model.robots import Robot

MAX_OMEGA_TS = 0.06
"""Largest ω_c·Ts tried [-] (60 rad/s at 1 ms: the tracking loop well below Nyquist)."""

MIN_OMEGA = 1.0
"""Slowest tracking bandwidth tried [rad/s]."""

LAMBDA_RATIOS = (40.0, 30.0, 20.0, 15.0, 10.0, 6.0)
"""λ / ω_c tried for each ω_c, the faster estimators first."""

MAX_LAMBDA_TS = 1.0
"""Largest λ·Ts tried [-]: beyond it the window of g closes quickly."""

INERTIA_MARGIN = 1.5
"""Default factor by which the arm's inertia may be off, either way, and the loop stay stable."""

ERROR_ALLOWANCE = 0.05
"""Default tracking-error allowance that widens the reference's samples [rad or m]."""

SCREEN_TOLERANCE = 0.03
"""Relative accuracy of the window ends the screen ranks candidates by [-]."""

SCREENED = 2
"""Diagonal candidates per bandwidth given the decisive check (the best by the window screen)."""

TORQUE_SHARE = 0.5
"""Share of a joint's effort limit the feedback torque of an allowance-sized error may use."""


@dataclass(frozen=True, eq=False)
class TunedSettings:
    """The controller's settings chosen by :func:`tune`, with their certificate.

    Attributes:
        A_e: The constant estimate of M⁻¹ [1/(kg·m²)], ``(nv, nv)``.
        estimator_gains: λ (all joints) and κ.
        tracking_gains: K1 = ω_c², K2 = 2 ω_c.
        Ts: Control period [s].
        omega_c: The tracking bandwidth chosen [rad/s].
        lam: The estimator gain chosen [rad/s].
        certificate: The frozen loop's certificate on the region, with the model's inertia.
        inertia_margin: Factor by which the inertia may be off, either way, with the loop
            still stable on every configuration of the region [-].
        region: The region certified.
        limited_by: What set the fastest ω_c tried (``"period"``, ``"torque limit of joint
            'name'"``, ``"omega_max"``).
        tried: Candidates examined.
        seconds: Wall time of the tuning [s].
    """

    A_e: np.ndarray
    estimator_gains: EstimatorGains
    tracking_gains: TrackingGains
    Ts: float
    omega_c: float
    lam: float
    certificate: AECertificate
    inertia_margin: float
    region: TaskRegion
    limited_by: str
    tried: int
    seconds: float

    objective = (
        "the largest tracking bandwidth ω_c that the certificate allows within the torque limits"
    )

    @property
    def settings(self) -> RobustLawSettings:
        """The law's settings chosen (:class:`~lumptrack.control.controllers.RobustLawSettings`).

        Add guards and limits with ``settings.replace(command_limits=..., ...)``.
        """
        return RobustLawSettings(
            A_e=self.A_e, estimator_gains=self.estimator_gains,
            tracking_gains=self.tracking_gains, Ts=self.Ts,
        )  # fmt: skip

    def controller(self, robot: Robot, **options) -> RobustTrackingController:
        """The robust controller with these settings (``options`` go to its constructor).

        ``options`` are the constructor's other settings (``sample_guard=``,
        ``command_limits=``, ``name=`` ...).
        """
        name = options.pop("name", "robust")
        if not options:
            return RobustTrackingController(robot, settings=self.settings, name=name)
        return RobustTrackingController(
            robot, A_e=self.A_e, estimator_gains=self.estimator_gains,
            tracking_gains=self.tracking_gains, Ts=self.Ts, name=name, **options,
        )  # fmt: skip

    def describe(self) -> str:
        """One phrase: ``λ = 600 rad/s, ω_c = 20 rad/s, diagonal A_e``."""
        full = np.count_nonzero(self.A_e - np.diag(np.diag(self.A_e))) > 0
        return (
            f"λ = {self.lam:.4g} rad/s, ω_c = {self.omega_c:.4g} rad/s, "
            f"{'full symmetric' if full else 'diagonal'} A_e (margin 1 − ρ = "
            f"{self.certificate.margin:.3g}, inertia may be off ×{self.inertia_margin:g})"
        )

    def summary(self) -> str:
        """A readable report: the choice, what it maximized and its certificate."""
        return "\n".join(
            [
                f"tuned at Ts = {self.Ts:g} s: {self.describe()}",
                f"  maximized {self.objective}; fastest tried set by the {self.limited_by}; "
                f"{self.tried} candidates in {self.seconds:.2f} s",
                self.certificate.summary(),
            ]
        )


def _radii_on(batches, factors, chunk: int = 32) -> np.ndarray | None:
    """Spectral radii of the frozen loop on every inertia of every batch, ``(len(batches), N)``.

    ``factors`` is the loop's ``A0 + C B T`` (:func:`~lumptrack.control.tuning.loop_factors`);
    stops at the first unstable loop (``None``), the batches' worst configurations first.
    """
    zero, C, T = factors
    radii = np.empty((len(batches), len(batches[0])))
    for b, minv in enumerate(batches):
        for k in range(0, len(minv), chunk):
            loops = zero[None] + np.einsum("an,knm,mb->kab", C, minv[k : k + chunk], T,
                                           optimize=True)  # fmt: skip
            rho = np.max(np.abs(np.linalg.eigvals(loops)), axis=1)
            if np.max(rho) >= STABILITY_MARGIN:
                return None
            radii[b, k : k + chunk] = rho
    return radii


def _modal_radii_on(batches, A_e, lam, K1, K2, Ts, kappa, delay, hold):
    """:func:`_radii_on` through the loop's modes (:func:`~lumptrack.control.tuning.modal_radii`).

    Returns the radii, ``None`` when a loop is unstable, ``False`` when the modes do not
    decouple the loop (then :func:`_radii_on` it is).
    """
    radii = []
    for minv in batches:
        rho = modal_radii(minv, A_e, lam, K1, K2, Ts, kappa=kappa, delay=delay, hold=hold)
        if rho is None:
            return False
        if np.max(rho) >= STABILITY_MARGIN:
            return None
        radii.append(rho)
    return np.array(radii)


def _full_structures(minv: np.ndarray) -> list[np.ndarray]:
    """Full symmetric A_e candidates: centres of M⁻¹ over the region.

    The arithmetic mean of M⁻¹, the inverse of the mean of M (the harmonic mean) and the
    log-Euclidean mean ``exp(mean log M⁻¹)``; G = M⁻¹ A_e⁻¹ spreads multiplicatively,
    so the last centres it best where the inertia varies by large factors.
    """
    values, vectors = np.linalg.eigh(0.5 * (minv + np.swapaxes(minv, 1, 2)))
    if not np.all(values > 0):
        return [np.mean(minv, axis=0)]
    logs = np.einsum("kij,kj,klj->il", vectors, np.log(values), vectors) / len(minv)
    w, V = np.linalg.eigh(0.5 * (logs + logs.T))
    inertia = np.einsum("kij,kj,klj->il", vectors, 1.0 / values, vectors) / len(minv)
    centres = [np.mean(minv, axis=0), np.linalg.inv(inertia), (V * np.exp(w)) @ V.T]
    # exactly symmetric: the round-off of an inverse would send the decisive check from
    # the loop's modes (n small eigenvalue problems) to the whole loops (one of size ~5n)
    return [0.5 * (c + c.T) for c in centres]


def _region_for(robot: Robot, reference, region, allowance) -> TaskRegion:
    if reference is not None and region is not None:
        raise SettingsError("give either a reference or a region, not both")
    if region is not None:
        return as_region(robot, region)
    if reference is None:
        reference = np.array([robot.home()])
    return reference_region(robot, reference, allowance=allowance)


def _diagonal_shape(minv: np.ndarray) -> np.ndarray:
    diag = np.diagonal(minv, axis1=1, axis2=2)
    return np.sqrt(diag.min(axis=0) * diag.max(axis=0))


def _g_spread(minv: np.ndarray, A_e: np.ndarray) -> tuple[float, float]:
    """Smallest real part and largest modulus of eig(M⁻¹ A_e⁻¹) over the region."""
    eig = np.linalg.eigvals(minv @ np.linalg.inv(A_e))
    return float(eig.real.min()), float(np.abs(eig).max())


def _centring(spread: tuple[float, float], window) -> float:
    """The factor c on an A_e whose G spread is ``spread`` that puts it at the window's log-centre.

    G = M⁻¹ (c A)⁻¹ = G_A / c: scaling A_e scales the spread, so the centring is closed form.
    """
    g_lo, g_hi = spread
    if not g_lo > 0:
        return 1.0
    return float(np.sqrt(g_lo * g_hi) / np.sqrt(window[0] * window[1]))


def tune(
    robot: Robot,
    reference=None,
    *,
    Ts: float,
    region=None,
    allowance: float = ERROR_ALLOWANCE,
    inertia_margin: float = INERTIA_MARGIN,
    omega_max: float | None = None,
    kappa: tuple[float, float, float] = DEFAULT_KAPPA,
    hold: str = "linear",
    delay: int = 0,
    model=None,
) -> TunedSettings:
    """Settings of the robust controller for this arm and task, and their certificate.

    Args:
        robot: The nominal robot.
        reference: The task: a :class:`~lumptrack.references.trajectories.Reference`, or
            its configurations ``(N, nq)`` / joint coordinates ``(N, nv)``; default the
            home pose. Its samples are widened by ``allowance``.
        Ts: Control period [s].
        region: Instead of a reference: a joint box ``(lower, upper)`` [rad or m],
            configurations, ``"global"`` or a :class:`~lumptrack.control.tuning.TaskRegion`.
        allowance: Tracking-error allowance around the reference [rad or m].
        inertia_margin: Factor (> 1) by which the arm's inertia may be off, either way.
        omega_max: Fastest tracking bandwidth to try [rad/s]; default from the period.
        kappa: Estimator polynomial.
        hold: Estimator measurement hold.
        delay: Measurement delay [samples].
        model: Model whose inertia is used; default ``robot.model``.

    Returns:
        The :class:`TunedSettings`.

    Raises:
        TuningError: No candidate is stable on the region (the message names the joint
            and configuration, and what to relax).
        SettingsError: A bad setting.
    """
    start = time.perf_counter()
    Ts = check_period(Ts)
    margin = float(inertia_margin)
    if not (np.isfinite(margin) and margin >= 1.0):
        raise SettingsError(f"inertia_margin must be finite and ≥ 1, got {inertia_margin}")
    task = _region_for(robot, reference, region, allowance)
    model = robot.model if model is None else model
    data = model.createData()
    minv = np.array([_inverse_inertia(model, data, q) for q in task.configurations])
    if not np.all(np.isfinite(minv)):
        raise SettingsError("M⁻¹(q) is not finite on the region: check the robot's inertias")
    omega_top, limited_by = MAX_OMEGA_TS / Ts, "period"
    if omega_max is not None:
        if not (np.isfinite(omega_max) and omega_max > 0):
            raise SettingsError(f"omega_max must be finite and > 0 [rad/s], got {omega_max}")
        if omega_max < omega_top:
            omega_top, limited_by = float(omega_max), "omega_max"
    shape = _diagonal_shape(minv)
    limits = robot.effort_limits
    finite = np.isfinite(limits) & (limits > 0)
    if np.any(finite) and allowance > 0:
        # K1 e / a_e ≤ share · limit with the nominal a_e (the shape, before centring)
        bound = np.sqrt(TORQUE_SHARE * limits[finite] * shape[finite] / allowance)
        k = int(np.argmin(bound))
        if bound[k] < omega_top:
            name = np.array(robot.joint_names)[finite][k]
            omega_top, limited_by = float(bound[k]), f"torque limit of joint '{name}'"
    omegas = np.geomspace(omega_top, min(MIN_OMEGA, omega_top), 14) if omega_top > MIN_OMEGA \
        else np.array([omega_top])  # fmt: skip
    # the configurations with the most extreme inertia first: an unstable one is met early
    diag = np.diagonal(minv, axis1=1, axis2=2)
    extremity = np.max(np.abs(np.log(diag / shape)), axis=1)
    order = np.argsort(-extremity)
    scales = (1.0, margin, 1.0 / margin)
    batches = [minv[order] / s for s in scales]
    # the spread of G for each structure, once: centring only rescales it
    structures = [(False, np.diag(shape))] + [(True, full) for full in _full_structures(minv)]
    spreads = [_g_spread(minv, structure) for _, structure in structures]
    tried = 0
    last = None
    for omega in omegas:
        K1, K2 = omega**2, 2.0 * omega
        ranked = []
        for ratio in LAMBDA_RATIOS:
            lam = ratio * omega
            if lam * Ts > MAX_LAMBDA_TS:
                continue
            window = gain_window(
                lam, K1, K2, Ts, kappa=kappa, delay=delay, hold=hold, rel_tol=SCREEN_TOLERANCE
            )
            if np.isnan(window[0]):
                continue
            for (full, structure), spread in zip(structures, spreads, strict=True):
                c = _centring(spread, window)
                A_e = check_A_e(structure * c, robot.nv)
                g_lo, g_hi = spread[0] / c, spread[1] / c
                screen = min(g_lo / window[0], window[1] / g_hi) if g_lo > 0 else 0.0
                ranked.append((full, -screen, lam, A_e))
        # diagonal first (by its screen), then full symmetric, at most SCREENED of each
        ranked.sort(key=lambda c: (c[0], c[1]))
        kept = [c for c in ranked if not c[0]][:SCREENED] + [c for c in ranked if c[0]][:1]
        for _, _, lam, A_e in kept:
            tried += 1
            last = (lam, omega, A_e)
            radii = _modal_radii_on(batches, A_e, lam, K1, K2, Ts, kappa, delay, hold)
            if radii is False:  # not decoupled by modes: the whole loops
                factors = loop_factors(robot.nv, A_e, lam, K1, K2, Ts, kappa=kappa,
                                       delay=delay, hold=hold)  # fmt: skip
                radii = _radii_on(batches, factors)
            if radii is not None:
                gains = EstimatorGains(lam, kappa)
                tracking = TrackingGains.from_bandwidth(omega)
                nominal = np.empty(len(order))
                nominal[order] = radii[0]  # back to the region's order
                g_window = gain_window(lam, K1, K2, Ts, kappa=kappa, delay=delay, hold=hold)
                cert = _certificate(
                    A_e, minv, task.configurations, task.description, gains.for_joints(robot.nv),
                    *tracking.for_joints(robot.nv), Ts, kappa=gains.kappa, delay=delay,
                    hold=hold, g_window=g_window, radii=nominal,
                )  # fmt: skip
                return TunedSettings(
                    A_e=A_e, estimator_gains=gains, tracking_gains=tracking, Ts=Ts,
                    omega_c=float(omega), lam=float(lam), certificate=cert,
                    inertia_margin=margin, region=task, limited_by=limited_by, tried=tried,
                    seconds=time.perf_counter() - start,
                )  # fmt: skip
    raise _refusal(robot, task, last, Ts, margin, model, kappa, hold, delay,
                   spread=_inertia_spread(robot, minv))  # fmt: skip


def _inertia_spread(robot: Robot, minv: np.ndarray) -> str:
    """What makes a constant A_e hard on the region: the joint whose M⁻¹ varies the most."""
    diag = np.diagonal(minv, axis1=1, axis2=2)
    ratio = diag.max(axis=0) / diag.min(axis=0)
    k = int(np.argmax(ratio))
    return (
        f"; over the region the inverse inertia of joint '{robot.joint_names[k]}' varies "
        f"×{ratio[k]:.3g} (a constant A_e has to cover it, times the inertia margin either way)"
    )


def _refusal(robot, task, last, Ts, margin, model, kappa, hold, delay, spread="") -> TuningError:
    """The typed refusal: which joint and configuration prevent the slowest candidate."""
    if last is None:
        return TuningError(
            f"robot '{robot.name}': no candidate gains at Ts = {Ts:g} s (λ·Ts ≤ "
            f"{MAX_LAMBDA_TS:g}): raise the sampling rate",
            joint=None, configuration=None,
        )  # fmt: skip
    lam, omega, A_e = last
    worst = None
    settings = RobustLawSettings(
        A_e=A_e, estimator_gains=EstimatorGains(lam, kappa),
        tracking_gains=TrackingGains.from_bandwidth(omega), Ts=Ts, hold=hold,
    )  # fmt: skip
    for s in (1.0, margin, 1.0 / margin):
        cert = certify_A_e(robot, settings, model=model, delay=delay, region=task, inertia_scale=s)
        if worst is None or cert.spectral_radius > worst[1].spectral_radius:
            worst = (s, cert)
    s, cert = worst
    joint = robot.joint_names[cert.worst_joint]
    q = np.round(robot.joint_coordinates(cert.worst_q), 3).tolist()
    return TuningError(
        f"robot '{robot.name}': no stable choice on {task.description} at Ts = {Ts:g} s; the "
        f"slowest candidate (λ = {lam:.4g} rad/s, ω_c = {omega:.4g} rad/s) has spectral radius "
        f"{cert.spectral_radius:.4f} with the inertia ×{s:.3g}, mostly in joint '{joint}', at "
        f"θ = {q}{spread}: lower inertia_margin, shrink the region, or raise the sampling rate",
        joint=joint, configuration=cert.worst_q,
    )  # fmt: skip
