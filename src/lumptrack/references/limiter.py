"""Velocity and acceleration limits on a reference streamed from outside (teleoperation).

A trajectory generator of the toolkit gives a reference that respects the arm; one that
arrives as a stream of targets (a teleoperation device, a planner on another machine)
may jump. :class:`ReferenceLimiter` turns each target into a reference sample
``(q_r, q̇_r, q̈_r)`` that follows it as fast as the bounds allow: per joint
``|q̇_r| ≤ v_max`` and ``|q̈_r| ≤ a_max``, and it stops on the target without passing it.

The rule, per joint and per period ``h``, with ``e = target ⊖ q`` (shortest angle on a
continuous joint): the velocity wanted is the largest from which braking at ``a_max``
still stops on the target, one period at a time: from ``w`` the periods cover
``h (w + (w − a_max h) + …)`` while the velocity stays positive, so with
``n = ⌊√(1/4 + 2|e| / (a_max h²)) − 1/2⌋`` whole braking periods it is
``v_b = |e| / (h (n + 1)) + a_max h n / 2``; and at most ``v_max`` and ``|e| / h``;
the new velocity is the one nearest it within ``a_max h`` of the last;
``q ← q ⊕ h q̇_r`` and ``q̈_r = Δq̇_r / h``. A step becomes a velocity- and
acceleration-limited ramp (a trapezoid of velocity), the closed form it is tested against.

The same limiter is exported to C with a controller (``export_c(..., limiter=...)``).
"""

from __future__ import annotations

import math

import numpy as np

from lumptrack import _kernels as kernels
from lumptrack._numbers import real_array
from lumptrack.control.controllers import ReferenceSample, robot_model
from lumptrack.control.estimator import check_period
from lumptrack.errors import SettingsError

_jit = kernels._jit


@_jit
def limit_reference(q, v, target, v_max, a_max, h, layout, a, step):
    """One period of the limiter, in place: ``q`` and ``v`` advance, ``a`` is written.

    Args:
        q: The limited reference configuration, ``(nq,)``; advanced.
        v: Its velocity [rad/s or m/s], ``(nv,)``; advanced.
        target: The streamed target configuration, ``(nq,)``.
        v_max: Velocity bound per joint, ``(nv,)`` (inf for none).
        a_max: Acceleration bound per joint [rad/s² or m/s²], ``(nv,)`` (inf for none).
        h: The period [s].
        layout: :func:`lumptrack._kernels.joint_layout`.
        a: Out: the acceleration over the period, ``(nv,)``.
        step: Scratch ``(nv,)``.
    """
    kernels.difference(q, target, step, layout)  # e = target ⊖ q
    for k in range(v.size):
        e = step[k]
        distance = abs(e)
        wanted = distance / h
        if a_max[k] < math.inf:
            change = a_max[k] * h
            n = math.floor(math.sqrt(0.25 + 2.0 * distance / (change * h)) - 0.5)
            brake = distance / (h * (n + 1)) + change * n / 2.0
            wanted = min(wanted, brake)
        wanted = min(wanted, v_max[k])
        if e < 0.0:
            wanted = -wanted
        change = a_max[k] * h
        new = min(max(wanted, v[k] - change), v[k] + change)
        a[k] = (new - v[k]) / h
        v[k] = new
        step[k] = new * h
    kernels.integrate(q, step, q, layout)


class ReferenceLimiter:
    """Limits on the velocity and acceleration of a streamed reference.

    Args:
        robot: The description (:class:`~lumptrack.model.robots.Robot` or its Pinocchio
            model); its velocity limits are the default ``velocity``.
        Ts: The period at which targets arrive [s].
        velocity: Bound on |q̇_r| per joint [rad/s or m/s], one number or ``(nv,)``;
            default the description's velocity limits (none where it has none).
        acceleration: Bound on |q̈_r| per joint [rad/s² or m/s²], one number or ``(nv,)``;
            a URDF states no acceleration limit, so the default is none (``inf``): give one.

    Call :meth:`reset` with the configuration to start from (the arm's), then the limiter
    once per period with the newest target; it returns the reference sample to give the
    controller.
    """

    def __init__(self, robot, Ts: float, *, velocity=None, acceleration=None):
        model = robot_model("ReferenceLimiter", robot)
        self.nq, self.nv = model.nq, model.nv
        self.Ts = check_period(Ts)
        self.layout = kernels.joint_layout(model)
        if velocity is None:
            limit = np.asarray(model.velocityLimit, dtype=float)
            velocity = np.where(np.isfinite(limit) & (limit > 0), limit, np.inf)
        self.velocity = self._bound(velocity, "velocity")
        self.acceleration = self._bound(np.inf if acceleration is None else acceleration,
                                        "acceleration")  # fmt: skip
        self._q = self._v = None
        self._a = np.zeros(self.nv)
        self._step = np.zeros(self.nv)

    def _bound(self, value, what: str) -> np.ndarray:
        array = np.atleast_1d(real_array(value, f"the {what} bound")).astype(float)
        if array.ndim != 1 or array.size not in (1, self.nv) or np.any(~(array > 0)):
            raise SettingsError(
                f"the {what} bound must be > 0 (inf for none), one number or {self.nv}, "
                f"got {value!r}"
            )
        return np.broadcast_to(array, (self.nv,)).copy()

    def reset(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        """Start from configuration ``q`` ``(nq,)`` and velocity ``v`` (default at rest)."""
        q = kernels.vector(q, self.nq, "the limiter's start q")
        v = np.zeros(self.nv) if v is None else kernels.vector(v, self.nv, "its start v")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            raise SettingsError("the limiter's start q and v must be finite")
        self._q, self._v = q.copy(), v.copy()

    def __call__(self, target: np.ndarray) -> ReferenceSample:
        """The limited reference after one more period toward ``target`` ``(nq,)``.

        Raises:
            SettingsError: Not reset, or a target of the wrong size or not finite (a
                stream that sends NaN must be stopped, not followed).
        """
        if self._q is None:
            raise SettingsError("call reset(q) with the arm's configuration first")
        target = kernels.vector(target, self.nq, "the target")
        if not np.all(np.isfinite(target)):
            raise SettingsError("the target must be finite: stop the stream, do not follow it")
        limit_reference(self._q, self._v, target, self.velocity, self.acceleration, self.Ts,
                        self.layout, self._a, self._step)  # fmt: skip
        return ReferenceSample(self._q.copy(), self._v.copy(), self._a.copy())
