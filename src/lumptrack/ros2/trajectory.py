"""A ``trajectory_msgs/JointTrajectory`` as a reference, interpolated like a JTC.

ros2_control's joint trajectory controller (JTC) is the model. Between two points the
reference is a quintic when both give velocities and accelerations, a cubic when both
give velocities, and a straight line otherwise. A new trajectory replaces the old one
from the instant it starts (its header stamp, or now when the stamp is zero): the first
segment runs from the reference's state at that instant to the first point, so a new
goal never makes the reference jump. Before any trajectory, and after the last point,
the reference holds still.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lumptrack.control.controllers import ReferenceSample
from lumptrack.errors import SettingsError
from lumptrack.ros2.joints import JointMap


@dataclass(frozen=True)
class _Knot:
    t: float
    p: np.ndarray
    v: np.ndarray | None
    a: np.ndarray | None


def _segment(k0: _Knot, k1: _Knot, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration at ``t`` between two knots (joint coordinates)."""
    T = k1.t - k0.t
    s = min(max(t - k0.t, 0.0), T)
    p0, p1 = k0.p, k1.p
    if k0.v is None or k1.v is None or T <= 0:
        if T <= 0:
            return p1.copy(), np.zeros_like(p1), np.zeros_like(p1)
        slope = (p1 - p0) / T
        return p0 + slope * s, slope, np.zeros_like(p0)
    v0, v1 = k0.v, k1.v
    if k0.a is not None and k1.a is not None:
        a0, a1 = k0.a, k1.a
        c0, c1, c2 = p0, v0, a0 / 2
        c3 = (20 * (p1 - p0) - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T**2) / (2 * T**3)
        c4 = (30 * (p0 - p1) + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4)
        c5 = (12 * (p1 - p0) - 6 * (v1 + v0) * T - (a0 - a1) * T**2) / (2 * T**5)
        p = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
        v = c1 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))
        a = 2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))
        return p, v, a
    c2 = (3 * (p1 - p0) - (2 * v0 + v1) * T) / T**2
    c3 = (2 * (p0 - p1) + (v0 + v1) * T) / T**3
    p = p0 + s * (v0 + s * (c2 + s * c3))
    v = v0 + s * (2 * c2 + s * 3 * c3)
    a = 2 * c2 + s * 6 * c3
    return p, v, a


class TrajectoryReference:
    """The reference of a joint trajectory controller.

    Args:
        joints: The robot's joint map (names and continuous joints).
        hold: Joint coordinates ``(nv,)`` held before the first trajectory; default the
            first :meth:`hold` call's.
    """

    def __init__(self, joints: JointMap, hold: np.ndarray | None = None):
        self.joints = joints
        self.nv = joints.robot.nv
        self._knots: list[_Knot] = []
        if hold is not None:
            self.hold(hold)

    def hold(self, theta: np.ndarray, t: float = 0.0) -> None:
        """Hold the joint coordinates ``theta`` [rad or m] from ``t`` [s] on."""
        theta = np.asarray(theta, dtype=float)
        self._knots = [_Knot(t, theta.copy(), np.zeros(self.nv), np.zeros(self.nv))]

    @property
    def holding(self) -> bool:
        """Whether a hold or trajectory has been set."""
        return bool(self._knots)

    def set_trajectory(
        self,
        start: float,
        names: Sequence[str],
        times: Sequence[float],
        positions: Sequence[Sequence[float]],
        velocities: Sequence[Sequence[float]] = (),
        accelerations: Sequence[Sequence[float]] = (),
    ) -> None:
        """Replace the trajectory from ``start`` [s] (the loop's time).

        Args:
            start: When the trajectory's time starts [s].
            names: The message's joint names (each robot joint once; any order).
            times: ``time_from_start`` of each point [s], increasing, > 0 for the first.
            positions: One row per point, in the order of ``names``.
            velocities: Rows like ``positions``, or empty rows for none.
            accelerations: Rows like ``positions``, or empty rows for none.

        Raises:
            SettingsError: A joint missing, times not increasing, a non-finite value, or
                rows of the wrong length; the reference is left as it was.
        """
        robot = self.joints.robot
        missing = [n for n in robot.joint_names if n not in names]
        if missing:
            raise SettingsError(
                f"the trajectory does not name the joints {missing}: a trajectory for this "
                f"controller must give every joint of {list(robot.joint_names)}"
            )
        times = np.asarray(times, dtype=float)
        if (
            times.size == 0
            or not np.all(np.isfinite(times))
            or times[0] < 0
            or np.any(np.diff(times) <= 0)
        ):
            raise SettingsError(
                f"trajectory time_from_start must be finite, ≥ 0 and increasing, got {times}"
            )
        index = [list(names).index(n) for n in robot.joint_names]

        def rows(values, what, required):
            out = []
            for k in range(times.size):
                row = values[k] if k < len(values) else ()
                if len(row) == 0 and not required:
                    out.append(None)
                    continue
                if len(row) != len(names):
                    raise SettingsError(
                        f"trajectory point {k} has {len(row)} {what} for {len(names)} joints"
                    )
                row = np.asarray(row, dtype=float)[index]
                if not np.all(np.isfinite(row)):
                    raise SettingsError(f"trajectory point {k} has non-finite {what}: {row}")
                out.append(row)
            return out

        p = rows(positions, "positions", True)
        v = rows(velocities, "velocities", False)
        a = rows(accelerations, "accelerations", False)
        first = self.sample_coordinates(start) if self._knots else (p[0], None, None)
        knots = [_Knot(start, first[0], first[1], first[2])]
        knots += [_Knot(start + t, p[k], v[k], a[k]) for k, t in enumerate(times)]
        self._knots = knots

    def sample_coordinates(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint coordinates, velocity and acceleration of the reference at ``t`` [s]."""
        knots = self._knots
        if not knots:
            raise SettingsError("the trajectory reference has nothing to hold yet")
        if t <= knots[0].t or len(knots) == 1:
            k = knots[0] if t <= knots[0].t else knots[-1]
            return k.p.copy(), np.zeros(self.nv), np.zeros(self.nv)
        if t >= knots[-1].t:
            return knots[-1].p.copy(), np.zeros(self.nv), np.zeros(self.nv)
        i = int(np.searchsorted([k.t for k in knots], t, side="right")) - 1
        return _segment(knots[i], knots[i + 1], t)

    def sample(self, t: float) -> ReferenceSample:
        """The reference at ``t`` [s] as the controller takes it."""
        p, v, a = self.sample_coordinates(t)
        return ReferenceSample(self.joints.configuration(p), v, a)
