r"""The simulated *true* plant.

.. math::

    M(q)\,\ddot q + C(q,\dot q)\,\dot q + G(q) + B(\dot q) = \tau + \tau_d

The rigid-body part is Pinocchio's ABA on the true model, which may differ from the
nominal URDF (scaled masses and inertias, a payload). Friction, disturbances and torque
limits are applied here: Pinocchio's ``aba`` ignores the URDF's damping, friction and
effort fields. Positions move on the configuration manifold with a fixed-step RK4.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from lumptrack import _kernels as kernels
from lumptrack._numbers import real_array, real_number
from lumptrack.errors import RobotModelError, SettingsError
from lumptrack.model import mimic
from lumptrack.model.configuration import ConfigurationSpace
from lumptrack.model.robots import Robot
from lumptrack.model.validation import check_inertia, validate_model
from lumptrack.sim import _native
from lumptrack.sim.disturbances import Disturbance, NoDisturbance
from lumptrack.sim.friction import JointFriction

ABA_CONVENTION = pin.Convention.WORLD
"""The frames Pinocchio's ``aba`` works in: the world frame is 10–25 % faster than the
local one on these arms (measured in ``benchmarks/bench.py``) and exact all the same;
the two differ by rounding only (1e-13 to 1e-11 rad/s²)."""


class AbaDynamics:
    """``(q, v, τ) → q̈`` [rad/s²]: Pinocchio's ABA on ``model`` in :data:`ABA_CONVENTION`.

    The compiled closed loop calls ``pin.aba(model, data, …)`` itself, without this
    object's own call in between.

    Attributes:
        model: The Pinocchio model.
        data: Its data (the workspace ``aba`` writes into).
    """

    __slots__ = ("model", "data", "_native")

    def __init__(self, model: pin.Model, data: pin.Data):
        self.model, self.data = model, data
        self._native = None

    def __call__(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ [rad/s²] at ``(q, v)`` under the total torque ``tau`` [N·m]."""
        return pin.aba(self.model, self.data, q, v, tau, ABA_CONVENTION)

    def __reduce__(self):
        """Pickle and copy the model and data; the native handle is this process's own."""
        return (AbaDynamics, (self.model, self.data))

    def native_segments(self) -> np.ndarray | None:
        """The model in the native library, as :func:`lumptrack._kernels.loop_run` takes it.

        ``None`` where the native dynamics is off or unavailable
        (:mod:`lumptrack.sim._native`); the model is opened there on the first call.
        """
        native = self.native_model()
        return None if native is None else np.array([[native.handle, 0, 0]], dtype=np.int64)

    def native_model(self) -> _native.NativeModel | None:
        """:func:`lumptrack.sim._native.native_model` of :attr:`model`, kept."""
        if ABA_CONVENTION != _native.CONVENTION or _native.mode() == "off":
            return None
        if self._native is None:
            self._native = _native.native_model(self.model, self.data) or False
        return self._native or None


def _plant_from_fields(cls, fields):
    return cls(**fields)


class MimicDynamics:
    """``(q, v, τ) → q̈`` [rad/s²] of a model with mimic joints: ``M q̈ = τ − b``.

    Pinocchio's ``aba`` does not take mimic joints; its ``crba`` and ``rnea`` give the
    constrained mechanism's M and bias forces exactly (see :mod:`lumptrack.model.mimic`).
    No native or compiled form: a plant of such a model runs in the general loop.
    """

    __slots__ = ("model", "data")

    def __init__(self, model: pin.Model, data: pin.Data):
        self.model, self.data = model, data

    def __call__(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ [rad/s²] at ``(q, v)`` under the total torque ``tau`` [N·m]."""
        M = mimic.mass_matrix(self.model, self.data, q)
        b = pin.rnea(self.model, self.data, q, v, np.zeros(self.model.nv))
        return np.linalg.solve(M, tau - b)

    def __reduce__(self):
        return (MimicDynamics, (self.model, self.data))

    def native_segments(self) -> None:
        """No native form (the loop calls this object)."""
        return None

    def native_model(self) -> None:
        """No native form."""
        return None


def forward_dynamics(model: pin.Model, data: pin.Data) -> AbaDynamics | MimicDynamics:
    """``(q, v, τ) → q̈`` [rad/s²]: ABA in :data:`ABA_CONVENTION`, or :class:`MimicDynamics`."""
    if mimic.has_mimic(model):
        return MimicDynamics(model, data)
    return AbaDynamics(model, data)


# -- true model ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Payload:
    """A rigid mass attached to a frame of the robot.

    Attributes:
        frame: Name of the frame it is attached to (e.g. the end effector).
        mass: [kg], > 0.
        com: Centre of mass in the frame [m], shape ``(3,)``.
        inertia: Rotational inertia about the centre of mass [kg·m²], ``(3, 3)``;
            default a point mass.
    """

    frame: str
    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[tuple[float, ...], ...] | None = None

    def __post_init__(self):
        mass = real_number(self.mass, "payload mass")
        if not (np.isfinite(mass) and mass > 0):
            raise SettingsError(f"payload mass must be finite and > 0 [kg], got {self.mass}")
        com = np.asarray(self.com, dtype=float)
        if com.shape != (3,):
            raise SettingsError(f"payload com must be 3 numbers [m], got shape {com.shape}")
        rot = np.zeros((3, 3)) if self.inertia is None else np.asarray(self.inertia, float)
        if rot.shape != (3, 3):
            raise SettingsError(f"payload inertia must be a 3×3 matrix, got shape {rot.shape}")
        try:
            check_inertia(mass, com, rot, f"the payload at frame '{self.frame}'")
        except RobotModelError as exc:
            raise SettingsError(str(exc)) from None


def perturbed_model(
    robot: Robot,
    *,
    mass_scale: float | Mapping[str, float] = 1.0,
    inertia_scale: float | Mapping[str, float] | None = None,
    payloads: Sequence[Payload] = (),
) -> pin.Model:
    """A copy of the robot's model with scaled bodies and added payloads.

    Args:
        robot: The nominal robot (its model is not modified).
        mass_scale: Factor on the mass of every body, or a mapping joint name → factor
            for the body each joint moves (others keep 1). The centre of mass is kept.
        inertia_scale: Factor on the rotational inertia about the centre of mass, in the
            same form; default: the same as ``mass_scale`` (a uniformly denser body).
        payloads: Masses added at named frames.

    Returns:
        A new Pinocchio model.
    """
    model = pin.Model(robot.model)
    inertia_scale = mass_scale if inertia_scale is None else inertia_scale
    for jid in range(1, model.njoints):
        name = model.names[jid]
        ms = _factor(mass_scale, name, robot, "mass_scale")
        js = _factor(inertia_scale, name, robot, "inertia_scale")
        old = model.inertias[jid]
        model.inertias[jid] = pin.Inertia(old.mass * ms, old.lever.copy(), old.inertia * js)
    for payload in payloads:
        if not (np.isfinite(payload.mass) and payload.mass > 0):
            raise SettingsError(f"payload mass must be finite and > 0 [kg], got {payload.mass}")
        frame_id = robot.frame_id(payload.frame)
        frame = model.frames[frame_id]
        rot = np.zeros((3, 3)) if payload.inertia is None else np.asarray(payload.inertia, float)
        local = pin.Inertia(payload.mass, np.asarray(payload.com, float), rot)
        joint = frame.parentJoint
        model.inertias[joint] = model.inertias[joint] + frame.placement.act(local)
    return model


def _factor(scale: float | Mapping[str, float], joint: str, robot: Robot, what: str) -> float:
    if isinstance(scale, Mapping):
        unknown = set(scale) - set(robot.joint_names)
        if unknown:
            raise SettingsError(
                f"{what} names unknown joints {sorted(unknown)}; joints are {robot.joint_names}"
            )
        value = real_number(scale.get(joint, 1.0), what)
    else:
        value = real_number(scale, what)
    if not (np.isfinite(value) and value > 0):
        raise SettingsError(f"{what} must be finite and > 0, got {value} for joint '{joint}'")
    return value


# -- plant ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class ModelChange:
    """The true model switches to ``model`` from time ``time`` [s] on (a payload picked up)."""

    time: float
    model: pin.Model

    def __post_init__(self):
        if not (np.isfinite(self.time) and self.time >= 0):
            raise SettingsError(f"model change time must be finite and ≥ 0 [s], got {self.time}")


class SampledPlant:
    """What every true plant shares: the period contract the closed loop drives.

    A subclass holds ``robot``, ``model``, ``changes``, ``disturbance``, ``torque_limits``,
    ``substeps`` and a configuration space ``_space``, and implements :meth:`_advance`,
    one period on checked arguments; :meth:`step` does the checking once for every plant
    (lumptrack's :class:`Plant` and the MuJoCo plant alike).
    """

    @property
    def nv(self) -> int:
        """Number of joints."""
        return self.robot.nv

    @property
    def space(self) -> ConfigurationSpace:
        """Configuration-space arithmetic of the plant."""
        return self._space

    def model_at(self, t: float) -> pin.Model:
        """The true model in force at time ``t`` [s]."""
        model = self.model
        for change in self.changes:
            if t >= change.time:
                model = change.model
        return model

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """Clip a commanded torque to the actuator limits [N·m] (any leading shape)."""
        limits = self.torque_limits
        return np.minimum(np.maximum(tau, -limits), limits)

    def disturbance_at_stages(self, t: np.ndarray, dt: float) -> np.ndarray:
        """τ_d [N·m] at the RK4 stage times of the periods starting at ``t`` [s].

        One call for many periods (the closed loop asks for a thousand at a time).

        Returns:
            Shape ``(N, 3 substeps, nv)`` for ``t`` of shape ``(N,)``; row ``k`` is what
            :meth:`step` at ``t[k]`` would evaluate, to the bit.
        """
        times = stage_times(t, dt / self.substeps, self.substeps)
        return self.disturbance.torque(times.reshape(-1)).reshape(*times.shape, self.nv)

    def step(
        self,
        t: float,
        q: np.ndarray,
        v: np.ndarray,
        tau: np.ndarray,
        dt: float,
        *,
        disturbance: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance the state over one control period with ``tau`` held.

        Args:
            t: Start time [s].
            q: Configuration at ``t``, shape ``(nq,)`` (``cos, sin`` for continuous joints).
            v: Velocity at ``t`` [rad/s], shape ``(nv,)``.
            tau: Torque command [N·m], ``(nv,)``; the plant applies it saturated to
                :attr:`torque_limits` (as :meth:`saturate`), held over the period.
            dt: Control period [s].
            disturbance: τ_d at this period's stage times [N·m], ``(3 substeps, nv)``,
                from :meth:`disturbance_at_stages`; default evaluated here.

        Returns:
            ``(q, v, a0)``: the state at ``t + dt`` and the acceleration at ``t``
            [rad/s²] (the first RK4 stage, so the true η at the sample costs nothing).
        """
        nq, nv = self.robot.nq, self.nv
        if not (np.isfinite(dt) and dt > 0):
            raise SettingsError(f"dt must be finite and > 0 [s], got {dt}")
        h = dt / self.substeps
        if disturbance is None:
            disturbance = self.disturbance.torque(stage_times(t, h, self.substeps))
        disturbance = np.ascontiguousarray(disturbance, dtype=float)
        if disturbance.shape != (3 * self.substeps, nv):
            raise SettingsError(
                f"disturbance must have shape ({3 * self.substeps}, {nv}): τ_d at the "
                f"stage times of {self.substeps} substeps, got {disturbance.shape}"
            )
        out = np.empty(nq), np.empty(nv), np.empty(nv)
        self._advance(
            t,
            kernels.vector(q, nq, "q"),
            kernels.vector(v, nv, "v"),
            kernels.vector(tau, nv, "tau"),
            dt,
            disturbance,
            out,
            np.empty(nv),
        )
        return out

    def _advance(self, t, q, v, command, dt, disturbance, out, applied, speed=np.inf) -> bool:
        """One period on checked arguments; writes ``out`` and ``applied``, returns sanity."""
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class Plant(SampledPlant):
    """The true robot: perturbed model, friction, disturbances and torque limits.

    Attributes:
        robot: Nominal robot (joint names, limits, configuration space).
        model: True model at t = 0; default the robot's nominal model.
        friction: Joint friction; default none.
        disturbance: External torques τ_d(t); default none.
        torque_limits: Symmetric actuator limits [N·m], shape ``(nv,)``; ``inf`` means
            none. Default: the URDF effort limits (a URDF 0 means none).
        substeps: RK4 steps per control period, ≥ 1.
        changes: Later switches of the true model, sorted by time.
        hard_stops: Rigid end stops at the joint limits (default off: the joints move
            freely, and a run that leaves the limits warns, see
            :class:`~lumptrack.errors.JointLimitWarning`). A joint that crosses a limit
            during a period is put back on it and hits it in a *plastic impact*
            (restitution 0): the impulse through M⁻¹ that stops its velocity into the
            stop, which also changes the other joints' velocities as momentum requires.
            That is what a stiff, well-damped mechanical stop does within one period;
            a stop's bounce and compliance are not modelled. A plant with stops runs in
            the general (Python) loop.
    """

    robot: Robot
    model: pin.Model | None = None
    friction: JointFriction | None = None
    disturbance: Disturbance | None = None
    torque_limits: np.ndarray | None = None
    substeps: int = 4
    changes: Sequence[ModelChange] = ()
    hard_stops: bool = False
    _space: ConfigurationSpace = field(init=False, repr=False)

    runs_compiled = True
    """The compiled loop may step this plant itself (a subclass that overrides
    :meth:`step` or :meth:`acceleration` loses it unless it sets it again)."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        changed = {"step", "acceleration", "_advance"} & set(cls.__dict__)
        if changed and "runs_compiled" not in cls.__dict__:
            cls.runs_compiled = False

    def __post_init__(self):
        # frozen: the checked and derived values are set once, here
        put = object.__setattr__
        nv = self.robot.nv
        if self.model is None:
            put(self, "model", self.robot.model)
        if self.model.nq != self.robot.nq or self.model.nv != nv:
            raise SettingsError(
                f"true model has nq = {self.model.nq}, nv = {self.model.nv}; robot "
                f"'{self.robot.name}' has nq = {self.robot.nq}, nv = {nv}"
            )
        if self.friction is None:
            put(self, "friction", JointFriction.zero(nv))
        put(self, "friction", self.friction.for_joints(nv))
        if self.disturbance is None:
            put(self, "disturbance", NoDisturbance(nv))
        probe = np.asarray(self.disturbance.torque(0.0))
        if probe.shape != (nv,):
            raise SettingsError(f"disturbance gives shape {probe.shape} at t = 0, expected ({nv},)")
        if self.torque_limits is None:
            put(self, "torque_limits", self.robot.effort_limits)
        limits = real_array(self.torque_limits, "torque_limits")
        if limits.ndim == 0:
            limits = np.full(nv, float(limits))
        if limits.shape != (nv,) or np.any(np.isnan(limits)) or np.any(limits <= 0):
            raise SettingsError(
                f"torque_limits must be {nv} values > 0 [N·m] (inf for none), got {limits}"
            )
        limits = limits.copy()
        limits.setflags(write=False)
        put(self, "torque_limits", limits)
        if (
            not np.isfinite(self.substeps)
            or int(self.substeps) != self.substeps
            or self.substeps < 1
        ):
            raise SettingsError(f"substeps must be an integer ≥ 1, got {self.substeps}")
        put(self, "substeps", int(self.substeps))
        put(self, "changes", tuple(sorted(self.changes, key=lambda c: c.time)))
        for change in self.changes:
            if change.model.nv != nv or change.model.nq != self.robot.nq:
                raise SettingsError("a model change must keep the robot's joints")
        for label, model in [("true model", self.model)] + [
            (f"model change at t = {c.time:g} s", c.model) for c in self.changes
        ]:
            validate_model(model, f"{self.robot.name} ({label})")
        put(self, "_space", ConfigurationSpace(self.model))
        put(self, "_datas", {id(m): m.createData() for m in self._models()})
        put(
            self,
            "_dynamics",
            {id(m): forward_dynamics(m, self._datas[id(m)]) for m in self._models()},
        )
        put(self, "_rk4", RK4Stepper.for_friction(self.friction, self.model, self.substeps))
        if not isinstance(self.hard_stops, bool | np.bool_):
            raise SettingsError(f"hard_stops must be True or False, got {self.hard_stops!r}")
        put(self, "_stops", _stop_table(self.robot) if self.hard_stops else None)
        if self.hard_stops:
            put(self, "runs_compiled", False)  # the stops act between periods, in Python
        if any(mimic.has_mimic(m) for m in self._models()):
            put(self, "runs_compiled", False)  # no compiled aba for mimic joints

    def __reduce__(self):
        """Pickle and copy by the fields; what ``__post_init__`` derives is made anew.

        (The derived tables are keyed by the identity of the models, which a copy does
        not keep.)
        """
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}
        return (_plant_from_fields, (type(self), fields))

    def _models(self) -> list[pin.Model]:
        return [self.model, *(c.model for c in self.changes)]

    @property
    def stepper(self) -> RK4Stepper:
        """The RK4 integrator of one period, with this plant's friction and substeps."""
        return self._rk4

    def acceleration(
        self,
        t: float,
        q: np.ndarray,
        v: np.ndarray,
        tau: np.ndarray,
        model: pin.Model | None = None,
    ) -> np.ndarray:
        """True joint acceleration q̈ [rad/s²] under applied torque ``tau`` [N·m]."""
        model = self.model_at(t) if model is None else model
        total = tau + self.disturbance.torque(t) - self.friction.torque(v)
        return self._dynamics[id(model)](q, v, total)

    def _advance(self, t, q, v, command, dt, disturbance, out, applied, speed=np.inf) -> bool:
        """:meth:`step` on arguments already checked (the closed loop's own arrays).

        Writes the result into ``out`` and the saturated torque into ``applied``; returns
        what :meth:`RK4Stepper.period` returns.
        """
        ok = self.stepper.period(
            self._dynamics[id(self.model_at(t))],
            q, v, command, self.torque_limits, disturbance, dt / self.substeps, out, applied,
            speed,
        )  # fmt: skip
        if self._stops is not None and ok:
            self._stop_at_limits(out[0], out[1], self.model_at(t + dt))
        return ok

    def _stop_at_limits(self, q: np.ndarray, v: np.ndarray, model: pin.Model) -> None:
        """Put joints past a limit back on it, with a plastic impact (in place)."""
        iq, iv, lower, upper = self._stops
        theta = q[iq]
        below, above = theta < lower, theta > upper
        if not (below.any() or above.any()):
            return
        q[iq] = np.clip(theta, lower, upper)
        into = (below & (v[iv] < 0)) | (above & (v[iv] > 0))
        if not into.any():
            return
        hit = iv[into]
        Minv = mimic.inverse_mass_matrix(model, self._datas[id(model)], q)
        # impulse p on the hit joints that zeroes their velocity: (J M⁻¹ Jᵀ) p = J v
        impulse = np.linalg.solve(Minv[np.ix_(hit, hit)], v[hit])
        v -= Minv[:, hit] @ impulse
        v[hit] = 0.0  # exactly on the stop, not 1e-17 into it

    def energy(self, q: np.ndarray, v: np.ndarray, t: float = 0.0) -> float:
        """Kinetic plus potential energy of the true model [J]."""
        model = self.model_at(t)
        data = self._datas[id(model)]
        return float(
            pin.computeKineticEnergy(model, data, q, v) + pin.computePotentialEnergy(model, data, q)
        )


def _stop_table(robot: Robot) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(q index, v index, lower, upper) of every joint with finite limits."""
    joints = [j for j in robot.joints if np.isfinite(j.lower) and np.isfinite(j.upper)]
    return (
        np.array([j.idx_q for j in joints], dtype=int),
        np.array([j.idx_v for j in joints], dtype=int),
        np.array([j.lower for j in joints]),
        np.array([j.upper for j in joints]),
    )


# -- the RK4 stepper, shared with lumptrack.sim.batch -------------------------------------------


def stage_times(t: float | np.ndarray, h: float, substeps: int) -> np.ndarray:
    """Times [s] at which RK4 evaluates τ_d over the period(s) starting at ``t``.

    Substep ``i`` starts at ``t_i = t + i h`` and samples ``t_i``, ``t_i + h/2`` and
    ``t_i + h`` (its stages 2 and 3 share the midpoint).

    Returns:
        Shape ``(3 substeps,)`` for a scalar ``t``, ``(N, 3 substeps)`` for ``t`` of
        shape ``(N,)``.
    """
    if np.ndim(t) == 0:  # one period: a plain loop is ~8× cheaper than the array code
        out = np.empty(3 * substeps)
        for i in range(substeps):
            ti = t + i * h
            out[3 * i : 3 * i + 3] = (ti, ti + 0.5 * h, ti + h)
        return out
    t = np.asarray(t, dtype=float)
    ti = t[:, None] + np.arange(substeps) * h  # the same arithmetic, for every period
    return np.stack([ti, ti + 0.5 * h, ti + h], axis=-1).reshape(t.size, 3 * substeps)


class RK4Stepper:
    """Classic RK4 over one control period, for one arm or a batch of them.

    The arithmetic between two ``aba`` calls is one compiled call
    (:func:`lumptrack._kernels.rk4_stage`), on workspaces allocated once. Velocities are
    flat, ``(B·nv,)``, and configurations ``(B·nq,)`` for ``B`` arms; every operation is
    elementwise over the arms, so an arm in a batch gets exactly the bits of the same arm
    stepped alone.

    Args:
        friction_coefficients: (Bν, Bf1, Bf2) of every joint of every arm, ``(3, B·nv)``.
        friction_sharpness: (s1, s2) [s/rad], ``(2, B·nv)``.
        layout: One arm's :func:`lumptrack._kernels.joint_layout`.
        substeps: RK4 steps per period.
        arms: ``B``.
    """

    def __init__(
        self,
        friction_coefficients: np.ndarray,
        friction_sharpness: np.ndarray,
        layout: np.ndarray,
        substeps: int,
        arms: int = 1,
    ):
        nv = layout.shape[0]
        nq = int(layout[-1, 0] + 1 + layout[-1, 1])
        shape = (arms * nv,)
        self.layout = layout
        self._S = kernels.plant_workspace(
            np.broadcast_to(friction_coefficients, (3, *shape)),
            np.broadcast_to(friction_sharpness, (2, *shape)),
            substeps,
        )
        self.substeps = substeps
        self._Q = np.zeros((2, arms * nq))
        self.stage_inputs = self._Q[kernels.QS], self._S[kernels.VS], self._S[kernels.TOTAL]

    @classmethod
    def for_friction(cls, friction: JointFriction, model: pin.Model, substeps: int) -> RK4Stepper:
        """Stepper of one arm (``model``'s configuration space) with this friction."""
        return cls(
            np.stack([friction.viscous, friction.coulomb, friction.stribeck]),
            np.stack([friction.coulomb_sharpness, friction.stribeck_sharpness]),
            kernels.joint_layout(model),
            substeps,
        )

    @property
    def friction_coefficients(self) -> np.ndarray:
        """(Bν, Bf1, Bf2) per joint, ``(3, B·nv)``."""
        return self._S[kernels.COEFFICIENTS : kernels.COEFFICIENTS + 3].copy()

    @property
    def friction_sharpness(self) -> np.ndarray:
        """(s1, s2) per joint [s/rad], ``(2, B·nv)``."""
        return self._S[kernels.SHARPNESS : kernels.SHARPNESS + 2].copy()

    def period(
        self,
        acceleration: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
        q: np.ndarray,
        v: np.ndarray,
        command: np.ndarray,
        limits: np.ndarray,
        disturbance: np.ndarray,
        h: float,
        out: tuple[np.ndarray, np.ndarray, np.ndarray],
        applied: np.ndarray,
        speed: float = np.inf,
    ) -> bool:
        """RK4 substeps over one period, with the saturated torque held.

        Args:
            acceleration: ``(q, v, τ_total) → q̈`` of the rigid body [rad/s²], called
                with the stage inputs (views of the workspace; it must not keep them).
            q: Configuration at the period start, ``(B·nq,)``.
            v: Velocity [rad/s], ``(B·nv,)``.
            command: Torque command [N·m], ``(B·nv,)``.
            limits: Actuator limits [N·m] (inf for none), ``(B·nv,)``.
            disturbance: τ_d at :func:`stage_times` [N·m], ``(3 substeps, B·nv)``.
            h: Substep [s].
            out: ``(q, v, a0)`` arrays the result is written into: the state at the
                period end and the acceleration at its start [rad/s²].
            applied: Out: the saturated torque [N·m], ``(B·nv,)``.
            speed: Bound on ``|v|`` at the period end [rad/s or m/s].

        Returns:
            Whether the command was finite and the end state is finite with every
            ``|v| < speed``.
        """
        S, Qw, layout = self._S, self._Q, self.layout
        qs, vs, total = self.stage_inputs
        if disturbance.shape[0] != 3 * self.substeps:
            raise SettingsError(
                f"the disturbance has {disturbance.shape[0]} stage rows; {self.substeps} "
                f"substeps need {3 * self.substeps} (see stage_times)"
            )
        finite = kernels.rk4_begin(S, Qw, q, v, command, limits, disturbance, applied)
        last = 4 * self.substeps - 1
        for s in range(last):
            kernels.rk4_stage(S, Qw, acceleration(qs, vs, total), s, h, layout)
        q1, v1, a0 = out
        a = acceleration(qs, vs, total)
        return kernels.rk4_finish(S, Qw, a, last, h, layout, q1, v1, a0, speed) and finite
