r"""The robust closed loop on a :class:`~lumptrack.sim.mujoco_plant.MujocoPlant`, compiled.

:func:`~lumptrack.sim.simulate.simulate` runs a MuJoCo plant in its general loop: per
period a Python call of the controller's ``update`` and of the plant's step, which calls
MuJoCo's ``mj_forward`` and integrator through the Python bindings. Where the controller
is the robust law and the sensor is exact, this module runs the same periods in one
compiled call per chunk instead: a numba kernel calls MuJoCo's C functions
(``mj_forward``, ``mj_RungeKutta``/``mj_Euler``/``mj_implicit`` and ``mj_step``) at their
addresses in the ``libmujoco`` the ``mujoco`` wheel ships, on the plant's own ``mjModel``
and ``mjData``, with the controller's update (the kernel the compiled loop of
:mod:`lumptrack.sim._robust_loop` calls) in the same period.

It makes the calls the general loop makes, in the same order, with the same inputs: the
law's kernel, the saturation, the state written into ``qpos``/``qvel``, the warm start
cleared, the Simpson mean of the disturbance over each substep
(:func:`simpson_forcing`, which the plant's own step uses), the motor commands, then
MuJoCo. The results are the general loop's to the bit (``tests/test_mujoco_loop.py``).

Where it cannot run, :func:`refusal` says why and the general loop runs; the result's
``info["loop"]`` says which loop ran and, for the general one, why.
"""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from lumptrack import _kernels as kernels
from lumptrack.control.controllers import law_parameters
from lumptrack.sim._robust_loop import DISTURBANCE_CHUNK, DIVERGENCE_SPEED, trip_time

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")

COMPILED = (
    "compiled: MuJoCo's C API called from the compiled loop, the robust law in the same period"
)
"""``info["loop"]`` of a run of this loop."""

# What the kernel's integrator code means (the step after ``mj_forward``).
RK4, ONE_CALL = 0, 1
# Addresses of the MuJoCo functions, in the kernel's ``functions`` argument.
FORWARD, STEP, INTEGRATE, INTEGRATE_KIND = 0, 1, 2, 3
# Addresses of the data's arrays, in the kernel's ``fields`` argument.
QPOS, QVEL, QACC, QFRC_APPLIED, QACC_WARMSTART, CTRL, BAD_QACC, TIME = range(8)


# -- MuJoCo's C library -----------------------------------------------------------------------


def _library_path() -> Path | None:
    """The ``libmujoco`` the Python bindings load (the same file, so the same library)."""
    folder = Path(mujoco.__file__).parent
    found = sorted(folder.glob("libmujoco.so*")) + sorted(folder.glob("libmujoco*.dylib"))
    exact = [p for p in found if p.name.endswith(mujoco.__version__)]
    return (exact or found or [None])[0]


_LIBRARY: dict[str, object] = {}


def _functions() -> dict[str, int] | str:
    """Addresses of the C functions the kernel calls, or why they cannot be had."""
    if "functions" in _LIBRARY:
        return _LIBRARY["functions"]
    path = _library_path()
    if path is None:
        found = f"the mujoco wheel at {Path(mujoco.__file__).parent} ships no libmujoco to call"
    else:
        try:
            library = ctypes.CDLL(str(path))
            names = ("mj_forward", "mj_step", "mj_RungeKutta", "mj_Euler", "mj_implicit")
            found = {n: ctypes.cast(getattr(library, n), ctypes.c_void_p).value for n in names}
            _LIBRARY["library"] = library  # kept loaded
        except (OSError, AttributeError) as exc:
            found = f"MuJoCo's library {path} cannot be called ({exc})"
    _LIBRARY["functions"] = found
    return found


def _time_address(data: mujoco.MjData) -> int | None:
    """Address of ``data.time`` in the ``mjData`` struct, or ``None`` if not located.

    The bindings give no view of a scalar field. In the struct, ``time`` lies a few words
    before the ``qpos`` pointer, whose value is known; the word is found (once per
    process) by writing values through the bindings and reading them back there, and
    checked so on every data.
    """
    base = data._address
    offsets = _LIBRARY.get("time_offsets")
    if offsets is None:
        words = 1 << 16
        view = (ctypes.c_uint64 * words).from_address(base)
        qpos = data.qpos.ctypes.data
        end = next((i for i in range(words) if view[i] == qpos), None)
        offsets = [] if end is None else [8 * i for i in range(max(0, end - 16), end)]
    saved = data.time
    try:
        for probe in (1234.5678, -0.0625):
            data.time = probe
            offsets = [o for o in offsets if ctypes.c_double.from_address(base + o).value == probe]
    finally:
        data.time = saved
    if len(offsets) != 1:
        return None
    _LIBRARY["time_offsets"] = offsets
    return base + offsets[0]


# -- the kernel -------------------------------------------------------------------------------


@intrinsic
def _call_mj(typingctx, function, model, data):
    """``function(model, data)``: a ``void f(const mjModel *, mjData *)`` at an address."""

    def codegen(context, builder, signature, args):
        pointer = _ir_pointer()
        kind = ir.FunctionType(ir.VoidType(), [pointer, pointer])
        callee = builder.inttoptr(args[0], kind.as_pointer())
        builder.call(callee, [builder.inttoptr(x, pointer) for x in args[1:]])
        return context.get_dummy_value()

    return types.none(types.intp, types.intp, types.intp), codegen


@intrinsic
def _call_mj_n(typingctx, function, model, data, n):
    """``function(model, data, n)``: ``void f(const mjModel *, mjData *, int)``."""

    def codegen(context, builder, signature, args):
        pointer = _ir_pointer()
        kind = ir.FunctionType(ir.VoidType(), [pointer, pointer, ir.IntType(32)])
        callee = builder.inttoptr(args[0], kind.as_pointer())
        n32 = builder.trunc(args[3], ir.IntType(32))
        builder.call(callee, [builder.inttoptr(args[1], pointer),
                              builder.inttoptr(args[2], pointer), n32])  # fmt: skip
        return context.get_dummy_value()

    return types.none(types.intp, types.intp, types.intp, types.intp), codegen


@intrinsic
def _int32_pointer(typingctx, address):
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return types.CPointer(types.int32)(types.intp), codegen


def _ir_pointer():
    """LLVM's ``i8*``: every pointer argument of a MuJoCo function."""
    return ir.IntType(8).as_pointer()


SIMPSON = (1.0 / 6.0, 4.0 / 6.0, 1.0 / 6.0)
"""Simpson's weights of the three stage times of an RK4 step."""


@_jit
def simpson_forcing(disturbance, applied, motor_joints, out):
    """The generalized force of each substep: the Simpson mean of τ_d plus the torque.

    MuJoCo holds ``qfrc_applied`` over an integrator step, so τ_d enters as its RK4
    quadrature over the substep; a joint driven by a motor gets its torque through
    ``ctrl`` instead, so it is taken out of the applied force again.

    Args:
        disturbance: τ_d at the stage times [N·m], ``(3 substeps, nv)``.
        applied: The saturated torque [N·m], ``(nv,)``.
        motor_joints: The joints commanded through a motor, ``(m,)``.
        out: ``(substeps, nv)``.
    """
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            mean = (
                SIMPSON[0] * disturbance[3 * i, j]
                + SIMPSON[1] * disturbance[3 * i + 1, j]
                + SIMPSON[2] * disturbance[3 * i + 2, j]
            )
            out[i, j] = mean + applied[j]
        for j in motor_joints:
            out[i, j] -= applied[j]


@_jit
def _doubles(address, size):
    return numba.carray(kernels._float_pointer(address), (size,))


@_jit
def mujoco_run(address, k, stop, model, data, functions, fields, sizes, qadr, dadr, motors,
               gears, forcing, times):  # fmt: skip
    """Periods ``k`` … ``stop - 1`` of the robust law on MuJoCo.

    Args:
        address: :attr:`lumptrack._kernels.LoopBuffers.address` of one arm (records,
            law and estimator, disturbance samples of the chunk).
        k: First period.
        stop: One past the last period.
        model: Address of the ``mjModel``.
        data: Address of the ``mjData``.
        functions: Addresses of ``mj_forward``, ``mj_step``, the integrator, and its kind
            (``RK4`` or ``ONE_CALL``).
        fields: Addresses of the data's ``qpos`` … (``QPOS`` …), ``int`` of the bad-qacc
            warning counter, ``time``.
        sizes: MuJoCo's ``nq``, ``nv``, ``nu``.
        qadr: ``qpos`` index of each joint, ``(nv,)``.
        dadr: ``qvel`` index of each joint, ``(nv,)``.
        motors: ``(2, m)``: the joints driven by a motor, and the motors.
        gears: The motors' gears, ``(m,)``.
        forcing: Workspace ``(substeps, nv)``.
        times: Sample times [s], ``(N,)``.

    Returns:
        ``(status, period)``: ``LOOP_OK`` and ``stop``, or ``LOOP_TOO_MANY_BAD`` (the law's
        sample guard ended the run), ``LOOP_BAD_COMMAND`` (period's
        command not finite, nothing stepped) or ``LOOP_BAD_STATE`` (the state at its end
        is not finite or too fast, or MuJoCo found a bad acceleration) and the period.
    """
    F, G, R, D, layout, head = kernels._loop_arrays(address)
    nv, substeps = head[kernels.JOINTS], head[kernels.SUBSTEPS]
    o = kernels.BASE + 3 * substeps
    E = F[o : o + kernels.ESTIMATOR_ROWS]
    o += kernels.ESTIMATOR_ROWS
    law = F[o : o + kernels.LAW_ROWS]
    o += kernels.LAW_ROWS
    C = kernels._rows_as(head, o, (5, 3, nv))
    o += 15
    A_e = kernels._rows_as(head, o, (1, nv, nv))
    A_e_inv = kernels._rows_as(head, o + nv, (1, nv, nv))
    limits = F[o + 2 * nv]
    o += 2 * nv + 1
    state = F[o : o + kernels.GUARD_ROWS]
    last = F[o + kernels.GUARD_ROWS + kernels.LAST_ROW]
    M = kernels._measurements(head)
    speed = F[-1, 0]
    qpos, qvel = _doubles(fields[QPOS], sizes[0]), _doubles(fields[QVEL], sizes[1])
    qacc, qfrc = _doubles(fields[QACC], sizes[1]), _doubles(fields[QFRC_APPLIED], sizes[1])
    warmstart, ctrl = _doubles(fields[QACC_WARMSTART], sizes[1]), _doubles(fields[CTRL], sizes[2])
    bad_qacc = numba.carray(_int32_pointer(fields[BAD_QACC]), (1,))
    time = _doubles(fields[TIME], 1)
    forward, step, integrate, kind = functions[0], functions[1], functions[2], functions[3]
    for period in range(k, stop):
        y = R[kernels.R_Q, 0, period]
        v = R[kernels.R_V, 0, period, :nv]
        command = R[kernels.R_COMMAND, 0, period, :nv]
        applied = R[kernels.R_TAU, 0, period, :nv]
        previous = R[kernels.R_TAU, 0, period - 1, :nv] if period > 0 else applied
        if period > 0:
            last[:] = R[kernels.R_COMMAND, 0, period - 1, :nv]
        mode = kernels.START if period == 0 else kernels.ADVANCE
        # the one law; a nominal period: no C_period, κ, hold or near-nominal table is read
        # (``law``, of LAW_ROWS rows, stands for none)
        status = kernels.law_update(
            E, G[2:4], G[kernels.W_ROW : kernels.W_ROW + 2], state, y,
            R[kernels.R_Q_REF, 0, period], R[kernels.R_V_REF, 0, period, :nv],
            R[kernels.R_A_REF, 0, period, :nv], previous, last, law, C, C, A_e, A_e_inv,
            F[-1], False, layout, mode, M[period % M.shape[0], 0], True, command, law,
        )  # fmt: skip
        R[kernels.R_V_HAT, 0, period, :nv] = E[kernels.Z2]
        R[kernels.R_ETA_HAT, 0, period, :nv] = E[kernels.ETA]
        if status == kernels.TOO_MANY_BAD:
            return kernels.LOOP_TOO_MANY_BAD, period
        if not kernels.all_finite(command):
            return kernels.LOOP_BAD_COMMAND, period
        for i in range(nv):
            applied[i] = min(max(command[i], -limits[i]), limits[i])
        time[0] = times[period]
        for i in range(nv):
            qpos[qadr[i]] = y[i]
            qvel[dadr[i]] = v[i]
        warmstart[:] = 0.0
        simpson_forcing(D[period % D.shape[0]], applied, motors[0], forcing)
        for i in range(motors.shape[1]):
            ctrl[motors[1, i]] = applied[motors[0, i]] / gears[i]
        for s in range(substeps):
            for i in range(nv):
                qfrc[dadr[i]] = forcing[s, i]
            if s == 0:
                _call_mj(forward, model, data)
                for i in range(nv):
                    R[kernels.R_QDD, 0, period, i] = qacc[dadr[i]]
                if kind == RK4:
                    _call_mj_n(integrate, model, data, 4)
                else:
                    _call_mj(integrate, model, data)
            else:
                _call_mj(step, model, data)
        q1, v1 = R[kernels.R_Q, 0, period + 1], R[kernels.R_V, 0, period + 1, :nv]
        if bad_qacc[0] != 0:  # MuJoCo reset the state: the run diverged
            bad_qacc[0] = 0
            q1[:] = np.nan
            v1[:] = np.nan
            return kernels.LOOP_BAD_STATE, period
        for i in range(nv):
            q1[i] = qpos[qadr[i]]
            v1[i] = qvel[dadr[i]]
        if not (kernels.all_finite(v1) and kernels.all_finite(q1)):
            return kernels.LOOP_BAD_STATE, period
        if speed != math.inf:
            fastest = 0.0
            for i in range(nv):
                fastest = max(fastest, abs(v1[i]))
            if not fastest < speed:
                return kernels.LOOP_BAD_STATE, period
    return kernels.LOOP_OK, stop


# -- when it runs, and the run ----------------------------------------------------------------


def refusal(plant, controller, sensor, base: type) -> str | None:
    """Why the compiled MuJoCo loop cannot run these, or ``None`` if it can.

    ``base``: :class:`~lumptrack.sim.mujoco_plant.MujocoPlant`, whose step this loop
    reproduces (a subclass that changes it runs in the general loop).
    """
    MujocoPlant = base  # noqa: N806 (the class, passed in: the plant's module imports this one)
    if not getattr(controller, "runs_compiled", False):
        return "the controller is not the robust law of the compiled loop (runs_compiled)"
    if sensor is not None and not getattr(sensor, "exact", False):
        return "the sensor is not exact (it measures in Python)"
    for name in ("_advance", "step", "mujoco_model", "model_at", "disturbance_at_stages"):
        if getattr(type(plant), name) is not getattr(MujocoPlant, name):
            return f"{type(plant).__name__} overrides {name}, which the compiled loop would bypass"
    if np.any(plant._continuous):
        return (
            "continuous joints: their angles are converted with numpy's trigonometry, which "
            "compiled code does not reproduce to the bit"
        )
    if plant.nv != plant.robot.nq:
        return "the configuration has more coordinates than joints"
    functions = _functions()
    if isinstance(functions, str):
        return functions
    if not all(hasattr(x, "_address") for x in (plant._data, plant.mujoco_model(0.0))):
        return f"mujoco {mujoco.__version__}'s bindings give no struct addresses (_address)"
    if _time_address(plant._data) is None:
        return "this mujoco version's mjData layout is not the one the loop reads time from"
    return None


def run(plant, controller, t, Ts, references, q0, v0, progress):
    """The compiled periods of :func:`~lumptrack.sim.simulate.simulate` on a MuJoCo plant.

    Arguments and return as the loops of :mod:`lumptrack.sim.simulate` (records,
    measurements, info); the controller ends in the state its ``update`` would have left.

    Raises:
        SimulationDivergedError: As the general loop, with the same time and values.
    """
    from lumptrack.sim._preparation import raise_diverged, run_info

    n, nv, substeps = t.size, plant.nv, plant.substeps
    functions = _functions()
    data = plant._data
    layout = kernels.joint_layout(plant.robot.model)
    S = kernels.plant_workspace(np.zeros((3, nv)), np.ones((2, nv)), substeps)
    loop = kernels.LoopBuffers(
        S, law_parameters(controller), controller.estimator.coefficients,
        controller.A_e[None], controller.A_e_inv[None], plant.torque_limits, layout, substeps,
        Ts / substeps, DIVERGENCE_SPEED, n, DISTURBANCE_CHUNK,
    )  # fmt: skip
    R = loop.R
    R[kernels.R_Q, 0, 0], R[kernels.R_V, 0, 0, :nv] = q0, v0
    loop.M[:, 0] = Ts  # every period nominal: the plant's clock is the controller's
    for row, values in zip((kernels.R_Q_REF, kernels.R_V_REF, kernels.R_A_REF), references,
                           strict=True):  # fmt: skip
        R[row, 0, :n, : values.shape[1]] = values
    kind = RK4 if plant.integrator == "rk4" else ONE_CALL
    integrate = {"rk4": "mj_RungeKutta", "euler": "mj_Euler"}.get(plant.integrator, "mj_implicit")
    calls = np.array(
        [functions["mj_forward"], functions["mj_step"], functions[integrate], kind], np.int64
    )
    bad = data.warning.number[mujoco.mjtWarning.mjWARN_BADQACC :]
    fields = np.array(
        [data.qpos.ctypes.data, data.qvel.ctypes.data, data.qacc.ctypes.data,
         data.qfrc_applied.ctypes.data, data.qacc_warmstart.ctypes.data, data.ctrl.ctypes.data,
         bad.ctypes.data, _time_address(data)], np.int64,
    )  # fmt: skip
    sizes = np.array([data.qpos.size, data.qvel.size, data.ctrl.size], np.int64)
    qadr, dadr = plant._qadr.astype(np.int64), plant._dadr.astype(np.int64)
    motors = np.array([plant._motor_joints, plant._motor_ids], np.int64).reshape(2, -1)
    gears = np.ascontiguousarray(plant._motor_gears, dtype=float)
    forcing = np.empty((substeps, nv))
    for model in plant._mj.values():  # as the plant's step sets it on the model in force
        model.opt.timestep = Ts / substeps
    switches = sorted({c.time for c in plant.changes if c.time > 0.0})
    boundaries = {int(np.searchsorted(t, time, side="left")) for time in switches}
    report_every = max(1, n // 50) if progress is not None else n
    if progress is not None:
        progress(0.0)
    k = 0
    while k < n:
        stop = min(n, (k // DISTURBANCE_CHUNK + 1) * DISTURBANCE_CHUNK)
        stop = min(stop, (k // report_every + 1) * report_every)
        later = [b for b in boundaries if b > k]
        if later:
            stop = min(stop, min(later))
        if k % DISTURBANCE_CHUNK == 0:  # a new chunk of disturbance samples
            times = t[k : k + DISTURBANCE_CHUNK]
            loop.D[: times.size] = plant.disturbance_at_stages(times, Ts)
        model = plant.mujoco_model(float(t[k]))
        status, k = mujoco_run(
            loop.address, k, stop, model._address, data._address, calls, fields, sizes,
            qadr, dadr, motors, gears, forcing, t,
        )  # fmt: skip
        if status == kernels.LOOP_TOO_MANY_BAD:  # as update would: the state, then the error
            controller.load_state(*loop.estimator, R[kernels.R_COMMAND, 0, k, :nv].copy(),
                                  time=float(t[k]), guard=loop.guard)  # fmt: skip
            raise controller.bad_sample_error(R[kernels.R_Q, 0, k].copy())
        if status != kernels.LOOP_OK:
            held = (np.zeros(nv, dtype=int), k + 1)
            q = R[kernels.R_Q, 0, k].copy()
            if status == kernels.LOOP_BAD_COMMAND:
                command = R[kernels.R_COMMAND, 0, k, :nv].copy()
                raise_diverged(plant, controller, t[k], q, command,
                               "the controller's torque command", Ts=Ts, dropouts=held)  # fmt: skip
            raise_diverged(plant, controller, t[k] + Ts, q, R[kernels.R_V, 0, k + 1, :nv].copy(),
                           "the joint velocity", model_time=t[k], Ts=Ts, dropouts=held)  # fmt: skip
        if progress is not None and k < n and k % report_every == 0:
            progress(k / n)
    if progress is not None:
        progress(1.0)
    estimates, positions = loop.estimator
    controller.load_state(estimates, positions, R[kernels.R_COMMAND, 0, n - 1, :nv],
                          time=float(t[-1]), guard=loop.guard,
                          trip_time=trip_time(loop.guard, t))  # fmt: skip
    arrays = tuple(
        np.ascontiguousarray(R[row, 0, :n, : (plant.robot.nq if row == kernels.R_Q else nv)])
        for row in (kernels.R_Q, kernels.R_V, kernels.R_TAU, kernels.R_COMMAND, kernels.R_QDD,
                    kernels.R_V_HAT, kernels.R_ETA_HAT)
    )  # fmt: skip
    info = run_info(nv)
    info["loop"] = COMPILED
    return arrays, arrays[0].copy(), info
