"""The robust controller under real-time imperfections: jittered and missed periods.

On a robot the control loop does not run at exactly ``Ts``: periods jitter, and a
deadline is sometimes missed, so the torque is held for longer and the next sample comes
late. :func:`timing_run` drives the paper's RR scenario with a plain loop that calls
:meth:`~lumptrack.control.controllers.RobustTrackingController.update` with the true
sample time (the plant is integrated over each actual period with the command held), so
the figures say what the measured-period update buys. :func:`activation_run` measures the
bumpless take-over of a moving arm.

Schedules (``Ts`` the nominal period, ``rng`` seeded):

- ``"fixed"``: every period is ``Ts``.
- ``"jitter"``: each period is ``Ts (1 + u)``, ``u`` uniform in ±``jitter``, and one
  period in ``miss_every`` is missed: the controller runs one period late, so that period
  lasts ``2 Ts`` (plus its jitter).
- ``"gap"``: one period in ``gap_every`` loses ``gap_periods`` samples in a row, so it
  lasts ``(1 + gap_periods) Ts``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lumptrack.control.controllers import ReferenceSample
from lumptrack.errors import SettingsError
from lumptrack.model.rr_arm import PAPER_RR, forward_kinematics
from lumptrack.studies.paper import TRANSIENT, paper_scenario
from lumptrack.studies.scenarios import Scenario

SCHEDULES = ("fixed", "jitter", "gap")


def sample_times(
    schedule: str,
    duration: float,
    Ts: float,
    *,
    seed: int = 0,
    jitter: float = 0.2,
    miss_every: int = 5,
    gap_every: int = 10,
    gap_periods: int = 3,
) -> np.ndarray:
    """Sample instants [s] of one schedule (see the module docstring), from 0 to ``duration``."""
    if schedule not in SCHEDULES:
        raise SettingsError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")
    n = int(round(duration / Ts))
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    if schedule == "fixed":
        periods = np.full(n, Ts)
    elif schedule == "jitter":
        periods = Ts * (1.0 + rng.uniform(-jitter, jitter, n))
        periods[k % miss_every == miss_every - 1] += Ts
    else:
        periods = np.full(n, Ts)
        periods[k % gap_every == gap_every - 1] = (1 + gap_periods) * Ts
    t = np.concatenate([[0.0], np.cumsum(periods)])
    return t[t <= duration]


@dataclass(frozen=True)
class TimingRun:
    """One run of :func:`timing_run`.

    Attributes:
        t: Sample times [s], ``(N,)``.
        q: Configuration at the samples [rad], ``(N, 2)``.
        q_ref: Reference at the samples [rad], ``(N, 2)``.
        tau: Commands [N·m], ``(N, 2)``.
        rms_workspace_error_mm: RMS tip error after :data:`TRANSIENT` [mm], time-weighted
            (each sample stands for the period that follows it).
    """

    t: np.ndarray
    q: np.ndarray
    q_ref: np.ndarray
    tau: np.ndarray
    rms_workspace_error_mm: float


def timing_run(
    t: np.ndarray,
    *,
    scenario: Scenario | None = None,
    measured_periods: bool = True,
    transient: float = TRANSIENT,
) -> TimingRun:
    """The RR paper scenario sampled at the instants ``t``.

    Args:
        t: Sample instants [s], increasing, from 0.
        scenario: Default :func:`~lumptrack.studies.paper.paper_scenario`.
        measured_periods: Give the controller the true ``t`` (else ``k · Ts``, as a
            controller that ignores time sees it).
        transient: Start of the RMS window [s].
    """
    s = paper_scenario() if scenario is None else scenario
    plant, reference = s.plant, s.reference
    controller = s.robust()
    q, v = s.q0.copy(), s.v0.copy()
    q_r, v_r, a_r = reference.evaluate(t)
    n = t.size
    Q, TAU = np.empty((n, 2)), np.empty((n, 2))
    applied = np.zeros(2)
    for k in range(n):
        clock = t[k] if measured_periods else k * controller.Ts
        tau = controller.update(
            clock, q, ReferenceSample(q_r[k], v_r[k], a_r[k]), applied_torque=applied
        )
        Q[k], TAU[k] = q, tau
        if k + 1 < n:
            applied = plant.saturate(tau)
            q, v, _ = plant.step(t[k], q, v, tau, t[k + 1] - t[k])
    error = forward_kinematics(Q, PAPER_RR) - forward_kinematics(q_r, PAPER_RR)
    weight = np.append(np.diff(t), 0.0) * (t >= transient)
    rms = float(np.sqrt(np.sum(weight * np.sum(error**2, axis=1)) / np.sum(weight)))
    return TimingRun(t, Q, q_r, TAU, rms * 1e3)


@dataclass(frozen=True)
class ActivationRun:
    """One run of :func:`activation_run`.

    Attributes:
        t: Sample times [s], ``(N,)``.
        tau: Commands of the controller taking over at ``t = 0`` [N·m], ``(N, 2)``.
        tau_steady: Commands of a controller running since ``-warmup`` on the same
            motion [N·m], ``(N, 2)``.
        error: Joint tracking error of the take-over run [rad], ``(N, 2)``.
        error_steady: Joint tracking error of the steady run [rad], ``(N, 2)``.
        first_command_error: ``max |τ_0 − τ_applied|`` [N·m].
    """

    t: np.ndarray
    tau: np.ndarray
    tau_steady: np.ndarray
    error: np.ndarray
    error_steady: np.ndarray
    first_command_error: float

    def settling_time(self, tolerance: float = 1e-4) -> float:
        """Time [s] after which the take-over's error stays near the steady run's.

        Args:
            tolerance: Allowed difference of the joint errors [rad].
        """
        off = np.abs(self.error - self.error_steady).max(axis=1) > tolerance
        if not off.any():
            return 0.0
        last = int(np.flatnonzero(off)[-1])
        return float(self.t[last + 1]) if last + 1 < self.t.size else float("inf")

    @property
    def peak_torque(self) -> float:
        """Largest |τ| of the take-over run [N·m]."""
        return float(np.abs(self.tau).max())

    @property
    def steady_peak_torque(self) -> float:
        """Largest |τ| of the steady run over the same window [N·m]."""
        return float(np.abs(self.tau_steady).max())


def activation_run(
    *,
    speed: float = 1.0,
    applied: float = 3.0,
    duration: float = 1.0,
    warmup: float = 2.0,
    give_velocity: bool = True,
) -> ActivationRun:
    """Take over the RR arm (the paper's plant) moving at ``speed`` with ``applied`` held.

    Both joints move at ``speed`` [rad/s] along the ramp reference ``q_r(t) = q0 + speed·t``,
    the arm holding ``applied`` [N·m] on each joint; the controller is activated at
    ``t = 0`` and runs ``duration`` [s]. The steady run is the same controller started
    ``warmup`` [s] earlier on the same ramp.

    Args:
        speed: Joint speed at the take-over [rad/s].
        applied: Torque held at the take-over [N·m].
        duration: Run after the take-over [s].
        warmup: Head start of the steady run [s].
        give_velocity: Pass the true joint velocity to ``activate`` (else ẑ2 starts at 0).
    """
    s = paper_scenario()
    plant, Ts = s.plant, s.Ts
    q0 = s.q0.copy()
    velocity = np.full(2, speed)

    def ramp(t):
        return ReferenceSample(q0 + speed * t, velocity.copy(), np.zeros(2))

    n = int(round(duration / Ts))
    t = np.arange(n) * Ts
    # the take-over
    c = s.robust()
    q, v = q0.copy(), velocity.copy()
    tau_a = np.full(2, applied)
    TAU, ERR = np.empty((n, 2)), np.empty((n, 2))
    tau = c.activate(0.0, q, ramp(0.0), applied_torque=tau_a,
                     velocity=velocity if give_velocity else None)  # fmt: skip
    first = float(np.abs(tau - tau_a).max())
    applied_now = tau_a
    for k in range(n):
        if k > 0:
            tau = c.update(t[k], q, ramp(t[k]), applied_torque=applied_now)
        TAU[k], ERR[k] = tau, q - ramp(t[k]).q
        applied_now = plant.saturate(tau)
        q, v, _ = plant.step(t[k], q, v, tau, Ts)
    # the steady run: the ramp from -warmup, the controller already converged at t = 0
    c = s.robust()
    m = int(round(warmup / Ts))
    q, v = q0 - speed * warmup, velocity.copy()
    steady, steady_error = np.empty((n, 2)), np.empty((n, 2))
    applied_now = np.zeros(2)
    for k in range(-m, n):
        time = k * Ts
        tau = c.update(time, q, ramp(time), applied_torque=applied_now)
        if k >= 0:
            steady[k], steady_error[k] = tau, q - ramp(time).q
        applied_now = plant.saturate(tau)
        q, v, _ = plant.step(time, q, v, tau, Ts)
    return ActivationRun(t, TAU, steady, ERR, steady_error, first)
