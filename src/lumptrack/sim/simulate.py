"""The sampled-data closed loop and its time-major result.

Every ``Ts`` the controller reads the measured configuration (the true position at the
sample instant) and returns a torque; the torque is saturated and held (zero-order hold)
while the plant integrates its RK4 substeps. The torque actually applied is handed back
to the controller at the next sample, so its estimator sees what the plant felt.

Two loops run it. The robust law with exact measurements, or exact but for faults known
in advance (:class:`~lumptrack.sim.sensors.GlitchSensor`), runs on the compiled loop of
:mod:`lumptrack.sim._robust_loop`, which the batch mode shares; every other controller,
sensor or plant runs in the general loop below, which calls ``controller.update``,
``sensor.measure`` and the plant's step once per period. Both run the one law
(:func:`lumptrack._kernels.law_update`: sample guard, estimator, law, command limits) and
give the same bits for the robust law (``tests/test_batch.py``, ``tests/test_one_law.py``).

Faults the loop survives or reports:

- a *dropout* (a measurement with non-finite entries) is replaced, joint by joint, by the
  last good sample of that joint and counted (``info["dropouts"]``: samples with any
  held joint; ``info["dropouts_per_joint"]``). Before every joint has delivered one
  finite sample the controller is not started and the actuators apply zero torque (a
  drive has no position to act on yet); it then starts bumplessly from the first
  complete measurement (``info["startup_samples"]``). A run with no complete
  measurement at all raises :class:`~lumptrack.errors.SensorError`;
- a reference that is non-finite or leaves the joint limits (the workspace) is refused
  before the run with the first time it does so;
- a reference that starts away from the given initial state gives a
  :class:`~lumptrack.errors.ReferenceJumpWarning` with the size of the jump;
- a diverging run raises :class:`~lumptrack.errors.SimulationDivergedError` with the
  time, the joint and the likely causes (:mod:`lumptrack.sim.diagnosis`).
"""

from __future__ import annotations

import functools
import json
import os
import textwrap
import warnings
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from lumptrack import _kernels as kernels
from lumptrack.control.controllers import (
    Controller,
    ReferenceSample,
    TrueState,
)
from lumptrack.errors import (
    ResultFileError,
    SaturationWarning,
    SensorError,
    SettingsError,
)
from lumptrack.files import atomic_write
from lumptrack.model.mimic import has_mimic
from lumptrack.references.trajectories import Reference
from lumptrack.sim._memory import check_fits
from lumptrack.sim._preparation import (
    bytes_per_sample,
    check_plant,
    prepare_run,
    raise_diverged,
    run_info,
    run_period,
    sample_times,
    warn_if_limits_left,
)
from lumptrack.sim._robust_loop import (
    DISTURBANCE_CHUNK,
    DIVERGENCE_SPEED,
    Diverged,
    TooManyBadSamples,
    compiled_sensor,
    measured_samples,
    run_robust_loop,
    trip_time,
)
from lumptrack.sim.diagnosis import run_saturation_evidence
from lumptrack.sim.io import (
    FORMAT_VERSION,
    check_nesting,
    check_robot_source,
    check_time_axis,
    check_version,
)
from lumptrack.sim.plant import Plant
from lumptrack.sim.sensors import IdealSensor, Sensor


@dataclass(eq=False)
class SimulationResult:
    """Everything a closed-loop run recorded, one row per sample instant ``t_k = k Ts``.

    Attributes:
        t: Sample times [s], ``(N,)``.
        q: True configuration, ``(N, nq)``.
        v: True velocity [rad/s], ``(N, nv)``.
        q_ref: Reference configuration, ``(N, nq)``.
        v_ref: Reference velocity [rad/s], ``(N, nv)``.
        a_ref: Reference acceleration [rad/s²], ``(N, nv)``.
        tau: Torque applied over ``[t_k, t_k + Ts)`` after saturation [N·m], ``(N, nv)``.
        tau_command: Torque the controller asked for [N·m], ``(N, nv)``.
        v_hat: Velocity the controller used (ẑ2) [rad/s], ``(N, nv)``; NaN if none.
        eta_hat: Lumped-state estimate η̂ [rad/s²], ``(N, nv)``; NaN if none.
        eta: True lumped state η = q̈ − A_e τ [rad/s²], ``(N, nv)``; NaN without A_e.
        qdd: True acceleration at the sample [rad/s²], ``(N, nv)``.
        friction: Friction torque B(q̇) [N·m], ``(N, nv)``.
        disturbance: Disturbance torque τ_d [N·m], ``(N, nv)``.
        y: Measurement the controller received, ``(N, nq)``.
        Ts: Control period [s].
        robot: Robot name.
        controller: Controller name.
        joint_names: Joint names in velocity order.
        info: Free-form metadata (JSON-serializable).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    q_ref: np.ndarray
    v_ref: np.ndarray
    a_ref: np.ndarray
    tau: np.ndarray
    tau_command: np.ndarray
    v_hat: np.ndarray
    eta_hat: np.ndarray
    eta: np.ndarray
    qdd: np.ndarray
    friction: np.ndarray
    disturbance: np.ndarray
    y: np.ndarray
    Ts: float
    robot: str
    controller: str
    joint_names: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)

    _ARRAYS = (
        "t", "q", "v", "q_ref", "v_ref", "a_ref", "tau", "tau_command",
        "v_hat", "eta_hat", "eta", "qdd", "friction", "disturbance", "y",
    )  # fmt: skip

    def __len__(self) -> int:
        return self.t.size

    def __repr__(self) -> str:
        """A short summary, like an xarray ``Dataset``'s: what ran, how long, which arrays."""
        n = self.t.size
        span = f"{self.t[0]:.4g}–{self.t[-1]:.4g} s" if n else "empty"
        joints = list(self.joint_names)
        shown = ", ".join(joints if len(joints) <= 8 else [*joints[:3], "…", *joints[-3:]])
        arrays = ", ".join(
            f"{name}[{'×'.join(map(str, np.shape(getattr(self, name))))}]"
            for name in self._ARRAYS[1:]
        )
        lines = [
            f"<SimulationResult: {self.controller} on {self.robot}, {n} samples ({span}, "
            f"Ts = {self.Ts * 1e3:.4g} ms)>",
            f"  joints ({len(joints)}): {shown}",
            *textwrap.wrap(f"arrays: {arrays}", 88, initial_indent="  ",
                           subsequent_indent="    "),
            f"  info: {', '.join(self.info) or '-'}",
        ]  # fmt: skip
        return "\n".join(lines)

    def to_pandas(self, layout: str = "wide"):
        """The result as a :class:`pandas.DataFrame` (needs the ``data`` extra).

        Args:
            layout: ``"wide"``: one row per sample, indexed by ``time`` [s], with
                columns ``(quantity, joint)`` (a two-level index: ``df["tau"]`` is the
                torque of every joint, ``df["tau", "elbow"]`` one joint's; with
                continuous joints, ``q``, ``q_ref`` and ``y`` are labelled by coordinate,
                ``q0``, ``q1``, …). ``"long"``
                (tidy): one row per sample and joint, with columns ``time``, ``joint`` and
                one per quantity, ready for ``groupby("joint")`` or seaborn. The
                configuration-sized ``q``, ``q_ref`` and ``y`` are columns of the long
                layout only when every joint has one coordinate (no continuous joint).

        Returns:
            The table; ``attrs`` holds ``units`` (by quantity), the robot, the
            controller, ``Ts`` [s], the joint names and ``info``.

        Raises:
            MissingDependencyError: pandas is not installed.
            SettingsError: ``layout`` is neither ``"wide"`` nor ``"long"``.
        """
        from lumptrack.sim import _tables

        return _tables.to_pandas(self, layout)

    def to_xarray(self):
        """The result as an :class:`xarray.Dataset` (needs the ``data`` extra).

        One variable per recorded quantity on dimensions ``(time, joint)`` (``q``,
        ``q_ref`` and ``y`` on ``(time, coordinate)`` when continuous joints make
        ``nq > nv``), each with ``units`` and ``long_name`` attributes. The robot, the
        controller, ``Ts`` [s], the joint names and ``info`` (as JSON) are attributes of
        the Dataset, all strings or numbers, so ``to_netcdf`` writes it as it is.

        Raises:
            MissingDependencyError: xarray is not installed.
        """
        from lumptrack.sim import _tables

        return _tables.to_xarray(self)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the result to a ``.npz`` file atomically (no half-written file is left)."""
        meta = {
            "format_version": FORMAT_VERSION,
            "Ts": self.Ts,
            "robot": self.robot,
            "controller": self.controller,
            "joint_names": list(self.joint_names),
            "info": self.info,
        }
        arrays = {name: getattr(self, name) for name in self._ARRAYS}
        with atomic_write(path) as file:
            np.savez_compressed(file, meta=np.array(json.dumps(meta)), **arrays)
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SimulationResult:
        """Read a result written by :meth:`save`.

        The headers of every array are read first (a few bytes each): shapes that do not
        fit together, or a size the file's directory contradicts, are refused before any
        array is decompressed, so a small hostile file cannot take gigabytes of memory.
        The metadata is checked field by field.

        Raises:
            ResultFileError: Missing, truncated, corrupt, written by another format
                version, with arrays whose shapes do not fit together, no sample, a time
                that does not increase, or metadata of the wrong type, nested too deep or
                a stored robot description of the wrong form (the message names the
                field; see :func:`lumptrack.sim.io.check_robot_source`).
        """
        path = Path(path)
        if not path.is_file():
            raise ResultFileError(f"result file '{path}' does not exist")
        try:
            with zipfile.ZipFile(path) as archive:
                headers = _npz_headers(archive, path)
                meta_shape, meta_dtype = headers["meta"][:2]
                if meta_shape != () or meta_dtype.kind != "U" or meta_dtype.itemsize > META_BYTES:
                    raise ResultFileError(
                        f"result file '{path}': meta is {meta_dtype} of shape {meta_shape}, "
                        "expected one JSON string"
                    )
                try:
                    meta = json.loads(str(_npz_array(archive, "meta")))
                except RecursionError:
                    raise ResultFileError(
                        f"result file '{path}': its metadata is nested too deeply to read; "
                        "the file is tampered with or foreign"
                    ) from None
                meta = _check_meta(meta, path)
                _check_loaded_shapes(
                    {}, meta, path, shapes={name: headers[name][:2] for name in cls._ARRAYS}
                )
                check_fits(
                    sum(headers[name][2] for name in cls._ARRAYS),
                    f"reading result file '{path}'",
                    "read it on a machine with more memory",
                    error=ResultFileError,
                )
                arrays = {name: _npz_array(archive, name) for name in cls._ARRAYS}
        except ResultFileError:
            raise
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
            raise ResultFileError(
                f"result file '{path}' is corrupt, truncated or not a lumptrack result "
                f"({type(exc).__name__}: {exc}); re-run the command that made it"
            ) from exc
        _check_loaded_shapes(arrays, meta, path)
        check_time_axis(arrays["t"], path)
        names = {f.name for f in fields(cls)}
        kwargs = {k: v for k, v in meta.items() if k in names}
        return cls(**arrays, **kwargs)


META_BYTES = 64 * 2**20
"""Largest metadata string a result file may hold [bytes of its NumPy dtype]."""


def _npz_headers(archive: zipfile.ZipFile, path: Path) -> dict[str, tuple]:
    """``name -> (shape, dtype, data bytes)`` of every ``.npy`` member, from the headers only.

    A member whose uncompressed size in the zip directory differs from its header's
    shape × item size is refused (a tampered or truncated file).
    """
    headers = {}
    for info in archive.infolist():
        if not info.filename.endswith(".npy"):
            continue
        with archive.open(info) as member:
            version = np.lib.format.read_magic(member)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(member)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(member)
            else:
                raise ResultFileError(f"result file '{path}': {info.filename} has npy {version}")
            offset = member.tell()
        if dtype.hasobject:
            raise ResultFileError(f"result file '{path}': {info.filename} holds Python objects")
        nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
        if info.file_size != offset + nbytes:
            raise ResultFileError(
                f"result file '{path}': {info.filename} declares shape {shape} of {dtype} "
                f"({nbytes} bytes) but holds {info.file_size - offset} bytes; the file is "
                "tampered with or truncated"
            )
        headers[info.filename.removesuffix(".npy")] = (tuple(shape), dtype, nbytes)
    missing = [name for name in ("meta", *SimulationResult._ARRAYS) if name not in headers]
    if missing:
        raise ResultFileError(
            f"result file '{path}' lacks the arrays {missing}: not a lumptrack result"
        )
    return headers


def _npz_array(archive: zipfile.ZipFile, name: str) -> np.ndarray:
    with archive.open(f"{name}.npy") as member:
        return np.lib.format.read_array(member, allow_pickle=False)


def _check_meta(meta: object, path: Path) -> dict:
    """The metadata, field by field: a tampered one is refused naming the field."""
    if not isinstance(meta, dict):
        raise ResultFileError(f"result file '{path}': meta is {type(meta).__name__}, not a dict")
    check_version(meta, path)
    expected = {"Ts": (int, float), "robot": str, "controller": str, "joint_names": list,
                "info": dict}  # fmt: skip
    for key, kind in expected.items():
        value = meta.get(key)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise ResultFileError(
                f"result file '{path}': meta field {key!r} is {value!r} "
                f"({type(value).__name__}); the file is tampered with or foreign"
            )
    check_nesting(meta["info"], path)
    if "robot_source" in meta["info"]:
        check_robot_source(meta["info"]["robot_source"], path)
    names = meta["joint_names"]
    if not all(isinstance(n, str) and n for n in names) or len(set(names)) != len(names):
        raise ResultFileError(
            f"result file '{path}': joint_names {names!r} must be distinct non-empty strings"
        )
    return meta


def _check_loaded_shapes(
    arrays: dict[str, np.ndarray], meta: dict, path: Path, *, shapes: dict | None = None
) -> None:
    """Refuse a result whose arrays do not fit together (a foreign or tampered file).

    With ``shapes`` (``name -> (shape, dtype)`` from the headers) the check runs on the
    headers, before any array is read.
    """
    if shapes is None:
        shapes = {name: (value.shape, value.dtype) for name, value in arrays.items()}
    t_shape = shapes["t"][0]
    nv = len(meta.get("joint_names", ()))
    Ts = meta.get("Ts")
    if not (
        isinstance(Ts, int | float) and not isinstance(Ts, bool) and np.isfinite(Ts) and Ts > 0
    ):
        raise ResultFileError(f"result file '{path}' has an invalid period Ts = {Ts!r}")
    if len(t_shape) != 1 or nv == 0:
        raise ResultFileError(
            f"result file '{path}' has t of shape {t_shape} and {nv} joint names; expected "
            "t of shape (N,) and at least one joint"
        )
    n = t_shape[0]
    q_shape = shapes["q"][0]
    nq = q_shape[1] if len(q_shape) == 2 else -1
    for name, (shape, dtype) in shapes.items():
        kind_ok = np.dtype(dtype).kind == "f"
        if name == "t":
            if not kind_ok:
                raise ResultFileError(f"result file '{path}': t has dtype {dtype}, not floats")
            continue
        width = nq if name in ("q", "q_ref", "y") else nv
        if tuple(shape) != (n, width) or not kind_ok:
            raise ResultFileError(
                f"result file '{path}': array '{name}' has shape {tuple(shape)} and dtype "
                f"{dtype}, expected ({n}, {width}) floats for {n} samples, nq = {nq}, "
                f"nv = {nv}"
            )


def simulate(
    plant: Plant,
    controller: Controller,
    reference: Reference,
    *,
    duration: float,
    Ts: float | None = None,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    A_e: np.ndarray | None = None,
    sensor: Sensor | None = None,
    progress: Callable[[float], None] | None = None,
) -> SimulationResult:
    """Run the sampled-data closed loop.

    Args:
        plant: The true plant.
        controller: Called once per period; it only sees the measured positions unless
            it declares ``requires_true_state``.
        reference: The reference, evaluated on the sample grid before the run.
        duration: Simulated time [s], > 0.
        Ts: Control period [s], > 0; default the controller's own (``controller.Ts``).
        q0: Initial configuration ``(nq,)``; default the reference at t = 0.
        v0: Initial velocity [rad/s] ``(nv,)``; default zero.
        A_e: The A_e used to report the true η = q̈ − A_e τ; default the controller's.
        sensor: Position measurement model; default exact positions. A non-finite
            entry (a dropout) is replaced by that joint's last good value and counted in
            ``result.info["dropouts"]`` and ``["dropouts_per_joint"]``; before a first
            complete measurement the drives apply zero torque (see the module docstring).
        progress: Called with the fraction done (0–1) about every 2 % of the run.

    Returns:
        The :class:`SimulationResult`. A run whose controller's safety monitor tripped
        (:class:`~lumptrack.control.controllers.SafetyMonitor`) ran to its end with the
        safe command on the plant; ``result.info["trip"]`` holds the trip (reason, joint,
        time [s], value, bound).

    Raises:
        SafetyTripError: The monitor tripped and its ``on_trip`` is ``"raise"``.
        SimulationDivergedError: The state became non-finite or a joint exceeded
            :data:`DIVERGENCE_SPEED`; the message names the time, the joint and the
            likely causes (also in its ``causes`` attribute).
        ReferenceTrackingError: The reference is non-finite or leaves the joint limits;
            the message names the first time, the joint and the value.
        SensorError: The sensor returns the wrong shape, or never a complete measurement.
        SettingsError: A setting has the wrong shape or value, or the controller was built
            for another robot or another period.

    Warns:
        ReferenceJumpWarning: ``q0`` is more than :data:`REFERENCE_JUMP_POSITION` from
            the reference's start on some joint.

    Examples:
        The standard scenario on the RR arm: a true plant 20 % heavier than its URDF,
        friction and a disturbance, half a second of closed loop at Ts = 1 ms.

        >>> import lumptrack as lt
        >>> from lumptrack.studies.scenarios import arm_tracking_scenario
        >>> s = arm_tracking_scenario(lt.load_robot("rr"))
        >>> result = lt.simulate(s.plant, s.robust(), s.reference, duration=0.5, Ts=s.Ts)
        >>> result.q.shape  # one row per period, one column per joint [rad]
        (500, 2)
    """
    check_plant(plant)
    robot = plant.robot
    nv = robot.nv
    Ts = run_period(controller, Ts)
    t = sample_times(duration, Ts, sample_bytes=bytes_per_sample(plant.robot.nq, plant.nv))
    n = t.size
    run = prepare_run(plant, controller, reference, t=t, Ts=Ts, q0=q0, v0=v0, A_e=A_e, stacklevel=2)
    A_e, (q_ref, v_ref, a_ref) = run.A_e, run.references
    controller.reset()
    sensor = IdealSensor() if sensor is None else sensor
    sensor.reset()
    refused = None  # why a plant's own compiled loop does not run
    own_loop = getattr(plant, "_compiled_loop", None)
    if compiled_loop_runs(plant, controller, sensor) and compiled_sensor(sensor, t[0], nv):
        loop = functools.partial(_robust_run, sensor=sensor)
    elif own_loop is not None and (refused := own_loop(controller, sensor)) is None:
        loop = type(plant)._compiled_run  # called with the plant first, as the others
    else:
        loop = functools.partial(_general_loop, sensor=sensor)
    records, measured, info = loop(plant, controller, t, Ts, run.references, run.q0, run.v0,
                                   progress)  # fmt: skip
    Q, V, TAU, CMD, QDD, VHAT, EHAT = records
    warn_if_limits_left(plant.robot, t, Q, stacklevel=2)
    info.update(
        torque_info(
            robot, TAU, CMD, plant.torque_limits,
            evidence=lambda: run_saturation_evidence(
                robot, t, Q[: t.size], q_ref, TAU, CMD, controller
            ),
        )
    )  # fmt: skip
    if refused is not None:
        info["loop"] = f"general: {refused}"
    ran_robust_loop = isinstance(loop, functools.partial) and loop.func is _robust_run
    if not ran_robust_loop and has_mimic(robot.model):
        info["loop"] = (
            "general: the robot has mimic joints, whose dynamics (M q̈ = τ − b) have no "
            "compiled form"
        )
    trip = getattr(controller, "trip", None)
    if trip is not None:
        info["trip"] = trip.to_dict()
        if controller.monitor.on_trip == "raise":  # the compiled loops ran to the end
            raise controller.trip_error(CMD[int(np.searchsorted(t, trip.time))])
    eta = QDD - TAU @ A_e.T if A_e is not None else np.full((n, nv), np.nan)
    return SimulationResult(
        t=t, q=Q, v=V, q_ref=q_ref, v_ref=v_ref, a_ref=a_ref, tau=TAU, tau_command=CMD,
        v_hat=VHAT, eta_hat=EHAT, eta=eta, qdd=QDD,
        friction=plant.friction.torque(V), disturbance=plant.disturbance.torque(t),
        y=measured, Ts=Ts, robot=robot.name, controller=controller.name,
        joint_names=robot.joint_names, info=info,
    )  # fmt: skip


SATURATION_WARN_FRACTION = 0.05
"""Share of saturated samples on a joint above which a run warns (SaturationWarning)."""


def torque_info(
    robot,
    tau: np.ndarray,
    command: np.ndarray,
    limits: np.ndarray,
    *,
    warn: bool = True,
    evidence=None,
) -> dict:
    """What a result's info says about its robot and its torque saturation.

    ``saturated_fraction`` is, per joint, the share of samples whose applied torque differs
    from the command (clipped at the effort limit); ``robot_source`` is the robot's
    :class:`~lumptrack.model.robots.RobotSource` record, from which it can be rebuilt.

    Args:
        robot: The nominal robot.
        tau: Applied torque [N·m], ``(N, nv)``.
        command: Commanded torque [N·m], ``(N, nv)``.
        limits: The plant's torque limits [N·m], ``(nv,)``.
        warn: Issue a :class:`~lumptrack.errors.SaturationWarning` when a joint saturates
            on more than :data:`SATURATION_WARN_FRACTION` of the samples.
        evidence: Called (no arguments) when the warning is issued, it returns the sentence
            saying, from the run's evidence in time order, whether the limits or the
            controller are at fault (:func:`lumptrack.sim.diagnosis.run_saturation_evidence`);
            without it the warning does not blame either.
    """
    clipped = np.abs(command - tau) > 1e-9 * np.maximum(1.0, np.abs(command))
    fraction = clipped.mean(axis=0) if len(tau) else np.zeros(robot.nv)
    info = {"saturated_fraction": [float(f) for f in fraction]}
    source = getattr(robot, "source", None)
    if source is not None:
        info["robot_source"] = source.to_dict()
    bad = [k for k in np.argsort(-fraction) if fraction[k] > SATURATION_WARN_FRACTION]
    if warn and bad:
        worst = ", ".join(
            f"'{robot.joint_names[k]}' {fraction[k]:.0%} (limit {limits[k]:.4g})" for k in bad[:5]
        )
        cause = (
            evidence()
            if evidence is not None
            else "tracking_metrics(...).verdict says whether the limits or the gains are at "
            "fault; if the limits: lower the reference's speed, or raise torque_limits"
        )
        warnings.warn(
            f"robot '{robot.name}': the torque was clipped at the effort limits on a large "
            f"share of the samples: {worst}; {cause} (result.info['saturated_fraction'] has "
            "every joint)",
            SaturationWarning,
            stacklevel=3,
        )
    return info


def compiled_loop_runs(plant, controller: Controller, sensor: Sensor | None) -> bool:
    """Whether the compiled loop can run this plant, controller and sensor.

    Each declares it (``runs_compiled``; an exact sensor has ``exact``, one whose
    samples are the true positions with faults known in advance ``faults_only``): the
    robust law, lumptrack's Pinocchio plant and such sensors do, unless a subclass
    changes how they behave (see :class:`~lumptrack.control.controllers.Controller`).
    """
    return (
        getattr(controller, "runs_compiled", False)
        and getattr(plant, "runs_compiled", False)
        and (
            sensor is None
            or getattr(sensor, "exact", False)
            or getattr(sensor, "faults_only", False)
        )
    )


def _robust_run(plant, controller, t, Ts, references, q, v, progress, *, sensor=None):
    """The robust law on :mod:`lumptrack.sim._robust_loop` for one arm.

    The sensor is exact or gives the true positions with faults (none at the first
    sample). The controller ends in the state :meth:`RobustTrackingController.update`
    would have left it in.
    """
    faulty = None if sensor is None or sensor.exact else [sensor]
    try:
        records = run_robust_loop(
            [controller], [plant], t, Ts, [references], q, v,
            lambda time: plant._dynamics[id(plant.model_at(time))], progress, faulty,
        )  # fmt: skip
    except Diverged as bad:
        what = "the controller's torque command" if bad.what == "command" else "the joint velocity"
        raise_diverged(plant, controller, bad.time, bad.q_last, bad.values, what,
                  model_time=bad.model_time, Ts=Ts,
                  dropouts=(np.zeros(plant.nv, dtype=int), 1 + round(bad.time / Ts)))  # fmt: skip
    except TooManyBadSamples as bad:
        controller.load_state(*bad.estimator, bad.command, time=float(t[bad.period]),
                              guard=bad.guard)  # fmt: skip
        raise controller.bad_sample_error(bad.sample) from None
    estimates, positions = records.estimator
    controller.load_state(estimates, positions, records.command[0, -1], time=float(t[-1]),
                          guard=records.guard, trip_time=trip_time(records.guard, t))  # fmt: skip
    arrays = tuple(
        np.ascontiguousarray(x[0])
        for x in (records.q, records.v, records.tau, records.command, records.qdd,
                  records.v_hat, records.eta_hat)
    )  # fmt: skip
    layout = kernels.joint_layout(plant.robot.model)
    measured, dropouts, per_joint = measured_samples(
        None if faulty is None else sensor, t, arrays[0], layout
    )
    info = run_info(plant.nv, dropouts=dropouts, dropouts_per_joint=per_joint)
    return arrays, measured, info


def _general_loop(plant, controller, t, Ts, references, q, v, progress, *, sensor):
    """Any controller, plant and sensor: the loop of the module docstring, in Python."""
    robot, n = plant.robot, t.size
    nq, nv = robot.nq, robot.nv
    q_ref, v_ref, a_ref = references
    # records; the plant writes each period's end state straight into the next row
    Q, V = np.empty((n + 1, nq)), np.empty((n + 1, nv))
    Q[0], V[0] = q, v
    TAU, CMD, QDD = np.empty((n, nv)), np.empty((n, nv)), np.empty((n, nv))
    VHAT, EHAT = np.full((n, nv), np.nan), np.full((n, nv), np.nan)
    ideal = sensor.exact
    measured = None if ideal else np.empty((n, nq))
    joint_of_q = _joint_of_each_coordinate(robot)
    last_good = np.full(nq, np.nan)
    dropouts = 0
    dropouts_per_joint = np.zeros(nv, dtype=int)
    started = False
    startup = 0
    applied = None
    wants_state = controller.requires_true_state
    report_every = max(1, n // 50)
    for k in range(n):
        if k % DISTURBANCE_CHUNK == 0:
            chunk = slice(k, k + DISTURBANCE_CHUNK)
            disturbance = plant.disturbance_at_stages(t[chunk], Ts)
            samples = list(map(ReferenceSample, q_ref[chunk], v_ref[chunk], a_ref[chunk]))
        tk = t[k]
        q, v = Q[k], V[k]
        if ideal:  # the true configuration, finite: the last period's check saw to it
            y = q.copy()
        else:
            y = _measure(sensor, tk, q, nq)
            if not kernels.all_finite(y):
                bad = ~np.isfinite(y)
                held = np.isin(joint_of_q, joint_of_q[bad])
                y = np.where(held, last_good, y)
                dropouts += 1
                dropouts_per_joint[np.unique(joint_of_q[bad])] += 1
            last_good = measured[k] = y
        if not started and not kernels.all_finite(y):
            startup += 1  # no complete measurement yet: the drives stay off
            command = np.zeros(nv)
        else:
            started = True
            command = controller.update(
                tk, y, samples[k % DISTURBANCE_CHUNK], applied_torque=applied,
                true_state=TrueState(q.copy(), v.copy()) if wants_state else None,
            )  # fmt: skip
            vh, eh = controller.velocity_estimate, controller.eta_estimate
            if vh is not None:
                VHAT[k] = vh
            if eh is not None:
                EHAT[k] = eh
            if type(command) is not np.ndarray:
                command = np.asarray(command, dtype=float)
            if command.shape != (nv,):
                raise SettingsError(
                    f"controller '{controller.name}' returned a torque of shape "
                    f"{np.shape(command)}; it must return ({nv},) [N·m]"
                )
        CMD[k] = command
        applied = TAU[k]
        if not plant._advance(  # the checks of plant.step hold for the loop's own arrays
            tk, q, v, CMD[k], Ts, disturbance[k % DISTURBANCE_CHUNK],
            (Q[k + 1], V[k + 1], QDD[k]), applied, DIVERGENCE_SPEED,
        ):  # fmt: skip
            held = (dropouts_per_joint, k + 1)
            if not kernels.all_finite(CMD[k]):
                raise_diverged(plant, controller, tk, q, command, "the controller's torque command",
                          Ts=Ts, dropouts=held)  # fmt: skip
            raise_diverged(plant, controller, tk + Ts, q, V[k + 1], "the joint velocity",
                      model_time=tk, Ts=Ts, dropouts=held)  # fmt: skip
        if progress is not None and k % report_every == 0:
            progress(k / n)
    if not started:
        raise SensorError(
            f"the sensor gave no complete (all-finite) measurement in the whole run of {n} "
            f"samples ({n * Ts:g} s): every sample had a dropout on some joint"
        )
    if progress is not None:
        progress(1.0)
    info = run_info(nv, dropouts=dropouts, dropouts_per_joint=dropouts_per_joint,
                    startup_samples=startup)  # fmt: skip
    Q = Q[:n]
    return (Q, V[:n], TAU, CMD, QDD, VHAT, EHAT), Q.copy() if ideal else measured, info


def _measure(sensor: Sensor, t: float, q: np.ndarray, nq: int) -> np.ndarray:
    y = np.asarray(sensor.measure(t, q.copy()), dtype=float)
    if y.shape != (nq,):
        raise SensorError(
            f"sensor {type(sensor).__name__} returned a measurement of shape {y.shape} at "
            f"t = {t:.4f} s; it must return the configuration, shape ({nq},)"
        )
    return y


def _joint_of_each_coordinate(robot) -> np.ndarray:
    """Index of the joint each configuration coordinate belongs to, shape ``(nq,)``."""
    owner = np.empty(robot.nq, dtype=int)
    for index, joint in enumerate(robot.joints):
        width = 2 if joint.kind == "continuous" else 1
        owner[joint.idx_q : joint.idx_q + width] = index
    return owner
