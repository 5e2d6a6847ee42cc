"""Reference trajectories: each gives q_r, q̇_r and q̈_r consistently at any time.

A :class:`Reference` is evaluated on a whole time grid at once (the simulator asks for
every sample instant before the run), which keeps the closed loop free of reference code.

- :class:`SinusoidalJointReference`: sums of sinusoids per joint;
- :class:`DuffingJointReference`: the Duffing chaotic signal per joint, about a pose;
- :class:`CartesianDuffingReference`: the Duffing signal as an end-effector position path,
  followed by damped-least-squares differential inverse kinematics;
- :class:`QuinticReference`: rest-to-rest quintic moves through waypoints.

Positions are produced in joint coordinates θ and mapped by ``robot.configuration`` (so
continuous joints are handled); velocities and accelerations live in the tangent space.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import pinocchio as pin
import scipy.integrate

from lumptrack.control.controllers import ReferenceSample
from lumptrack.errors import ReferenceTrackingError, SettingsError
from lumptrack.model.robots import Robot
from lumptrack.references.duffing import DuffingSignal


class Reference(ABC):
    """A joint-space reference for a robot with ``nq`` configuration and ``nv`` velocity entries."""

    nq: int
    nv: int

    @abstractmethod
    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference on a time grid.

        Args:
            t: Times [s], shape ``(N,)``, non-decreasing.

        Returns:
            ``(q_r, v_r, a_r)`` of shapes ``(N, nq)``, ``(N, nv)`` [rad/s], ``(N, nv)`` [rad/s²].
        """

    def sample(self, t: float) -> ReferenceSample:
        """The reference at one instant ``t`` [s]."""
        q, v, a = self.evaluate(np.array([float(t)]))
        return ReferenceSample(q[0], v[0], a[0])


class SinusoidalJointReference(Reference):
    r"""Sums of sinusoids about a centre pose, per joint.

    .. math:: \theta_i(t) = c_i + \sum_j A_{ji} \sin(\omega_{ji} t + \phi_{ji})

    and ``q_r = robot.configuration(θ)``, so continuous joints are handled.

    Args:
        robot: The robot.
        amplitudes: A [rad or m], shape ``(K, nv)`` or ``(nv,)`` for one component.
        frequencies: ω [rad/s], same shape as ``amplitudes`` (or broadcastable).
        phases: φ [rad], same shape (default 0).
        center: c [rad or m], shape ``(nv,)``; default the robot's home.
    """

    def __init__(
        self,
        robot: Robot,
        amplitudes: np.ndarray,
        frequencies: np.ndarray,
        phases: np.ndarray | float = 0.0,
        center: np.ndarray | None = None,
    ):
        self.robot = robot
        self.nq, self.nv = robot.nq, robot.nv
        amplitudes = np.atleast_2d(np.asarray(amplitudes, dtype=float))
        if amplitudes.shape[-1] != self.nv:
            raise SettingsError(
                f"amplitudes must have {self.nv} columns (one per joint of '{robot.name}'), "
                f"got shape {amplitudes.shape}"
            )
        try:
            frequencies = np.broadcast_to(np.asarray(frequencies, dtype=float), amplitudes.shape)
            phases = np.broadcast_to(np.asarray(phases, dtype=float), amplitudes.shape)
        except ValueError as exc:
            raise SettingsError(
                f"frequencies and phases must broadcast to the amplitudes' shape {amplitudes.shape}"
            ) from exc
        for name, value in (
            ("amplitudes", amplitudes),
            ("frequencies", frequencies),
            ("phases", phases),
        ):
            if not np.all(np.isfinite(value)):
                raise SettingsError(f"{name} must be finite, got {value}")
        self.amplitudes, self.frequencies, self.phases = amplitudes, frequencies, phases
        self.center = (
            robot.home_theta if center is None else robot.check_velocity_vector(center, "center")
        )

    def joint_coordinates(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """θ, θ̇, θ̈ of shape ``(N, nv)``."""
        t = np.asarray(t, dtype=float)[:, None, None]
        arg = self.frequencies * t + self.phases
        A, w = self.amplitudes, self.frequencies
        sine = np.sin(arg)
        terms = (A * sine, A * w * np.cos(arg), A * w**2 * sine)
        theta, dtheta, ddtheta = (_sum_components(x) for x in terms)
        return self.center + theta, dtheta, -ddtheta

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_r ``(N, nq)``, q̇_r ``(N, nv)``, q̈_r ``(N, nv)`` at times ``t`` [s]."""
        theta, dtheta, ddtheta = self.joint_coordinates(t)
        return configurations(self.robot, theta), dtheta, ddtheta


def _sum_components(x: np.ndarray) -> np.ndarray:
    """``np.sum(x, axis=1)`` of ``(N, K, nv)``, to the bit, at a fraction of its cost.

    numpy reduces that axis in order from its identity, ``0 + x_0 + x_1 + …``
    (so a sum of ``-0`` is ``+0``); the same additions on whole rows skip its
    strided reduction.
    """
    total = 0.0 + x[:, 0]
    for k in range(1, x.shape[1]):
        total += x[:, k]
    return total


def configurations(robot: Robot, theta: np.ndarray) -> np.ndarray:
    """Configurations ``(N, nq)`` from joint coordinates ``(N, nv)``."""
    if not robot.has_continuous_joints:
        return np.array(theta, dtype=float)
    return np.array([robot.configuration(row) for row in theta])


def _duffing_peak(signal: DuffingSignal, start: float, stop: float) -> float:
    """Max |y1| of the signal on ``[start, stop]`` [units of y], sampled every 2 ms."""
    n = max(2, int(np.ceil((stop - start) / 2e-3)) + 1)
    y, _, _ = signal.evaluate(np.linspace(start, stop, n))
    return float(np.max(np.abs(y[:, 0])))


class DuffingJointReference(Reference):
    r"""The Duffing chaotic signal in joint space, about a centre pose.

    .. math:: \theta_i(t) = c_i + a_i\, y_1(s\,t + \phi_i)

    Each joint follows a copy of the first Duffing state :math:`y_1`, scaled by
    :math:`a_i`, time-scaled by :math:`s` and shifted by :math:`\phi_i`. The scale is
    chosen so that the largest excursion of joint i over the horizon is ``amplitude_i``,
    then reduced, if needed, to 90 % of the room between the centre and the nearer joint
    limit: the reference never leaves the limits. Derivatives are exact
    (:class:`~lumptrack.references.duffing.DuffingSignal`): θ̇_i = a_i s ẏ_1, θ̈_i = a_i s² ÿ_1.

    Args:
        robot: The robot.
        amplitude: Largest excursion per joint [rad or m], ``(nv,)`` or scalar, > 0.
        duration: Last time the reference is asked for [s].
        time_shift: φ_i [s] (in Duffing time), ``(nv,)`` or scalar, ≥ 0; default spread
            over ``[0, 2π)`` so the joints do not move in lockstep.
        time_scale: s (> 0): values above 1 make the motion brisker.
        center: c [rad or m], ``(nv,)``; default the robot's home.
        signal: The Duffing signal; default :class:`DuffingSignal` integrated over the
            horizon needed.

    Raises:
        SettingsError: Bad amplitudes, shifts, scale, or a centre outside the limits.
        ReferenceTrackingError: ``signal`` does not cover the horizon needed.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        amplitude: np.ndarray | float,
        duration: float = 60.0,
        time_shift: np.ndarray | float | None = None,
        time_scale: float = 1.0,
        center: np.ndarray | None = None,
        signal: DuffingSignal | None = None,
    ):
        self.robot = robot
        self.nq, self.nv = robot.nq, robot.nv
        amplitude = robot.check_velocity_vector(amplitude, "amplitude", broadcast=True)
        if np.any(amplitude <= 0):
            raise SettingsError(f"amplitude must be > 0 [rad or m] per joint, got {amplitude}")
        if time_shift is None:
            time_shift = np.linspace(0.0, 2 * np.pi, self.nv, endpoint=False)
        shift = robot.check_velocity_vector(time_shift, "time_shift", broadcast=True)
        if np.any(shift < 0):
            raise SettingsError(f"time_shift must be ≥ 0 [s], got {shift}")
        if not (np.isfinite(time_scale) and time_scale > 0):
            raise SettingsError(f"time_scale must be finite and > 0, got {time_scale}")
        if not (np.isfinite(duration) and duration > 0):
            raise SettingsError(f"duration must be finite and > 0 [s], got {duration}")
        self.center = (
            robot.home_theta.copy()
            if center is None
            else robot.check_velocity_vector(center, "center")
        )
        lower, upper = robot.lower_limits, robot.upper_limits
        if np.any(self.center <= lower) or np.any(self.center >= upper):
            raise SettingsError(
                f"center {self.center} must lie strictly inside the joint limits "
                f"[{lower}, {upper}] of '{robot.name}'"
            )
        self.time_scale = float(time_scale)
        self.time_shift = shift
        self.duration = float(duration)
        horizon = self.time_scale * self.duration + float(shift.max())
        self.signal = DuffingSignal(duration=horizon) if signal is None else signal
        if self.signal.duration < horizon - 1e-9:
            raise ReferenceTrackingError(
                f"the Duffing signal covers [0, {self.signal.duration:g}] but this reference "
                f"needs [0, {horizon:g}] (duration·time_scale + largest time_shift)"
            )
        peak = np.array(
            [_duffing_peak(self.signal, s, s + self.time_scale * self.duration) for s in shift]
        )
        room = np.minimum(self.center - lower, upper - self.center)
        self.gain = np.minimum(amplitude, 0.9 * room) / np.maximum(peak, 1e-9)

    def joint_coordinates(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """θ, θ̇, θ̈ of shape ``(N, nv)`` at times ``t`` [s] in ``[0, duration]``."""
        t = _within_horizon(t, self.duration, "reference")
        s = self.time_scale
        theta, dtheta, ddtheta = (np.empty((t.size, self.nv)) for _ in range(3))
        for i in range(self.nv):
            y, dy, ddy = self.signal.evaluate(s * t + self.time_shift[i])
            theta[:, i] = self.center[i] + self.gain[i] * y[:, 0]
            dtheta[:, i] = self.gain[i] * s * dy[:, 0]
            ddtheta[:, i] = self.gain[i] * s**2 * ddy[:, 0]
        return theta, dtheta, ddtheta

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_r ``(N, nq)``, q̇_r ``(N, nv)``, q̈_r ``(N, nv)`` at times ``t`` [s]."""
        theta, dtheta, ddtheta = self.joint_coordinates(t)
        return configurations(self.robot, theta), dtheta, ddtheta


class QuinticReference(Reference):
    r"""Rest-to-rest quintic moves through joint-space waypoints.

    Between waypoints k and k + 1, reached at times :math:`t_k < t_{k+1}`,

    .. math:: \theta(t) = \theta_k + (\theta_{k+1} - \theta_k)\,(10 u^3 - 15 u^4 + 6 u^5),
        \quad u = (t - t_k) / (t_{k+1} - t_k)

    so velocity and acceleration are zero at every waypoint; the last waypoint is held
    after :math:`t_K`, and the first before :math:`t_0`.

    Args:
        robot: The robot.
        waypoints: Joint coordinates [rad or m], shape ``(K, nv)``, K ≥ 2, inside the
            joint limits (a quintic between two points inside stays inside).
        times: Arrival time at each waypoint [s], shape ``(K,)``, strictly increasing.
    """

    def __init__(self, robot: Robot, waypoints: np.ndarray, times: np.ndarray):
        self.robot = robot
        self.nq, self.nv = robot.nq, robot.nv
        waypoints = np.asarray(waypoints, dtype=float)
        times = np.asarray(times, dtype=float)
        if waypoints.ndim != 2 or waypoints.shape[1] != self.nv or waypoints.shape[0] < 2:
            raise SettingsError(
                f"waypoints must have shape (K ≥ 2, {self.nv}) for '{robot.name}', "
                f"got {waypoints.shape}"
            )
        if times.shape != (waypoints.shape[0],):
            raise SettingsError(
                f"times must have one entry per waypoint ({waypoints.shape[0]}), got "
                f"shape {times.shape}"
            )
        if not (np.all(np.isfinite(waypoints)) and np.all(np.isfinite(times))):
            raise SettingsError("waypoints and times must be finite")
        if np.any(np.diff(times) <= 0):
            raise SettingsError(f"times must be strictly increasing [s], got {times}")
        outside = (waypoints < robot.lower_limits) | (waypoints > robot.upper_limits)
        if np.any(outside):
            k, j = np.argwhere(outside)[0]
            raise SettingsError(
                f"waypoint {k} puts joint '{robot.joint_names[j]}' at {waypoints[k, j]:g}, "
                f"outside its limits [{robot.lower_limits[j]:g}, {robot.upper_limits[j]:g}]"
            )
        self.waypoints, self.times = waypoints, times

    def joint_coordinates(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """θ, θ̇, θ̈ of shape ``(N, nv)`` at times ``t`` [s]."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        tk = self.times
        k = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 2)
        T = (tk[k + 1] - tk[k])[:, None]
        u = np.clip((t[:, None] - tk[k][:, None]) / T, 0.0, 1.0)
        delta = self.waypoints[k + 1] - self.waypoints[k]
        s = u**3 * (10 - 15 * u + 6 * u**2)
        ds = 30 * u**2 * (1 - u) ** 2 / T
        dds = 60 * u * (1 - u) * (1 - 2 * u) / T**2
        return self.waypoints[k] + delta * s, delta * ds, delta * dds

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_r ``(N, nq)``, q̇_r ``(N, nv)``, q̈_r ``(N, nv)`` at times ``t`` [s]."""
        theta, dtheta, ddtheta = self.joint_coordinates(t)
        return configurations(self.robot, theta), dtheta, ddtheta


class CartesianDuffingReference(Reference):
    r"""The Duffing signal as an end-effector position path, through differential IK.

    The path is :math:`Y_R(t) = c + S\,y(s\,t)` [m] with :math:`y = (y_1, y_2)` the
    Duffing state, :math:`S` a ``(3, 2)`` map into the world and :math:`s` a time scale.
    Joint coordinates θ (``q_r = robot.configuration(θ)``) follow it by a second-order
    damped-least-squares law on Pinocchio's position Jacobian
    :math:`J` (``LOCAL_WORLD_ALIGNED``, first three rows):

    .. math::

        \ddot\theta = J^+\bigl(\ddot Y_R + K_d(\dot Y_R - J\dot\theta)
            + K_p(Y_R - p(\theta)) - \dot J\dot\theta\bigr)
            + (I - J^+J)\bigl(K_n(\theta_0 - \theta) - D_n\dot\theta\bigr),
        \qquad J^+ = J^\top (J J^\top + \mu^2 I)^{-1}

    (the second term keeps redundant arms near their start pose). The state
    :math:`(\theta, \dot\theta)` is integrated once, accurately (DOP853 with dense
    output, tolerances 1e-9), so q_r, q̇_r are the integrator's and q̈_r is the law itself at the same
    state: the three agree to the integrator's tolerance. θ(0) solves the inverse
    kinematics of :math:`Y_R(0)` from the robot's home; θ̇(0) = J⁺ Ẏ_R(0).

    Args:
        robot: The robot.
        duration: Length of the path [s].
        scale: S [m], shape ``(3, 2)``; default 0.05 m along world x (y1) and z (y2).
        center: c [m], shape ``(3,)``; default such that Y_R(0) is the end effector at home.
        time_scale: s (> 0).
        frame: Frame that follows the path; default the robot's end effector.
        signal: The Duffing signal; default integrated over ``time_scale · duration``.
        kp: K_p [1/s²] and ``kd``: K_d [1/s] of the task-space feedback.
        null_gains: (K_n [1/s²], D_n [1/s]) of the null-space pull to θ(0).
        damping: μ of the damped least squares [m].
        tolerance: Largest accepted distance between the path and the frame [m].
        min_singular_value: Smallest accepted singular value of J [m]; below it the arm
            is at a (position) singularity.

    Raises:
        ReferenceTrackingError: The arm cannot follow the path — the frame falls more than
            ``tolerance`` behind it (out of reach) or J becomes singular; the message gives
            the time and the distance.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        duration: float,
        scale: np.ndarray | None = None,
        center: np.ndarray | None = None,
        time_scale: float = 1.0,
        frame: str | None = None,
        signal: DuffingSignal | None = None,
        kp: float = 400.0,
        kd: float = 40.0,
        null_gains: tuple[float, float] = (25.0, 10.0),
        damping: float = 1e-3,
        tolerance: float = 1e-3,
        min_singular_value: float = 1e-3,
    ):
        self.robot = robot
        self.nq, self.nv = robot.nq, robot.nv
        self.frame = frame or robot.end_effector
        self.frame_id = robot.frame_id(self.frame)
        for name, value in (
            ("duration", duration),
            ("time_scale", time_scale),
            ("kp", kp),
            ("kd", kd),
            ("damping", damping),
            ("tolerance", tolerance),
            ("min_singular_value", min_singular_value),
            ("null_gains[0]", null_gains[0]),
            ("null_gains[1]", null_gains[1]),
        ):
            if not (np.isfinite(value) and value > 0):
                raise SettingsError(f"{name} must be finite and > 0, got {value}")
        self.duration, self.time_scale = float(duration), float(time_scale)
        self.kp, self.kd, self.damping = float(kp), float(kd), float(damping)
        self.null_gains = (float(null_gains[0]), float(null_gains[1]))
        self.tolerance, self.min_singular_value = float(tolerance), float(min_singular_value)
        S = np.array([[0.05, 0.0], [0.0, 0.0], [0.0, 0.05]]) if scale is None else scale
        S = np.asarray(S, dtype=float)
        if S.shape != (3, 2) or not np.all(np.isfinite(S)):
            raise SettingsError(f"scale S must be a finite (3, 2) matrix [m], got {S}")
        self.S = S
        horizon = self.time_scale * self.duration
        self.signal = DuffingSignal(duration=horizon) if signal is None else signal
        if self.signal.duration < horizon - 1e-9:
            raise ReferenceTrackingError(
                f"the Duffing signal covers [0, {self.signal.duration:g}] but this path needs "
                f"[0, {horizon:g}] (duration · time_scale)"
            )
        self._data = robot.model.createData()
        y0, _, _ = self.signal.evaluate(np.array([0.0]))
        if center is None:
            self.center = robot.frame_position(robot.home(), self.frame) - S @ y0[0]
        else:
            self.center = np.asarray(center, dtype=float)
            if self.center.shape != (3,) or not np.all(np.isfinite(self.center)):
                raise SettingsError(f"center must be a finite (3,) point [m], got {center}")
        self.theta0 = self._inverse_kinematics(self.path(np.array([0.0]))[0][0])
        J = self._kinematics(self.theta0, np.zeros(self.nv))[1]
        v0 = self._pinv(J) @ self.path(np.array([0.0]))[1][0]
        self._solution = self._integrate(np.concatenate([self.theta0, v0]))

    # -- the path and the arm's kinematics -------------------------------------------------

    def path(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Y_R, Ẏ_R, Ÿ_R [m, m/s, m/s²], each ``(N, 3)``, at times ``t`` [s]."""
        s = self.time_scale
        y, dy, ddy = self.signal.evaluate(s * np.atleast_1d(np.asarray(t, dtype=float)))
        return self.center + y @ self.S.T, s * dy @ self.S.T, s**2 * ddy @ self.S.T

    def _kinematics(self, theta: np.ndarray, dtheta: np.ndarray):
        """Frame position p, position Jacobian J ``(3, nv)`` and drift J̇θ̇ at (θ, θ̇)."""
        model, data = self.robot.model, self._data
        q = pin.integrate(model, pin.neutral(model), theta)
        pin.forwardKinematics(model, data, q, dtheta, np.zeros(self.nv))
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        J = pin.getFrameJacobian(model, data, self.frame_id, frame)[:3]
        drift = pin.getFrameClassicalAcceleration(model, data, self.frame_id, frame).linear
        return data.oMf[self.frame_id].translation.copy(), J, np.asarray(drift)

    def _pinv(self, J: np.ndarray) -> np.ndarray:
        return J.T @ np.linalg.inv(J @ J.T + self.damping**2 * np.eye(3))

    def _inverse_kinematics(self, target: np.ndarray) -> np.ndarray:
        theta = self.robot.home_theta.copy()
        for _ in range(200):
            p, J, _ = self._kinematics(theta, np.zeros(self.nv))
            error = target - p
            if np.linalg.norm(error) < 1e-10:
                return theta
            theta = theta + self._pinv(J) @ error
        raise ReferenceTrackingError(
            f"the path starts at {target} m, which frame '{self.frame}' of '{self.robot.name}' "
            f"cannot reach from home (closest {np.linalg.norm(error):.3g} m away) at t = 0 s; "
            "move center= or shrink scale="
        )

    def _acceleration(self, theta, dtheta, Y, dY, ddY):
        """The law's θ̈ at (θ, θ̇) on the path point (Y, Ẏ, Ÿ), the path error [m], σ_min(J) [m]."""
        p, J, drift = self._kinematics(theta, dtheta)
        task = ddY + self.kd * (dY - J @ dtheta) + self.kp * (Y - p) - drift
        JJt = J @ J.T
        pinv = np.linalg.solve(JJt + self.damping**2 * np.eye(3), J).T
        kn, dn = self.null_gains
        null = (np.eye(self.nv) - pinv @ J) @ (kn * (self.theta0 - theta) - dn * dtheta)
        eig = np.linalg.eigvalsh(JJt)  # ascending; J has min(3, nv) singular values
        sigma = np.sqrt(max(eig[3 - min(3, self.nv)], 0.0))
        return pinv @ task + null, float(np.linalg.norm(Y - p)), float(sigma)

    def _check(self, t: float, distance: float, sigma: float, *, force: bool = False) -> None:
        if force or distance > self.tolerance or sigma < self.min_singular_value:
            reason = "J is singular there" if sigma < self.min_singular_value else "out of reach"
            raise ReferenceTrackingError(
                f"frame '{self.frame}' of '{self.robot.name}' cannot follow the Cartesian path "
                f"at t = {t:.3f} s ({reason}): it is {distance:.3g} m from the path, smallest "
                f"singular value of J {sigma:.3g} m; shrink scale= or move center= inside "
                "the workspace, away from singular poses"
            )

    def _integrate(self, x0: np.ndarray):
        nv = self.nv

        def point(t):
            return (p[0] for p in self.path(np.array([t])))

        def rate(t, x):
            a, _, _ = self._acceleration(x[:nv], x[nv:], *point(t))
            return np.concatenate([x[nv:], a])

        def margin(t, x):  # < 0 once the arm falls behind the path or J is singular
            _, distance, sigma = self._acceleration(x[:nv], x[nv:], *point(t))
            return min(self.tolerance - distance, sigma - self.min_singular_value)

        margin.terminal = True
        solution = scipy.integrate.solve_ivp(
            rate,
            (0.0, self.duration),
            x0,
            method="DOP853",
            rtol=1e-9,
            atol=1e-9,
            dense_output=True,
            events=margin,
        )
        if solution.status == 1:  # stopped by the event: report where it happened
            t = float(solution.t_events[0][0])
            x = solution.y_events[0][0]
            self._check(t, *self._acceleration(x[:nv], x[nv:], *point(t))[1:], force=True)
        grid = np.linspace(0.0, solution.t[-1], max(2, int(solution.t[-1] / 5e-3) + 1))
        states = solution.sol(grid).T
        for t, x, *sample in zip(grid, states, *self.path(grid), strict=True):
            _, distance, sigma = self._acceleration(x[:nv], x[nv:], *sample)
            self._check(t, distance, sigma)
        if not solution.success:
            raise ReferenceTrackingError(
                f"frame '{self.frame}' of '{self.robot.name}' cannot follow the Cartesian path "
                f"after t = {solution.t[-1]:.3f} s: the inverse kinematics stalls "
                f"({solution.message}); the path likely crosses a singularity"
            )
        return solution.sol

    def joint_coordinates(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """θ, θ̇, θ̈ of shape ``(N, nv)`` at times ``t`` [s] in ``[0, duration]``."""
        t = _within_horizon(t, self.duration, "Cartesian reference")
        x = self._solution(np.minimum(t, self.duration)).T
        theta, dtheta = x[:, : self.nv], x[:, self.nv :]
        ddtheta = np.empty_like(dtheta)
        for k, (Y, dY, ddY) in enumerate(zip(*self.path(t), strict=True)):
            ddtheta[k], distance, sigma = self._acceleration(theta[k], dtheta[k], Y, dY, ddY)
            self._check(t[k], distance, sigma)
        return theta, dtheta, ddtheta

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_r ``(N, nq)``, q̇_r ``(N, nv)``, q̈_r ``(N, nv)`` at times ``t`` [s]."""
        theta, dtheta, ddtheta = self.joint_coordinates(t)
        return configurations(self.robot, theta), dtheta, ddtheta


def _within_horizon(t: np.ndarray, duration: float, what: str) -> np.ndarray:
    """``t`` [s] as a 1-D array, or :class:`ReferenceTrackingError` if outside [0, duration]."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if t.size and (t.min() < 0 or t.max() > duration + 1e-9):
        raise ReferenceTrackingError(
            f"{what} asked at t in [{t.min():g}, {t.max():g}] s but built for "
            f"[0, {duration:g}] s; pass a longer duration="
        )
    return t
