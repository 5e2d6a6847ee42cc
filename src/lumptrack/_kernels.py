"""Compiled inner loops of the closed loop, shared by single runs and batches.

A closed-loop period makes a handful of ``pin.aba`` calls; what lies between them (the
RK4 stage arithmetic, friction, the estimator and the law) is a few dozen operations on
vectors of ``nv`` numbers. Written as numpy calls, the interpreter overhead of those
operations costs several times the dynamics. Here they are compiled with numba, so one
call does the work between two ``aba`` calls.

Conventions of every kernel:

- Arrays hold ``B`` arms one after another (``B = 1`` for a single run): a velocity
  is ``(B·nv,)`` and a configuration ``(B·nq,)``. Per-arm parameters are stacked the
  same way, so a batch is the same loop run over more rows.
- Arithmetic is scalar and in a fixed order, so an arm in a batch gets exactly the bits
  of the same arm run alone.
- A :func:`joint_layout` ``(nv, 2)`` describes one arm's configuration space: the
  first configuration index of each joint and whether it is a continuous joint (a unit
  complex number ``(cos θ, sin θ)``, ``nq = 2``, ``nv = 1``) or a plain coordinate
  (revolute or prismatic). The arithmetic is Pinocchio's (``integrate`` and
  ``difference`` on SO(2) and R), checked against it in the tests.
- Non-finite numbers propagate (no clipping hides a NaN), so the loop's divergence
  checks see them.

The module compiles on first use and caches the machine code next to the source.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from lumptrack.errors import SettingsError

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


def vector(x, size: int, name: str) -> np.ndarray:
    """``x`` as a contiguous float vector of ``size`` entries, or :class:`SettingsError`.

    The compiled kernels read exactly ``size`` numbers, so a wrong shape is refused here.
    """
    x = np.ascontiguousarray(x, dtype=float)
    if x.shape != (size,):
        raise SettingsError(f"{name} must have shape ({size},), got {x.shape}")
    return x


# -- configuration space -------------------------------------------------------------------


def joint_layout(model) -> np.ndarray:
    """``(nv, 2)`` int array: first configuration index and 1 for a continuous joint.

    Args:
        model: Pinocchio model with revolute, prismatic and continuous joints only.
    """
    rows = []
    for joint in model.joints[1:]:
        if joint.nq == joint.nv:
            rows.extend((joint.idx_q + i, 0) for i in range(joint.nv))
        elif (joint.nq, joint.nv) == (2, 1):
            rows.append((joint.idx_q, 1))
        else:  # robots.load_robot refuses these before a kernel sees them
            raise ValueError(f"joint {joint.shortname()} has no kernel arithmetic")
    return np.array(rows, dtype=np.int64).reshape(-1, 2)


@_jit
def _configuration_size(layout):
    last = layout.shape[0] - 1
    return layout[last, 0] + 1 + layout[last, 1]


@_jit
def integrate(q, dq, out, layout):
    """``out = q ⊕ dq`` for every arm; ``out`` may be ``q``."""
    nv = layout.shape[0]
    nq = _configuration_size(layout)
    for b in range(dq.size // nv):
        for j in range(nv):
            iq = b * nq + layout[j, 0]
            w = dq[b * nv + j]
            if layout[j, 1]:
                c, s = q[iq], q[iq + 1]
                cw, sw = math.cos(w), math.sin(w)
                x = cw * c - sw * s
                y = sw * c + cw * s
                renormalize = (3.0 - (x * x + y * y)) / 2.0  # as Pinocchio's SO(2)
                out[iq] = x * renormalize
                out[iq + 1] = y * renormalize
            else:
                out[iq] = q[iq] + w


@_jit
def difference(q0, q1, out, layout):
    """``out = q1 ⊖ q0`` for every arm (shortest angle on continuous joints)."""
    nv = layout.shape[0]
    nq = _configuration_size(layout)
    for b in range(out.size // nv):
        for j in range(nv):
            iq = b * nq + layout[j, 0]
            if layout[j, 1]:
                c0, s0, c1, s1 = q0[iq], q0[iq + 1], q1[iq], q1[iq + 1]
                out[b * nv + j] = math.atan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)
            else:
                out[b * nv + j] = q1[iq] - q0[iq]


# -- the plant: friction and the RK4 stages --------------------------------------------------

# Rows of the plant workspace ``S`` (each ``(B·nv,)``); rows from BASE on hold the
# applied torque plus τ_d at each stage time of the period (3 per substep).
V, VS, TOTAL, STEP, A0 = 0, 1, 2, 3, 4
KV, KA = 5, 9  # four rows each: the stage velocities and accelerations
COEFFICIENTS, SHARPNESS = 13, 16  # (Bν, Bf1, Bf2) and (s1, s2)
BASE = 18
# Rows of the configuration workspace ``Q`` (each ``(B·nq,)``).
Q, QS = 0, 1


def plant_workspace(
    friction_coefficients: np.ndarray, friction_sharpness: np.ndarray, substeps: int
) -> np.ndarray:
    """The plant workspace ``S`` of :func:`rk4_begin` and :func:`rk4_stage`.

    Args:
        friction_coefficients: (Bν, Bf1, Bf2) per joint of every arm, ``(3, B·nv)``.
        friction_sharpness: (s1, s2) [s/rad], ``(2, B·nv)``.
        substeps: RK4 steps per period.

    Returns:
        ``(BASE + 3 substeps, B·nv)``, holding the friction.
    """
    S = np.zeros((BASE + 3 * substeps, friction_coefficients.shape[1]))
    S[COEFFICIENTS : COEFFICIENTS + 3] = friction_coefficients
    S[SHARPNESS : SHARPNESS + 2] = friction_sharpness
    return S


@_jit
def _friction(S, i, v):
    """B_i(q̇) [N·m] in the order of JointFriction.torque.

    A term whose coefficient is zero is left out: adding the ``±0`` it would give changes
    no bit of the sum (its sign is that of the viscous term's), and it saves the
    ``tanh``, the larger part of a stage's arithmetic.
    """
    f = S[COEFFICIENTS, i] * v
    if S[COEFFICIENTS + 1, i] != 0.0:
        f = f + S[COEFFICIENTS + 1, i] * math.tanh(S[SHARPNESS, i] * v)
    if S[COEFFICIENTS + 2, i] != 0.0:
        f = f + S[COEFFICIENTS + 2, i] * math.tanh(S[SHARPNESS + 1, i] * v)
    return f


@_jit
def _stage_inputs(S, Qw, base, c, j, layout):
    """Stage inputs after stage ``j``: ``qs = q ⊕ c kv_j``, ``vs = v + c ka_j``, torque."""
    for i in range(S.shape[1]):
        S[STEP, i] = c * S[KV + j, i]
        vs = S[V, i] + c * S[KA + j, i]
        S[VS, i] = vs
        S[TOTAL, i] = S[base, i] - _friction(S, i, vs)
    integrate(Qw[Q], S[STEP], Qw[QS], layout)


@_jit
def _substep_start(S, Qw, base):
    """Stage 0 of a substep: the inputs are the state itself."""
    Qw[QS, :] = Qw[Q]
    for i in range(S.shape[1]):
        v = S[V, i]
        S[VS, i] = v
        S[TOTAL, i] = S[base, i] - _friction(S, i, v)


@_jit
def rk4_begin(S, Qw, q, v, command, limits, disturbance, applied):
    """Saturate the command, load the state and set up the first stage of a period.

    Args:
        S: Plant workspace (:func:`plant_workspace`).
        Qw: Configuration workspace ``(2, B·nq)``.
        q: Configuration at the period start, ``(B·nq,)``.
        v: Velocity [rad/s], ``(B·nv,)``.
        command: Torque command [N·m], ``(B·nv,)``.
        limits: Actuator limits [N·m] (inf for none), ``(B·nv,)``.
        disturbance: τ_d at the stage times [N·m], ``(3 substeps, B·nv)``.
        applied: Out: the command clipped to ``±limits``, held over the period [N·m].

    Returns:
        Whether the command is finite.
    """
    finite = True
    for i in range(command.size):
        x = command[i]
        if not math.isfinite(x):
            finite = False
        applied[i] = min(max(x, -limits[i]), limits[i])
    Qw[Q, :] = q
    S[V, :] = v
    for r in range(disturbance.shape[0]):
        for i in range(applied.size):
            S[BASE + r, i] = applied[i] + disturbance[r, i]
    _substep_start(S, Qw, BASE)
    return finite


@_jit
def rk4_stage(S, Qw, a, s, h, layout):
    """Take the acceleration of stage ``s`` and set up stage ``s + 1``.

    Stage ``s = 4 i + j`` is stage ``j`` of substep ``i``; its inputs are in rows
    ``Q[QS]``, ``S[VS]`` and ``S[TOTAL]``. After stage 3 the substep is combined,
    ``x ← x + h/6 (k0 + 2 k1 + 2 k2 + k3)``, into ``Q[Q]`` and ``S[V]``.

    Args:
        S: Plant workspace, loaded by :func:`rk4_begin`.
        Qw: Configuration workspace.
        a: q̈ [rad/s²] of the rigid body at the stage inputs, ``(B·nv,)``.
        s: Stage index.
        h: Substep [s].
        layout: :func:`joint_layout`.
    """
    i, j = s // 4, s % 4
    n = a.size
    for m in range(n):
        S[KV + j, m] = S[VS, m]
        S[KA + j, m] = a[m]
    if s == 0:
        S[A0, :] = a
    if j < 3:
        c = 0.5 * h if j < 2 else h
        _stage_inputs(S, Qw, BASE + 3 * i + (1 if j < 2 else 2), c, j, layout)
        return
    sixth = h / 6.0
    for m in range(n):
        S[STEP, m] = (((S[KV, m] + 2.0 * S[KV + 1, m]) + 2.0 * S[KV + 2, m]) + S[KV + 3, m]) * sixth
        dv = (((S[KA, m] + 2.0 * S[KA + 1, m]) + 2.0 * S[KA + 2, m]) + S[KA + 3, m]) * sixth
        S[V, m] = S[V, m] + dv
    integrate(Qw[Q], S[STEP], Qw[Q], layout)
    if BASE + 3 * (i + 1) < S.shape[0]:
        _substep_start(S, Qw, BASE + 3 * (i + 1))


@_jit
def rk4_finish(S, Qw, a, s, h, layout, q, v, a0, speed):
    """The last stage (:func:`rk4_stage`), then the result copied out and checked.

    Args:
        S: Plant workspace.
        Qw: Configuration workspace.
        a: q̈ [rad/s²] at the last stage's inputs, ``(B·nv,)``.
        s: Index of the last stage, ``4 substeps − 1``.
        h: Substep [s].
        layout: :func:`joint_layout`.
        q: Out: configuration at the period end, ``(B·nq,)``.
        v: Out: velocity at the period end [rad/s], ``(B·nv,)``.
        a0: Out: acceleration at the period start [rad/s²], ``(B·nv,)``.
        speed: Divergence bound [rad/s or m/s].

    Returns:
        Whether ``q`` is finite and every ``|v| < speed`` (:func:`state_is_sane`).
    """
    rk4_stage(S, Qw, a, s, h, layout)
    flush_tiny(Qw[Q])
    flush_tiny(S[V])
    q[:] = Qw[Q]
    v[:] = S[V]
    a0[:] = S[A0]
    return state_is_sane(q, v, speed)


# -- subnormal numbers -----------------------------------------------------------------------

FLUSH_BELOW = 1e-200
"""States smaller than this in magnitude are set to zero at the end of each period."""


@_jit
def flush_tiny(x):
    """Set every ``|x_i| < FLUSH_BELOW`` to zero, in place.

    A state decaying to rest heads for subnormal numbers (below 2.2e-308), on which x86
    arithmetic is some hundred times slower; there the rounding of gradual underflow even
    sustains a limit cycle near 1e-305, so a run at rest stays twice as expensive per
    period. Flushing only values below 2.2e-308 is not enough: their products with the
    loop's coefficients are subnormal too. Below 1e-200 (rad, rad/s, N·m …) nothing is
    physical, and products with any coefficient above 1e-100 stay normal.
    """
    for i in range(x.size):
        if abs(x[i]) < FLUSH_BELOW:
            x[i] = 0.0


# -- checks of the closed loop --------------------------------------------------------------


@_jit
def all_finite(x):
    """Whether every entry of ``x`` is finite."""
    for value in x:
        if not math.isfinite(value):
            return False
    return True


@_jit
def state_is_sane(q, v, speed):
    """Whether ``q`` is finite and every ``|v|`` is below ``speed`` (NaN is not)."""
    if not all_finite(q):
        return False
    for value in v:
        if not abs(value) < speed:
            return False
    return True


# -- the estimator and the robust law ---------------------------------------------------------

# Rows of the estimator workspace ``E`` (each ``(B·nv,)``).
Z2, ETA, INNOVATION, INCREMENT, INPUT, DZ1 = 0, 1, 2, 3, 4, 5
ESTIMATOR_ROWS = 6
# Rows of the estimator's configuration workspace ``Z`` (each ``(B·nq,)``).
Z1, Y_PREVIOUS = 0, 1
# Rows of the law's settings ``P`` (each ``(B·nv,)``): the tracking gains, the
# anti-peaking bounds (inf for none), 1 or 0 for cancelling η̂, the sample guard's jump
# speed (inf for none) and its run of bad samples that ends the update, the estimator's
# λ (for measured periods), the command limits: torque [N·m] and torque rate
# [N·m/s] (inf for none), 1 where the estimator is fed the unlimited command (the
# anti-windup off: only to show what it buys), and the sample guard's jump acceleration
# (0 for none: the jump check is then the speed alone).
K1, K2, V_MAX, ETA_MAX, USE_ETA, JUMP_SPEED, MAX_BAD, LAM, TAU_MAX, RATE_MAX, WINDUP = range(11)
JUMP_ACCELERATION = 11
# Then the safety monitor's (:func:`monitor_update`): 1 where the arm has a monitor (else
# nothing below is read), the bounds on the following error |y ⊖ q_r| [rad or m], on
# the time without a good sample [s], on |ẑ2| [rad/s] and |η̂| [rad/s²], the reference's
# and the sample's position bounds [rad or m] (a continuous joint has none), and the
# safe command's decay time constant [s] (0: zero torque at once); inf (−inf for a lower
# bound) for none.
MONITOR, FOLLOW_MAX, GOOD_TIMEOUT, Z2_BOUND, ETA_BOUND = 12, 13, 14, 15, 16
REF_LOW, REF_HIGH, POS_LOW, POS_HIGH, DECAY = 17, 18, 19, 20, 21
LAW_ROWS = 22


@_jit
def estimator_advance(E, Z, y_start, y_end, C, layout):
    """Propagate the estimate over one period (exact discretization).

    ``E[INPUT]`` must hold ``A_e τ`` with the torque applied over the period. In
    coordinates centred on ẑ1 the update of joint ``k`` is
    ``(δẑ1, ẑ2, η̂)⁺ = Σ_b C[b, :, k] X[b, k]`` with
    ``X = (ẑ2, η̂, y_start ⊖ ẑ1, y_end ⊖ y_start, A_e τ)``, summed in that order.

    Args:
        E: Estimator workspace ``(ESTIMATOR_ROWS, B·nv)``.
        Z: ``(2, B·nq)``: ẑ1 in row ``Z1``.
        y_start: Measured configuration at the period start, ``(B·nq,)``.
        y_end: Measured configuration at its end, ``(B·nq,)``.
        C: Coefficients ``(5, 3, B·nv)``
            (:func:`~lumptrack.control.estimator.estimator_coefficients`).
        layout: :func:`joint_layout`.
    """
    difference(Z[Z1], y_start, E[INNOVATION], layout)
    difference(y_start, y_end, E[INCREMENT], layout)
    for k in range(E.shape[1]):
        x0, x1, x2, x3, x4 = E[Z2, k], E[ETA, k], E[INNOVATION, k], E[INCREMENT, k], E[INPUT, k]
        for r, row in ((0, DZ1), (1, Z2), (2, ETA)):  # Z2 and ETA are read above
            total = C[0, r, k] * x0
            total += C[1, r, k] * x1
            total += C[2, r, k] * x2
            total += C[3, r, k] * x3
            E[row, k] = total + C[4, r, k] * x4
    integrate(Z[Z1], E[DZ1], Z[Z1], layout)


@_jit
def matvec(A, x, out):
    """``out = A x`` for every arm: ``A`` ``(B, nv, nv)``, row sums in column order."""
    nv = A.shape[1]
    for b in range(A.shape[0]):
        for i in range(nv):
            total = 0.0
            for j in range(nv):
                total += A[b, i, j] * x[b * nv + j]
            out[b * nv + i] = total


@_jit
def _clip(x, bound):
    """``x`` limited to ``[-bound, bound]``; NaN stays NaN."""
    if x > bound:
        return bound
    if x < -bound:
        return -bound
    return x


# How :func:`_estimate_and_law` treats the estimator at this sample.
ADVANCE, START, BUMPLESS = 0, 1, 2


@_jit
def _estimate_and_law(
    E, Z, y, q_r, v_r, a_r, P, C, A_e_inv, layout, mode, tau_last, dt, out, unlimited
):
    """The estimator step and the law, ``E[INPUT]`` holding ``A_e τ`` of the last period.

    ``mode`` is ``ADVANCE`` (one period with the coefficients ``C``), ``START`` (ẑ1 = y,
    ẑ2 = η̂ = 0) or ``BUMPLESS`` (ẑ1 = y, ẑ2 as it is, and η̂ chosen so that the command
    equals the torque whose ``A_e τ`` is in ``E[INPUT]``). The command is then limited
    (:func:`limit_command`); ``unlimited`` is left holding it before the limits.
    """
    if mode == START:
        Z[Z1, :] = y
        E[Z2, :] = 0.0
        E[ETA, :] = 0.0
    elif mode == BUMPLESS:
        Z[Z1, :] = y
    else:
        estimator_advance(E, Z, Z[Y_PREVIOUS], y, C, layout)
    flush_tiny(E[Z2])
    flush_tiny(E[ETA])
    flush_tiny(Z[Z1])
    Z[Y_PREVIOUS, :] = y
    difference(q_r, y, out, layout)  # the tracking error y ⊖ q_r, for now
    demand = E[INPUT]  # free once the estimator has used it
    for k in range(out.size):
        velocity = _clip(E[Z2, k], P[V_MAX, k])
        nu = -P[K1, k] * out[k] - P[K2, k] * (velocity - v_r[k])
        if mode == BUMPLESS:  # the η̂ for which the law returns the applied torque
            E[ETA, k] = (a_r[k] + nu) - demand[k]
        if P[USE_ETA, k] != 0.0:
            demand[k] = a_r[k] + nu - _clip(E[ETA, k], P[ETA_MAX, k])
        else:
            demand[k] = a_r[k] + nu
    matvec(A_e_inv, demand, out)
    flush_tiny(out)
    unlimited[:] = out
    limit_command(out, tau_last, P, dt, mode == ADVANCE)


@_jit
def limit_command(out, tau_last, P, dt, rate_limited):
    """The command limits, in place: first the rate, then the torque.

    When ``rate_limited`` (an advancing update: the last command is the torque the
    drives hold), ``τ ← clip(τ, τ_last − r dt, τ_last + r dt)`` with ``r = P[RATE_MAX]``
    [N·m/s] and ``dt`` the period [s]; then
    ``τ ← clip(τ, −τ_max, τ_max)`` with ``τ_max = P[TAU_MAX]`` [N·m]; an infinite bound
    leaves the command as it is (bit for bit). The torque clip comes last, so the
    command is always within ``±τ_max``, even where the last command was not. A NaN
    stays NaN (the callers guarantee finite inputs).
    """
    for k in range(out.size):
        x = out[k]
        rate = P[RATE_MAX, k]
        if rate_limited and rate < np.inf:
            step = rate * dt
            x = min(max(x, tau_last[k] - step), tau_last[k] + step)
        bound = P[TAU_MAX, k]
        if bound < np.inf:
            x = min(max(x, -bound), bound)
        out[k] = x


# -- measured periods ---------------------------------------------------------------------

TAYLOR_DEGREE = 14
"""Degree of the Taylor polynomial of :func:`period_coefficients` (after scaling to ≤ 1/2)."""


@_jit
def _matmul6(A, B, out):
    """``out = A B`` for 6 × 6 matrices whose lower-left 3 × 3 blocks are zero.

    The sums skip only terms that are exact zeros, in the full product's order.
    """
    for i in range(3):
        for j in range(3):
            total = 0.0
            for m in range(3):
                total += A[i, m] * B[m, j]
            out[i, j] = total
        for j in range(3, 6):
            total = 0.0
            for m in range(6):
                total += A[i, m] * B[m, j]
            out[i, j] = total
    for i in range(3, 6):
        for j in range(3):
            out[i, j] = 0.0
        for j in range(3, 6):
            total = 0.0
            for m in range(3, 6):
                total += A[i, m] * B[m, j]
            out[i, j] = total


@_jit
def _expm6(G, out):
    """``out = exp(G)`` for a 6 × 6 matrix: scaling and squaring of a Taylor polynomial.

    ``G`` is scaled by 2⁻ˢ to a 1-norm ≤ 1/2, where the degree-14 Taylor remainder is
    below 1e-19 relative, then squared ``s`` times. ``G`` must be block upper triangular
    (zero lower-left 3 × 3 block), as the estimator's augmented system is.
    """
    norm = 0.0
    for j in range(6):
        column = 0.0
        for i in range(6):
            column += abs(G[i, j])
        norm = max(norm, column)
    s = 0
    scale = 1.0
    while norm * scale > 0.5:
        scale *= 0.5
        s += 1
    X = np.empty((6, 6))
    P = np.empty((6, 6))
    T = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            X[i, j] = G[i, j] * scale
            P[i, j] = 1.0 if i == j else 0.0
    for degree in range(TAYLOR_DEGREE, 0, -1):  # Horner: P ← I + X P / degree
        _matmul6(X, P, T)
        for i in range(6):
            for j in range(6):
                P[i, j] = T[i, j] / degree + (1.0 if i == j else 0.0)
    for _ in range(s):
        _matmul6(P, P, T)
        P[:, :] = T
    out[:, :] = P


@_jit
def _joint_coefficients(lam, kappa, dt, linear, C, k):
    """``C[:, :, k]`` for gain λ [rad/s] over the period ``dt`` [s] (exact discretization).

    The augmented system of :func:`~lumptrack.control.estimator.discretize` is
    exponentiated in the dimensionless time λ t and the scaled states
    ``(ẑ1, ẑ2/λ, η̂/λ², y, ẏ dt, u/λ²)``, where every entry is of order λ·dt, then scaled
    back.
    """
    theta = lam * dt
    G = np.zeros((6, 6))
    for r in range(3):
        G[r, 0] = -kappa[r] * theta
        G[r, 3] = kappa[r] * theta
    G[0, 1] = theta
    G[1, 2] = theta
    G[1, 5] = theta
    G[3, 4] = 1.0
    X = np.empty((6, 6))
    _expm6(G, X)
    # exp(F dt)[i, j] = X[i, j] S[j] / S[i], S = (1, 1/λ, 1/λ², 1, dt, 1/λ²)
    S = np.array([1.0, 1.0 / lam, 1.0 / (lam * lam), 1.0, dt, 1.0 / (lam * lam)])
    for r in range(3):
        C[0, r, k] = X[r, 1] * S[1] / S[r]  # ẑ2 column of Phi
        C[1, r, k] = X[r, 2] * S[2] / S[r]  # η̂ column of Phi
        C[2, r, k] = X[r, 3] * S[3] / S[r]  # y_k
        C[3, r, k] = (X[r, 4] * S[4] / S[r]) / dt if linear else 0.0  # y_{k+1} − y_k
        C[4, r, k] = X[r, 5] * S[5] / S[r]  # u


@_jit
def period_coefficients(lam, kappa, dt, linear, C):
    """The estimator coefficients ``(5, 3, nv)`` for a period of ``dt`` [s].

    What :func:`~lumptrack.control.estimator.estimator_coefficients` computes with
    ``scipy.linalg.expm`` at construction, for any period; a joint with the λ of the joint
    before it reuses that joint's exponential.

    Args:
        lam: λ per joint [rad/s], ``(nv,)``.
        kappa: (κ1, κ2, κ3), ``(3,)``.
        dt: Period [s], > 0.
        linear: Linear measurement hold (else zero-order).
        C: Out, ``(5, 3, nv)``.
    """
    for k in range(lam.size):
        if k > 0 and lam[k] == lam[k - 1]:
            C[:, :, k] = C[:, :, k - 1]
        else:
            _joint_coefficients(lam[k], kappa, dt, linear, C, k)


# -- near-nominal periods ------------------------------------------------------------------

NEAR_ORDER = 8
"""Degree of the Taylor polynomial in ``dt − Ts`` of :func:`near_nominal_coefficients`."""

NEAR_ERROR = 1e-15
"""Bound on the truncation error of :func:`near_nominal_coefficients` (see
:func:`near_nominal_table`), relative to the column of the exact discretization it
approximates, in the λ-scaled coordinates."""

NEAR_LARGEST = 0.5
"""Widest near-nominal band [fractions of ``Ts``]: ``|dt − Ts| ≤ 0.5 Ts`` at most."""

# Rows of the near-nominal table ``T`` (each ``(nv,)``): Ts [s] and the band's half-width
# [s] (the same in every column), then the Taylor coefficients, order m, input b, row r
# in row NEAR_COEFFICIENTS + (5 m + b) 3 + r.
NEAR_TS, NEAR_BAND, NEAR_COEFFICIENTS = 0, 1, 2
NEAR_ROWS = NEAR_COEFFICIENTS + 15 * (NEAR_ORDER + 1)


def _scaled_generator(kappa) -> np.ndarray:
    """``N`` with ``F = λ D N D⁻¹``: the estimator's augmented generator, λ-scaled.

    ``F`` acts on ``(ẑ1, ẑ2, η̂, y, ẏ, u)``; ``D = diag(1, λ, λ², 1, λ, λ²)``.
    """
    N = np.zeros((6, 6))
    for r in range(3):
        N[r, 0], N[r, 3] = -kappa[r], kappa[r]
    N[0, 1] = N[1, 2] = N[1, 5] = N[3, 4] = 1.0
    return N


def near_nominal_bound(kappa, x) -> float:
    """Truncation bound of :func:`near_nominal_coefficients` at ``x = λ |dt − Ts|``.

    ``exp(F (Ts + δ)) = exp(F δ) exp(F Ts)``, so the coefficients for ``Ts + δ`` are a
    power series in ``x = λ δ`` whose terms are ``(N^m / m!) Φ̂(Ts) x^m`` (``Φ̂`` the
    λ-scaled ``exp(F Ts)``). Cut after degree ``M =`` :data:`NEAR_ORDER`, the rest of each
    column ``j`` is at most ``‖N^(M+1)‖₁ x^(M+1) / (M+1)! · exp(‖N‖₁ x) · ‖Φ̂[:, j]‖₁``;
    this returns the factor before ``‖Φ̂[:, j]‖₁``.
    """
    N = _scaled_generator(np.asarray(kappa, dtype=float))
    power = np.linalg.matrix_power(N, NEAR_ORDER + 1)
    norm = np.abs(N).sum(axis=0).max()
    return float(
        np.abs(power).sum(axis=0).max() * x ** (NEAR_ORDER + 1)
        / math.factorial(NEAR_ORDER + 1) * math.exp(norm * x)
    )  # fmt: skip


def near_nominal_table(lam, kappa, Ts, C, linear) -> np.ndarray:
    """The table of :func:`near_nominal_coefficients` for one controller.

    The band is the widest ``|dt − Ts| ≤ x / max λ`` whose :func:`near_nominal_bound` is
    at most :data:`NEAR_ERROR`, and at most :data:`NEAR_LARGEST` ``Ts``. The degree-0 terms
    are the nominal coefficients ``C`` themselves (the ``y_{k+1} − y_k`` column times
    ``Ts``), so the near-nominal path tends to the nominal one.

    Args:
        lam: λ per joint [rad/s], ``(nv,)``.
        kappa: (κ1, κ2, κ3).
        Ts: Nominal period [s].
        C: The nominal coefficients ``(5, 3, nv)``.
        linear: Linear measurement hold (else zero-order).

    Returns:
        ``(NEAR_ROWS, nv)``.
    """
    lam = np.asarray(lam, dtype=float)
    N = _scaled_generator(np.asarray(kappa, dtype=float))
    low, high = 0.0, 1.0
    for _ in range(60):  # bisection: the bound grows with x
        middle = 0.5 * (low + high)
        within = near_nominal_bound(kappa, middle) <= NEAR_ERROR
        low, high = (middle, high) if within else (low, middle)
    T = np.zeros((NEAR_ROWS, lam.size))
    T[NEAR_TS] = Ts
    T[NEAR_BAND] = min(low / lam.max(), NEAR_LARGEST * Ts)
    for k, lam_k in enumerate(lam):
        D = np.array([1.0, lam_k, lam_k**2, 1.0, lam_k, lam_k**2])
        Phi = np.zeros((6, 5))  # the columns of ẑ2, η̂, y, ẏ, u of exp(F Ts)
        Phi[:3] = C[:, :, k].T
        Phi[:3, 3] = C[3, :, k] * Ts if linear else 0.0
        Phi[3, 2] = 1.0
        Phi[3, 3], Phi[4, 3] = (Ts, 1.0) if linear else (0.0, 0.0)
        Phi[5, 4] = 1.0
        R = Phi * D[1:][None, :] / D[:, None]  # Φ̂, λ-scaled
        for m in range(NEAR_ORDER + 1):
            if m > 0:
                R = N @ R / m
            term = Phi[:3] if m == 0 else R[:3] * D[:3, None] / D[1:][None, :]
            for b in range(5):
                for r in range(3):
                    T[NEAR_COEFFICIENTS + (5 * m + b) * 3 + r, k] = term[r, b]
    return T


@_jit
def near_nominal_coefficients(T, lam, dt, C):
    """The coefficients for a period ``dt`` [s] near ``Ts``, if within the band.

    A Taylor polynomial of degree :data:`NEAR_ORDER` in ``x = λ (dt − Ts)`` per joint
    (Horner's rule), its coefficients from :func:`near_nominal_table`; the
    ``y_{k+1} − y_k`` column is then divided by ``dt``. A few dozen operations per run of
    equal λ, against a 6 × 6 exponential for :func:`period_coefficients`, whose result it
    equals to :data:`NEAR_ERROR` (plus rounding; tested).

    Args:
        T: :func:`near_nominal_table` ``(NEAR_ROWS, nv)``.
        lam: λ per joint [rad/s], ``(nv,)``.
        dt: The period [s].
        C: Out, ``(5, 3, nv)``.

    Returns:
        Whether ``|dt − Ts|`` is within the band (else ``C`` is untouched).
    """
    delta = dt - T[NEAR_TS, 0]
    if not abs(delta) <= T[NEAR_BAND, 0]:
        return False
    for k in range(lam.size):
        if k > 0 and lam[k] == lam[k - 1]:
            C[:, :, k] = C[:, :, k - 1]
            continue
        x = lam[k] * delta
        for b in range(5):
            for r in range(3):
                C[b, r, k] = T[NEAR_COEFFICIENTS + (5 * NEAR_ORDER + b) * 3 + r, k]
        for m in range(NEAR_ORDER - 1, -1, -1):  # Horner's rule, the 15 side by side
            for b in range(5):
                for r in range(3):
                    row = NEAR_COEFFICIENTS + (5 * m + b) * 3 + r
                    C[b, r, k] = C[b, r, k] * x + T[row, k]
        for r in range(3):
            C[3, r, k] = C[3, r, k] / dt
    return True


# -- inputs that no arm produces ------------------------------------------------------------

SAMPLE_LIMIT = 1e6
"""Largest |entry| of a sample [rad or m]: a larger one is treated as a non-finite one."""

REFERENCE_LIMIT = 1e6
"""Largest |entry| of a reference [rad, rad/s, rad/s²]: a larger one is refused."""

TORQUE_LIMIT = 1e9
"""Largest |applied torque| [N·m]: a larger one is treated as a non-finite one."""

LONGEST_PERIOD = 1e6
"""Longest period the estimator advances over [periods Ts]; a longer one is cut to it."""

PAIR_TOLERANCE = 1e-9
"""A continuous joint's ``(cos θ, sin θ)`` sample whose norm is off 1 by more is rescaled."""


@_jit
def all_within(x, bound):
    """Whether every ``|x_i| ≤ bound`` (NaN is not)."""
    for value in x:
        if not abs(value) <= bound:
            return False
    return True


@_jit
def unit_pairs(y, layout):
    """Rescale each continuous joint's ``(cos, sin)`` of ``y`` onto the unit circle, in place.

    Only a pair whose norm is off 1 by more than :data:`PAIR_TOLERANCE` is touched (so a
    sample that is already one keeps its bits). ``y`` may hold ``B`` arms one after
    another (``layout`` is one arm's); each arm is treated on its own.

    Returns:
        False if an arm has a pair ``(0, 0)`` or not finite (that arm's ``y`` untouched).
    """
    arm_nq = _configuration_size(layout)
    every = True
    for b in range(y.size // arm_nq):
        base, usable = b * arm_nq, True
        for j in range(layout.shape[0]):
            if layout[j, 1]:
                norm = math.hypot(y[base + layout[j, 0]], y[base + layout[j, 0] + 1])
                if not (norm > 0.0 and norm < math.inf):
                    usable = False
        if not usable:
            every = False
            continue
        for j in range(layout.shape[0]):
            if layout[j, 1]:
                iq = base + layout[j, 0]
                norm = math.hypot(y[iq], y[iq + 1])
                if abs(norm - 1.0) > PAIR_TOLERANCE:
                    y[iq] = y[iq] / norm
                    y[iq + 1] = y[iq + 1] / norm
    return every


# -- the law: the guarded update, the one definition every caller runs ----------------------

# Rows of the law's state ``G`` besides the estimator (each ``(B·nv,)``): the sample
# guard's counters and the last command before its limits (what the estimator is fed
# when the anti-windup is off).
CONSECUTIVE_BAD, BAD_SAMPLES, SINCE_GOOD, TORQUE_FALLBACKS, UNLIMITED = 0, 1, 2, 3, 4
# Then the safety monitor's trip (:func:`monitor_update`): the reason (a ``TRIP_*`` code)
# in the column of the joint that tripped (0 elsewhere and before a trip), the value and
# the bound there, and in every column of the arm the updates made since the trip.
TRIP_REASON, TRIP_VALUE, TRIP_BOUND, TRIP_UPDATES = 5, 6, 7, 8
GUARD_ROWS = 9
# What :func:`law_update` returns: the update is done (``UPDATED``; ``TOO_MANY_BAD``
# when a joint's run of bad samples has reached ``P[MAX_BAD]`` after it on an arm without
# a monitor; ``TRIPPED`` when an arm's monitor has tripped, now or before, and the
# command is the safe one), or refused with the state untouched.
UPDATED, WRONG_SIZE, BAD_REFERENCE, BAD_FIRST_SAMPLE, TOO_MANY_BAD, TRIPPED = range(6)
# Why the monitor tripped (``lumptrack.control.controllers.TripReason``; the exported C
# numbers its reasons alike), in the order the checks run.
TRIP_NONE, TRIP_REFERENCE, TRIP_NO_GOOD_SAMPLE, TRIP_BAD_SAMPLE_RUN = 0, 1, 2, 3
TRIP_POSITION, TRIP_FOLLOWING, TRIP_VELOCITY, TRIP_ETA = 4, 5, 6, 7


UNIT_TOLERANCE = PAIR_TOLERANCE
"""The same tolerance as :data:`PAIR_TOLERANCE` (the law renormalizes with :func:`unit_pairs`)."""


@_jit
def law_update(
    E, Z, W, G, y, q_r, v_r, a_r, tau_applied, tau_last, P, C, C_period, A_e, A_e_inv, kappa,
    linear, layout, mode, dt, nominal, out, near,
):  # fmt: skip
    """The robust law on a robot: sample guard, estimator, law and command limits.

    The one compiled definition of the controller: ``RobustTrackingController.update``
    (through :func:`law_update_at`), the compiled closed loop and the batch all call it.
    In order: a reference entry that is not finite or beyond :data:`REFERENCE_LIMIT`
    refuses the call with nothing touched, and so does a first sample (not advancing)
    beyond :data:`SAMPLE_LIMIT` or with a continuous joint's pair ``(0, 0)``; the torque
    the estimator is fed is the applied one (``tau_applied``: what the drives held, after
    every limit — the anti-windup), joint by joint replaced by the last command where it
    is not finite or beyond :data:`TORQUE_LIMIT`, or, where ``P[WINDUP]`` is 1, the last
    command before its limits (the estimator then absorbs the clipping: kept only to show
    what the anti-windup buys); when advancing, the estimator predicts each joint's
    sample, ``ŷ = ẑ1 ⊕ (ẑ2 dt + ½ (η̂ + A_e τ) dt²)``, and a sample beyond
    :data:`SAMPLE_LIMIT` (or not finite, or a continuous joint's pair ``(0, 0)``) or
    differing from ``ŷ`` by more than ``P[JUMP_SPEED] · (time since the joint's last good
    sample)`` is replaced by ``ŷ`` and counted; a continuous joint's pair off the unit
    circle (beyond :data:`PAIR_TOLERANCE`) is rescaled onto it (:func:`unit_pairs`); the
    estimator advances over ``dt`` with the construction-time coefficients ``C`` when
    ``nominal``, else with :func:`near_nominal_coefficients` (within its band) or
    :func:`period_coefficients` written into ``C_period``; then the law
    τ = A_e⁻¹(−η̂ + q̈_r + ν) and :func:`limit_command`; last, on an arm with a
    monitor (``P[MONITOR]``), :func:`monitor_update`: its checks, and the safe command
    in place of the law's once it has tripped (a run of bad samples then trips it
    instead of ending the update with ``TOO_MANY_BAD``).

    Arrays hold ``B`` arms one after another (the module's convention); ``kappa`` and
    ``linear`` (used for a measured period only) are those of every arm.

    Args:
        E: Estimator workspace ``(ESTIMATOR_ROWS, B·nv)``.
        Z: ``(2, B·nq)``: ẑ1 and the previous sample used.
        W: ``(2, B·nq)`` scratch; ``W[0]`` is left holding the sample used.
        G: The rest of the state ``(GUARD_ROWS, B·nv)``, updated.
        y: Measured configuration, ``(B·nq,)``.
        q_r: Reference configuration, ``(B·nq,)``.
        v_r: Reference velocity [rad/s], ``(B·nv,)``.
        a_r: Reference acceleration [rad/s²], ``(B·nv,)``.
        tau_applied: Torque applied over the last period [N·m], ``(B·nv,)``.
        tau_last: The last command [N·m], ``(B·nv,)``; must not be ``out``.
        P: Law settings ``(LAW_ROWS, B·nv)``.
        C: Estimator coefficients for the nominal period ``(5, 3, B·nv)``.
        C_period: Scratch ``(5, 3, B·nv)`` for another period's coefficients.
        A_e: ``(B, nv, nv)``.
        A_e_inv: ``(B, nv, nv)``.
        kappa: (κ1, κ2, κ3).
        linear: Linear measurement hold (else zero-order).
        layout: One arm's :func:`joint_layout`.
        mode: ``ADVANCE``, ``START`` or ``BUMPLESS`` (see :func:`_estimate_and_law`).
        dt: Period since the previous call [s] (used only when advancing).
        nominal: Whether ``dt`` is the nominal period.
        out: The torque command [N·m], ``(B·nv,)``.
        near: The arms' :func:`near_nominal_table` side by side ``(NEAR_ROWS, B·nv)``,
            read only for a period that is not nominal; an array with another number of
            rows is no table (every measured period then takes the exponential).

    Returns:
        ``UPDATED``, ``TOO_MANY_BAD`` or ``TRIPPED``; or ``WRONG_SIZE``,
        ``BAD_REFERENCE``, ``BAD_FIRST_SAMPLE`` with the state untouched.
    """
    nq, nv = Z.shape[1], out.size
    if y.size != nq or q_r.size != nq or v_r.size != nv or a_r.size != nv:
        return WRONG_SIZE
    if tau_applied.size != nv or tau_last.size != nv:
        return WRONG_SIZE
    bound = REFERENCE_LIMIT
    if not (all_within(q_r, bound) and all_within(v_r, bound) and all_within(a_r, bound)):
        return BAD_REFERENCE
    W[0, :] = y
    if mode != ADVANCE and not (all_within(y, SAMPLE_LIMIT) and unit_pairs(W[0], layout)):
        return BAD_FIRST_SAMPLE
    for k in range(nv):  # the torque the estimator is fed, held in ``out`` for now
        if P[WINDUP, k] != 0.0 and mode == ADVANCE:
            out[k] = G[UNLIMITED, k]
        elif abs(tau_applied[k]) <= TORQUE_LIMIT:
            out[k] = tau_applied[k]
        else:
            out[k] = tau_last[k]
            G[TORQUE_FALLBACKS, k] += 1.0
    matvec(A_e, out, E[INPUT])
    joints = layout.shape[0]
    arm_nq = nq // (nv // joints)
    if mode == ADVANCE:
        step = E[DZ1]  # scratch until the estimator writes it
        for k in range(nv):
            step[k] = E[Z2, k] * dt + 0.5 * (E[ETA, k] + E[INPUT, k]) * (dt * dt)
        integrate(Z[Z1], step, W[1], layout)  # the predicted sample ŷ
        deviation = E[INNOVATION]  # scratch too
        difference(W[1], y, deviation, layout)
        for k in range(nv):
            j = k % joints
            iq, width = (k // joints) * arm_nq + layout[j, 0], 1 + layout[j, 1]
            elapsed = G[SINCE_GOOD, k] + dt
            allowed = P[JUMP_SPEED, k] * elapsed + 0.5 * P[JUMP_ACCELERATION, k] * (
                elapsed * elapsed
            )
            good = abs(deviation[k]) <= allowed
            for i in range(iq, iq + width):
                good = good and abs(y[i]) <= SAMPLE_LIMIT
            if width == 2:  # a continuous joint's pair must have a direction
                good = good and math.hypot(y[iq], y[iq + 1]) > 0.0
            if good:
                G[CONSECUTIVE_BAD, k] = 0.0
                G[SINCE_GOOD, k] = 0.0
            else:
                for i in range(iq, iq + width):
                    W[0, i] = W[1, i]
                G[CONSECUTIVE_BAD, k] += 1.0
                G[BAD_SAMPLES, k] += 1.0
                G[SINCE_GOOD, k] += dt
        unit_pairs(W[0], layout)
        if not nominal:
            for b in range(nv // joints):  # each arm: its band, else the exponential
                arm = slice(b * joints, (b + 1) * joints)
                if not (
                    near.shape[0] == NEAR_ROWS
                    and near_nominal_coefficients(
                        near[:, arm], P[LAM, arm], dt, C_period[:, :, arm]
                    )
                ):
                    period_coefficients(P[LAM, arm], kappa, dt, linear, C_period[:, :, arm])
            C = C_period
    else:
        for k in range(nv):
            G[CONSECUTIVE_BAD, k] = 0.0
            G[SINCE_GOOD, k] = 0.0
    _estimate_and_law(
        E, Z, W[0], q_r, v_r, a_r, P, C, A_e_inv, layout, mode, tau_last, dt, out, G[UNLIMITED]
    )
    status = UPDATED
    for b in range(nv // joints):
        first = b * joints
        if P[MONITOR, first] != 0.0:
            if monitor_update(
                E, G, W[0], q_r, tau_applied, tau_last, P, layout, b, arm_nq, mode, dt, out
            ):
                status = TRIPPED
    for k in range(nv):
        if G[CONSECUTIVE_BAD, k] >= P[MAX_BAD, k] and P[MONITOR, k] == 0.0:
            return TOO_MANY_BAD
    return status


@_jit
def _tripped(G, first, joints):
    for k in range(first, first + joints):
        if G[TRIP_REASON, k] != 0.0:
            return True
    return False


@_jit
def _trip(G, k, reason, value, bound):
    G[TRIP_REASON, k] = reason
    G[TRIP_VALUE, k] = value
    G[TRIP_BOUND, k] = bound


@_jit
def _joint_error(y, q_r, iq, continuous):
    """``y ⊖ q_r`` of one joint (the arithmetic of :func:`difference`)."""
    if continuous:
        c0, s0, c1, s1 = q_r[iq], q_r[iq + 1], y[iq], y[iq + 1]
        return math.atan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)
    return y[iq] - q_r[iq]


@_jit
def _outside(G, q, P, low, high, reason, layout, b, arm_nq):
    """Whether a position of ``q`` (arm ``b``) leaves ``[P[low], P[high]]``; if so, trip.

    Joint by joint, the lower bound first; continuous joints have no position bounds, and
    a NaN is outside.
    """
    first = b * layout.shape[0]
    for j in range(layout.shape[0]):
        k, iq = first + j, b * arm_nq + layout[j, 0]
        if layout[j, 1] == 0:
            x = q[iq]
            if not x >= P[low, k]:
                _trip(G, k, reason, x, P[low, k])
                return True
            if not x <= P[high, k]:
                _trip(G, k, reason, x, P[high, k])
                return True
    return False


@_jit
def monitor_checks(E, G, y, q_r, P, layout, b, arm_nq):
    """The safety monitor's checks on arm ``b``, in order; the first failure trips it.

    Each check runs joint by joint; in order: the reference's position within
    ``[P[REF_LOW], P[REF_HIGH]]`` (``TRIP_REFERENCE``), the time since the joint's last
    good sample within ``P[GOOD_TIMEOUT]`` (``TRIP_NO_GOOD_SAMPLE``), the run of bad
    samples below ``P[MAX_BAD]`` (``TRIP_BAD_SAMPLE_RUN``), the sample's position within
    ``[P[POS_LOW], P[POS_HIGH]]`` (``TRIP_POSITION``), the following error ``|y ⊖ q_r|``
    within ``P[FOLLOW_MAX]`` (``TRIP_FOLLOWING``), ``|ẑ2|`` within ``P[Z2_BOUND]``
    (``TRIP_VELOCITY``) and ``|η̂|`` within ``P[ETA_BOUND]`` (``TRIP_ETA``). A NaN fails
    every check. Continuous joints have no position bounds.

    Returns:
        The reason (``TRIP_NONE`` if every check passed; else written into ``G``).
    """
    joints = layout.shape[0]
    first = b * joints
    if _outside(G, q_r, P, REF_LOW, REF_HIGH, TRIP_REFERENCE, layout, b, arm_nq):
        return TRIP_REFERENCE
    for k in range(first, first + joints):
        if not G[SINCE_GOOD, k] <= P[GOOD_TIMEOUT, k]:
            _trip(G, k, TRIP_NO_GOOD_SAMPLE, G[SINCE_GOOD, k], P[GOOD_TIMEOUT, k])
            return TRIP_NO_GOOD_SAMPLE
    for k in range(first, first + joints):
        if not G[CONSECUTIVE_BAD, k] < P[MAX_BAD, k]:
            _trip(G, k, TRIP_BAD_SAMPLE_RUN, G[CONSECUTIVE_BAD, k], P[MAX_BAD, k])
            return TRIP_BAD_SAMPLE_RUN
    if _outside(G, y, P, POS_LOW, POS_HIGH, TRIP_POSITION, layout, b, arm_nq):
        return TRIP_POSITION
    for j in range(joints):
        k, iq = first + j, b * arm_nq + layout[j, 0]
        x = _joint_error(y, q_r, iq, layout[j, 1] != 0)
        if not abs(x) <= P[FOLLOW_MAX, k]:
            _trip(G, k, TRIP_FOLLOWING, x, P[FOLLOW_MAX, k])
            return TRIP_FOLLOWING
    for k in range(first, first + joints):
        x = E[Z2, k]
        if not abs(x) <= P[Z2_BOUND, k]:
            _trip(G, k, TRIP_VELOCITY, x, P[Z2_BOUND, k])
            return TRIP_VELOCITY
    for k in range(first, first + joints):
        x = E[ETA, k]
        if not abs(x) <= P[ETA_BOUND, k]:
            _trip(G, k, TRIP_ETA, x, P[ETA_BOUND, k])
            return TRIP_ETA
    return TRIP_NONE


@_jit
def monitor_update(E, G, y, q_r, tau_applied, tau_last, P, layout, b, arm_nq, mode, dt, out):
    """The safety monitor of arm ``b`` after the law; the safe command if it has tripped.

    An arm that has not tripped runs :func:`monitor_checks`; an arm that has (now or at
    an earlier update, until the caller clears the ``TRIP_*`` rows: the re-arm) gets
    the safe command in ``out``: the torque applied over the last period (``tau_applied``,
    the last command where that is not finite or beyond :data:`TORQUE_LIMIT`) times
    ``exp(−dt / P[DECAY])`` (0 where ``P[DECAY]`` is 0), then the command limits of
    :func:`limit_command` (the rate only when advancing). So after a trip the torque
    decays to zero from what the drives held, with the time constant ``P[DECAY]`` [s].

    Returns:
        Whether the arm is tripped.
    """
    joints = layout.shape[0]
    first = b * joints
    if _tripped(G, first, joints):
        for k in range(first, first + joints):
            G[TRIP_UPDATES, k] += 1.0
    elif monitor_checks(E, G, y, q_r, P, layout, b, arm_nq) != TRIP_NONE:
        for k in range(first, first + joints):
            G[TRIP_UPDATES, k] = 0.0
    else:
        return False
    for k in range(first, first + joints):
        held = tau_applied[k] if abs(tau_applied[k]) <= TORQUE_LIMIT else tau_last[k]
        decay = P[DECAY, k]
        x = held * math.exp(-dt / decay) if decay > 0.0 else 0.0
        if mode == ADVANCE and P[RATE_MAX, k] < np.inf:
            step = P[RATE_MAX, k] * dt
            x = min(max(x, tau_last[k] - step), tau_last[k] + step)
        if P[TAU_MAX, k] < np.inf:
            x = min(max(x, -P[TAU_MAX, k]), P[TAU_MAX, k])
        out[k] = 0.0 if abs(x) < FLUSH_BELOW else x
    return True


# A controller's :func:`law_update` through one address (what ``update`` calls per
# sample): the int table :func:`update_table` builds holds the sizes, two settings and the
# addresses of the arrays that stay fixed for the controller's life, so a call passes
# only the sample's vectors (each array argument costs the interpreter more than the
# arithmetic of a joint) and the kernel's views of the fixed arrays count no references.
U_JOINTS, U_COORDINATES, U_LINEAR = 0, 1, 2
U_E, U_Z, U_W, U_G, U_P, U_C, U_C_PERIOD, U_A_E, U_A_E_INV = 3, 4, 5, 6, 7, 8, 9, 10, 11
U_KAPPA, U_LAYOUT, U_NEAR = 12, 13, 14
UPDATE_TABLE = 15


def update_table(E, Z, W, G, P, C, C_period, A_e, A_e_inv, kappa, layout, linear, near):
    """The int64 table :func:`law_update_at` reads, and the arrays it points into.

    Args: the state and settings of :func:`law_update` for one arm (``A_e`` and
    ``A_e_inv`` ``(nv, nv)``, ``near`` its :func:`near_nominal_table`).

    Returns:
        ``(table, arrays)``: the table ``(UPDATE_TABLE,)``, valid while ``arrays`` (the
        same arrays, C-contiguous) live and none is replaced; the address to pass is
        ``table.ctypes.data``.

    Raises:
        ValueError: An array that is not C-contiguous of the kernel's dtype.
    """
    floats = (E, Z, W, G, P, C, C_period, A_e, A_e_inv, kappa)
    for x in (*floats, near):
        if x.dtype != np.float64 or not x.flags.c_contiguous:
            raise ValueError("the controller's arrays must be C-contiguous float64")
    if layout.dtype != np.int64 or not layout.flags.c_contiguous:
        raise ValueError("the joint layout must be C-contiguous int64")
    arrays = (*floats, layout, near)
    table = np.zeros(UPDATE_TABLE, dtype=np.int64)
    table[U_JOINTS], table[U_COORDINATES] = layout.shape[0], Z.shape[1]
    table[U_LINEAR] = 1 if linear else 0
    table[U_E : U_NEAR + 1] = [x.ctypes.data for x in arrays]
    return table, arrays


@_jit
def law_update_at(address, y, q_r, v_r, a_r, tau_applied, tau_last, mode, dt, nominal, out):
    """:func:`law_update` on the fixed arrays of an :func:`update_table` at ``address``.

    Args:
        address: ``table.ctypes.data`` of :func:`update_table`.
        y: Measured configuration, ``(nq,)``.
        q_r: Reference configuration, ``(nq,)``.
        v_r: Reference velocity [rad/s], ``(nv,)``.
        a_r: Reference acceleration [rad/s²], ``(nv,)``.
        tau_applied: Torque applied over the last period [N·m], ``(nv,)``.
        tau_last: The last command [N·m], ``(nv,)``.
        mode: ``ADVANCE``, ``START`` or ``BUMPLESS``.
        dt: Period since the previous call [s] (used only when advancing).
        nominal: Whether ``dt`` is the nominal period.
        out: The torque command [N·m], ``(nv,)``.

    Returns:
        :func:`law_update`'s status.
    """
    head = numba.carray(_int_pointer(address), (UPDATE_TABLE,))
    nv, nq = head[U_JOINTS], head[U_COORDINATES]
    E = numba.carray(_float_pointer(head[U_E]), (ESTIMATOR_ROWS, nv))
    Z = numba.carray(_float_pointer(head[U_Z]), (2, nq))
    W = numba.carray(_float_pointer(head[U_W]), (2, nq))
    G = numba.carray(_float_pointer(head[U_G]), (GUARD_ROWS, nv))
    P = numba.carray(_float_pointer(head[U_P]), (LAW_ROWS, nv))
    C = numba.carray(_float_pointer(head[U_C]), (5, 3, nv))
    C_period = numba.carray(_float_pointer(head[U_C_PERIOD]), (5, 3, nv))
    A_e = numba.carray(_float_pointer(head[U_A_E]), (1, nv, nv))
    A_e_inv = numba.carray(_float_pointer(head[U_A_E_INV]), (1, nv, nv))
    kappa = numba.carray(_float_pointer(head[U_KAPPA]), (3,))
    layout = numba.carray(_int_pointer(head[U_LAYOUT]), (nv, 2))
    near = numba.carray(_float_pointer(head[U_NEAR]), (NEAR_ROWS, nv))
    return law_update(
        E, Z, W, G, y, q_r, v_r, a_r, tau_applied, tau_last, P, C, C_period, A_e, A_e_inv, kappa,
        head[U_LINEAR] != 0, layout, mode, dt, nominal, out, near,
    )  # fmt: skip


# -- the robust closed loop, a whole period between two aba calls ----------------------------

# Between two ``aba`` calls the loop makes one kernel call, and what that call costs
# beyond its arithmetic is set by its arguments: each array argument costs the interpreter
# about as much as a dozen of the operations the call then makes, and inside the call
# every view of an array handed in from Python counts references to it (two atomic
# operations each; a period makes some fifty views). So the loop's arrays are reached
# through one address: :class:`LoopBuffers` keeps them alive, and the header of its int
# buffer holds their sizes and addresses; a kernel makes views of them that count no
# references (``numba.carray``), then runs the same kernels as ``update`` and ``step``.
# Even the stage's acceleration is read at an address: where ``aba`` leaves it (the
# ``ddq`` of the Pinocchio data), so no array passes from Python per call.
#
# The velocity-sized buffer ``F`` ``(·, B·nv)`` holds, from row 0 on, the plant workspace
# ``S``, the estimator workspace, the law settings, the estimator coefficients (15 rows),
# A_e and A_e⁻¹ (``nv`` rows each, ``(B, nv, nv)`` in C order), the torque limits, the
# rest of the law's state (:data:`GUARD_ROWS`), the rows of :data:`F_SCRATCH`, the
# substep [s] (in column 0) and the divergence speed (column 0 of the last row); ``G``
# ``(G_ROWS, B·nq)`` holds the configuration workspace, the estimator's configurations,
# the reference configuration of the period, the law's scratch and the sample the law
# reads. ``M`` ``(chunk, 2 + B·nv)`` holds per period of the chunk the measured period
# ``t_k − t_{k−1}`` [s], 1 where a sample has a fault, and the faults: per joint an
# offset along the joint [rad or m] added to the true position (0: exact; NaN: a
# dropout, the joint's last sample held).
# Header of the int buffer (then the :func:`joint_layout`, ``(nv, 2)``):
ARMS, JOINTS, COORDINATES, SUBSTEPS, PERIODS, CHUNK, F_ROWS = 0, 1, 2, 3, 4, 5, 6
F_ADDRESS, G_ADDRESS, R_ADDRESS, D_ADDRESS, ACCELERATION_ADDRESS = 7, 8, 9, 10, 11
M_ADDRESS, FAULTS = 12, 13
HEADER = 14
# Scratch rows of ``F`` (offsets from the first) and rows of ``G``: the period's command,
# applied torque, reference velocity and acceleration, and the last command; the
# reference configuration, the law's scratch and the sample.
COMMAND_ROW, APPLIED_ROW, V_REF_ROW, A_REF_ROW, LAST_ROW = 0, 1, 2, 3, 4
F_SCRATCH = 5
Q_REF_ROW, W_ROW, SAMPLE_ROW, G_ROWS = 4, 5, 7, 8
# Rows of the records ``R`` ``(RECORD_ROWS, B, N + 1, nq)``: arm-major, so that each arm's
# record is one block (velocity-sized records use the first ``nv`` columns; the references
# have N rows of use).
R_Q, R_V, R_TAU, R_COMMAND, R_QDD, R_V_HAT, R_ETA_HAT, R_Q_REF, R_V_REF, R_A_REF = range(10)
RECORD_ROWS = 10
# What :func:`loop_begin`, :func:`loop_period` and :func:`loop_run` return.
LOOP_OK, LOOP_BAD_COMMAND, LOOP_BAD_STATE, LOOP_DYNAMICS_FAILED, LOOP_TOO_MANY_BAD = range(5)


class LoopBuffers:
    """The arrays of one run of the compiled loop, reached by the kernels through :attr:`address`.

    Args:
        S: Plant workspace holding the friction (:func:`plant_workspace`).
        law: Law parameters ``(LAW_ROWS, B·nv)``.
        C: Estimator coefficients ``(5, 3, B·nv)``.
        A_e: ``(B, nv, nv)``.
        A_e_inv: ``(B, nv, nv)``.
        limits: Actuator limits [N·m] (inf for none), ``(B·nv,)``.
        layout: One arm's :func:`joint_layout`.
        substeps: RK4 steps per period.
        h: Substep [s].
        speed: Divergence bound on ``|v|`` [rad/s or m/s].
        periods: ``N``.
        chunk: Periods of disturbance samples :attr:`D` holds.

    Attributes:
        F: Velocity-sized buffer (see above).
        G: Configuration-sized buffer.
        R: Records ``(RECORD_ROWS, B, N + 1, nq)``; row ``k`` of ``R_Q`` and ``R_V`` is
            the state at ``t_k``, rows ``R_Q_REF`` … the reference, to be filled by the
            caller (and row 0 of ``R_Q`` and ``R_V``).
        D: τ_d at the stage times of ``chunk`` periods, period ``k`` in row ``k % chunk``,
            ``(chunk, 3 substeps, B·nv)``, to be filled by the caller.
        M: The measured periods and the sample faults of ``chunk`` periods (see above),
            to be filled by the caller.
        stage_inputs: ``(q_s, v_s, τ_total)``, views of the buffers to call ``aba`` with.
        acceleration: ``(B·nv,)``, where the kernels read q̈ of a stage unless
            :meth:`read_acceleration_from` points them elsewhere.
        address: What the loop kernels take. Valid while this object lives; the arrays
            must not be replaced.
    """

    def __init__(self, S, law, C, A_e, A_e_inv, limits, layout, substeps, h, speed, periods, chunk):
        B, nv = A_e.shape[0], layout.shape[0]
        nq = int(layout[-1, 0] + 1 + layout[-1, 1])
        bv, bq = B * nv, B * nq
        scalars = np.zeros((2, bv))
        scalars[:, 0] = h, speed
        blocks = [S, np.zeros((ESTIMATOR_ROWS, bv)), law, C.reshape(15, bv)]
        blocks += [A_e.reshape(nv, bv), A_e_inv.reshape(nv, bv), limits.reshape(1, bv)]
        blocks += [np.zeros((GUARD_ROWS + F_SCRATCH, bv)), scalars]
        self.F = np.ascontiguousarray(np.concatenate(blocks), dtype=float)
        self.G = np.zeros((G_ROWS, bq))
        self.R = np.empty((RECORD_ROWS, B, periods + 1, nq))
        self.D = np.zeros((chunk, 3 * substeps, bv))
        self.M = np.zeros((chunk, 2 + bv))
        self.acceleration = np.zeros(bv)
        self._source = self.acceleration
        header = [B, nv, nq, substeps, periods, chunk, self.F.shape[0]]
        header += [x.ctypes.data for x in (self.F, self.G, self.R, self.D, self.acceleration)]
        header += [self.M.ctypes.data, 0]
        self._I = np.array(header + list(layout.ravel()), dtype=np.int64)
        self.address = self._I.ctypes.data
        self.stage_inputs = self.G[QS], self.F[VS], self.F[TOTAL]

    def expect_faults(self) -> None:
        """Have the law read its samples with the faults of :attr:`M` (else the true q)."""
        self._I[FAULTS] = 1

    @property
    def has_faults(self) -> bool:
        """Whether the law reads its samples with the faults of :attr:`M`."""
        return bool(self._I[FAULTS])

    def read_acceleration_from(self, source: np.ndarray) -> None:
        """Have the kernels read each stage's q̈ from ``source``, ``(B·nv,)`` float64.

        ``source`` is kept alive here; its memory must not move (the ``ddq`` of a
        Pinocchio data, where ``pin.aba`` writes its result, or :attr:`acceleration`).
        """
        if source.dtype != np.float64 or source.shape != self.acceleration.shape:
            raise ValueError(f"acceleration source must be {self.acceleration.shape} float64")
        if not source.flags.c_contiguous:
            raise ValueError("acceleration source must be contiguous")
        self._source = source
        self._I[ACCELERATION_ADDRESS] = source.ctypes.data

    @property
    def estimator(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the estimator workspace and its configurations ``(ẑ1, last y)``."""
        o = BASE + 3 * int(self._I[SUBSTEPS])
        return self.F[o : o + ESTIMATOR_ROWS].copy(), self.G[2:4].copy()

    @property
    def guard(self) -> np.ndarray:
        """A copy of the rest of the law's state, ``(GUARD_ROWS, B·nv)``."""
        nv = int(self._I[JOINTS])
        o = BASE + 3 * int(self._I[SUBSTEPS]) + ESTIMATOR_ROWS + LAW_ROWS + 15 + 2 * nv + 1
        return self.F[o : o + GUARD_ROWS].copy()


@intrinsic
def _float_pointer(typingctx, address):
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return types.CPointer(types.float64)(types.intp), codegen


@intrinsic
def _int_pointer(typingctx, address):
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return types.CPointer(types.int64)(types.intp), codegen


@_jit
def _loop_arrays(address):
    """Views ``(F, G, R, D, layout, header)`` of a :class:`LoopBuffers`."""
    head = numba.carray(_int_pointer(address), (HEADER,))
    B, nv, nq = head[ARMS], head[JOINTS], head[COORDINATES]
    F = numba.carray(_float_pointer(head[F_ADDRESS]), (head[F_ROWS], B * nv))
    G = numba.carray(_float_pointer(head[G_ADDRESS]), (G_ROWS, B * nq))
    R = numba.carray(_float_pointer(head[R_ADDRESS]), (RECORD_ROWS, B, head[PERIODS] + 1, nq))
    D = numba.carray(_float_pointer(head[D_ADDRESS]), (head[CHUNK], 3 * head[SUBSTEPS], B * nv))
    layout = numba.carray(_int_pointer(address + 8 * HEADER), (nv, 2))
    return F, G, R, D, layout, head


@_jit
def _measurements(head):
    """The view ``M`` of a :class:`LoopBuffers`."""
    width = 2 + head[ARMS] * head[JOINTS]
    return numba.carray(_float_pointer(head[M_ADDRESS]), (head[CHUNK], width))


@_jit
def faulty_sample(q, offsets, out, layout, hold):
    """``out ← q ⊕ offsets`` joint by joint, for every arm: a sample with faults.

    An offset of 0 copies the joint's coordinates of ``q`` (bit for bit); a NaN offset
    is a dropout: with ``hold`` the joint's coordinates of ``out`` (the last sample) are
    kept, else they become NaN; another offset moves the joint along itself (on a
    continuous joint, the arithmetic of :func:`integrate`).

    Args:
        q: True configuration, ``(B·nq,)``.
        offsets: Per joint [rad or m], ``(B·nv,)``.
        out: The sample, ``(B·nq,)``; ``out`` may not be ``q``.
        layout: :func:`joint_layout`.
        hold: Keep a dropped-out joint's last sample (else NaN).
    """
    nv = layout.shape[0]
    nq = _configuration_size(layout)
    for b in range(offsets.size // nv):
        for j in range(nv):
            iq = b * nq + layout[j, 0]
            w = offsets[b * nv + j]
            if w == 0.0:
                out[iq] = q[iq]
                if layout[j, 1]:
                    out[iq + 1] = q[iq + 1]
            elif math.isnan(w):
                if not hold:
                    out[iq] = math.nan
                    if layout[j, 1]:
                        out[iq + 1] = math.nan
            elif layout[j, 1]:
                c, s = q[iq], q[iq + 1]
                cw, sw = math.cos(w), math.sin(w)
                x = cw * c - sw * s
                y = sw * c + cw * s
                renormalize = (3.0 - (x * x + y * y)) / 2.0
                out[iq] = x * renormalize
                out[iq + 1] = y * renormalize
            else:
                out[iq] = q[iq] + w


@_jit
def _acceleration(head):
    """The stage's q̈, where :meth:`LoopBuffers.read_acceleration_from` says."""
    return numba.carray(_float_pointer(head[ACCELERATION_ADDRESS]), (head[ARMS] * head[JOINTS],))


@_jit
def _gather(R, row, k, x, width):
    """``x`` (all arms, flat) ← ``R[row, b, k, :width]`` of every arm ``b``."""
    for b in range(R.shape[1]):
        for i in range(width):
            x[b * width + i] = R[row, b, k, i]


@_jit
def _scatter(x, R, row, k, width):
    """``R[row, b, k, :width]`` of every arm ``b`` ← ``x`` (all arms, flat)."""
    for b in range(R.shape[1]):
        for i in range(width):
            R[row, b, k, i] = x[b * width + i]


@_jit
def _rows_as(head, row, shape):
    """Rows ``row …`` of ``F`` viewed with ``shape`` (C order), as a reshape would."""
    address = head[F_ADDRESS] + 8 * row * head[ARMS] * head[JOINTS]
    return numba.carray(_float_pointer(address), shape)


@_jit
def _begin(F, G, R, D, layout, head, k):
    B, nv, nq = head[ARMS], head[JOINTS], head[COORDINATES]
    bv = B * nv
    o = BASE + 3 * head[SUBSTEPS]
    S, E = F[:o], F[o : o + ESTIMATOR_ROWS]
    o += ESTIMATOR_ROWS
    law = F[o : o + LAW_ROWS]
    o += LAW_ROWS
    C = _rows_as(head, o, (5, 3, bv))  # views without numba's reshape (a helper call)
    o += 15
    A_e = _rows_as(head, o, (B, nv, nv))
    A_e_inv = _rows_as(head, o + nv, (B, nv, nv))
    limits = F[o + 2 * nv]
    o += 2 * nv + 1
    state = F[o : o + GUARD_ROWS]
    o += GUARD_ROWS
    command, applied, last = F[o + COMMAND_ROW], F[o + APPLIED_ROW], F[o + LAST_ROW]
    v_ref, a_ref, q_ref = F[o + V_REF_ROW], F[o + A_REF_ROW], G[Q_REF_ROW]
    y = G[Q]  # the period's start state, where the last period (or the caller) left it
    M = _measurements(head)
    row = M[k % M.shape[0]]
    if head[FAULTS] != 0:  # the sample the sensor gives: y with its faults
        if row[1] != 0.0:
            faulty_sample(y, row[2:], G[SAMPLE_ROW], layout, True)
        else:
            G[SAMPLE_ROW, :] = y
        y = G[SAMPLE_ROW]
    _gather(R, R_Q_REF, k, q_ref, nq)
    _gather(R, R_V_REF, k, v_ref, nv)
    _gather(R, R_A_REF, k, a_ref, nv)
    last[:] = command
    # a nominal period: neither C_period, κ, the hold nor a near-nominal table is read
    # (``law`` has LAW_ROWS rows, so it is no table)
    status = law_update(
        E, G[2:4], G[W_ROW : W_ROW + 2], state, y, q_ref, v_ref, a_ref, applied, last, law, C,
        C, A_e, A_e_inv, F[-1], False, layout, START if k == 0 else ADVANCE, row[0], True,
        command, law,
    )  # fmt: skip
    _scatter(command, R, R_COMMAND, k, nv)
    _scatter(E[Z2], R, R_V_HAT, k, nv)
    _scatter(E[ETA], R, R_ETA_HAT, k, nv)
    finite = rk4_begin(S, G[:2], G[Q], S[V], command, limits, D[k % D.shape[0]], applied)
    _scatter(applied, R, R_TAU, k, nv)
    if not finite:
        return LOOP_BAD_COMMAND
    return LOOP_TOO_MANY_BAD if status == TOO_MANY_BAD else LOOP_OK


@_jit
def loop_begin(address, k):
    """Period ``k``'s controller update (recorded), then :func:`rk4_begin`.

    The state at ``t_k`` is read from the plant workspace, where the last period left it
    (before the first period the caller puts ``q0`` and ``v0`` there).

    Args:
        address: :attr:`LoopBuffers.address`.
        k: Period index.

    Returns:
        ``LOOP_OK``, ``LOOP_BAD_COMMAND`` (a non-finite command) or ``LOOP_TOO_MANY_BAD``
        (a joint's run of bad samples reached the guard's ``max_consecutive``).
    """
    F, G, R, D, layout, head = _loop_arrays(address)
    return _begin(F, G, R, D, layout, head, k)


@_jit
def loop_stage(address, s):
    """:func:`rk4_stage` ``s`` (not the last) on the buffers at ``address``."""
    F, G, R, D, layout, head = _loop_arrays(address)
    _stage(F, G, layout, head, s)


@_jit
def _stage(F, G, layout, head, s):
    a = _acceleration(head)
    rk4_stage(F[: BASE + 3 * head[SUBSTEPS]], G[:2], a, s, F[-2, 0], layout)


@_jit
def loop_period(address, k):
    """Finish period ``k`` (:func:`rk4_finish`, recorded), then begin ``k + 1``.

    Period ``k + 1`` is begun (:func:`loop_begin`) unless it is the end of the run or
    the first of a new chunk of disturbance samples; the caller begins those.

    Args:
        address: :attr:`LoopBuffers.address` (the last stage's q̈ at its acceleration
            source).
        k: Period index.

    Returns:
        ``LOOP_OK``, ``LOOP_BAD_STATE`` (the state at ``t_{k+1}`` is not finite or too
        fast), or :func:`loop_begin`'s status for period ``k + 1``.
    """
    F, G, R, D, layout, head = _loop_arrays(address)
    return _finish(F, G, R, D, layout, head, k)


@_jit
def _finish(F, G, R, D, layout, head, k):
    nv, nq = head[JOINTS], head[COORDINATES]
    a = _acceleration(head)
    S = F[: BASE + 3 * head[SUBSTEPS]]
    sane = rk4_finish(
        S, G[:2], a, 4 * head[SUBSTEPS] - 1, F[-2, 0], layout, G[Q], S[V], S[A0], F[-1, 0]
    )
    _scatter(G[Q], R, R_Q, k + 1, nq)
    _scatter(S[V], R, R_V, k + 1, nv)
    _scatter(S[A0], R, R_QDD, k, nv)
    if not sane:
        return LOOP_BAD_STATE
    following = k + 1
    if following >= head[PERIODS] or following % head[CHUNK] == 0:
        return LOOP_OK
    return _begin(F, G, R, D, layout, head, following)


@intrinsic
def _call_dynamics(typingctx, function, handle, q, v, tau, out):
    """``function(handle, q, v, tau, out)``: a C function at an address.

    Its signature is ``int f(void *, const double *, const double *, const double *,
    double *)``; every argument is an address.
    """

    def codegen(context, builder, signature, args):
        pointer = ir.IntType(8).as_pointer()
        kind = ir.FunctionType(ir.IntType(32), [pointer] * 5)
        callee = builder.inttoptr(args[0], kind.as_pointer())
        return builder.call(callee, [builder.inttoptr(x, pointer) for x in args[1:]])

    return types.int32(*[types.intp] * 6), codegen


@_jit
def loop_run(address, k, stop, function, segments):
    """Periods ``k`` … ``stop - 1`` of the loop with the dynamics called from here.

    The loop the caller would run with :func:`loop_stage` and :func:`loop_period`,
    calling instead of ``pin.aba`` the C function ``function`` (``int f(handle, q, v,
    τ, q̈)``, 0 on success) once per segment at each stage: a segment is the rows
    ``(handle, first configuration index, first velocity index)`` of ``segments``
    ``(m, 3)``, one model of the stacked arms (the whole of them, or one forest of a
    batch). Its q̈ goes where :meth:`LoopBuffers.read_acceleration_from` says, which must
    be :attr:`LoopBuffers.acceleration`.

    Returns:
        ``(status, period)``: ``LOOP_OK`` and ``stop``, or the status of the period
        that stopped the run, as :func:`loop_period` gives it, or
        ``LOOP_DYNAMICS_FAILED`` (``function`` returned non-zero).
    """
    F, G, R, D, layout, head = _loop_arrays(address)
    bq, bv = head[ARMS] * head[COORDINATES], head[ARMS] * head[JOINTS]
    qs = head[G_ADDRESS] + 8 * QS * bq
    vs, total = head[F_ADDRESS] + 8 * VS * bv, head[F_ADDRESS] + 8 * TOTAL * bv
    a = head[ACCELERATION_ADDRESS]
    stages = 4 * head[SUBSTEPS] - 1
    for period in range(k, stop):
        for s in range(stages + 1):
            for m in range(segments.shape[0]):
                iq, iv = 8 * segments[m, 1], 8 * segments[m, 2]
                failed = _call_dynamics(
                    function, segments[m, 0], qs + iq, vs + iv, total + iv, a + iv
                )
                if failed != 0:
                    return LOOP_DYNAMICS_FAILED, period
            if s < stages:
                _stage(F, G, layout, head, s)
        status = _finish(F, G, R, D, layout, head, period)
        if status != LOOP_OK:
            return status, period
    return LOOP_OK, stop


def compiled(kernel, *examples):
    """``kernel``'s machine code for the types of ``examples``, called without dispatch.

    A call through numba's dispatcher first looks up the compiled version for the
    argument types, about a third of the cost of a kernel call between two ``aba``
    calls. The returned function skips that lookup: it must only be given arguments of
    exactly the example types (same dtype, dimensions and contiguity), as the loop's own
    buffers are. If numba cannot hand the function out, the dispatcher is returned.
    """
    try:
        return kernel.compile(tuple(numba.typeof(x) for x in examples))
    except Exception:  # noqa: BLE001 (any numba internals change: keep the dispatcher)
        return kernel
