"""Errors raised by lumptrack.

Every error says what was wrong and, where it can, what would be right. All derive
from :class:`LumptrackError`; settings errors are also :class:`ValueError`, so code that
already catches ``ValueError`` keeps working.
"""

from __future__ import annotations


class LumptrackError(Exception):
    """Base class of every error lumptrack raises on purpose."""


class RobotModelError(LumptrackError):
    """A robot description cannot be loaded or is physically invalid."""


class UnknownRobotError(RobotModelError, KeyError):
    """A robot name is not in the registry; the message lists the known names."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class UnsupportedJointError(RobotModelError):
    """A joint lumptrack cannot control (not 1-DOF, or a mimic joint)."""


class SettingsError(LumptrackError, ValueError):
    """A number or array given by the user has the wrong shape, sign or value."""


class TuningError(SettingsError):
    """No controller settings are stable on the task's region (:func:`lumptrack.tune`).

    Attributes:
        joint: Name of the joint that moves most in the loop's unstable mode, or ``None``.
        configuration: The configuration where it is unstable, ``(nq,)``, or ``None``.
    """

    def __init__(self, message: str, *, joint=None, configuration=None):
        super().__init__(message)
        self.joint = joint
        self.configuration = configuration


class TorqueBudgetError(SettingsError):
    """The arm cannot hold a task's pose within its effort limits, so it cannot track it.

    Attributes:
        joint: Name of the joint most over its limit.
        need: Torque that joint needs [N·m].
        limit: Its effort limit [N·m].
    """

    def __init__(self, message: str, *, joint: str, need: float, limit: float):
        super().__init__(message)
        self.joint = joint
        self.need = need
        self.limit = limit


class ReferenceTrackingError(LumptrackError):
    """A reference trajectory cannot be produced (out of reach, singular, wrong size)."""


class SimulationDivergedError(LumptrackError):
    """A closed-loop run produced a non-finite or exploding state.

    Attributes:
        time: Simulated time of the failure in [s].
        joint: Name of the first offending joint, or ``None``.
        causes: Likely causes found by cheap checks at the failing state, most likely
            first (see :mod:`lumptrack.sim.diagnosis`); empty when none was checked.
    """

    def __init__(
        self,
        message: str,
        *,
        time: float,
        joint: str | None = None,
        causes: tuple[str, ...] = (),
    ):
        super().__init__(message)
        self.time = time
        self.joint = joint
        self.causes = tuple(causes)


class SensorError(LumptrackError):
    """A sensor gave measurements the closed loop cannot use (wrong shape, none at all)."""


class MeasurementError(SensorError):
    """The controller had too many consecutive bad samples of a joint: stop the robot.

    Attributes:
        joint: Name of the joint.
        value: The last sample of that joint.
        count: How many consecutive samples of it were bad.
    """

    def __init__(self, message: str, *, joint: str, value: float, count: int):
        super().__init__(message)
        self.joint, self.value, self.count = joint, value, count


class SafetyTripError(LumptrackError):
    """The robust law's safety monitor tripped (raised only with ``on_trip="raise"``).

    Attributes:
        reason: Why (``lumptrack.control.controllers.TripReason``).
        joint: Name of the joint whose check failed.
        time: Time of the sample that tripped it [s].
        value: The value checked.
        bound: The bound it broke.
        command: The safe command of this update [N·m], ``(nv,)``: apply it.
    """

    def __init__(self, message: str, *, reason, joint: str, time: float, value: float,
                 bound: float, command):  # fmt: skip
        super().__init__(message)
        self.reason, self.joint, self.time = reason, joint, time
        self.value, self.bound, self.command = value, bound, command


class BadReferenceError(ReferenceTrackingError, ValueError):
    """A reference sample handed to a controller is not finite.

    Attributes:
        joint: Name of the joint.
        value: The offending entry.
    """

    def __init__(self, message: str, *, joint: str, value: float):
        super().__init__(message)
        self.joint, self.value = joint, value


class ControlTimingError(LumptrackError, ValueError):
    """The time given to a controller does not move forward (a period ≤ 0 or not finite)."""


class ControllerStateError(LumptrackError):
    """A controller is used in the wrong lifecycle state (updated while deactivated)."""


class ResultFileError(LumptrackError):
    """A saved result is missing, corrupt or of another format version."""


class OutputPathError(LumptrackError):
    """An output path is refused before any work.

    It is an input, not a regular file, a folder of something else, under a file, not
    writable, or locked by another run.
    """


class LumptrackWarning(UserWarning):
    """Base class of the warnings lumptrack issues: the run goes on, but look at this."""


class ReferenceJumpWarning(LumptrackWarning):
    """The reference starts away from the robot's initial state: the run begins with a step."""


class JointLimitWarning(LumptrackWarning):
    """The true state left a joint's limits by more than a margin (the plant has no stops)."""


class TorqueLimitWarning(LumptrackWarning):
    """A torque limit cannot hold the arm against gravity at the start: it will fall."""


class ControlPeriodWarning(LumptrackWarning):
    """A measured control period is longer than the controller's documented window."""


class SampledStabilityWarning(LumptrackWarning):
    """Gains beyond the sampled stability limit were accepted with ``on_unstable="warn"``."""


class VisualizationError(LumptrackError):
    """A snapshot cannot be built: no meshcat server, an unreadable mesh, a bad result."""


class UnsupportedModelError(RobotModelError):
    """A description uses a feature lumptrack cannot simulate (tendons, equality constraints)."""


class RobotLoadWarning(LumptrackWarning):
    """Loading a robot changed or chose something the description did not say: read it."""


class MissingMeshWarning(RobotLoadWarning):
    """A mesh file of the description was not found; that part is drawn by a stand-in."""


class InertiaRepairWarning(RobotLoadWarning):
    """An inertial was repaired (a tiny violation) or computed from the link's geometry."""


class EndEffectorWarning(RobotLoadWarning):
    """No end effector was given: the warning names the frame lumptrack chose."""


class StartPoseWarning(LumptrackWarning):
    """The description's home pose is singular or at a joint limit; another start pose is used."""


class SaturationWarning(LumptrackWarning):
    """The applied torque was clipped at the effort limits on a large share of the samples."""


class RobotMismatchError(RobotModelError, ValueError):
    """A robot does not fit a saved result: its joint names differ (the message names them)."""


class MissingDependencyError(LumptrackError, ImportError):
    """An optional package a feature needs is not installed; the message names the extra."""


class NativeBuildError(LumptrackError):
    """The native dynamics library cannot be built or loaded here.

    The message says what is missing (a C++ compiler, Eigen's headers, Pinocchio's
    headers) or carries the compiler's output. Outside ``LUMPTRACK_NATIVE=require`` the
    loop falls back to ``pin.aba`` from Python instead of raising this.
    """


class SweepExecutorError(LumptrackError):
    """The executor of a sweep was lost (a Dask scheduler or cluster that went away).

    Attributes:
        table: The sweep's :class:`~lumptrack.studies.sweep.SweepTable`: every completed
            row as usual, the others with ``status = "lost"`` and no metrics.
    """

    def __init__(self, message: str, *, table):
        super().__init__(message)
        self.table = table
