"""Tracking, estimation and effort metrics of a :class:`~lumptrack.sim.simulate.SimulationResult`.

All metrics except the peaks skip an initial transient window; the estimation metrics
are ``None`` for controllers that keep no estimate. Every metrics record carries a
:class:`TrackingVerdict`: whether the arm tracked and, if not, why, from the run's own
evidence taken in time order (:func:`tracking_verdict`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from lumptrack.control.controllers import RobustLawSettings, TrackingGains
from lumptrack.errors import SettingsError
from lumptrack.model.configuration import ConfigurationSpace
from lumptrack.model.robots import Robot
from lumptrack.sim.diagnosis import (
    AMPLITUDE_FLOOR,
    RELATIVE_TOLERANCE,
    error_envelope,
    lambda_beyond_limit,
    saturation_onset,
    seconds,
)
from lumptrack.sim.simulate import SimulationResult

VERDICT_CAUSES = ("tracked", "lambda", "gains", "saturation", "error", "trip")
"""What a verdict can name: tracked; λ beyond the largest stable λ of the sampled loop;
gains unstable for the arm (an error growing before any clipping, or a frozen loop that
the region's certificate finds unstable); the torque limits (the clipping came first);
a steady error above the tolerance (too low a bandwidth for the disturbance); the safety
monitor tripped (the law gave the safe command from then on)."""


@dataclass(frozen=True)
class TrackingVerdict:
    """Whether the arm tracked its reference, and the reason, from the run's evidence.

    Attributes:
        tracked: The error stayed within the tolerances and did not grow.
        cause: One of :data:`VERDICT_CAUSES`.
        reason: One or two sentences with the numbers behind the verdict.
        relative_error: Worst joint's RMS error after the transient over its reference
            amplitude [-].
        growth: Rise of the error envelope over its earlier minimum [-].
        growth_onset: When the error started to grow above the tolerance [s], or ``None``.
        saturation_onset: First clipped torque sample [s], or ``None``.
        suggestion: What to change (the tuner's settings when the gains are at fault), or
            ``None``.
    """

    tracked: bool
    cause: str
    reason: str
    relative_error: float
    growth: float
    growth_onset: float | None
    saturation_onset: float | None
    suggestion: str | None = None

    def summary(self) -> str:
        """One line: ``tracked`` or ``NOT TRACKED (cause)``, then the reason."""
        head = "tracked" if self.tracked else f"NOT TRACKED ({self.cause})"
        tail = f" Suggestion: {self.suggestion}" if self.suggestion else ""
        return f"verdict: {head}: {self.reason}{tail}"


@dataclass(frozen=True)
class TrackingMetrics:
    """Summary of one run after the transient.

    Attributes:
        rms_joint_error: RMS of q ⊖ q_r per joint [rad or m], ``(nv,)``.
        max_joint_error: Max of |q ⊖ q_r| per joint [rad or m], ``(nv,)``.
        rms_ee_error: RMS end-effector position error [m].
        max_ee_error: Max end-effector position error [m].
        rms_velocity_error: RMS of v̂ − v per joint [rad/s], or ``None``.
        rms_eta_error: RMS of η̂ − η per joint [rad/s²], or ``None``.
        rms_torque: RMS applied torque per joint [N·m], ``(nv,)``.
        peak_torque: Max |τ| per joint over the whole run [N·m], ``(nv,)``.
        transient: Window skipped [s].
        verdict: Whether the arm tracked, and why (:func:`tracking_verdict`).
    """

    rms_joint_error: np.ndarray
    max_joint_error: np.ndarray
    rms_ee_error: float
    max_ee_error: float
    rms_velocity_error: np.ndarray | None
    rms_eta_error: np.ndarray | None
    rms_torque: np.ndarray
    peak_torque: np.ndarray
    transient: float
    verdict: TrackingVerdict | None = None


def joint_errors(result: SimulationResult, robot: Robot) -> np.ndarray:
    """Q ⊖ q_r at every sample [rad or m], ``(N, nv)`` (``pin.difference`` on the manifold)."""
    space = ConfigurationSpace(robot.model)
    if space.is_vector_space:
        return result.q - result.q_ref
    return np.array([space.difference(r, q) for q, r in zip(result.q, result.q_ref, strict=True)])


def frame_positions(robot: Robot, q: np.ndarray, frame: str | None = None) -> np.ndarray:
    """World positions [m] of a frame along a path of configurations ``(N, nq)`` → ``(N, 3)``."""
    model = robot.model
    data = model.createData()
    frame_id = robot.frame_id(frame or robot.end_effector)
    out = np.empty((len(q), 3))
    for i, qi in enumerate(q):
        pin.forwardKinematics(model, data, qi)
        out[i] = pin.updateFramePlacement(model, data, frame_id).translation
    return out


def _rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=0))


def reference_amplitude(result: SimulationResult, robot: Robot) -> np.ndarray:
    """Half the peak-to-peak excursion of the reference per joint [rad or m], ``(nv,)``.

    Measured from the reference's first sample on the manifold, floored at
    :data:`AMPLITUDE_FLOOR` (a reference that holds still is judged against the floor).
    """
    space = ConfigurationSpace(robot.model)
    start = result.q_ref[0]
    if space.is_vector_space:
        offsets = result.q_ref - start
    else:
        offsets = np.array([space.difference(start, r) for r in result.q_ref])
    return np.maximum(0.5 * np.ptp(offsets, axis=0), AMPLITUDE_FLOOR)


def tracking_metrics(
    result: SimulationResult,
    robot: Robot,
    *,
    transient: float = 2.0,
    frame: str | None = None,
    controller=None,
    joint_tolerance: float | None = None,
    ee_tolerance: float | None = None,
) -> TrackingMetrics:
    """Metrics of a run, with its verdict.

    Args:
        result: The run.
        robot: The nominal robot (its kinematics give the end-effector error).
        transient: Initial window skipped by the RMS and max errors [s], ≥ 0 and shorter
            than the run.
        frame: Frame for the Cartesian error; default the robot's end effector.
        controller: The run's controller, if known: its settings let the verdict test λ
            against its limit and the frozen loop on the visited configurations.
        joint_tolerance: Largest RMS joint error after the transient that counts as
            tracking [rad or m]; default none (only the relative tolerance).
        ee_tolerance: Largest RMS end-effector error that counts as tracking [m];
            default none.

    Examples:
        >>> import lumptrack as lt
        >>> from lumptrack.studies.scenarios import arm_tracking_scenario
        >>> s = arm_tracking_scenario(lt.load_robot("rr"))
        >>> result = lt.simulate(s.plant, s.robust(), s.reference, duration=0.5)
        >>> metrics = lt.tracking_metrics(result, s.robot, transient=0.2)
        >>> bool(metrics.rms_ee_error < 0.01)  # [m]
        True
    """
    if not (np.isfinite(transient) and 0 <= transient < result.t[-1] + result.Ts):
        raise SettingsError(
            f"transient must be ≥ 0 and shorter than the run ({result.t[-1] + result.Ts:g} s), "
            f"got {transient}"
        )
    keep = result.t >= transient - 1e-12
    all_errors = joint_errors(result, robot)
    err = all_errors[keep]
    ee = frame_positions(robot, result.q[keep], frame) - frame_positions(
        robot, result.q_ref[keep], frame
    )
    ee_norm = np.linalg.norm(ee, axis=1)
    has_v = np.all(np.isfinite(result.v_hat[keep]))
    has_eta = np.all(np.isfinite(result.eta_hat[keep])) and np.all(np.isfinite(result.eta[keep]))
    metrics = TrackingMetrics(
        rms_joint_error=_rms(err),
        max_joint_error=np.max(np.abs(err), axis=0),
        rms_ee_error=float(np.sqrt(np.mean(ee_norm**2))),
        max_ee_error=float(np.max(ee_norm)),
        rms_velocity_error=_rms(result.v_hat[keep] - result.v[keep]) if has_v else None,
        rms_eta_error=_rms(result.eta_hat[keep] - result.eta[keep]) if has_eta else None,
        rms_torque=_rms(result.tau[keep]),
        peak_torque=np.max(np.abs(result.tau), axis=0),
        transient=float(transient),
    )
    verdict = tracking_verdict(
        result, robot, metrics, errors=all_errors, controller=controller,
        joint_tolerance=joint_tolerance, ee_tolerance=ee_tolerance,
    )  # fmt: skip
    return replace(metrics, verdict=verdict)


def _controller_settings(controller):
    """The :class:`RobustLawSettings` of a robust controller (or one like it), or ``None``."""
    settings = getattr(controller, "settings", None)
    if isinstance(settings, RobustLawSettings):
        return settings
    estimator = getattr(controller, "estimator", None)
    if estimator is None or getattr(controller, "A_e", None) is None:
        return None
    try:  # a controller of its own with the robust law's parts
        return RobustLawSettings(
            A_e=np.asarray(controller.A_e, dtype=float), estimator_gains=estimator.gains,
            tracking_gains=TrackingGains(controller.K1, controller.K2),
            Ts=float(controller.Ts), hold=estimator.hold,
        )  # fmt: skip
    except (AttributeError, SettingsError):
        return None


def tracking_verdict(
    result: SimulationResult,
    robot: Robot,
    metrics: TrackingMetrics,
    *,
    errors: np.ndarray | None = None,
    controller=None,
    joint_tolerance: float | None = None,
    ee_tolerance: float | None = None,
) -> TrackingVerdict:
    """Whether the arm tracked, by evidence in time order.

    A run whose safety monitor tripped (``result.info["trip"]``) did not track: from the
    trip on the law gave its safe command, not the tracking one (cause ``trip``, first).
    Otherwise the run tracked when, after the transient, every joint's RMS error is within
    :data:`RELATIVE_TOLERANCE` of the reference's own amplitude (and within the absolute
    tolerances, if given) and the error envelope did not grow. When it did not track, the
    cause is named by the first of these that holds:

    1. ``lambda``: λ is beyond the largest stable λ of the sampled loop with the
       controller's gains (needs ``controller``);
    2. ``gains``: the error grew (by :data:`~lumptrack.sim.diagnosis.GROWTH_FACTOR` to
       above the tolerance) before any torque was clipped, or no torque was clipped and
       the frozen loop is unstable on a configuration the run visited;
    3. ``saturation``: the clipping began before the error grew and holds on at least
       :data:`CLIPPED_SHARE` of a joint's samples after the transient: the limits;
    4. ``error``: a steady error above the tolerance, with no growth and (almost) no
       clipping where it was measured.

    Args:
        result: The run.
        robot: The nominal robot.
        metrics: The run's metrics (the RMS errors after the transient).
        errors: The joint errors of the whole run, ``(N, nv)`` (computed if not given).
        controller: The run's controller, if known.
        joint_tolerance: Absolute RMS joint tolerance [rad or m], or ``None``.
        ee_tolerance: Absolute RMS end-effector tolerance [m], or ``None``.
    """
    errors = joint_errors(result, robot) if errors is None else errors
    amplitude = reference_amplitude(result, robot)
    relative = metrics.rms_joint_error / amplitude
    worst = int(np.argmax(relative))
    names = robot.joint_names
    env = error_envelope(result.t, errors, amplitude, tolerance=RELATIVE_TOLERANCE)
    sat = saturation_onset(result.t, result.tau, result.tau_command)
    figures = (
        f"RMS joint error {1e3 * metrics.rms_joint_error[worst]:.3g} mrad on '{names[worst]}' "
        f"({relative[worst]:.1%} of its reference amplitude {amplitude[worst]:.3g}), "
        f"end effector {1e3 * metrics.rms_ee_error:.3g} mm after {metrics.transient:g} s"
    )
    failures = []
    if relative[worst] > RELATIVE_TOLERANCE:
        failures.append(f"above {RELATIVE_TOLERANCE:.0%} of the reference amplitude")
    if joint_tolerance is not None and np.max(metrics.rms_joint_error) > joint_tolerance:
        failures.append(f"joint error above {1e3 * joint_tolerance:g} mrad")
    if ee_tolerance is not None and metrics.rms_ee_error > ee_tolerance:
        failures.append(f"end-effector error above {1e3 * ee_tolerance:g} mm")
    growing_late = env.growth_onset is not None and env.growth_onset >= metrics.transient
    if growing_late:
        failures.append(f"the error grows from t = {seconds(env.growth_onset)} s")

    def verdict(tracked, cause, reason, suggestion=None):
        return TrackingVerdict(
            tracked=tracked, cause=cause, reason=reason, relative_error=float(relative[worst]),
            growth=env.growth, growth_onset=env.growth_onset, saturation_onset=sat,
            suggestion=suggestion,
        )  # fmt: skip

    trip = result.info.get("trip")
    if trip is not None:
        reason = (
            f"the safety monitor tripped at t = {seconds(trip['time'])} s ({trip['reason']} on "
            f"joint '{trip['joint']}': value {trip['value']:.4g}, bound {trip['bound']:.4g}); "
            f"the law gave its safe command from then on. {figures}"
        )
        return verdict(False, "trip", reason, "find the cause of the trip, then activate() again")
    if not failures:
        return verdict(True, "tracked", figures)
    figures = f"{figures}: {'; '.join(failures)}"
    settings = _controller_settings(controller)
    if settings is not None:
        lam, Ts = settings.estimator_gains.for_joints(settings.nv), settings.Ts
        beyond = lambda_beyond_limit(settings)
        if beyond is not None:
            k, limit = beyond
            what = (
                f"λ = {lam[k]:.4g} rad/s on joint '{names[k]}' is beyond the largest stable λ "
                f"of its sampled loop, {limit:.4g} rad/s (Ts = {Ts:g} s)"
                if limit > 0
                else f"the tracking gains on joint '{names[k]}' have no stable λ at Ts = {Ts:g} s"
            )
            return verdict(
                False, "lambda", f"{what}. {figures}", _suggest(robot, result, controller)
            )
    if env.growth_onset is not None and (sat is None or env.growth_onset < sat):
        before = (
            f"before the first clipped torque at t = {seconds(sat)} s"
            if sat is not None
            else "with no torque clipped"
        )
        reason = (
            f"the error grew ×{env.growth:.3g} from t = {seconds(env.growth_onset)} s, "
            f"{before}: the gains are unstable for this arm, not the limits. {figures}"
        )
        return verdict(False, "gains", reason, _suggest(robot, result, controller))
    share = _clipped_share(result, metrics.transient)
    if sat is not None and share >= CLIPPED_SHARE:
        reason = (
            f"the torque was clipped from t = {seconds(sat)} s (up to {share:.0%} of the "
            f"samples after {metrics.transient:g} s on a joint), before the error grew: the "
            f"limits. {figures}"
        )
        return verdict(
            False, "saturation", reason,
            "lower the reference's speed or amplitude, or raise the torque limits",
        )  # fmt: skip
    if settings is not None:
        unstable = _unstable_on_visited(robot, result, settings)
        if unstable is not None:
            return verdict(
                False, "gains", f"{unstable}. {figures}", _suggest(robot, result, controller)
            )
    reason = (
        f"a steady error, neither growing nor from clipping: the tracking bandwidth is too "
        f"low for the disturbance or the model error{_estimate_note(result, metrics)}. {figures}"
    )
    return verdict(False, "error", reason, _suggest(robot, result, controller))


CLIPPED_SHARE = 0.01
"""Share of a joint's samples after the transient that must be clipped for the limits to be
named as the cause of an error measured there [-]: a clip or two at start-up cannot hold
an error over the measured window."""


def _clipped_share(result: SimulationResult, transient: float) -> float:
    """Largest share over the joints of the samples after ``transient`` whose torque was clipped."""
    keep = result.t >= transient - 1e-12
    command, tau = result.tau_command[keep], result.tau[keep]
    if not len(tau):
        return 0.0
    clipped = np.abs(command - tau) > 1e-9 * np.maximum(1.0, np.abs(command))
    return float(np.max(np.mean(clipped, axis=0)))


def _estimate_note(result: SimulationResult, metrics: TrackingMetrics) -> str:
    """How well η̂ followed η after the transient, for the reason of a steady error."""
    if metrics.rms_eta_error is None:
        return ""
    keep = result.t >= metrics.transient - 1e-12
    scale = np.sqrt(np.mean(np.square(result.eta[keep]), axis=0))
    share = metrics.rms_eta_error / np.maximum(scale, 1e-12)
    k = int(np.argmax(share))
    return (
        f" (the estimate η̂ misses η by {share[k]:.0%} of its RMS on joint "
        f"'{result.joint_names[k]}': a faster estimator, larger λ, follows it closer)"
    )


def _period(result: SimulationResult) -> float:
    """The run's control period [s]."""
    return float(result.Ts)


def _unstable_on_visited(robot: Robot, result: SimulationResult, settings) -> str | None:
    """A sentence when the frozen loop is unstable on a configuration the run visited."""
    from lumptrack.control.tuning import certify_A_e

    picks = result.q_ref[:: max(1, len(result.q_ref) // 24)]
    cert = certify_A_e(robot, settings, configurations=picks)
    if cert.stable:
        return None
    return (
        f"the frozen sampled loop is unstable on the reference's configurations (spectral "
        f"radius {cert.spectral_radius:.4f} at q = {np.round(cert.worst_q, 3).tolist()}): "
        "the gains do not suit this arm"
    )


def _suggest(robot: Robot, result: SimulationResult, controller) -> str | None:
    """The tuner's settings for this arm and reference, as a sentence.

    ``None`` without the run's controller: the tuner is run only for a verdict that knows
    the settings it would replace.
    """
    if controller is None:
        return None
    from lumptrack.errors import LumptrackError

    try:
        from lumptrack.control.tuner import tune
    except ImportError:  # pragma: no cover - the tuner ships with the core
        return None
    try:
        settings = tune(robot, result.q_ref, Ts=_period(result))
    except LumptrackError as exc:
        return f"the tuner finds no certified settings: {exc}"
    return f"the tuner chooses {settings.describe()}"
