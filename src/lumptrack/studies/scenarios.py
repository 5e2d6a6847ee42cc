"""Ready-made experiments: the uncertain plant, the reference and the controller settings.

:func:`arm_tracking_scenario` builds, for any arm, a joint-space tracking task with the
kinds of uncertainty the paper lumps into η (friction, a disturbance and a mass error),
each scaled to the size of the joint so that a 4 g wrist and a 12 kg shoulder see
comparable trouble. The numbers and their reasons:

- *torque scale* of joint i: ``s_i = |G_i(home)| + M_ii(home) · 10 rad/s²`` of the
  nominal model [N·m] (what holding the arm and a brisk move cost);
- viscous friction ``B_ν,i = 2 s⁻¹ · M_ii(home)`` (the joint's speed decays at 2 1/s);
  Coulomb and Stribeck terms of ``0.1 s_i`` each with the paper's literal sharpness;
- disturbance ``0.5 s_i sin(t + φ_i)``, phases spread over the joints;
- reference (``reference="sinusoid"``): each joint ``0.3 rad`` (``0.02 m`` if prismatic)
  of two sinusoids about the home pose, clipped inside the joint limits;
- reference (``reference="duffing"``): each joint a copy of the Duffing signal y1, twice
  as fast (time scale 2), shifted in time by 2π i / n and scaled so its largest excursion
  is the same amplitude (at most 90 % of the room to the nearer limit)
  (:class:`~lumptrack.references.trajectories.DuffingJointReference`);
- A_e, λ and ω_c: by default those of :func:`lumptrack.tune` for this reference and
  period, from the *nominal* model only — the true plant is never consulted. Gains given
  win: with both λ and ω_c given (or ``tuned=False``) the scenario's fixed settings,
  A_e = ``diag(M⁻¹(start pose))`` of the nominal URDF, λ = 400 rad/s and ω_c = 10 rad/s
  for what is not given.
- start pose: the description's home unless it is singular or at a joint limit
  (:func:`start_pose`), or a joint cannot hold it against the true plant's gravity
  within its effort limit (:func:`holdable_start_pose` then searches for one it holds);
  ``home=`` overrides it. When the reference about it would take a joint beyond its
  effort limit against gravity, its amplitude is reduced until none does (with a warning).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from lumptrack import _deprecations
from lumptrack._compat import _UNSET, deprecated
from lumptrack.control.controllers import (
    ComputedTorqueController,
    Controller,
    PerfectController,
    RobustLawSettings,
    RobustTrackingController,
    TrackingGains,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import (
    SettingsError,
    StartPoseWarning,
    TorqueBudgetError,
    TorqueLimitWarning,
)
from lumptrack.model.robots import Robot
from lumptrack.references.trajectories import (
    DuffingJointReference,
    Reference,
    SinusoidalJointReference,
)
from lumptrack.sim.disturbances import SinusoidalDisturbance
from lumptrack.sim.friction import PAPER_OMEGA1, PAPER_OMEGA2, JointFriction
from lumptrack.sim.plant import Plant, perturbed_model
from lumptrack.sim.simulate import SimulationResult, simulate
from lumptrack.studies.holding import (
    HOLD_TARGET,
    holdable_amplitude,
    holdable_pose,
    holding_ratios,
    reference_holding_ratio,
)

REFERENCE_ACCELERATION = 10.0  # [rad/s²] used for the torque scale
REFERENCES = ("sinusoid", "duffing")
DUFFING_TIME_SCALE = 2.0  # Duffing time per second of reference
ROBOT_MATRIX = ("rr", "ur3", "ur5", "ur10", "panda", "kinova", "xarm7", "z1", "so101")
"""The arms every scaling study runs on: the paper's RR and eight from example-robot-data."""


UNCERTAINTY_SHARE = 0.7
"""Bound of the scenario's disturbance and friction in torque scales: 0.5 + 0.1 + 0.1 [-]."""

SINGULAR_CONDITION = 0.02
"""Smallest singular value over the largest of the end effector's Jacobian below which a
pose counts as singular [-] (two collinear axes give 0)."""

LIMIT_ROOM = 0.05
"""Share of a joint's range a start pose keeps from each limit [-]."""

START_STEPS = (0.2, 0.4, 0.8)
"""Distances from the home pose at which other start poses are tried [rad or m]."""

START_CONDITION = 0.1
"""Jacobian condition a moved start pose aims for [-]: five times the singular threshold,
so that the start pose is not at the edge of the singularity it leaves."""

START_CANDIDATES = 24
"""Seeded directions tried at each distance."""


def pose_condition(robot: Robot, theta: np.ndarray) -> float:
    """Smallest over largest singular value of the end effector's 6×nv Jacobian at θ [-].

    The Jacobian is taken in the world-aligned frame of the end effector; its
    ``min(6, nv)``-th singular value is 0 where two joint axes line up.
    """
    model = robot.model
    data = model.createData()
    q = robot.configuration(theta)
    frame = robot.frame_id(robot.end_effector)
    J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
    sigma = np.linalg.svd(J, compute_uv=False)
    k = min(6, robot.nv)
    return float(sigma[k - 1] / sigma[0]) if sigma[0] > 0 else 0.0


def _at_limit(robot: Robot, theta: np.ndarray) -> list[int]:
    lower, upper = robot.lower_limits, robot.upper_limits
    span = np.where(np.isfinite(upper - lower), upper - lower, np.inf)
    room = np.minimum(theta - lower, upper - theta)
    return [k for k in range(robot.nv) if np.isfinite(span[k]) and room[k] < LIMIT_ROOM * span[k]]


def start_pose(robot: Robot, *, warn: bool = True) -> np.ndarray:
    """The scenario's start pose θ [rad or m]: the home pose, unless it is singular or at a limit.

    When the home pose (``robot.home_theta``) has a Jacobian condition below
    :data:`SINGULAR_CONDITION` or a joint within :data:`LIMIT_ROOM` of its range from a
    limit, the start pose is the best-conditioned of :data:`START_CANDIDATES` seeded
    poses at the nearest of the distances :data:`START_STEPS` from home (each joint moved
    by up to that much, kept inside the limits by the same room) where one reaches the
    condition :data:`START_CONDITION` (else the best-conditioned of them all),
    with a :class:`~lumptrack.errors.StartPoseWarning` naming both poses. ``robot.home()``
    itself is never changed.
    """
    home = np.asarray(robot.home_theta, dtype=float)
    condition = pose_condition(robot, home)
    at_limit = _at_limit(robot, home)
    if condition >= SINGULAR_CONDITION and not at_limit:
        return home
    lower, upper = robot.lower_limits, robot.upper_limits
    span = np.where(np.isfinite(upper - lower), upper - lower, 0.0)
    inner_lo = np.where(np.isfinite(lower), lower + LIMIT_ROOM * span, -np.inf)
    inner_hi = np.where(np.isfinite(upper), upper - LIMIT_ROOM * span, np.inf)
    rng = np.random.default_rng(0)
    best, best_condition = None, condition
    for step in START_STEPS:
        for _ in range(START_CANDIDATES):
            theta = np.clip(home + step * rng.uniform(-1, 1, robot.nv), inner_lo, inner_hi)
            c = pose_condition(robot, theta)
            if c > best_condition:
                best, best_condition = theta, c
        if best is not None and best_condition >= START_CONDITION:
            break
    if best is None:
        best = np.clip(home, inner_lo, inner_hi)
        best_condition = pose_condition(robot, best)
    if warn:
        why = []
        if condition < SINGULAR_CONDITION:
            why.append(f"singular (Jacobian condition {condition:.2g} < {SINGULAR_CONDITION:g})")
        if at_limit:
            why.append(f"at the limit of joints {[robot.joint_names[k] for k in at_limit]}")
        warnings.warn(
            f"robot '{robot.name}': the home pose {np.round(home, 3).tolist()} is "
            f"{' and '.join(why)}; the scenario starts from {np.round(best, 3).tolist()} "
            f"(Jacobian condition {best_condition:.2g}), the best-conditioned of the seeded "
            "poses nearest home inside the limits; give home=... to choose another",
            StartPoseWarning,
            stacklevel=3,
        )
    return best


@dataclass(frozen=True, eq=False, init=False)
class Scenario:
    """A tracking experiment: the true plant, the reference and the robust law's settings.

    One type for every experiment (:func:`arm_tracking_scenario`,
    :func:`~lumptrack.studies.paper.paper_scenario`); ``ArmScenario`` and
    ``PaperScenario`` are its deprecated old names.

    Attributes:
        robot: Nominal robot (what the controller designer has).
        plant: True plant (mass error, friction, disturbance, payload change).
        reference: Joint-space or Cartesian reference.
        settings: The robust law's settings (:class:`RobustLawSettings`): A_e from the
            nominal model, λ and κ, K1 and K2, Ts.
        home: The start pose θ the reference moves about [rad or m], ``(nv,)``, if any.
        tuning: The tuner's settings when the scenario is tuned, else ``None``.
        q0: Initial configuration ``(nq,)``; ``None``: the reference's at t = 0.
        v0: Initial velocity [rad/s] ``(nv,)``; ``None``: zero.
        friction_reading: The paper's friction reading (``"literal"`` or ``"sharp"``),
            or ``None`` for an arm scenario.
        ct_mass_scale: Masses of the computed-torque baseline's model relative to the
            URDF (1.3: +30 %).

    The old constructor fields ``A_e``, ``estimator_gains``, ``tracking_gains`` and ``Ts``
    still work, with a :class:`DeprecationWarning`: they make the settings (or replace
    those of ``settings``).
    """

    robot: Robot
    plant: Plant
    reference: Reference
    settings: RobustLawSettings
    home: np.ndarray | None = None
    tuning: object | None = None
    q0: np.ndarray | None = None
    v0: np.ndarray | None = None
    friction_reading: str | None = None
    ct_mass_scale: float = 1.3

    def __init__(
        self,
        robot: Robot,
        plant: Plant,
        reference: Reference,
        settings: RobustLawSettings | None = None,
        home: np.ndarray | None = None,
        tuning: object | None = None,
        q0: np.ndarray | None = None,
        v0: np.ndarray | None = None,
        friction_reading: str | None = None,
        ct_mass_scale: float = 1.3,
        **old_fields,
    ):
        if old_fields:
            settings = _settings_of_old_fields(settings, old_fields)
        if not isinstance(settings, RobustLawSettings):
            raise SettingsError(f"settings must be RobustLawSettings, got {settings!r}")
        values = dict(robot=robot, plant=plant, reference=reference, settings=settings,
                      home=home, tuning=tuning, q0=q0, v0=v0, friction_reading=friction_reading,
                      ct_mass_scale=ct_mass_scale)  # fmt: skip
        for name, value in values.items():
            object.__setattr__(self, name, value)

    A_e = property(lambda self: self.settings.A_e, doc="A_e [1/(kg·m²)], ``(nv, nv)``.")
    estimator_gains = property(lambda self: self.settings.estimator_gains, doc="λ and κ.")
    tracking_gains = property(lambda self: self.settings.tracking_gains, doc="K1, K2.")
    Ts = property(lambda self: self.settings.Ts, doc="Control period [s].")

    def robust(
        self, *, lam: float | None = None, use_eta: bool = True, name: str = "robust"
    ) -> RobustTrackingController:
        """The robust controller with the scenario's settings.

        Optionally another λ [rad/s] (with the default κ), or the η̂ = 0 ablation.
        """
        settings = self.settings
        if lam is not None:
            settings = settings.replace(estimator_gains=EstimatorGains(lam))
        if not use_eta:
            settings = settings.replace(use_eta=False)
        return RobustTrackingController(self.robot, settings=settings, name=name)

    def controllers(self) -> dict[str, Controller]:
        """Fresh instances of the robust controller and every baseline, by name."""
        ct_model = perturbed_model(self.robot, mass_scale=self.ct_mass_scale)
        tracking, Ts = self.tracking_gains, self.Ts
        return {
            "robust": self.robust(),
            "perfect": PerfectController(self.plant, tracking_gains=tracking),
            "no_eta": self.robust(use_eta=False, name="no_eta"),
            "computed_torque": ComputedTorqueController(ct_model, tracking_gains=tracking, Ts=Ts),
        }

    def run(
        self,
        controller: Controller,
        *,
        duration: float,
        plant: Plant | None = None,
        progress: Callable[[float], None] | None = None,
    ) -> SimulationResult:
        """Simulate ``controller`` for ``duration`` [s] on the scenario's plant (or ``plant``).

        The true η is always reported against the scenario's A_e, so every controller's
        result holds the same lumped state definition. A controller without a period of
        its own (the perfect one) runs at the scenario's Ts.
        """
        own = getattr(controller, "Ts", None) is not None
        return simulate(
            self.plant if plant is None else plant, controller, self.reference,
            duration=duration, Ts=None if own else self.Ts, q0=self.q0, v0=self.v0,
            A_e=self.A_e, progress=progress,
        )  # fmt: skip


_OLD_FIELDS = ("A_e", "estimator_gains", "tracking_gains", "Ts")


def _settings_of_old_fields(settings, old_fields: dict) -> RobustLawSettings:
    """The settings of the old constructor fields (``A_e=...`` ...), through the table."""
    unknown = sorted(set(old_fields) - set(_OLD_FIELDS))
    if unknown:
        raise SettingsError(f"Scenario has no field {', '.join(unknown)}")
    _deprecations.warn("scenario-fields", where="Scenario", stacklevel=4)
    if isinstance(settings, RobustLawSettings):
        return settings.replace(**old_fields)
    missing = [f"{name}=..." for name in _OLD_FIELDS if name not in old_fields]
    if missing or settings is not None:
        raise SettingsError(
            f"Scenario needs settings=RobustLawSettings(...) (or {', '.join(missing)})"
        )
    return RobustLawSettings(**old_fields)


def _check_given_settings(settings, robot: Robot, Ts, **gains) -> None:
    """Refuse settings given with gains of their own, for another robot or another period."""
    if not isinstance(settings, RobustLawSettings):
        raise SettingsError(f"settings must be RobustLawSettings, got {settings!r}")
    given = [f"{k}=..." for k, v in gains.items() if v is not None and v is not False]
    if given:
        raise SettingsError(f"give settings=... or {', '.join(given)}, not both")
    if settings.nv != robot.nv:
        raise SettingsError(f"settings are for {settings.nv} joints; '{robot.name}' has {robot.nv}")
    if Ts is not None and Ts != settings.Ts:
        raise SettingsError(f"Ts = {Ts:g} s differs from the settings' Ts = {settings.Ts:g} s")


__getattr__ = _deprecations.old_attribute(__name__, "ArmScenario", Scenario, key="scenario-type")


def torque_scale(robot: Robot, q: np.ndarray | None = None) -> np.ndarray:
    """Per-joint torque scale ``|G(q)| + diag M(q) · 10 rad/s²`` of the nominal model [N·m]."""
    q = robot.home() if q is None else q
    model = robot.model
    data = model.createData()
    M = pin.crba(model, data, q)
    gravity = pin.computeGeneralizedGravity(model, data, q)
    return np.abs(gravity) + np.diag(M) * REFERENCE_ACCELERATION


def holding_torque(plant: Plant, q: np.ndarray) -> np.ndarray:
    """Torque the scenario's true plant needs to hold ``q`` still [N·m], ``(nv,)``.

    ``|G_true(q)|``: the gravity of the heavier plant alone. A joint whose effort limit
    is below it cannot even hold the pose, let alone reject the scenario's disturbance
    and friction (those come on top, but with signs and phases that vary, so they are
    not counted: an arm that holds its pose may still track).
    """
    model = plant.model
    return np.abs(pin.computeGeneralizedGravity(model, model.createData(), q))


def _check_torque_budget(robot: Robot, model: pin.Model, q: np.ndarray, mass_scale=None) -> None:
    """:class:`~lumptrack.errors.TorqueBudgetError` when a joint cannot hold the start pose.

    ``model`` is the true plant's (its gravity is :func:`holding_torque`).
    """
    limits = np.asarray(robot.effort_limits, dtype=float)
    need = np.abs(pin.computeGeneralizedGravity(model, model.createData(), q))
    over = np.where(np.isfinite(limits) & (limits > 0), need / limits, 0.0)
    k = int(np.argmax(over))
    if over[k] <= 1.0:
        return
    name = robot.joint_names[k]
    theta = robot.joint_coordinates(q)
    search = _search_holdable(robot, model, theta)
    if search.holds:
        where = (
            f"the pose {np.round(search.theta, 3).tolist()} (found by the scenario's own "
            "search when home= is not given) is one every joint holds"
        )
    else:
        where = "no pose the scenario's search reached is one every joint holds"
    raise TorqueBudgetError(
        f"robot '{robot.name}': joint '{name}' needs {need[k]:.3g} N·m to hold the start pose "
        f"{np.round(theta, 3).tolist()} against the gravity of the scenario's heavier plant, "
        f"but its effort limit is {limits[k]:.3g} N·m ({over[k]:.2g}×): the arm cannot track "
        f"here; {where}; give a start pose where it carries less (home=...), "
        f"{_lighter_plant(mass_scale, over[k])} or check_torque=False to build the scenario "
        "anyway",
        joint=name, need=float(need[k]), limit=float(limits[k]),
    )  # fmt: skip


def _lighter_plant(mass_scale, over: float) -> str:
    """The mass_scale remedy: gravity is proportional to a uniform mass scale.

    The bound puts gravity at :data:`~lumptrack.studies.holding.HOLD_TARGET` of the limit,
    leaving the rest for the reference's swing.
    """
    if isinstance(mass_scale, (int, float)) and np.isfinite(over) and over > 0:
        bound = HOLD_TARGET * float(mass_scale) / over
        return f"a lighter plant (mass_scale ≤ {bound:.3g}, gravity at half the limit)"
    return "a lighter plant (mass_scale=...)"


def _search_holdable(robot: Robot, model: pin.Model, theta: np.ndarray):
    """:func:`~lumptrack.studies.holding.holdable_pose` with the scenario's pose rules."""
    return holdable_pose(
        robot, model, theta, room=LIMIT_ROOM,
        condition=lambda pose: pose_condition(robot, pose), condition_floor=SINGULAR_CONDITION,
    )  # fmt: skip


def holdable_start_pose(
    robot: Robot, model: pin.Model, theta: np.ndarray, *, mass_scale=None, warn: bool = True
) -> np.ndarray:
    """The start pose θ, or one the joints can hold against ``model``'s gravity [rad or m].

    Where a joint's effort limit is below the gravity torque it carries at θ, the joint
    box is searched (:func:`~lumptrack.studies.holding.holdable_pose`: from θ, the home,
    the zero pose and the limits' mid-points, keeping the room to the limits and a
    Jacobian condition of at least :data:`SINGULAR_CONDITION`) for a pose where gravity
    is at most half of every limit, else as far below the limits as it gets, with a
    :class:`~lumptrack.errors.StartPoseWarning` naming both poses.

    Args:
        robot: The nominal robot.
        model: The true plant's model (the gravity the joints hold).
        theta: The start pose [rad or m], ``(nv,)``.
        mass_scale: The scenario's mass scale (for the remedy of the refusal).
        warn: Warn when the pose is moved.

    Raises:
        TorqueBudgetError: No pose the search reaches is one every joint holds (the message
            names the joint, its need and limit, and what would make it hold).
    """
    theta = np.asarray(theta, dtype=float)
    ratios = holding_ratios(robot, model, theta)
    if np.max(ratios, initial=0.0) <= 1.0:
        return theta
    search = _search_holdable(robot, model, theta)
    if not search.holds:
        k = search.joint
        limit = float(robot.effort_limits[k])
        name = robot.joint_names[k]
        raise TorqueBudgetError(
            f"robot '{robot.name}': no pose the search reached is one every joint holds "
            f"against the gravity of the scenario's heavier plant: at the start pose "
            f"{np.round(theta, 3).tolist()} joint '{robot.joint_names[search.start_joint]}' "
            f"needs {search.start_ratio:.2g}× its effort limit, and at the best pose found, "
            f"{np.round(search.theta, 3).tolist()}, joint '{name}' still needs "
            f"{search.ratio * limit:.3g} N·m, over its effort limit {limit:.3g} N·m "
            f"({search.ratio:.2g}×): give "
            f"{_lighter_plant(mass_scale, search.ratio)}, a start pose you know it holds "
            "(home=...), or check_torque=False to build the scenario anyway",
            joint=name, need=float(search.ratio * limit), limit=limit,
        )  # fmt: skip
    if warn:
        k = search.start_joint
        warnings.warn(
            f"robot '{robot.name}': joint '{robot.joint_names[k]}' cannot hold the start pose "
            f"{np.round(theta, 3).tolist()} (gravity of the scenario's heavier plant "
            f"{search.start_ratio:.2g}× its effort limit); the scenario starts from "
            f"{np.round(search.theta, 3).tolist()} (largest share of an effort limit "
            f"{search.ratio:.2g}, joint '{robot.joint_names[search.joint]}'), the pose "
            f"nearest it of those the search found holdable; give home=... to choose another",
            StartPoseWarning,
            stacklevel=3,
        )
    return search.theta


def _scenario_reference(robot: Robot, kind: str, amp: np.ndarray, center: np.ndarray,
                        duration: float, phases: np.ndarray) -> Reference:  # fmt: skip
    """The scenario's reference of amplitude ``amp`` [rad or m] about ``center``."""
    if kind == "duffing":
        return DuffingJointReference(
            robot,
            amplitude=amp,
            duration=duration,
            time_scale=DUFFING_TIME_SCALE,
            center=center,
        )
    room = np.minimum(center - robot.lower_limits, robot.upper_limits - center)
    amp = np.minimum(amp, 0.45 * room)  # two components, each below half the room
    nv = robot.nv
    return SinusoidalJointReference(
        robot,
        np.stack([0.6 * amp, 0.4 * amp]),
        np.stack([np.full(nv, 1.3), np.full(nv, 2.9)]),
        phases=np.stack([phases, 2 * phases]),
        center=center,
    )


def _budgeted_scale(robot: Robot, scale: np.ndarray) -> np.ndarray:
    """The torque scale, sized to the actuator where it exceeds the joint's effort limit.

    The scenario's uncertainty (disturbance and friction) is scaled to the joint's torque
    scale; a joint whose effort limit is below that scale could not reject it even at
    rest. Its scale becomes :data:`~lumptrack.studies.holding.HOLD_TARGET` of its limit
    (the uncertainty then takes :data:`UNCERTAINTY_SHARE` of that), with a
    :class:`~lumptrack.errors.TorqueLimitWarning` naming the joints.
    """
    limits = np.asarray(robot.effort_limits, dtype=float)
    over = np.isfinite(limits) & (limits > 0) & (scale > limits)
    if not np.any(over):
        return scale
    names = [robot.joint_names[k] for k in np.flatnonzero(over)]
    warnings.warn(
        f"robot '{robot.name}': the scenario's torque scale of joints {names} "
        f"({np.round(scale[over], 3).tolist()} N·m) exceeds their effort limits "
        f"({np.round(limits[over], 3).tolist()} N·m); their disturbance and friction are "
        f"sized to {HOLD_TARGET:g} of the limit instead; give check_torque=False to keep them",
        TorqueLimitWarning,
        stacklevel=3,
    )
    return np.where(over, HOLD_TARGET * limits, scale)


def _holdable_reference(robot: Robot, model: pin.Model, path: Reference, kind: str,
                        amp: np.ndarray, center: np.ndarray, duration: float,
                        phases: np.ndarray, extra: np.ndarray) -> Reference:  # fmt: skip
    """The reference, its amplitude shrunk (with a warning) until every joint can follow it.

    The torque the true plant needs to follow the whole reference (its samples over
    10 s: gravity, inertia and Coriolis by RNEA) plus ``extra`` (the bound of the
    scenario's disturbance and friction [N·m]) is kept within every effort limit by the
    largest factor of :data:`~lumptrack.studies.holding.AMPLITUDE_FACTORS` that does it;
    when even the smallest does not, the reference is left as it is and the warning says
    so (the run then saturates). Returns the reference and the factor kept.
    """
    ratio, joint = reference_holding_ratio(robot, model, path, extra)
    if ratio <= 1.0:
        return path, 1.0

    def build(factor: float) -> Reference:
        return _scenario_reference(robot, kind, factor * amp, center, duration, phases)

    factor, smaller, new_ratio, new_joint = holdable_amplitude(robot, model, build, extra)
    name = robot.joint_names[joint]
    if new_ratio > 1.0:
        warnings.warn(
            f"robot '{robot.name}': joint '{name}' cannot follow the reference about the start "
            f"pose with the scenario's disturbance and friction (up to {ratio:.2g}× its "
            f"effort limit), and not even at "
            f"{factor:g} of its amplitude (joint '{robot.joint_names[new_joint]}' "
            f"{new_ratio:.2g}×): the reference is kept and its runs will saturate; give "
            "home=... where the arm carries less or a lighter plant (mass_scale=...)",
            TorqueLimitWarning,
            stacklevel=3,
        )
        return path, 1.0
    warnings.warn(
        f"robot '{robot.name}': joint '{name}' cannot follow the reference about the start pose "
        f"with the scenario's disturbance and friction (up to {ratio:.2g}× its effort "
        f"limit): its amplitude is reduced to "
        f"{factor:g} of the one asked for (largest share of a limit {new_ratio:.2g}); give "
        "check_torque=False to keep the full amplitude",
        TorqueLimitWarning,
        stacklevel=3,
    )
    return smaller, factor


TUNING_SHRINK = (0.5, 0.25)
"""Factors on the reference's amplitude the scenario retries the tuner with when it refuses."""


def _tune_or_shrink(robot: Robot, path: Reference, kind: str, amp: np.ndarray,
                    center: np.ndarray, duration: float, phases: np.ndarray,
                    Ts: float):  # fmt: skip
    """The tuner's settings for the reference, shrinking its amplitude while the tuner refuses.

    A constant A_e has to cover how much M⁻¹ varies over the task's region (near a
    three-axis shoulder's alignment it varies tenfold within a few tenths of a radian):
    the tuner's remedy "shrink the region" is taken with the amplitude factors of
    :data:`TUNING_SHRINK`, with a warning; the last refusal is raised when none tunes.
    """
    from lumptrack.control.tuner import tune
    from lumptrack.errors import LumptrackWarning, TuningError

    try:
        return tune(robot, path, Ts=Ts), path
    except TuningError as refusal:
        first = refusal
    for factor in TUNING_SHRINK:
        smaller = _scenario_reference(robot, kind, factor * amp, center, duration, phases)
        try:
            tuning = tune(robot, smaller, Ts=Ts)
        except TuningError:
            continue
        warnings.warn(
            f"robot '{robot.name}': the tuner finds no stable choice on the scenario's "
            f"reference ({first}); the reference's amplitude is reduced to {factor:g} of the "
            "one asked for, where it does: give lam= and omega_c= to keep it",
            LumptrackWarning,
            stacklevel=3,
        )
        return tuning, smaller
    raise first


def arm_tracking_scenario(
    robot: Robot,
    *,
    mass_scale: float = 1.2,
    lam: float | None = None,
    omega_c: float | None = None,
    Ts: float | None = None,
    substeps: int = 2,
    amplitude: float = 0.3,
    reference: str = "sinusoid",
    duration: float = 60.0,
    friction_scale: float = 1.0,
    mass_error=_UNSET,
    tuned: bool | None = None,
    home=None,
    check_torque: bool = True,
    settings: RobustLawSettings | None = None,
) -> Scenario:
    """The standard joint-space tracking experiment for any arm (see module docstring).

    Args:
        robot: The nominal robot.
        mass_scale: True masses and inertias relative to the nominal (1.2: 20 % heavier).
        lam: Estimator gain λ [rad/s], all joints (default the tuner's; 400 when not tuned).
        omega_c: Tracking bandwidth ω_c [rad/s] (K1 = ω_c², K2 = 2 ω_c; default the
            tuner's; 10 when not tuned).
        Ts: Control period [s]; default ``settings.Ts`` with settings, else 1 ms.
        substeps: Plant RK4 steps per period.
        amplitude: Reference amplitude of revolute joints [rad].
        reference: ``"sinusoid"`` or ``"duffing"`` (see module docstring).
        duration: Horizon the Duffing reference is built for [s].
        friction_scale: Factor on every friction coefficient of the true plant (≥ 0).
        mass_error: Deprecated: ``mass_scale = 1 + mass_error``.
        tuned: Take A_e, λ and ω_c from :func:`lumptrack.tune` for this reference and
            period (a λ or ω_c given overrides the tuner's, with the nominal diagonal A_e
            kept only when both are given). Default ``None``: tuned unless both λ and
            ω_c are given; ``False``: the fixed settings (nominal diagonal A_e, λ = 400,
            ω_c = 10 for what is not given) without running the tuner.
        home: Start pose θ [rad or m], ``(nv,)``; default :func:`start_pose` (the home
            pose unless it is singular or at a limit), moved by :func:`holdable_start_pose`
            where a joint cannot hold it.
        check_torque: Keep the start pose and the reference within what the effort
            limits hold against gravity (:func:`holding_torque`): search a holdable start
            pose, shrink the amplitude, refuse an arm that holds no pose; ``False``
            builds the scenario as asked (its runs then saturate).
        settings: The robust law's settings to use as they are
            (:class:`RobustLawSettings`, e.g. ``tune(...).settings`` or a saved result's):
            no tuner, and no ``lam``, ``omega_c`` or ``tuned=True`` with them; ``Ts``, if
            given, must be theirs.

    Raises:
        TorqueBudgetError: A joint's effort limit is below the true plant's gravity
            torque at the start pose given (``home=``), or at every pose the search
            reaches (the arm cannot hold them).
        TuningError: Tuned, and no stable choice on the reference's region (the message
            names the joint and configuration; give ``lam`` and ``omega_c``, or
            ``tuned=False``, to run with fixed gains anyway).
        SettingsError: A bad setting.
    """
    if mass_error is not _UNSET:
        deprecated("arm_tracking_scenario(mass_error=e) is now arm_tracking_scenario("
                   "mass_scale=1 + e)")  # fmt: skip
        mass_scale = 1.0 + float(mass_error)
    if reference not in REFERENCES:
        raise SettingsError(f"reference must be one of {REFERENCES}, got {reference!r}")
    if not (np.isfinite(friction_scale) and friction_scale >= 0):
        raise SettingsError(f"friction_scale must be finite and ≥ 0, got {friction_scale}")
    true_model = perturbed_model(robot, mass_scale=mass_scale)
    if home is None:
        theta_home = start_pose(robot)
        if check_torque:
            theta_home = holdable_start_pose(robot, true_model, theta_home, mass_scale=mass_scale)
    else:
        theta_home = robot.check_velocity_vector(home, "home")
    q_home = robot.configuration(theta_home)
    if check_torque:
        _check_torque_budget(robot, true_model, q_home, mass_scale)
    model = robot.model
    M = pin.crba(model, model.createData(), q_home)
    scale = torque_scale(robot, q_home)
    if check_torque:
        scale = _budgeted_scale(robot, scale)
    nv = robot.nv
    friction = JointFriction(
        viscous=friction_scale * 2.0 * np.diag(M),
        coulomb=friction_scale * 0.1 * scale,
        coulomb_sharpness=PAPER_OMEGA1,
        stribeck=friction_scale * 0.1 * scale,
        stribeck_sharpness=PAPER_OMEGA2,
    )
    phases = np.linspace(0.0, np.pi, nv, endpoint=False)
    disturbance = SinusoidalDisturbance(amplitude=0.5 * scale, frequency=1.0, phase=phases)
    plant = Plant(
        robot,
        model=true_model,
        friction=friction,
        disturbance=disturbance,
        substeps=substeps,
    )
    prismatic = np.array([j.kind == "prismatic" for j in robot.joints])
    amp = np.where(prismatic, 0.02, amplitude)
    path = _scenario_reference(robot, reference, amp, theta_home, duration, phases)
    if check_torque:
        path, factor = _holdable_reference(robot, true_model, path, reference, amp, theta_home,
                                           duration, phases, UNCERTAINTY_SHARE * scale)  # fmt: skip
        amp = factor * amp
    if settings is not None:
        _check_given_settings(settings, robot, Ts, lam=lam, omega_c=omega_c, tuned=tuned)
        return Scenario(robot=robot, plant=plant, reference=path, settings=settings,
                        home=theta_home)  # fmt: skip
    Ts = 1e-3 if Ts is None else Ts
    A_e, tuning = nominal_diagonal_A_e(model, q_home), None
    if tuned is None:
        tuned = lam is None or omega_c is None
    if tuned:
        tuning, path = _tune_or_shrink(robot, path, reference, amp, theta_home, duration,
                                       phases, Ts)  # fmt: skip
        if lam is None or omega_c is None:
            A_e = tuning.A_e
        lam = tuning.lam if lam is None else lam
        omega_c = tuning.omega_c if omega_c is None else omega_c
    settings = RobustLawSettings(
        A_e=A_e,
        estimator_gains=EstimatorGains(400.0 if lam is None else lam),
        tracking_gains=TrackingGains.from_bandwidth(10.0 if omega_c is None else omega_c),
        Ts=Ts,
    )
    return Scenario(
        robot=robot, plant=plant, reference=path, settings=settings, home=theta_home,
        tuning=tuning,
    )  # fmt: skip
