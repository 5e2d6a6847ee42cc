"""A start pose the joints can hold: the search behind the scenario's torque budget.

A joint whose effort limit is below the gravity torque it carries at the start pose cannot
hold that pose, let alone track about it. Where the scenario's start pose is such a pose,
:func:`holdable_pose` searches the joint box for one where every joint can hold: it
minimizes the largest *holding ratio* ``max_i |G_i(θ)| / τ_max,i`` (gravity of the true
plant over the effort limit) from a few seeds — the start pose, the description's home,
the zero pose and the mid-points of the joint limits, each kept inside the limits by the
scenario's room — with projected gradient steps (the gradient of a smooth p-norm of the
ratios, from Pinocchio's derivative of the gravity torque), and a coordinate step (each
joint moved alone) where the gradient stops. Every pose it moves to keeps the scenario's
conditioning rule (Jacobian condition at least the singular threshold) and the room to
the limits.
A seed's descent stops once the ratio is below :data:`HOLD_TARGET` (room for the
reference's swing, the friction and the disturbance on top of gravity); the pose kept is
the one nearest the start pose among those below the target, else the lowest.

:func:`holdable_amplitude` then shrinks the reference's amplitude about that pose until
the torque it needs (gravity, inertia and Coriolis of the true plant, plus a bound on
the scenario's disturbance and friction) stays within the limits over the whole reference.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from lumptrack.model.robots import Robot

HOLD_TARGET = 0.5
"""Holding ratio a search aims for [-]: gravity at most half of every effort limit."""

SEARCH_STEPS = 60
"""Largest number of gradient steps in a row."""

SEARCH_ROUNDS = 6
"""Largest number of rounds (gradient steps, then one coordinate step) per seed."""

FIRST_STEP = 0.3
"""Largest joint move of a first gradient step [rad] (prismatic joints: that share of 1 m,
at most their range)."""

SMOOTHING_POWER = 8
"""The p of the p-norm whose gradient stands for that of the largest ratio [-]."""

AMPLITUDE_FACTORS = (1.0, 0.7, 0.5, 0.35, 0.25, 0.15, 0.1)
"""Factors on the reference's amplitude tried, largest first."""

REFERENCE_SAMPLES = 200
"""Reference samples the amplitude check evaluates gravity on (over 10 s)."""


def holding_ratios(robot: Robot, model: pin.Model, theta: np.ndarray) -> np.ndarray:
    """``|G_i(θ)| / τ_max,i`` per joint [-], 0 where the effort limit is not finite and > 0.

    Args:
        robot: The robot (joint map and effort limits).
        model: Model whose gravity is used (the scenario's true plant).
        theta: Joint coordinates [rad or m], ``(nv,)``.
    """
    limits = np.asarray(robot.effort_limits, dtype=float)
    finite = np.isfinite(limits) & (limits > 0)
    q = robot.configuration(np.asarray(theta, dtype=float))
    g = pin.computeGeneralizedGravity(model, model.createData(), q)
    return np.where(finite, np.abs(g) / np.where(finite, limits, 1.0), 0.0)


@dataclass(frozen=True)
class HoldingSearch:
    """What :func:`holdable_pose` found.

    Attributes:
        theta: The pose kept [rad or m], ``(nv,)``.
        ratio: Its largest holding ratio [-] (≤ 1: every joint holds).
        joint: Index of the joint with that ratio.
        seed: Name of the seed the pose descends from (``"start"``, ``"home"``, ``"zero"``,
            ``"mid-range"``).
        start_ratio: The start pose's largest holding ratio [-].
        start_joint: Index of the joint with that ratio.
    """

    theta: np.ndarray
    ratio: float
    joint: int
    seed: str
    start_ratio: float
    start_joint: int

    @property
    def holds(self) -> bool:
        """Every joint can hold the pose found."""
        return self.ratio <= 1.0


class _Search:
    """The objective, its gradient and the admissible box of one search."""

    def __init__(self, robot: Robot, model: pin.Model, room: float, condition_floor: float,
                 condition: Callable[[np.ndarray], float]) -> None:  # fmt: skip
        self.robot, self.model, self.data = robot, model, model.createData()
        limits = np.asarray(robot.effort_limits, dtype=float)
        self.finite = np.isfinite(limits) & (limits > 0)
        self.inv_limit = np.where(self.finite, 1.0 / np.where(self.finite, limits, 1.0), 0.0)
        lower, upper = robot.lower_limits, robot.upper_limits
        span = np.where(np.isfinite(upper - lower), upper - lower, 0.0)
        self.lo = np.where(np.isfinite(lower), lower + room * span, -np.inf)
        self.hi = np.where(np.isfinite(upper), upper - room * span, np.inf)
        width = np.where(np.isfinite(self.hi - self.lo), self.hi - self.lo, np.inf)
        self.scale = np.clip(width, 0.0, 1.0)  # [rad or m] a unit step moves each joint
        self.condition, self.condition_floor = condition, condition_floor

    def clip(self, theta: np.ndarray) -> np.ndarray:
        return np.clip(theta, self.lo, self.hi)

    def ratios(self, theta: np.ndarray) -> np.ndarray:
        q = self.robot.configuration(theta)
        g = pin.computeGeneralizedGravity(self.model, self.data, q)
        return np.abs(g) * self.inv_limit

    def gradient(self, theta: np.ndarray) -> np.ndarray:
        """Gradient of the p-norm of the ratios with respect to θ."""
        q = self.robot.configuration(theta)
        g = pin.computeGeneralizedGravity(self.model, self.data, q).copy()
        dg = pin.computeGeneralizedGravityDerivatives(self.model, self.data, q)
        r = g * self.inv_limit
        top = np.max(np.abs(r))
        if top == 0:
            return np.zeros_like(theta)
        w = (np.abs(r) / top) ** (SMOOTHING_POWER - 1) * np.sign(r) * self.inv_limit
        return w @ dg

    def admissible(self, theta: np.ndarray) -> bool:
        return self.condition(theta) >= self.condition_floor

    def descend(self, theta: np.ndarray, target: float) -> tuple[np.ndarray, float]:
        """Gradient steps and coordinate steps in turn, from θ; ``(pose, ratio)``.

        The coordinate steps leave the stationary points the gradient stops at (a limb
        stretched out horizontally is a maximum of its gravity torque).
        """
        theta = self.clip(theta)
        value = float(np.max(self.ratios(theta)))
        for _ in range(SEARCH_ROUNDS):
            theta, value = self._gradient_steps(theta, value, target)
            if value <= target:
                break
            moved = self._coordinate_step(theta, value)
            if moved is None:
                break
            theta, value = moved
        return theta, value

    def _gradient_steps(self, theta: np.ndarray, value: float, target: float):
        """Projected steps along the p-norm's gradient, with backtracking."""
        step = FIRST_STEP
        for _ in range(SEARCH_STEPS):
            if value <= target:
                break
            grad = self.gradient(theta) * self.scale
            size = np.max(np.abs(grad))
            if not size > 0:
                break
            moved = False
            while step >= 1e-3:
                trial = self.clip(theta - step * self.scale * grad / size)
                trial_value = float(np.max(self.ratios(trial)))
                if trial_value < value and self.admissible(trial):
                    theta, value, moved = trial, trial_value, True
                    step = min(2.0 * step, FIRST_STEP)
                    break
                step *= 0.5
            if not moved:
                break
        return theta, value

    def _coordinate_step(self, theta: np.ndarray, value: float):
        """The best of each joint moved alone by ±0.4, ±0.2, ±0.1 of its scale, or ``None``."""
        best = (value, None)
        for k in np.flatnonzero(self.scale > 0):
            for delta in (0.4, -0.4, 0.2, -0.2, 0.1, -0.1):
                trial = theta.copy()
                trial[k] += delta * self.scale[k]
                trial = self.clip(trial)
                v = float(np.max(self.ratios(trial)))
                if v < best[0] and self.admissible(trial):
                    best = (v, trial)
        return None if best[1] is None else (best[1], best[0])


def holdable_pose(
    robot: Robot,
    model: pin.Model,
    start: np.ndarray,
    *,
    room: float,
    condition: Callable[[np.ndarray], float],
    condition_floor: float,
    target: float = HOLD_TARGET,
) -> HoldingSearch:
    """Search the joint box for a pose every joint can hold against the gravity of ``model``.

    Args:
        robot: The nominal robot (joint limits, effort limits).
        model: Model whose gravity the joints must hold (the true plant's) .
        start: The pose the search prefers [rad or m], ``(nv,)``.
        room: Share of each joint's range kept from each limit [-].
        condition: The conditioning measure of a pose (the scenario's Jacobian condition).
        condition_floor: Smallest condition a pose the search moves to may have [-].
        target: Holding ratio at which a seed's descent stops [-].

    Returns:
        The :class:`HoldingSearch`; its ``holds`` says whether every joint can hold.
    """
    start = np.asarray(start, dtype=float)
    search = _Search(robot, model, room, condition_floor, condition)
    ratios = search.ratios(start)
    start_joint = int(np.argmax(ratios))
    start_ratio = float(ratios[start_joint])
    home = np.asarray(robot.home_theta, dtype=float)
    lower, upper = robot.lower_limits, robot.upper_limits
    mid = np.where(np.isfinite(lower) & np.isfinite(upper), 0.5 * (lower + upper), home)
    seeds = [("start", start), ("home", home), ("zero", np.zeros(robot.nv)), ("mid-range", mid)]
    found = []
    for name, seed in seeds:
        seed = search.clip(seed)
        if not search.admissible(seed):
            continue
        if any(np.allclose(seed, other) for other, *_ in found):
            continue
        theta, value = search.descend(seed, target)
        found.append((theta, value, name))
    if not found:
        theta, value, name = search.clip(start), start_ratio, "start"
    else:
        below = [f for f in found if f[1] <= target]
        pool = below if below else found
        if below:
            theta, value, name = min(pool, key=lambda f: float(np.sum((f[0] - start) ** 2)))
        else:
            theta, value, name = min(pool, key=lambda f: f[1])
    ratios = search.ratios(theta)
    return HoldingSearch(
        theta=theta, ratio=float(np.max(ratios)), joint=int(np.argmax(ratios)), seed=name,
        start_ratio=start_ratio, start_joint=start_joint,
    )  # fmt: skip


def reference_holding_ratio(
    robot: Robot, model: pin.Model, reference, extra: np.ndarray | None = None
) -> tuple[float, int]:
    """Largest share of an effort limit the reference needs, over its samples (10 s), and its joint.

    The need of joint i at a sample is ``|RNEA(q_r, v_r, a_r)_i| + extra_i``: the torque
    ``model`` needs to follow the reference exactly (gravity, inertia, Coriolis) plus a
    bound on what comes on top (the scenario's disturbance and friction) [N·m].

    Args:
        robot: The robot (effort limits).
        model: The true plant's model.
        reference: The reference.
        extra: Torque added to every sample's need [N·m], ``(nv,)``; default 0.

    Returns:
        ``(ratio, joint)`` [-].
    """
    horizon = getattr(reference, "duration", None)
    horizon = 10.0 if horizon is None else min(float(horizon), 10.0)
    qs, vs, accs = reference.evaluate(np.linspace(0.0, horizon, REFERENCE_SAMPLES))
    limits = np.asarray(robot.effort_limits, dtype=float)
    finite = np.isfinite(limits) & (limits > 0)
    inv = np.where(finite, 1.0 / np.where(finite, limits, 1.0), 0.0)
    extra = np.zeros(robot.nv) if extra is None else np.asarray(extra, dtype=float)
    data = model.createData()
    need = np.array(
        [np.abs(pin.rnea(model, data, q, v, a)) for q, v, a in zip(qs, vs, accs, strict=True)]
    )
    worst = np.max(need + extra, axis=0) * inv
    k = int(np.argmax(worst))
    return float(worst[k]), k


def holdable_amplitude(
    robot: Robot,
    model: pin.Model,
    build: Callable[[float], object],
    extra: np.ndarray | None = None,
) -> tuple[float, object, float, int]:
    """The largest factor of :data:`AMPLITUDE_FACTORS` whose reference stays holdable.

    Args:
        robot: The nominal robot.
        model: Model whose gravity the joints must hold.
        build: The reference for a factor on the scenario's amplitude.
        extra: Torque on top of the reference's own [N·m] (:func:`reference_holding_ratio`).

    Returns:
        ``(factor, reference, ratio, joint)``: the factor kept, its reference, and the
        largest holding ratio over that reference with its joint (the smallest factor's
        when none holds: then ``ratio > 1``).
    """
    for factor in AMPLITUDE_FACTORS:
        reference = build(factor)
        ratio, joint = reference_holding_ratio(robot, model, reference, extra)
        if ratio <= 1.0:
            break
    return factor, reference, ratio, joint
