"""The controller node's work on each joint-state sample, free of ROS.

:class:`TrackingLoop` turns one sample (its stamp, positions, velocities and efforts)
into one command, the way the node does and the way a bag replay does, so that both
run the same code on the same numbers:

- *take-over* (:meth:`TrackingLoop.arm`, then the next sample): the robust controller's
  ``activate`` from the effort the joint state reports and, by default, its velocity:
  the first command equals that effort (bumpless). The sample's stamp is the time
  origin of the run (``t = 0``);
- *every later sample*: ``update`` at ``t`` = the stamp's time since the take-over (the
  measured-period path: the estimator advances over the period that really elapsed),
  fed the effort the joint state reports as the applied torque (a NaN effort is
  replaced by the last command, joint by joint);
- a sample stamped no later than the previous one is skipped and counted; a period
  longer than ``max_period_ratio · Ts`` is a *gap*, counted, and either advanced
  through or taken over again (``after_gap``);
- without a safety monitor, a measurement error the sample guard cannot ride out (too
  many bad samples in a row), or a non-finite reference, *trips* the loop: it commands
  nothing more until it is armed again;
- with the law's safety monitor (``monitor: true``), a breached bound (a run of bad
  samples among them) trips the monitor: :attr:`TrackingLoop.trip` holds its reason,
  and every later sample's command is the monitor's safe one (the applied torque
  decaying to zero) until the loop is armed again, whose take-over re-arms it; a gap
  after a trip is advanced through, never taken over again.

Every update is kept as a :class:`StateRow` (the node publishes it); :meth:`result`
gives the run as a :class:`~lumptrack.sim.simulate.SimulationResult`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from lumptrack.control.controllers import (
    CommandLimits,
    EstimateLimits,
    ReferenceSample,
    RobustTrackingController,
    SafetyMonitor,
    SampleGuard,
    TrackingGains,
    Trip,
    check_A_e,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.control.identification import TAU_OF_PREVIOUS_PERIOD
from lumptrack.errors import (
    BadReferenceError,
    ControlPeriodWarning,
    ControlTimingError,
    MeasurementError,
    SettingsError,
)
from lumptrack.model.robots import Robot
from lumptrack.ros2.joints import JointMap
from lumptrack.ros2.settings import OFF, ControllerSettings
from lumptrack.ros2.trajectory import TrajectoryReference

UPDATE, TAKEOVER, RETAKEOVER, FRESH = 0, 1, 2, 3
"""Kinds of :class:`StateRow`: an update, the take-over, a take-over after a gap, and a
fresh start (ẑ2 = η̂ = 0, a replay without the controller's take-over)."""


def controller_A_e(robot: Robot, settings: ControllerSettings) -> np.ndarray:
    """The A_e the settings ask for with given gains, ``(nv, nv)`` (unset: nominal)."""
    value = settings.A_e
    if value is None:
        value = "nominal"
    if isinstance(value, str):
        if value == "nominal":
            return nominal_diagonal_A_e(robot)
        if value == "tune":
            from lumptrack.control.tuning import propose_diagonal_A_e

            A_e, _ = propose_diagonal_A_e(
                robot, estimator_gains=EstimatorGains(settings.lam),
                tracking_gains=TrackingGains.from_bandwidth(settings.omega_c), Ts=settings.Ts,
            )  # fmt: skip
            return A_e
        raise SettingsError(
            f"A_e must be 'nominal', 'tune' or numbers (diagonal or matrix), got {value!r}"
        )
    return check_A_e(np.asarray(value, dtype=float), robot.nv)


@dataclass(frozen=True, eq=False)
class LoopGains:
    """The gains the loop runs with.

    Attributes:
        A_e: The constant estimate of M⁻¹ [1/(kg·m²)], ``(nv, nv)``.
        lam: Estimator gain λ [rad/s].
        omega_c: Tracking bandwidth ω_c [rad/s].
        source: ``"tuned"`` (:func:`lumptrack.tune`'s for ``Ts``) or ``"given"``.
        description: One phrase for the log.
    """

    A_e: np.ndarray
    lam: float
    omega_c: float
    source: str
    description: str

    def info(self) -> dict:
        """The gains as JSON-serializable numbers."""
        return {"source": self.source, "lam": self.lam, "omega_c": self.omega_c,
                "A_e": np.asarray(self.A_e).tolist()}  # fmt: skip


def loop_gains(robot: Robot, settings: ControllerSettings) -> LoopGains:
    """The gains the settings ask for: the user's, or the tuner's for ``Ts``.

    With ``lam`` and ``omega_c`` unset, :func:`lumptrack.tune` chooses A_e, λ and ω_c
    for the period ``Ts``, certified on the built-in reference's region (widened by the
    tuner's error allowance) or, for ``reference: topic``, on the whole joint space.

    Raises:
        TuningError: The tuner finds no stable gains at this period (the message says
            what to relax).
        SettingsError: A bad A_e.
    """
    if settings.lam is not None:
        lam, omega_c = float(settings.lam), float(settings.omega_c)
        return LoopGains(
            A_e=controller_A_e(robot, settings), lam=lam, omega_c=omega_c, source="given",
            description=f"given: λ = {lam:g} rad/s, ω_c = {omega_c:g} rad/s",
        )  # fmt: skip
    from lumptrack.control.tuner import tune

    if settings.reference == "builtin":
        tuned = tune(robot, builtin_reference(robot, settings), Ts=settings.Ts)
    else:
        tuned = tune(robot, region="global", Ts=settings.Ts)
    return LoopGains(
        A_e=tuned.A_e, lam=tuned.lam, omega_c=tuned.omega_c, source="tuned",
        description=f"tuned for Ts = {settings.Ts:g} s: {tuned.describe()}",
    )  # fmt: skip


def build_controller(
    robot: Robot, settings: ControllerSettings, gains: LoopGains | None = None
) -> RobustTrackingController:
    """The robust controller the settings describe.

    Its command limits (:func:`command_limits`: torque and rate, applied inside the
    law), anti-peaking bounds (:func:`estimate_limits`) and sample guard
    (``jump_margin``, ``max_consecutive``) come from the settings.

    Args:
        robot: The robot.
        settings: The settings (``Ts``, limits, monitor bounds).
        gains: The gains; default :func:`loop_gains` of the settings.
    """
    gains = loop_gains(robot, settings) if gains is None else gains
    A_e = gains.A_e
    return RobustTrackingController(
        robot,
        A_e=A_e,
        estimator_gains=EstimatorGains(gains.lam),
        tracking_gains=TrackingGains.from_bandwidth(gains.omega_c),
        Ts=settings.Ts,
        estimate_limits=estimate_limits(robot, settings, A_e),
        sample_guard=SampleGuard.from_robot(
            robot, margin=settings.jump_margin, max_consecutive=int(settings.max_consecutive)
        ),
        command_limits=command_limits(robot, settings),
        max_period=settings.max_period_ratio * settings.Ts,
        monitor=safety_monitor(robot, settings),
        name="robust",
    )


def safety_monitor(robot: Robot, settings: ControllerSettings) -> SafetyMonitor | None:
    """The law's safety monitor from the ``monitor_*`` settings (``None``: ``monitor`` off).

    A :class:`~lumptrack.control.controllers.SafetyMonitor`: its bounds are the
    description's limits widened by the margins, and the bounds given; it returns the
    safe command on a trip (a node never raises in its loop).
    """
    if not settings.monitor:
        return None

    def bound(values: tuple, name: str, unit: str):
        return None if values in ((), OFF) else _per_joint(robot, values, name, unit)

    position = settings.monitor_position_margin
    return SafetyMonitor.from_robot(
        robot,
        reference_margin=settings.monitor_reference_margin,
        position_margin=None if position < 0 else position,
        velocity_margin=settings.monitor_velocity_margin or None,
        following_error=bound(settings.monitor_following_error, "monitor_following_error",
                              "rad or m"),
        no_good_sample=settings.monitor_no_good_sample or None,
        eta_estimate=bound(settings.monitor_eta_estimate, "monitor_eta_estimate", "rad/s²"),
        decay=settings.monitor_decay,
        on_trip="command",
    )  # fmt: skip


def _per_joint(robot: Robot, values: tuple, name: str, unit: str) -> np.ndarray:
    limits = np.asarray(values, dtype=float)
    if limits.size == 1:
        limits = np.full(robot.nv, float(limits[0]))
    if limits.shape != (robot.nv,):
        raise SettingsError(
            f"{name} must be one number per joint ({robot.nv} for {robot.name}: "
            f"{list(robot.joint_names)}) [{unit}], .inf for none, or off; got {list(values)}"
        )
    return limits


def torque_limits(robot: Robot, settings: ControllerSettings) -> np.ndarray:
    """Bounds on the command [N·m], ``(nv,)`` (inf where none).

    Empty ``torque_limits``: the description's effort limits (inf where it states none);
    ``off``: inf.
    """
    if settings.torque_limits == OFF:
        return np.full(robot.nv, np.inf)
    if settings.torque_limits:
        return _per_joint(robot, settings.torque_limits, "torque_limits", "N·m")
    return np.asarray(CommandLimits.from_robot(robot).torque, dtype=float)


def rate_limits(robot: Robot, settings: ControllerSettings) -> np.ndarray:
    """Bounds on the command's rate [N·m/s], ``(nv,)`` (inf where none; default none)."""
    if settings.rate_limits in ((), OFF):
        return np.full(robot.nv, np.inf)
    return _per_joint(robot, settings.rate_limits, "rate_limits", "N·m/s")


def command_limits(robot: Robot, settings: ControllerSettings) -> CommandLimits:
    """The law's :class:`~lumptrack.control.controllers.CommandLimits` from the settings."""
    return CommandLimits(torque=torque_limits(robot, settings), rate=rate_limits(robot, settings))


def estimate_limits(robot: Robot, settings: ControllerSettings, A_e) -> EstimateLimits:
    """The anti-peaking bounds (:class:`~lumptrack.control.controllers.EstimateLimits`).

    ``velocity_margin`` × the velocity limits on ẑ2 and ``eta_margin`` × |A_e| τ_max on
    η̂, τ_max the torque limits (the description's effort limits where they are off).
    """
    limits = torque_limits(robot, settings)
    effort = np.asarray(robot.effort_limits, dtype=float)
    limits = np.where(np.isfinite(limits), limits, effort)
    return EstimateLimits.from_limits(
        robot, A_e, torque_limits=np.where(np.isfinite(limits), limits, 0.0),
        velocity_margin=settings.velocity_margin, eta_margin=settings.eta_margin,
    )  # fmt: skip


def builtin_reference(robot: Robot, settings: ControllerSettings):
    """The standard sinusoid about the home pose, as the simulated robot starts from it."""
    from lumptrack.studies.scenarios import arm_tracking_scenario

    return arm_tracking_scenario(
        robot, lam=settings.lam, omega_c=settings.omega_c, Ts=settings.Ts,
        amplitude=settings.amplitude, duration=1.0,
    ).reference  # fmt: skip


@dataclass(frozen=True)
class StateRow:
    """One update of the loop.

    Attributes:
        stamp_ns: The sample's stamp [ns].
        kind: :data:`UPDATE`, :data:`TAKEOVER` or :data:`RETAKEOVER`.
        t: Time since the take-over [s].
        y: Measured configuration ``(nq,)`` (NaN where the sample had none).
        velocity: Measured velocity ``(nv,)`` [rad/s] (NaN where none).
        effort: Reported effort fed as the applied torque ``(nv,)`` [N·m].
        reference: The reference sample used.
        command: The command published [N·m], ``(nv,)`` (within the command limits).
        v_hat: ẑ2 after the update [rad/s].
        eta_hat: η̂ after the update [rad/s²].
        bad_samples: Bad samples replaced so far, per joint.
    """

    stamp_ns: int
    kind: int
    t: float
    y: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    reference: ReferenceSample
    command: np.ndarray
    v_hat: np.ndarray
    eta_hat: np.ndarray
    bad_samples: np.ndarray

    def pack(self) -> list[float]:
        """The row as numbers (see :func:`unpack_row` for the layout)."""
        sec, nsec = divmod(int(self.stamp_ns), 1_000_000_000)
        q_r, v_r, a_r = self.reference
        return [float(sec), float(nsec), float(self.kind), *np.concatenate(
            [self.y, q_r, v_r, a_r, self.effort, self.command, self.v_hat, self.eta_hat,
             self.bad_samples.astype(float)]
        ).tolist()]  # fmt: skip


def row_size(nq: int, nv: int) -> int:
    """Length of a packed :class:`StateRow`: ``3 + 2 nq + 7 nv``."""
    return 3 + 2 * nq + 7 * nv


def unpack_row(data, nq: int, nv: int) -> StateRow:
    """A :class:`StateRow` from :meth:`StateRow.pack`'s numbers.

    Layout: stamp seconds, stamp nanoseconds, kind, then y and q_r ``(nq)``, and q̇_r,
    q̈_r, effort, command, ẑ2, η̂, bad samples ``(nv)`` each.

    Raises:
        SettingsError: The row has the wrong length (another robot's).
    """
    x = np.asarray(data, dtype=float)
    if x.size != row_size(nq, nv):
        raise SettingsError(
            f"a lumptrack state row has {x.size} numbers; this robot's has "
            f"{row_size(nq, nv)} (nq = {nq}, nv = {nv}): the bag was recorded for another robot"
        )
    parts = np.split(x[3:], np.cumsum([nq, nq, nv, nv, nv, nv, nv, nv]))
    y, q_r, v_r, a_r, effort, command, v_hat, eta_hat, bad = parts
    return StateRow(
        stamp_ns=int(x[0]) * 1_000_000_000 + int(x[1]), kind=int(x[2]), t=np.nan, y=y,
        velocity=np.full(nv, np.nan), effort=effort, reference=ReferenceSample(q_r, v_r, a_r),
        command=command, v_hat=v_hat, eta_hat=eta_hat, bad_samples=bad.astype(int),
    )  # fmt: skip


class TrackingLoop:
    """The robust controller driven by time-stamped joint-state samples.

    Args:
        robot: The robot.
        settings: The controller's settings.
        reference: An object with ``sample(t) -> ReferenceSample`` (t [s] since the
            take-over); default from ``settings.reference`` (``"builtin"``; ``"topic"``
            needs a :class:`~lumptrack.ros2.trajectory.TrajectoryReference` passed here).
        gains: The gains; default :func:`loop_gains` of the settings (the tuner's unless
            ``lam`` and ``omega_c`` are set).
    """

    def __init__(self, robot: Robot, settings: ControllerSettings, *, reference=None,
                 gains: LoopGains | None = None):  # fmt: skip
        self.robot, self.settings = robot, settings
        self.joints = JointMap(robot, settings.joints)
        self.gains = loop_gains(robot, settings) if gains is None else gains
        self.controller = build_controller(robot, settings, self.gains)
        if reference is None:
            if settings.reference != "builtin":
                raise SettingsError("reference 'topic' needs a TrajectoryReference")
            reference = builtin_reference(robot, settings)
        self.reference = reference
        self.rows: list[StateRow] = []
        self.origin_ns: int | None = None
        self.armed = False
        self.tripped: str | None = None
        self.trip: Trip | None = None
        """The safety monitor's trip since the last take-over, or ``None``."""
        self.counts = {"samples": 0, "out_of_order": 0, "gaps": 0, "skipped_inactive": 0}
        self._last_ns: int | None = None
        self._max_period_ns = settings.max_period_ratio * settings.Ts * 1e9

    def warm_up(self) -> None:
        """Run a throwaway copy of the controller for a few samples.

        The compiled update is loaded (or built) on its first call, which can take
        seconds: better at configuration than at the take-over.
        """
        spare = build_controller(self.robot, self.settings, self.gains)
        q = self.robot.home()
        sample = ReferenceSample(q, np.zeros(self.robot.nv), np.zeros(self.robot.nv))
        effort = np.zeros(self.robot.nv)
        spare.activate(0.0, q, sample, applied_torque=effort, velocity=effort)
        for periods in (1.0, 2.5, 3.7):  # the nominal period, then measured ones
            spare.update(periods * self.settings.Ts, q, sample, applied_torque=effort)
        if not isinstance(self.reference, TrajectoryReference):
            self.reference.sample(0.0)

    def arm(self) -> None:
        """Take over at the next complete sample (the node's activation)."""
        self.armed, self.tripped, self.trip = True, None, None
        self.origin_ns = self._last_ns = None

    def disarm(self) -> None:
        """Stop commanding (the node's deactivation)."""
        self.armed = False
        self.controller.deactivate()

    @property
    def running(self) -> bool:
        """Whether the loop has taken over and commands the robot."""
        return self.armed and self.origin_ns is not None and self.tripped is None

    def time_of(self, stamp_ns: int) -> float:
        """Seconds since the take-over of a stamp [s]."""
        return (int(stamp_ns) - int(self.origin_ns)) * 1e-9

    def step(
        self,
        stamp_ns: int,
        y: np.ndarray,
        velocity: np.ndarray,
        effort: np.ndarray,
        *,
        reference: ReferenceSample | None = None,
        kind: int | None = None,
    ) -> StateRow | None:
        """Process one sample; the row of the update, or ``None`` if nothing is commanded.

        Args:
            stamp_ns: The sample's stamp [ns].
            y: Configuration ``(nq,)``; NaN entries are bad samples.
            velocity: Measured velocity ``(nv,)`` [rad/s]; NaN where unknown.
            effort: Reported applied effort ``(nv,)`` [N·m]; NaN where unknown.
            reference: Use this reference sample instead of the loop's own (a replay).
            kind: Force this kind of update (a replay of a recorded run); default as the
                loop decides.

        Raises:
            MeasurementError, BadReferenceError: Only on the take-over sample's own
                refusal is the loop left armed; later ones trip it (see :attr:`tripped`).
        """
        self.counts["samples"] += 1
        if not self.armed or self.tripped is not None:
            self.counts["skipped_inactive"] += 1
            return None
        controller = self.controller
        if self.origin_ns is None:
            if kind not in (None, TAKEOVER, FRESH):
                return None
            if not (np.all(np.isfinite(y)) and np.all(np.isfinite(effort))):
                return None  # the take-over needs a complete sample and the held effort
            self.origin_ns = int(stamp_ns)
            kind = TAKEOVER if kind is None else kind
        t = self.time_of(stamp_ns)
        if kind is None:
            if self._last_ns is not None and stamp_ns <= self._last_ns:
                self.counts["out_of_order"] += 1
                return None
            gap = self._last_ns is not None and stamp_ns - self._last_ns > self._max_period_ns
            kind = UPDATE
            if gap:
                self.counts["gaps"] += 1
                # a take-over re-arms the monitor: after a trip, only the life cycle does
                retake = self.settings.after_gap == "activate" and self.trip is None
                if retake and np.all(np.isfinite(y)):
                    kind = RETAKEOVER
        elif kind == RETAKEOVER:
            self.counts["gaps"] += 1
        if reference is None:
            reference = self.reference.sample(t)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ControlPeriodWarning)  # counted as gaps
                if kind == FRESH:
                    controller.reset()
                    tau = controller.update(t, y, reference, applied_torque=effort)
                elif kind == UPDATE:
                    tau = controller.update(t, y, reference, applied_torque=effort)
                else:
                    held = np.where(np.isfinite(effort), effort, self._last_command())
                    measured = self.settings.takeover_velocity == "measured" and np.all(
                        np.isfinite(velocity)
                    )
                    tau = controller.activate(
                        t, y, reference, applied_torque=held,
                        velocity=velocity if measured else None,
                    )  # fmt: skip
        except (MeasurementError, BadReferenceError) as exc:
            self.tripped = str(exc)
            return None
        except ControlTimingError:
            self.counts["out_of_order"] += 1
            return None
        self._last_ns = int(stamp_ns)
        if self.trip is None and controller.monitor is not None:
            self.trip = controller.trip  # the command is now the safe one
        command = tau  # limited inside the law (its CommandLimits)
        if not np.all(np.isfinite(command)):  # the controller's contract; never publish it
            self.tripped = f"non-finite command {command.tolist()} at t = {t:.4f} s"
            return None
        row = StateRow(
            stamp_ns=int(stamp_ns), kind=kind, t=t, y=np.array(y, dtype=float),
            velocity=np.array(velocity, dtype=float), effort=np.array(effort, dtype=float),
            reference=ReferenceSample(*(np.array(x, dtype=float) for x in reference)),
            command=command, v_hat=controller.velocity_estimate.copy(),
            eta_hat=controller.eta_estimate.copy(), bad_samples=controller.bad_samples.copy(),
        )  # fmt: skip
        self.rows.append(row)
        return row

    def _last_command(self) -> np.ndarray:
        return self.rows[-1].command if self.rows else np.zeros(self.robot.nv)

    def info(self) -> dict:
        """Counters and the trip message (JSON-serializable)."""
        rows = self.rows
        periods = np.diff([r.stamp_ns for r in rows]) * 1e-9 if len(rows) > 1 else np.zeros(0)
        return {
            **self.counts,
            "updates": len(rows),
            "tripped": self.tripped,
            "trip": None
            if self.trip is None
            else {**self.trip.to_dict(), "message": self.trip.describe()},
            "bad_samples": (rows[-1].bad_samples.tolist() if rows else [0] * self.robot.nv),
            "mean_period_s": float(periods.mean()) if periods.size else None,
            "max_period_s": float(periods.max()) if periods.size else None,
            "gains": self.gains.info(),
        }

    def result(self, *, source: str):
        """The run as a :class:`~lumptrack.sim.simulate.SimulationResult`.

        ``q`` and ``y`` are the measured configuration, ``v`` the measured velocity,
        ``tau`` the reported effort and ``tau_command`` the command; ``eta``, ``qdd``,
        ``friction`` and ``disturbance`` are unknown on a robot (NaN). A joint state
        reports the effort of the period that ended at its sample, not of the one that
        begins there as in a simulation's result: ``info["tau_period"]`` is
        ``"previous"`` to say so (:func:`~lumptrack.control.identification.identify_A_e`
        reads it).

        Raises:
            SettingsError: No update was made (nothing to write).
        """
        from lumptrack.sim.simulate import SimulationResult

        rows = self.rows
        if not rows:
            raise SettingsError(
                "the controller made no update (no joint state arrived after the take-over): "
                "nothing to write"
            )
        nv = self.robot.nv
        stack = lambda get: np.array([get(r) for r in rows], dtype=float)  # noqa: E731
        unknown = np.full((len(rows), nv), np.nan)
        y = stack(lambda r: r.y)
        info = self.info()
        info.update(source=source, takeover_stamp_ns=int(self.origin_ns or rows[0].stamp_ns),
                    kinds=[r.kind for r in rows], measured_q=True,
                    tau_period=TAU_OF_PREVIOUS_PERIOD)  # fmt: skip
        return SimulationResult(
            t=stack(lambda r: r.t), q=y, v=stack(lambda r: r.velocity),
            q_ref=stack(lambda r: r.reference.q), v_ref=stack(lambda r: r.reference.v),
            a_ref=stack(lambda r: r.reference.a), tau=stack(lambda r: r.effort),
            tau_command=stack(lambda r: r.command), v_hat=stack(lambda r: r.v_hat),
            eta_hat=stack(lambda r: r.eta_hat), eta=unknown, qdd=unknown.copy(),
            friction=unknown.copy(), disturbance=unknown.copy(), y=y.copy(),
            Ts=self.settings.Ts, robot=self.robot.name, controller="robust",
            joint_names=list(self.robot.joint_names), info=info,
        )  # fmt: skip
