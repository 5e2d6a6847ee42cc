"""Settings of the ROS 2 controller and of the simulated robot, from YAML and parameters.

Both nodes take their settings three ways, later ones winning: the defaults here, a
YAML file (``--params FILE``: either a flat mapping of the names below, or the ROS
parameter-file form ``node_name: {ros__parameters: {...}}``), and ROS parameters of the
same names (``--ros-args -p lam:=150.0``). Every value is checked when the node is
configured; a wrong one is a :class:`~lumptrack.errors.SettingsError` naming it.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

from lumptrack.errors import SettingsError

REFERENCES = ("builtin", "topic")
OPTIONAL_NUMBERS = ("lam", "omega_c")
"""Settings that are numbers or unset (``None``)."""
TAKEOVER_VELOCITIES = ("measured", "estimate")
LIMIT_SETTINGS = ("torque_limits", "rate_limits", "monitor_following_error", "monitor_eta_estimate")
"""Settings that are lists of bounds per joint, or ``off``."""
OFF = ("off",)
"""A limit setting that is switched off (YAML's ``off`` reads as false: both mean it)."""
AFTER_GAP = ("update", "activate")
PLANTS = ("pinocchio", "mujoco")
"""Engines of the simulated robot: lumptrack's ``Plant`` or the ``MujocoPlant`` twin."""


@dataclass(frozen=True)
class ControllerSettings:
    """What the controller node needs.

    Attributes:
        robot: Registry name or URDF path.
        joints: Joint names in the order of the effort controller's command vector;
            empty: the robot's order. Each of the robot's joints exactly once.
        controller_name: Name of the ros2_control effort group controller: commands go
            to ``/<controller_name>/commands``.
        joint_states_topic: Where ``sensor_msgs/JointState`` comes from.
        Ts: Nominal control period [s]: the rate at which joint states arrive.
        A_e: With ``lam`` and ``omega_c`` given: ``"nominal"`` (diag M⁻¹ at home of the
            URDF; the default), ``"tune"`` (the certified proposal of
            :func:`~lumptrack.control.tuning.propose_diagonal_A_e`), or numbers: ``nv``
            diagonal entries or an ``nv × nv`` matrix [1/(kg·m²)]. Unset with the gains
            unset: the tuner's.
        lam: Estimator gain λ [rad/s]. Unset (and ``omega_c`` unset): λ, ω_c and A_e are
            :func:`lumptrack.tune`'s for the robot, the reference (its region, or the
            whole joint space for ``reference: topic``) and ``Ts``, certified.
        omega_c: Tracking bandwidth ω_c [rad/s] (K1 = ω_c², K2 = 2 ω_c); give it with
            ``lam``, or leave both unset for the tuner's.
        torque_limits: Bound on each command [N·m], applied inside the law
            (:class:`~lumptrack.control.controllers.CommandLimits`): empty for the
            description's effort limits (a joint without one unbounded), ``off`` for
            none, or one number per joint (``.inf`` for none on that joint).
        rate_limits: Bound on each command's rate [N·m/s], applied inside the law before
            the torque bound: empty or ``off`` for none, one number for every joint, or
            one per joint. The drive's own rate limit, if it has one: a rate limit adds a
            lag the gains' certificate does not include.
        velocity_margin: Anti-peaking bound on ẑ2, as a factor on the velocity limits.
        eta_margin: Anti-peaking bound on η̂, as a factor on |A_e| τ_max (τ_max the
            torque limits, or the description's effort limits when they are ``off``).
        jump_margin: Sample guard: a jump faster than this factor times the velocity
            limit is a bad sample.
        max_consecutive: Sample guard: this many bad samples in a row trip the node.
        max_period_ratio: A measured period longer than this many ``Ts`` is a gap.
        monitor: Run the law's safety monitor
            (:class:`~lumptrack.control.controllers.SafetyMonitor`, from the description's
            limits and the ``monitor_*`` bounds below). Its trip goes to the status topic
            with its reason; the node then publishes the monitor's safe command (the
            applied torque decaying to zero) until it is activated again (the life
            cycle's *activate* re-arms it). A run of ``max_consecutive`` bad samples is
            then a trip too. Off: such a run stops the node's commands.
        monitor_reference_margin: The reference must stay within the joint limits
            widened by this [rad or m].
        monitor_position_margin: The sampled position must stay within the joint limits
            widened by this [rad or m]; negative for no position bound.
        monitor_velocity_margin: ``|ẑ2|`` must stay within this factor on the velocity
            limits (≥ 1); 0 for no bound.
        monitor_following_error: Bound on ``|y − q_r|`` [rad or m]: empty or ``off`` for
            none, one number for every joint, or one per joint.
        monitor_no_good_sample: Longest time without a good sample of a joint [s]; 0 for
            no bound (a stall longer than this trips the monitor).
        monitor_eta_estimate: Bound on ``|η̂|`` [rad/s²], as ``monitor_following_error``.
        monitor_decay: Time constant of the safe command's decay to zero [s] (0: zero at
            once).
        after_gap: After a gap: ``"update"`` (advance through it) or ``"activate"``
            (take over again from the new sample, bumplessly).
        reference: ``"topic"`` (a ``JointTrajectory`` on ``trajectory_topic``) or
            ``"builtin"`` (the standard sinusoid about the home pose of
            :func:`~lumptrack.studies.scenarios.arm_tracking_scenario`, from the take-over).
        amplitude: Amplitude of the built-in reference [rad].
        trajectory_topic: Topic of ``trajectory_msgs/JointTrajectory``; empty:
            ``/<controller_name>/joint_trajectory``.
        takeover_velocity: ``"measured"``: start ẑ2 at ``JointState.velocity``;
            ``"estimate"``: take over over two samples, from their difference.
        out: When set, the node writes its log as a result ``.npz`` there when it stops.
        state_subscribers: The take-over also waits until this many subscribers listen
            on the state topic (a recorder), so that a recording holds the run from its
            first update; default 0.
    """

    robot: str = "ur5"
    joints: tuple[str, ...] = ()
    controller_name: str = "effort_controller"
    joint_states_topic: str = "/joint_states"
    Ts: float = 0.005
    A_e: object = None
    lam: float | None = None
    omega_c: float | None = None
    torque_limits: tuple[float, ...] = ()
    rate_limits: tuple[float, ...] = ()
    velocity_margin: float = 1.5
    eta_margin: float = 1.0
    jump_margin: float = 2.0
    max_consecutive: int = 20
    max_period_ratio: float = 5.0
    monitor: bool = False
    monitor_reference_margin: float = 0.0
    monitor_position_margin: float = 0.05
    monitor_velocity_margin: float = 2.0
    monitor_following_error: tuple[float, ...] = ()
    monitor_no_good_sample: float = 0.0
    monitor_eta_estimate: tuple[float, ...] = ()
    monitor_decay: float = 0.05
    after_gap: str = "update"
    reference: str = "builtin"
    amplitude: float = 0.3
    trajectory_topic: str = ""
    takeover_velocity: str = "measured"
    out: str = ""
    state_subscribers: int = 0

    def __post_init__(self):
        _check_choice(self.reference, REFERENCES, "reference")
        _check_choice(self.takeover_velocity, TAKEOVER_VELOCITIES, "takeover_velocity")
        _check_choice(self.after_gap, AFTER_GAP, "after_gap")
        for name in ("Ts", "amplitude", "max_period_ratio"):
            _positive(getattr(self, name), name)
        for name in ("lam", "omega_c"):
            if getattr(self, name) is not None:
                _positive(getattr(self, name), name)
        if (self.lam is None) != (self.omega_c is None):
            given, unset = ("lam", "omega_c") if self.omega_c is None else ("omega_c", "lam")
            raise SettingsError(
                f"{given} is set but {unset} is not: give both (your own gains, with A_e "
                "'nominal' unless set) or neither (the tuner's λ, ω_c and A_e for Ts)"
            )
        if self.lam is None and self.A_e is not None:
            raise SettingsError(
                f"A_e is set ({self.A_e!r}) but lam and omega_c are not: the tuner chooses "
                "A_e with the gains; give lam and omega_c with your A_e, or unset A_e"
            )
        for name in LIMIT_SETTINGS:
            object.__setattr__(self, name, _limits(getattr(self, name), name))
        for name in ("velocity_margin", "jump_margin"):
            if not _positive(getattr(self, name), name) >= 1.0:
                raise SettingsError(f"{name} must be ≥ 1, got {getattr(self, name)}")
        _positive(self.eta_margin, "eta_margin")
        if not isinstance(self.monitor, bool | np.bool_):
            raise SettingsError(f"monitor must be true or false, got {self.monitor!r}")
        for name in ("monitor_reference_margin", "monitor_no_good_sample", "monitor_decay"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (np.isfinite(value) and value >= 0):
                raise SettingsError(f"{name} must be finite and ≥ 0, got {value!r}")
        if not np.isfinite(self.monitor_position_margin):
            raise SettingsError(
                f"monitor_position_margin must be finite (negative: no position bound), got "
                f"{self.monitor_position_margin!r}"
            )
        velocity = self.monitor_velocity_margin
        if not (np.isfinite(velocity) and (velocity == 0 or velocity >= 1)):
            raise SettingsError(
                f"monitor_velocity_margin must be ≥ 1 (0: no bound), got {velocity!r}"
            )
        for name in ("max_consecutive", "state_subscribers"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 0:
                raise SettingsError(f"{name} must be a whole number ≥ 0, got {value!r}")
        if not self.controller_name or "/" in self.controller_name.strip("/"):
            raise SettingsError(
                f"controller_name must be a plain name (the effort controller's), got "
                f"{self.controller_name!r}"
            )

    @property
    def command_topic(self) -> str:
        """``/<controller_name>/commands`` (ros2_control's forward command controller)."""
        return f"/{self.controller_name.strip('/')}/commands"

    @property
    def state_topic(self) -> str:
        """``/<controller_name>/lumptrack_state``: one row of numbers per update."""
        return f"/{self.controller_name.strip('/')}/lumptrack_state"

    @property
    def status_topic(self) -> str:
        """``/<controller_name>/lumptrack_status``: JSON events (take-over, trips, gaps)."""
        return f"/{self.controller_name.strip('/')}/lumptrack_status"

    @property
    def reference_topic(self) -> str:
        """The ``JointTrajectory`` topic."""
        return self.trajectory_topic or f"/{self.controller_name.strip('/')}/joint_trajectory"


@dataclass(frozen=True)
class SimSettings:
    """What the simulated robot node needs.

    Attributes:
        robot: Registry name or URDF path.
        plant: ``"pinocchio"`` (lumptrack's :class:`~lumptrack.sim.plant.Plant`) or
            ``"mujoco"`` (its MuJoCo twin,
            :func:`~lumptrack.studies.mujoco_study.mujoco_arm_plant`: the same true
            model, disturbance and torque limits, with the friction as MuJoCo's damping
            and dry friction and a rotor inertia; needs the ``mujoco`` extra).
        armature_ratio: With ``plant: mujoco``, the rotor inertia reflected through the
            gear, as a fraction of each joint's nominal M_ii at home (0 for none).
        rate: Joint-state publishing rate [Hz].
        controller_name: Commands are read from ``/<controller_name>/commands``.
        joint_states_topic: Where the joint states go.
        mass_scale: True masses relative to the URDF's (the controller does not know).
        friction_scale: Factor on the standard scenario's friction.
        amplitude: Amplitude of the standard reference [rad]: the arm starts at rest at
            its start, so the built-in reference of the controller begins where it is.
        latency: Delay before a received command is applied [s].
        drop_rate: Probability that a joint-state sample is not published.
        nan_at: Time of a burst of NaN positions [s] after the first command applied;
            negative for none.
        nan_samples: Samples in that burst.
        stall_at: Time at which publishing stalls [s] after the first command applied;
            negative for none.
        stall_duration: Length of the stall [s] (the plant runs on, holding the command).
        seed: Seed of the drops.
        lockstep: ``False``: the plant runs in wall-clock time. ``True``: after the
            first command, the plant advances exactly one period per sample and waits
            for the command that answers it (up to ``answer_timeout``), pacing no faster
            than the wall clock: the loop's timing is exact however loaded the machine
            is (rehearsals and tests; a real robot does not wait).
        answer_timeout: In lockstep, how long to wait for a command [s] before going
            on with the held one (and without waiting until the next command comes).
    """

    robot: str = "ur5"
    plant: str = "pinocchio"
    armature_ratio: float = 0.5
    rate: float = 200.0
    controller_name: str = "effort_controller"
    joint_states_topic: str = "/joint_states"
    mass_scale: float = 1.2
    friction_scale: float = 1.0
    amplitude: float = 0.3
    latency: float = 0.0
    drop_rate: float = 0.0
    nan_at: float = -1.0
    nan_samples: int = 10
    stall_at: float = -1.0
    stall_duration: float = 0.1
    seed: int = 0
    lockstep: bool = False
    answer_timeout: float = 1.0

    def __post_init__(self):
        _check_choice(self.plant, PLANTS, "plant")
        if not (np.isfinite(self.armature_ratio) and self.armature_ratio >= 0):
            raise SettingsError(f"armature_ratio must be ≥ 0, got {self.armature_ratio}")
        for name in ("rate", "mass_scale", "amplitude", "stall_duration", "answer_timeout"):
            _positive(getattr(self, name), name)
        if not (np.isfinite(self.latency) and self.latency >= 0):
            raise SettingsError(f"latency must be ≥ 0 [s], got {self.latency}")
        if not (0.0 <= self.drop_rate < 1.0):
            raise SettingsError(f"drop_rate must be in [0, 1), got {self.drop_rate}")
        if not (np.isfinite(self.friction_scale) and self.friction_scale >= 0):
            raise SettingsError(f"friction_scale must be ≥ 0, got {self.friction_scale}")
        if int(self.nan_samples) != self.nan_samples or self.nan_samples < 0:
            raise SettingsError(f"nan_samples must be a whole number ≥ 0, got {self.nan_samples}")

    @property
    def command_topic(self) -> str:
        """``/<controller_name>/commands``."""
        return f"/{self.controller_name.strip('/')}/commands"


def _check_choice(value, choices, name):
    if value not in choices:
        raise SettingsError(f"{name} must be one of {list(choices)}, got {value!r}")


def _positive(value, name) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise SettingsError(f"{name} must be a number, got {value!r}") from None
    if not (np.isfinite(number) and number > 0):
        raise SettingsError(f"{name} must be finite and > 0, got {value!r}")
    return number


def _limits(value, name) -> tuple:
    """A limit setting as a tuple: ``()`` (the default), :data:`OFF`, or numbers > 0."""
    if value is False or (isinstance(value, str) and value.strip().lower() in ("off", "none")):
        return OFF
    if isinstance(value, int | float) and not isinstance(value, bool):
        value = (value,)
    if isinstance(value, str):  # "1, 2" or "1 2" from a command line
        value = [part for part in value.replace(",", " ").split() if part]
    if not isinstance(value, tuple | list):
        raise SettingsError(
            f"{name} must be a list of numbers > 0 (.inf for none on a joint), empty, or off; "
            f"got {value!r}"
        )
    if tuple(str(x).strip().lower() for x in value) in (OFF, ("none",), ("false",)):
        return OFF
    numbers = []
    for x in value:
        try:
            number = float(x)
        except (TypeError, ValueError):
            number = np.nan
        if isinstance(x, bool) or not number > 0:
            raise SettingsError(
                f"{name} must be numbers > 0 (.inf for none on a joint), empty, or off; got "
                f"{list(value)!r}"
            )
        numbers.append(number)
    return tuple(numbers)


def read_yaml(path: str | os.PathLike[str]) -> dict:
    """The settings mapping of a YAML file (flat, or ROS's ``ros__parameters`` form).

    Raises:
        SettingsError: The file is missing, not YAML, or not a mapping.
    """
    import yaml

    try:
        with open(path) as file:
            document = yaml.safe_load(file)
    except OSError as exc:
        raise SettingsError(f"params file '{path}': {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise SettingsError(f"params file '{path}' is not valid YAML: {exc}") from None
    if document is None:
        return {}
    if not isinstance(document, dict):
        raise SettingsError(
            f"params file '{path}' must hold a mapping, got {type(document).__name__}"
        )
    nested = [v for v in document.values() if isinstance(v, dict) and "ros__parameters" in v]
    if nested:
        merged: dict = {}
        for block in nested:
            merged.update(block["ros__parameters"] or {})
        return merged
    return document


def settings_from(cls, values: Mapping, *, where: str = "settings"):
    """An instance of ``cls`` from a mapping; an unknown name is refused by name.

    Tuples and numbers are converted to the fields' types; ``None`` keeps the default.
    """
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise SettingsError(
            f"{where}: unknown setting(s) {unknown}; the known ones are {sorted(known)}"
        )
    kwargs = {}
    for name, value in values.items():
        if value is None:
            continue
        default = known[name].default
        if name in OPTIONAL_NUMBERS:
            default = 0.0
        if name in LIMIT_SETTINGS:
            kwargs[name] = _limits(value, f"{where}: {name}")
            continue
        if isinstance(default, tuple):
            if isinstance(value, str):
                value = [part for part in value.replace(",", " ").split() if part]
            value = tuple(value)
        elif isinstance(default, bool):
            if isinstance(value, str) and value.lower() in ("true", "false"):
                value = value.lower() == "true"
            if not isinstance(value, bool | int):
                raise SettingsError(f"{where}: {name} must be true or false, got {value!r}")
            value = bool(value)
        elif isinstance(default, int):
            try:
                value = int(value) if float(value) == int(float(value)) else value
            except (TypeError, ValueError):
                raise SettingsError(
                    f"{where}: {name} must be a whole number, got {value!r}"
                ) from None
        elif isinstance(default, float):
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise SettingsError(f"{where}: {name} must be a number, got {value!r}") from None
        elif isinstance(default, str) and not isinstance(value, str):
            if name != "A_e":
                raise SettingsError(f"{where}: {name} must be a string, got {value!r}")
        kwargs[name] = value
    return cls(**kwargs)


def defaults(cls) -> dict:
    """The default of every setting of ``cls``, by name."""
    return {f.name: f.default for f in fields(cls)}


def replace(settings, **changes):
    """``settings`` with some fields changed (checked again)."""
    return dataclasses.replace(settings, **changes)


__all__ = [
    "ControllerSettings",
    "SimSettings",
    "read_yaml",
    "settings_from",
    "defaults",
    "replace",
]
