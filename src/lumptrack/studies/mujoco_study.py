"""The robustness claim on a foreign plant: the same controllers on MuJoCo.

Every experiment here is one of lumptrack's own (the robot matrix's arm scenario, the
paper's RR scenario) with the true plant replaced by a :class:`~lumptrack.sim.mujoco_plant.
MujocoPlant` that has the drive effects MuJoCo models and lumptrack's plant does not. The
controllers are unchanged: the robust law keeps A_e = diag(M⁻¹) of the *nominal*
Pinocchio model, computed torque uses the nominal model, and the η̂ = 0 ablation is the
robust law without the cancellation.

The drive effects (:func:`drive_effects`), and why:

- *armature* ``0.5 · M_ii(q*)`` of the nominal model at the design pose q*: a geared
  joint's reflected rotor inertia ``J_m N²`` is of the order of the link inertia it
  moves (a harmonic-drive joint of a UR5 or Panda: ``J_m ≈ 1e-5 kg·m²``, ``N ≈ 100``,
  ``J_m N² ≈ 0.1 kg·m²``, MuJoCo Menagerie's value, against diagonal inertias from
  0.01 to 3 kg·m²). Half the joint's own inertia gives every arm, from the SO-101's
  wrist to the UR10's shoulder, the same relative change; it is never in A_e, so the
  controller's gain is wrong by it on top of the mass error;
- *damping* the lumptrack scenario's viscous coefficient (a speed decay of 2 1/s, or the
  paper's 0.45 N·m·s/rad);
- *frictionloss* the scenario's Coulomb plus Stribeck magnitude (the breakaway torque),
  as MuJoCo's dry-friction constraint: a true stick-slip friction, where lumptrack's
  plant has smooth tanh terms (the paper's literal reading is nearly viscous);
- *joint-limit constraints* on (the references stay inside the limits; the constraint
  acts only if the arm overshoots);
- the scenario's mass error and disturbances unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from lumptrack.control.controllers import ComputedTorqueController, RobustTrackingController
from lumptrack.errors import SettingsError
from lumptrack.model.robots import Robot
from lumptrack.sim.metrics import tracking_metrics
from lumptrack.sim.simulate import SimulationResult, simulate

ARMATURE_RATIO = 0.5
"""Armature as a fraction of the joint's nominal inertia M_ii at the design pose."""

CONTROLLERS = ("robust", "no_eta", "computed_torque")
"""The controllers of the robustness table, in column order."""


@dataclass(frozen=True)
class DriveEffects:
    """Per-joint drive effects of a MuJoCo plant.

    Attributes:
        armature: Reflected rotor inertia [kg·m²], ``(nv,)``.
        damping: Viscous damping [N·m·s/rad], ``(nv,)``.
        frictionloss: Dry friction [N·m], ``(nv,)``.
        joint_limits: Joint-limit constraints on.
    """

    armature: np.ndarray
    damping: np.ndarray
    frictionloss: np.ndarray
    joint_limits: bool = True

    def options(self) -> dict:
        """Keyword arguments of :class:`~lumptrack.sim.mujoco_plant.MujocoPlant`."""
        return {
            "armature": self.armature,
            "damping": self.damping,
            "frictionloss": self.frictionloss,
            "joint_limits": self.joint_limits,
        }


def drive_effects(
    robot: Robot,
    friction,
    *,
    q: np.ndarray | None = None,
    armature_ratio: float = ARMATURE_RATIO,
    joint_limits: bool = True,
) -> DriveEffects:
    """The drive effects of the module docstring for a robot and its plant's friction.

    Args:
        robot: The nominal robot.
        friction: The lumptrack plant's :class:`~lumptrack.sim.friction.JointFriction`:
            its viscous term becomes damping, Coulomb plus Stribeck the frictionloss.
        q: Design pose of the armature; default home.
        armature_ratio: Armature / M_ii(q), ≥ 0.
        joint_limits: Joint-limit constraints on.
    """
    if not (np.isfinite(armature_ratio) and armature_ratio >= 0):
        raise SettingsError(f"armature_ratio must be finite and ≥ 0, got {armature_ratio}")
    q = robot.home() if q is None else q
    M = pin.crba(robot.model, robot.model.createData(), q)
    friction = friction.for_joints(robot.nv)
    return DriveEffects(
        armature=armature_ratio * np.diag(M).copy(),
        damping=friction.viscous.copy(),
        frictionloss=(friction.coulomb + friction.stribeck).copy(),
        joint_limits=joint_limits,
    )


EFFECTS = ("armature", "damping", "frictionloss", "joint_limits")
"""The drive effects a twin can be restricted to, one at a time (``only=``)."""


def mujoco_arm_plant(
    scenario,
    *,
    armature_ratio: float = ARMATURE_RATIO,
    joint_limits: bool = True,
    only: str | None = None,
):
    """The MuJoCo twin of an :class:`~lumptrack.studies.scenarios.ArmScenario`'s plant.

    Args:
        scenario: The arm scenario (its mass error and disturbance are kept).
        armature_ratio: See :func:`drive_effects`.
        joint_limits: Joint-limit constraints on.
        only: Keep one of :data:`EFFECTS` and drop the others (to tell which one
            matters); default all.
    """
    plant = scenario.plant
    effects = drive_effects(
        scenario.robot, plant.friction, armature_ratio=armature_ratio, joint_limits=joint_limits
    )
    if only is not None:
        if only not in EFFECTS:
            raise SettingsError(f"only must be one of {EFFECTS}, got {only!r}")
        zero = np.zeros(scenario.robot.nv)
        effects = DriveEffects(
            armature=effects.armature if only == "armature" else zero,
            damping=effects.damping if only == "damping" else zero,
            frictionloss=effects.frictionloss if only == "frictionloss" else zero,
            joint_limits=only == "joint_limits",
        )
    return _twin(scenario.robot, plant, effects)


def _twin(robot, plant, effects: DriveEffects):
    """The MuJoCo twin of ``plant``, with ``effects`` in place of its friction.

    The true model, disturbance, torque limits, substeps and model changes are kept.
    """
    from lumptrack.sim.mujoco_plant import MujocoPlant

    return MujocoPlant(
        robot,
        model=plant.model,
        disturbance=plant.disturbance,
        torque_limits=plant.torque_limits,
        substeps=plant.substeps,
        changes=plant.changes,
        **effects.options(),
    )


def arm_controller(scenario, which: str):
    """One of :data:`CONTROLLERS` for an arm scenario, from the nominal model only."""
    robot = scenario.robot
    if which == "computed_torque":
        return ComputedTorqueController(
            robot, tracking_gains=scenario.tracking_gains, Ts=scenario.Ts
        )
    if which not in CONTROLLERS:
        raise SettingsError(f"controller must be one of {CONTROLLERS}, got {which!r}")
    return RobustTrackingController(
        robot,
        A_e=scenario.A_e,
        estimator_gains=scenario.estimator_gains,
        tracking_gains=scenario.tracking_gains,
        Ts=scenario.Ts,
        use_eta=which == "robust",
        name=which,
    )


def run_arm_on_mujoco(case) -> dict[str, float]:
    """A sweep runner (:func:`~lumptrack.studies.sweep.run_sweep`): one arm case.

    Parameters understood: ``engine`` (``"mujoco"`` default, or ``"pinocchio"``),
    ``controller`` (one of :data:`CONTROLLERS`, default robust), ``armature_ratio``,
    ``joint_limits``, ``only`` (one of :data:`EFFECTS`), ``duration`` [s] (default 3),
    ``transient`` [s] (default 1) and ``reference`` (default ``"duffing"``).

    Returns:
        ``rms_joint_error`` (worst joint) [rad or m], ``rms_ee_error`` [m],
        ``max_ee_error`` [m] and ``peak_torque`` (worst joint) [N·m].
    """
    from lumptrack.model.robots import load_robot
    from lumptrack.studies.scenarios import arm_tracking_scenario

    params = dict(case.params)
    known = {"engine", "controller", "armature_ratio", "joint_limits", "only", "duration",
             "transient", "reference"}  # fmt: skip
    unknown = set(params) - known
    if unknown:
        raise SettingsError(f"unknown case parameters {sorted(unknown)}; known: {sorted(known)}")
    duration = float(params.get("duration", 3.0))
    robot = load_robot(case.robot)
    sc = arm_tracking_scenario(
        robot, reference=str(params.get("reference", "duffing")), duration=duration
    )
    engine = params.get("engine", "mujoco")
    if engine == "mujoco":
        plant = mujoco_arm_plant(
            sc,
            armature_ratio=float(params.get("armature_ratio", ARMATURE_RATIO)),
            joint_limits=bool(params.get("joint_limits", True)),
            only=params.get("only"),
        )
    elif engine == "pinocchio":
        plant = sc.plant
    else:
        raise SettingsError(f"engine must be 'mujoco' or 'pinocchio', got {engine!r}")
    controller = arm_controller(sc, str(params.get("controller", "robust")))
    result = simulate(plant, controller, sc.reference, duration=duration, A_e=sc.A_e)
    m = tracking_metrics(result, robot, transient=float(params.get("transient", 1.0)))
    return {
        "rms_joint_error": float(m.rms_joint_error.max()),
        "rms_ee_error": m.rms_ee_error,
        "max_ee_error": m.max_ee_error,
        "peak_torque": float(m.peak_torque.max()),
    }


# -- the paper's RR case -----------------------------------------------------------------------


def mujoco_paper_plant(scenario, *, armature_ratio: float = ARMATURE_RATIO, joint_limits=True):
    """The MuJoCo twin of the paper scenario's plant.

    The same rigid body, disturbances and payload changes, with MuJoCo's drive effects in
    place of the paper's friction model.
    """
    from lumptrack.model.rr_arm import PAPER_RR, inverse_kinematics
    from lumptrack.references.rr_reference import DEFAULT_CENTER

    plant = scenario.plant
    q_mid = inverse_kinematics(np.asarray(DEFAULT_CENTER), PAPER_RR, elbow=scenario.reference.elbow)
    effects = drive_effects(
        scenario.robot,
        plant.friction,
        q=q_mid,
        armature_ratio=armature_ratio,
        joint_limits=joint_limits,
    )
    return _twin(scenario.robot, plant, effects)


def paper_controller(scenario, which: str):
    """One of :data:`CONTROLLERS` for the paper scenario (computed torque: nominal URDF)."""
    if which == "computed_torque":
        return ComputedTorqueController(
            scenario.robot, tracking_gains=scenario.tracking_gains, Ts=scenario.Ts
        )
    if which == "no_eta":
        return scenario.robust(use_eta=False, name="no_eta")
    if which == "robust":
        return scenario.robust()
    raise SettingsError(f"controller must be one of {CONTROLLERS}, got {which!r}")


def paper_on_both_engines(
    scenario, *, duration: float, controllers=CONTROLLERS, armature_ratio=ARMATURE_RATIO
) -> dict[str, dict[str, SimulationResult]]:
    """Each controller on the Pinocchio paper plant and on its MuJoCo twin.

    Returns:
        ``{"pinocchio": {controller: result}, "mujoco": {controller: result}}``.
    """
    twin = mujoco_paper_plant(scenario, armature_ratio=armature_ratio)
    out: dict[str, dict[str, SimulationResult]] = {"pinocchio": {}, "mujoco": {}}
    for which in controllers:
        for engine, plant in (("pinocchio", scenario.plant), ("mujoco", twin)):
            out[engine][which] = scenario.run(
                paper_controller(scenario, which), duration=duration, plant=plant
            )
    return out


# -- the two engines cross-checked -------------------------------------------------------------


def dynamics_agreement(robot: Robot, plant, *, states: int = 20, seed: int = 7):
    """Worst relative mismatch of M(q) and of C(q, q̇)q̇ + G(q), MuJoCo against Pinocchio.

    Args:
        robot: The robot (Pinocchio's nominal model).
        plant: A :class:`~lumptrack.sim.mujoco_plant.MujocoPlant` of it without armature.
        states: Random states: joint angles uniform in ±π, velocities normal, 2 rad/s.
        seed: Seed of the draw.

    Returns:
        ``(worst_M, worst_bias)``, each ``max |MuJoCo − Pinocchio| / max |Pinocchio|``
        over the states.
    """
    data = robot.model.createData()
    rng = np.random.default_rng(seed)
    worst_M = worst_b = 0.0
    for _ in range(states):
        q = robot.configuration(rng.uniform(-np.pi, np.pi, robot.nv))
        v = rng.normal(scale=2.0, size=robot.nv)
        M = pin.crba(robot.model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        b = pin.rnea(robot.model, data, q, v, np.zeros(robot.nv))
        worst_M = max(worst_M, np.abs(plant.mass_matrix(q) - M).max() / np.abs(M).max())
        worst_b = max(worst_b, np.abs(plant.bias_forces(q, v) - b).max() / np.abs(b).max())
    return worst_M, worst_b


def trajectory_agreement(robot: Robot, plant, *, duration: float = 2.0, Ts: float = 1e-3):
    """Largest joint-angle gap [rad] between the engines replaying one torque sequence.

    The sequence is recorded from an inverse-dynamics PD loop on lumptrack's Pinocchio
    plant around a moving reference (so the arm does not fall chaotically, which would
    amplify rounding), then both engines integrate it open loop with RK4, one step per
    period, friction off.

    Args:
        robot: The robot.
        plant: A :class:`~lumptrack.sim.mujoco_plant.MujocoPlant` of it, friction and
            armature off, one substep per period.
        duration: [s].
        Ts: Period and RK4 step [s].
    """
    from lumptrack.sim.plant import Plant

    reference_plant = Plant(robot, substeps=1, torque_limits=np.inf)
    data = robot.model.createData()
    w = 1.0 + 2.0 * np.arange(1, robot.nv + 1) / robot.nv
    q = robot.home()
    v = 0.3 * w
    q_mj, v_mj = q.copy(), v.copy()
    worst = 0.0
    for k in range(int(round(duration / Ts))):
        t = k * Ts
        theta = robot.home_theta + 0.3 * np.sin(w * t)
        e = pin.difference(robot.model, q, robot.configuration(theta))
        a = -0.3 * w**2 * np.sin(w * t) + 400.0 * e + 40.0 * (0.3 * w * np.cos(w * t) - v)
        tau = pin.rnea(robot.model, data, q, v, a)
        q, v, _ = reference_plant.step(t, q, v, tau, Ts)
        q_mj, v_mj, _ = plant.step(t, q_mj, v_mj, tau, Ts)
        worst = max(worst, float(np.abs(pin.difference(robot.model, q, q_mj)).max()))
    return worst
