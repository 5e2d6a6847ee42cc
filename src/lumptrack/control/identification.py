r"""A_e from data: an estimate of M⁻¹ from a recorded run with known applied torques.

Over one sample period the arm obeys :math:`\ddot q = M^{-1}(q)\,\tau + \eta`, with
:math:`\eta` everything else (gravity, Coriolis, friction, disturbances). Both terms
are large and correlated along an ordinary tracking run, so a regression of
:math:`\ddot q` on :math:`\tau` alone would be biased. The identification therefore
uses only the part of the signals *above the motion's band*: both the measured
acceleration and the applied torque are high-passed (a centred moving average of
``window`` seconds is subtracted), which removes the slow :math:`\eta` of the
trajectory and keeps the fast response to a torque *dither* added to the commands:

.. math:: \tilde{\ddot q}_k \approx M^{-1}\,\tilde\tau_k

One least-squares fit of the high-passed accelerations on the high-passed torques of
every joint (with the high-passed joint positions and velocities as further
regressors, which take up friction and the controller's own feedback within the band)
gives the matrix and the standard error of each entry; its diagonal is the positive
diagonal estimate, and, when the regressors are well conditioned (every joint dithered
independently), the symmetrized matrix is the full estimate. The estimate is the run's
average :math:`M^{-1}(q)` weighted by the excitation, so it matches :math:`M^{-1}` at
the run's mean configuration when the arm stays near it.

**Excitation it needs:** a zero-mean torque dither on every joint, independent across
joints, switching every sample (white up to the sample rate), of at least a few per
cent of each joint's torque scale (:class:`DitheredController` adds one to any
controller), for a run of a few seconds, with the joints' velocity (or positions)
recorded at every sample. Slow motion alone does not identify :math:`M^{-1}`: a run
whose high-passed torques are not white (lag-one correlation above
:data:`MAX_TORQUE_CORRELATION`: no dither), or whose estimate has a relative standard
error above ``max_relative_error``, is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lumptrack.control.controllers import Controller, ReferenceSample, TrueState
from lumptrack.errors import SettingsError
from lumptrack.model.robots import Robot

TAU_OF_PREVIOUS_PERIOD = "previous"
"""``info["tau_period"]`` of a run whose ``tau[k]`` was applied *before* sample ``k`` (a
robot's reported effort), not from it on as in a simulation's result."""

MAX_TORQUE_CORRELATION = 0.5
"""Largest lag-one correlation of a joint's high-passed applied torque accepted as a dither."""


class DitheredController(Controller):
    """Another controller's command plus a random torque dither (the excitation).

    Args:
        base: The controller that tracks the reference (a :class:`~lumptrack.Controller`).
        amplitude: Dither amplitude per joint [N·m], ``(nv,)`` or scalar: each sample
            adds ``± amplitude`` (equally likely, independent across joints and samples).
        seed: Seed of the dither.
    """

    def __init__(self, base, amplitude, *, seed: int = 0):
        self.base = base
        self.nv = base.nv
        self.name = f"{base.name}+dither"
        self.Ts = getattr(base, "Ts", None)
        amplitude = np.broadcast_to(np.asarray(amplitude, dtype=float), (self.nv,))
        if not np.all(np.isfinite(amplitude)) or np.any(amplitude < 0):
            raise SettingsError(f"dither amplitude must be finite and ≥ 0 [N·m], got {amplitude}")
        self.amplitude = amplitude.copy()
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self.requires_true_state = base.requires_true_state

    def reset(self) -> None:
        """Reset the base controller and restart the dither sequence."""
        self.base.reset()
        self._rng = np.random.default_rng(self.seed)

    @property
    def velocity_estimate(self):
        """The base controller's velocity estimate."""
        return self.base.velocity_estimate

    @property
    def eta_estimate(self):
        """The base controller's η̂."""
        return self.base.eta_estimate

    def update(
        self,
        t: float,
        y: np.ndarray,
        reference: ReferenceSample,
        *,
        applied_torque: np.ndarray | None = None,
        true_state: TrueState | None = None,
    ) -> np.ndarray:
        """The base command plus ``± amplitude`` per joint [N·m]."""
        tau = self.base.update(
            t, y, reference, applied_torque=applied_torque, true_state=true_state
        )
        signs = self._rng.integers(0, 2, self.nv) * 2.0 - 1.0
        return tau + signs * self.amplitude


@dataclass(frozen=True)
class AEIdentification:
    """What a run says about M⁻¹.

    Attributes:
        A_e: The positive diagonal estimate [1/(kg·m²)], ``(nv, nv)``.
        diagonal_std: Standard error of each diagonal entry, ``(nv,)``.
        full: The full symmetric estimate, ``(nv, nv)``, or ``None`` when the data do
            not determine it (see ``full_reason``).
        full_std: Standard error of each entry of ``full``, or ``None``.
        full_reason: Why ``full`` is ``None`` (empty when it is not).
        mean_q: The run's mean configuration ``(nq,)``.
        configurations: The run's configurations the certificate checked, ``(K, nq)``.
        samples: Samples used in the fit.
        certificate: :func:`~lumptrack.control.tuning.certify_A_e` of ``A_e`` on
            ``configurations``, or ``None`` without the controller's gains.
        full_certificate: The same for ``full``, or ``None``.
    """

    A_e: np.ndarray
    diagonal_std: np.ndarray
    full: np.ndarray | None
    full_std: np.ndarray | None
    full_reason: str
    mean_q: np.ndarray
    configurations: np.ndarray
    samples: int
    certificate: object | None
    full_certificate: object | None = None

    @property
    def relative_error(self) -> np.ndarray:
        """Standard error of each diagonal entry relative to the entry."""
        return self.diagonal_std / np.diag(self.A_e)

    def summary(self) -> str:
        """A readable report."""
        lines = [
            f"A_e identified from {self.samples} samples: diag = "
            f"{np.round(np.diag(self.A_e), 5).tolist()} (relative standard errors "
            f"{np.round(self.relative_error, 4).tolist()})",
            "full symmetric estimate: "
            + ("available" if self.full is not None else f"not determined ({self.full_reason})"),
        ]
        if self.certificate is not None:
            lines.append("diagonal estimate: " + self.certificate.summary())
        if self.full_certificate is not None:
            lines.append("full estimate: " + self.full_certificate.summary())
        return "\n".join(lines)


def _accelerations(t, v, q, robot: Robot):
    """Finite-difference acceleration over each period and the index of its torque."""
    dt = np.diff(t)
    if np.all(np.isfinite(v)):
        return np.diff(v, axis=0) / dt[:, None], np.arange(t.size - 1)
    theta = np.array([robot.joint_coordinates(x) for x in q])
    if not np.all(np.isfinite(theta)):
        raise SettingsError(
            "the run has neither finite velocities nor finite positions at every sample: "
            "identify_A_e needs one of them at each sample"
        )
    speed = np.diff(theta, axis=0) / dt[:, None]  # over [t_k, t_k+1): the torque of k
    return np.diff(speed, axis=0) / (0.5 * (dt[1:] + dt[:-1]))[:, None], np.arange(1, t.size - 1)


def _high_pass(x: np.ndarray, width: int) -> np.ndarray:
    """``x`` minus its centred moving average over ``width`` samples (edges dropped)."""
    kernel = np.ones(width) / width
    smooth = np.array([np.convolve(column, kernel, mode="valid") for column in x.T]).T
    half = width // 2
    return x[half : half + smooth.shape[0]] - smooth


def identify_A_e(
    data,
    robot: Robot,
    *,
    window: float = 0.05,
    max_relative_error: float = 0.05,
    estimator_gains=None,
    tracking_gains=None,
    Ts: float | None = None,
    model=None,
    certificate_samples: int = 50,
) -> AEIdentification:
    """Estimate M⁻¹ (diagonal, and full when the data allow) from a recorded run.

    Args:
        data: A :class:`~lumptrack.sim.simulate.SimulationResult` (of a simulation, a
            file read with ``SimulationResult.load``, or a bag replayed with
            :func:`lumptrack.ros2.bag.replay_bag`), or anything with ``t``, ``q``, ``v``
            and ``tau``. Its applied torques (``tau``) must be known, and its velocities
            ``v`` or positions ``q``. A result file's path or a rosbag2 folder is taken
            by :func:`lumptrack.ros2.bag.identify_A_e` (the ``ros`` extra for a bag). A run
            whose ``info["tau_period"]`` is ``"previous"`` (a ROS controller's or replay's:
            each sample reports the effort of the period before it) is paired with the
            torque of the next sample.
        robot: The robot the run is of.
        window: Width of the high-pass's moving average [s]: longer than a few samples,
            shorter than the motion's periods.
        max_relative_error: Largest accepted standard error of a diagonal entry,
            relative to it.
        estimator_gains: The controller's λ and κ; with the next two the estimate is
            certified on the run's configurations.
        tracking_gains: The controller's K1, K2.
        Ts: The controller's period [s].
        model: The model whose M(q) the certificate uses (the true one if known, as in
            :func:`~lumptrack.control.tuning.certify_A_e`); default the robot's.
        certificate_samples: Configurations of the run the certificate checks.

    Returns:
        The :class:`AEIdentification`.

    Raises:
        SettingsError: Too short a run, unknown torques, a non-positive diagonal, or too
            little excitation (the message gives the relative errors and the remedy).
    """
    result = _as_result(data)
    t, tau = np.asarray(result.t, float), np.asarray(result.tau, float)
    if tau.shape[1:] != (robot.nv,) or not np.all(np.isfinite(tau)):
        raise SettingsError(
            "identify_A_e needs the applied torque at every sample (result.tau finite, one "
            "column per joint of the robot)"
        )
    accel, rows = _accelerations(t, np.asarray(result.v, float), np.asarray(result.q), robot)
    period = float(np.median(np.diff(t)))
    width = max(3, int(round(window / period)) | 1)
    if accel.shape[0] < 5 * width:
        raise SettingsError(
            f"the run has {t.size} samples; identify_A_e needs at least {5 * width + 2} "
            f"(five windows of {window:g} s)"
        )
    v = np.asarray(result.v, float)
    theta = np.array([robot.joint_coordinates(x) for x in np.asarray(result.q, float)])
    states = [theta[rows]] + ([v[rows]] if np.all(np.isfinite(v)) else [])
    Y, X = _high_pass(accel, width), _high_pass(tau[rows], width)
    S = np.hstack([_high_pass(x, width) for x in states])  # the fast part of η's states
    A, A_std, conditioning = _fit(X, S, Y)
    n, nv = X.shape
    diag, std = np.diag(A).copy(), np.diag(A_std).copy()
    for i in range(nv):
        x = X[:, i]
        power = x @ x
        # a dither is white: consecutive high-passed torques are nearly uncorrelated; the
        # controller's own fast torque is smooth (correlation near 1) and would bias the fit
        correlation = (x[1:] @ x[:-1]) / power if power > 0 else 1.0
        if correlation > MAX_TORQUE_CORRELATION:
            raise SettingsError(
                f"joint '{robot.joint_names[i]}' has no torque dither above the motion's band "
                f"(consecutive high-passed torques correlate at {correlation:.2f} > "
                f"{MAX_TORQUE_CORRELATION}): add a dither to the commands (DitheredController)"
            )
    if np.any(diag <= 0):
        k = int(np.argmin(diag))
        raise SettingsError(
            f"the identified M⁻¹ entry of joint '{robot.joint_names[k]}' is {diag[k]:.3g} ≤ 0: "
            "the run does not excite it enough (add a larger dither) or its torques are not "
            "the applied ones"
        )
    relative = std / diag
    if np.any(relative > max_relative_error):
        worst = int(np.argmax(relative))
        raise SettingsError(
            f"too little excitation: the estimate of joint '{robot.joint_names[worst]}' has a "
            f"relative standard error of {relative[worst]:.1%} (> {max_relative_error:.0%}); "
            "add a larger torque dither (DitheredController) or record a longer run"
        )
    full, full_std, reason = _full(A, A_std, conditioning)
    q = np.asarray(result.q, float)
    mean_q = _mean_configuration(robot, q)
    pick = np.linspace(0, q.shape[0] - 1, min(certificate_samples, q.shape[0])).astype(int)
    configurations = q[pick]
    certificate = full_certificate = None
    if estimator_gains is not None and tracking_gains is not None and Ts is not None:
        from lumptrack.control.controllers import RobustLawSettings
        from lumptrack.control.tuning import certify_A_e

        def certified(A_e):
            settings = RobustLawSettings(
                A_e=A_e, estimator_gains=estimator_gains, tracking_gains=tracking_gains, Ts=Ts
            )
            return certify_A_e(robot, settings, model=model, configurations=configurations)

        certificate = certified(np.diag(diag))
        full_certificate = None if full is None else certified(full)
    return AEIdentification(
        A_e=np.diag(diag), diagonal_std=std, full=full, full_std=full_std, full_reason=reason,
        mean_q=mean_q, configurations=configurations, samples=n, certificate=certificate,
        full_certificate=full_certificate,
    )  # fmt: skip


def _fit(X: np.ndarray, S: np.ndarray, Y: np.ndarray):
    """Least squares ``Y ≈ X Aᵀ + S Bᵀ``: A, its standard errors, the conditioning.

    The state columns ``S`` (joint coordinates and velocities, high-passed) take up the
    part of η that follows the state within the band (friction, the controller's own
    feedback), which would otherwise bias A. Columns are scaled to unit norm first.
    """
    R = np.hstack([X, S])
    scale = np.sqrt(np.sum(R**2, axis=0))
    scale[scale == 0] = 1.0
    Rn = R / scale
    coefficients, *_ = np.linalg.lstsq(Rn, Y, rcond=None)
    residual = Y - Rn @ coefficients
    n, p = Rn.shape
    sigma2 = np.sum(residual**2, axis=0) / max(n - p, 1)
    inverse = np.linalg.pinv(Rn.T @ Rn)
    nv = X.shape[1]
    A = (coefficients[:nv] / scale[:nv, None]).T
    A_std = np.sqrt(np.outer(sigma2, np.diag(inverse)[:nv])) / scale[None, :nv]
    return A, A_std, float(np.linalg.cond(Rn))


def _full(A: np.ndarray, A_std: np.ndarray, conditioning: float):
    """The full estimate, symmetrized, with standard errors; or why the data do not allow it."""
    if conditioning > 1e3:
        return (
            None,
            None,
            (
                f"the joints' torques and states are not excited independently (condition "
                f"number {conditioning:.3g} of the regressors)"
            ),
        )
    symmetric = 0.5 * (A + A.T)
    std = 0.5 * np.sqrt(A_std**2 + A_std.T**2)
    if np.any(np.linalg.eigvalsh(symmetric) <= 0):
        return None, None, "the fitted matrix is not positive definite"
    return symmetric, std, ""


@dataclass(frozen=True)
class _Run:
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray


def _mean_configuration(robot: Robot, q: np.ndarray) -> np.ndarray:
    theta = np.array([robot.joint_coordinates(x) for x in q])
    return robot.configuration(theta.mean(axis=0))


def _as_result(data):
    """The run the fit reads: ``tau[k]`` the torque applied from sample ``k`` on."""
    if all(hasattr(data, name) for name in ("t", "q", "v", "tau")):
        info = getattr(data, "info", None)
        if isinstance(info, dict) and info.get("tau_period") == TAU_OF_PREVIOUS_PERIOD:
            return _Run(t=np.asarray(data.t)[:-1], q=np.asarray(data.q)[:-1],
                        v=np.asarray(data.v)[:-1], tau=np.asarray(data.tau)[1:])  # fmt: skip
        return data
    raise SettingsError(
        f"identify_A_e takes a run with t, q, v and tau (a SimulationResult: load a file with "
        f"SimulationResult.load), got {type(data).__name__}; lumptrack.ros2.identify_A_e "
        "takes a result file's path or a rosbag2 folder too"
    )
