"""Export one configured robust controller as dependency-free C99 (a header and a source).

The exported update is :meth:`RobustTrackingController.update
<lumptrack.control.controllers.RobustTrackingController.update>` operation for operation:
the same sample guard (bad samples replaced by the estimator's prediction and counted,
non-finite applied torques replaced by the last command, a non-finite reference refused),
the same measured-period path (the construction-time coefficients within the period
tolerance, the near-nominal Taylor polynomial within its band
(:func:`~lumptrack._kernels.near_nominal_coefficients`), else the exact discretization for
the measured period by the same 6 × 6 scaling-and-squaring exponential), the
configuration-space arithmetic of continuous joints (``(cos θ, sin θ)`` pairs, as
Pinocchio's SO(2)), and the same take-over. Every coefficient is baked in as a ``static
const double`` printed to round trip exactly; arrays are of fixed size; nothing is
allocated. It needs only ``<math.h>``.

Compile with :data:`COMPILE_FLAGS` (``-std=c99 -O2 -ffp-contract=off``; link with
``-lm``): without floating-point contraction the C gives Python's bits up to the rounding
of ``atan2``/``cos``/``sin`` in the C library. The guards against NaN and infinity need
IEEE arithmetic, so the source refuses to compile (``#error``) under ``-ffast-math``,
``-Ofast`` or ``-ffinite-math-only``, which let the compiler assume every number finite
and delete the guards.

The header lists every safeguard of the exported controller with its value per joint and
says which are off (:func:`safeguards`): the anti-peaking bounds on the ẑ2 and η̂ the law
uses (``V_MAX``, ``ETA_MAX``), the jump check of the sample guard (``JUMP_SPEED``), the run
of bad samples that ends in status ``-4``, the longest period before status ``1`` and the
command limits (``TAU_MAX``, ``RATE_MAX``: the controller's
:class:`~lumptrack.control.controllers.CommandLimits`, applied as ``law_update`` does, rate
first, then size, the estimator fed the applied torque). :func:`with_safeguards` rebuilds
a controller with the description's safeguards (or given ones) before an export;
``lumptrack export-c`` does so by default.

The C interface (``PREFIX`` is the ``prefix`` argument, ``lumptrack`` by default)::

    PREFIX_state s;  PREFIX_init(&s);
    int status = PREFIX_update(&s, t, y, q_r, v_r, a_r, tau_applied, tau);
    status = PREFIX_activate(&s, t, y, q_r, v_r, a_r, tau_applied, velocity_or_NULL, tau);
    PREFIX_deactivate(&s);
    PREFIX_get_state(&s, x);  PREFIX_set_state(&s, x);   /* x: PREFIX_STATE_SIZE doubles */

    const char *name = PREFIX_joint_name(k);  /* joint k's name (UTF-8), NULL past NV */
    const char *controller = PREFIX_name();
    int k = PREFIX_JOINT_shoulder_pan_joint;  /* a joint's velocity index, by name */

Names from the description never reach the C text as they are (see
:func:`c_identifier` and :func:`comment_text`): a joint's macro is its name mapped to a
C identifier (collisions refused), the comments carry an escaped form, and the exact
names are C string literals of escaped bytes. The prefix is checked by
:func:`check_prefix`.

Statuses: ``0`` done; ``1`` done, but the period was longer than ``max_period`` (the
warning of the Python controller); negative values are refusals with the state untouched
(``-1`` a reference entry not finite or beyond ±1e6, ``-2`` a first sample not finite,
beyond ±1e6 or with a continuous joint's pair (0, 0), ``-3`` time not after the
previous sample, ``-5`` deactivated, ``-6`` non-finite applied torque or velocity given to
activate or a non-finite state), except ``-4``: the command was computed but a joint has
had ``max_consecutive`` bad samples in a row: stop the robot (the Python controller's
:class:`~lumptrack.errors.MeasurementError`). ``PREFIX_bad_joint(&s)`` is then that joint.

With a safety monitor (:class:`~lumptrack.control.controllers.SafetyMonitor`) the export
runs its checks in ``law_update``'s order, and ``2`` (``PREFIX_TRIPPED``) says the monitor
has tripped (at this update or before): the command is the safe one, the applied torque
decaying to zero, until ``PREFIX_activate`` re-arms it; ``PREFIX_trip(&s, &joint, &time,
&value, &bound)`` returns the reason, numbered as
:class:`~lumptrack.control.controllers.TripReason` (``PREFIX_TRIP_*``). A run of bad
samples is then a trip, not status ``-4``.
"""

from __future__ import annotations

import os
import re
import tempfile
import textwrap
from pathlib import Path

import numpy as np

from lumptrack import _kernels as kernels
from lumptrack._numbers import real_array
from lumptrack.control.controllers import (
    PERIOD_TOLERANCE,
    CommandLimits,
    EstimateLimits,
    RobustTrackingController,
    SampleGuard,
    TrackingGains,
    TripReason,
    robot_model,
)
from lumptrack.errors import SettingsError

COMPILE_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off")
"""The flags the exported source is written for (then link with ``-lm``)."""

VELOCITY_MARGIN = 1.5
"""Default anti-peaking bound on |ẑ2|: this factor times the description's velocity limit
(:meth:`EstimateLimits.from_limits`)."""

JUMP_MARGIN = 2.0
"""Default jump speed: this factor times the description's velocity limit
(:meth:`SampleGuard.from_robot`)."""

_C_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

PREFIX_LENGTH = 20
"""Longest prefix [characters]: every external name (``PREFIX_joint_name``, 11 characters
after the prefix) then stays within the 31 significant characters C99 guarantees."""

MACRO_LENGTH = 63
"""Longest joint macro (``PREFIX_JOINT_<name>``) [characters]: the significant initial
characters C99 guarantees for a macro name."""

STRING_LENGTH = 4095
"""Longest name [bytes of UTF-8]: the longest string literal C99 guarantees."""

_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto "
    "if inline int long register restrict return short signed sizeof static struct switch "
    "typedef union unsigned void volatile while alignas alignof bool constexpr false "
    "nullptr static_assert thread_local true typeof typeof_unqual".split()
)

_STANDARD_HEADERS = frozenset(
    "assert complex ctype errno fenv float inttypes iso646 limits locale math setjmp signal "
    "stdalign stdarg stdatomic stdbool stddef stdint stdio stdlib stdnoreturn string tgmath "
    "threads time uchar wchar wctype".split()
)

_LIBRARY_NAMES = frozenset(
    "memcpy memset memmove memcmp cos sin atan2 fabs isfinite isnan isinf NAN INFINITY NULL "
    "main errno assert".split()
)

# Names C99 (7.26) reserves for the headers the source includes: <string.h> (str, mem,
# wcs + a lowercase letter) and <math.h> (FP_ + an uppercase letter, for the macros):
# tested on the names the prefix starts, PREFIX_init and PREFIX_NQ.
_RESERVED_NAMES = re.compile(r"^(str|mem|wcs)[a-z]|^FP_[A-Z]")

_COMMENT_SAFE = frozenset(
    "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789 _-.,:;()[]{}+=#!%&|^~@$'\""
)


def check_prefix(prefix: str) -> str:
    """Refuse a prefix that could clash with C or its library.

    A prefix is an ASCII C identifier of at most :data:`PREFIX_LENGTH` characters that
    does not start with ``_`` (reserved to the implementation: ``_MATH_H`` is glibc's
    guard), is not a C keyword, a name of the C library the source uses (``memcpy``) or
    of a standard header (``math`` would write a ``math.h`` that hides the system's), and
    does not start with a prefix C99 reserves for ``<string.h>``/``<math.h>``
    (``str``/``mem``/``wcs`` + a lowercase letter, ``FP_`` + an uppercase letter).

    Returns:
        The prefix.

    Raises:
        SettingsError: The prefix breaks one of these rules (the message says which).
    """
    if not isinstance(prefix, str) or not _C_NAME.fullmatch(prefix) or not prefix.isascii():
        raise SettingsError(
            f"prefix must be a C identifier (ASCII letters, digits, _), got {prefix!r}"
        )
    why = None
    if prefix.startswith("_"):
        why = "starts with _, which C reserves for the compiler and its library"
    elif len(prefix) > PREFIX_LENGTH:
        why = f"is longer than {PREFIX_LENGTH} characters"
    elif prefix in _C_KEYWORDS or prefix.lower() in _STANDARD_HEADERS:
        why = "is a C keyword or the name of a standard header"
    elif prefix in _LIBRARY_NAMES or any(
        _RESERVED_NAMES.match(name) for name in (f"{prefix}_init", f"{prefix.upper()}_NQ")
    ):
        why = "is, or starts like, a name of the C library"
    if why is not None:
        raise SettingsError(
            f"prefix {prefix!r} {why}; choose another C identifier, e.g. 'robot_ctl'"
        )
    return prefix


def c_identifier(name: str) -> str:
    """The C identifier part a name maps to: ``PREFIX_JOINT_<c_identifier(name)>``.

    Every ASCII letter, digit and ``_`` is kept; every other character (space,
    punctuation, a control or bidi character, any non-ASCII letter) becomes ``_``. So
    ``"shoulder_pan_joint"`` stays as it is and ``"elbow-joint 2"`` becomes
    ``"elbow_joint_2"``. Two names that map to the same identifier are refused by the
    export.

    Raises:
        SettingsError: ``name`` is not a non-empty string.
    """
    if not isinstance(name, str) or not name:
        raise SettingsError(f"a joint name must be a non-empty string, got {name!r}")
    return "".join(ch if ch.isascii() and (ch.isalnum() or ch == "_") else "_" for ch in name)


def comment_text(text: str) -> str:
    r"""``text`` in a form safe inside a C comment (and a Python-readable one).

    ASCII letters, digits, space and the punctuation ``_-.,:;()[]{}+=#!%&|^~@$'"`` are
    kept; every other character (``*``, ``/``, ``?``, ``\``, ``<``, ``>``, newlines, control,
    bidi and non-ASCII characters) is written ``<U+XXXX>``, its Unicode code point. So no
    comment can end early (``*/``), start a line splice or a trigraph, or hold a
    character an editor shows otherwise than a compiler reads it.
    """
    return "".join(ch if ch in _COMMENT_SAFE else f"<U+{ord(ch):04X}>" for ch in str(text))


def c_string(text: str) -> str:
    r"""``text`` as a C string literal of its UTF-8 bytes.

    Printable ASCII is kept except ``\``, ``"`` and ``?`` (no trigraph); every other byte
    is a three-digit octal escape, which cannot run into the next character.

    Raises:
        SettingsError: ``text`` holds a NUL character (a C string would end there), or is
            longer than the :data:`STRING_LENGTH` bytes C99 guarantees in a literal.
    """
    if "\0" in str(text):
        raise SettingsError(
            f"the name {comment_text(text)[:80]!r} holds a NUL character, which no C string "
            "can hold; rename it in the description"
        )
    if len(str(text).encode("utf-8", "surrogatepass")) > STRING_LENGTH:
        raise SettingsError(
            f"the name {comment_text(text)[:40]!r}... is longer than {STRING_LENGTH} bytes "
            "(the longest string a C99 compiler must accept); give a shorter name"
        )
    out = []
    for byte in str(text).encode("utf-8", "surrogatepass"):
        ch = chr(byte)
        if 0x20 <= byte < 0x7F and ch not in '\\"?':
            out.append(ch)
        else:
            out.append(f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


def _joint_macros(prefix: str, joint_names) -> list[tuple[str, str]]:
    """``(macro, joint)`` per joint; refuses collisions and over-long macros."""
    upper = prefix.upper()
    seen: dict[str, str] = {}
    macros = []
    for joint in joint_names:
        macro = f"{upper}_JOINT_{c_identifier(joint)}"
        if macro in seen:
            raise SettingsError(
                f"joints {seen[macro]!r} and {joint!r} both map to the C name {macro}; "
                "rename one of them in the description (names keep ASCII letters, digits "
                "and _; every other character becomes _)"
            )
        if len(macro) > MACRO_LENGTH:
            raise SettingsError(
                f"joint {comment_text(joint[:80])!r}: its C name {macro[:40]}... is longer "
                f"than {MACRO_LENGTH} characters; rename the joint or use a shorter prefix"
            )
        seen[macro] = joint
        macros.append((macro, joint))
    return macros


def _number(x: float) -> str:
    x = float(x)
    if np.isnan(x):
        raise SettingsError("cannot export a NaN coefficient")
    if np.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    text = repr(x)
    return text if ("." in text or "e" in text) else text + ".0"


def _array(values) -> str:
    flat = np.asarray(values, dtype=float)
    if flat.ndim == 1:
        return "{" + ", ".join(_number(v) for v in flat) + "}"
    return "{" + ", ".join(_array(row) for row in flat) + "}"


def _ints(values) -> str:
    return "{" + ", ".join(str(int(v)) for v in values) + "}"


def _per_joint(value, nv: int, what: str, *, allowance: bool = False) -> np.ndarray:
    """A bound given as one number or one per joint, > 0 (inf for none), as ``(nv,)``.

    An ``allowance`` is finite and ≥ 0 instead (0 for none).
    """
    array = np.atleast_1d(real_array(value, what)).astype(float)
    if array.ndim != 1 or array.size not in (1, nv):
        raise SettingsError(f"{what} must be one number or {nv} (one per joint), got {value!r}")
    if allowance and not np.all(np.isfinite(array) & (array >= 0)):
        raise SettingsError(f"{what} must be finite and ≥ 0 per joint (0 for none), got {value!r}")
    if not allowance and (np.any(np.isnan(array)) or np.any(array <= 0)):
        raise SettingsError(f"{what} must be > 0 per joint (inf for none), got {value!r}")
    return np.broadcast_to(array, (nv,)).copy()


def with_safeguards(
    controller: RobustTrackingController,
    robot,
    *,
    v_max=None,
    eta_max=None,
    jump_speed=None,
    max_consecutive: int | None = None,
    torque_limit=None,
    rate_limit=None,
    jump_acceleration=None,
) -> RobustTrackingController:
    """A new controller with ``controller``'s settings and the safeguards given or defaulted.

    Every bound not given is the description's: ``v_max`` = :data:`VELOCITY_MARGIN` × the
    velocity limit and ``eta_max`` = ``|A_e|`` × the effort limits
    (:meth:`EstimateLimits.from_limits`), ``jump_speed`` = :data:`JUMP_MARGIN` × the
    velocity limit and ``jump_acceleration`` twice the torque range's acceleration
    (:meth:`SampleGuard.from_robot`), ``max_consecutive`` the controller's.
    The command limits (:class:`~lumptrack.control.controllers.CommandLimits`):
    ``torque_limit`` is the controller's torque limit where it has one, else the
    description's effort limit (:meth:`CommandLimits.from_robot`); ``rate_limit`` is the
    controller's (none by default: no description states a torque rate, and a rate limit
    adds a lag the gain window does not account for, so it is chosen for the drive).
    Where the description has no limit (a URDF without ``velocity``/``effort``, such as the
    RR arm's) that safeguard stays off on that joint; :func:`safeguards` and the exported
    header say so. ``inf`` turns a bound off on purpose.

    Args:
        controller: The configured controller (only its settings are used).
        robot: The description (:class:`~lumptrack.model.robots.Robot`) whose limits give
            the defaults.
        v_max: Bound on the |ẑ2| the law uses [rad/s or m/s], one number or one per joint.
        eta_max: Bound on the |η̂| the law uses [rad/s² or m/s²], one or one per joint.
        jump_speed: Jump-check speed [rad/s or m/s], one or one per joint.
        max_consecutive: Bad samples in a row that stop the controller, ≥ 1.
        torque_limit: Bound on the |command| [N·m or N], one or one per joint.
        rate_limit: Bound on the command's rate of change [N·m/s or N/s], one or one per
            joint.
        jump_acceleration: The jump check's acceleration allowance [rad/s² or m/s²], ≥ 0
            (0: the speed alone), one or one per joint.

    Returns:
        The new controller (fresh state).

    Raises:
        SettingsError: A bound that is not > 0 or of the wrong size, or a robot whose
            joints are not the controller's.
    """
    if not isinstance(controller, RobustTrackingController):
        raise SettingsError(
            f"with_safeguards needs a RobustTrackingController, got {type(controller).__name__}"
        )
    model = robot_model("with_safeguards", robot)
    nv = controller.nv
    if model.nv != nv or model.nq != controller.nq:
        raise SettingsError(
            f"the robot has nq = {model.nq}, nv = {model.nv}; the controller {controller.nq}, "
            f"{nv}: give the description the controller was built for"
        )
    defaults = EstimateLimits.from_limits(robot, controller.A_e, velocity_margin=VELOCITY_MARGIN)
    limits = EstimateLimits(
        velocity=defaults.velocity if v_max is None else _per_joint(v_max, nv, "v_max"),
        eta=defaults.eta if eta_max is None else _per_joint(eta_max, nv, "eta_max"),
    )
    guard = controller.sample_guard
    count = guard.max_consecutive if max_consecutive is None else max_consecutive
    described = SampleGuard.from_robot(model, margin=JUMP_MARGIN, max_consecutive=count)
    if jump_acceleration is None:
        acceleration = described.jump_acceleration
    else:
        acceleration = _per_joint(jump_acceleration, nv, "jump_acceleration", allowance=True)
    guard = SampleGuard(
        jump_speed=described.jump_speed if jump_speed is None else _per_joint(
            jump_speed, nv, "jump_speed"),
        max_consecutive=count, jump_acceleration=acceleration,
    )  # fmt: skip
    own_torque, own_rate = controller.command_limits.for_joints(nv)
    if torque_limit is None:
        described = CommandLimits.from_robot(model).torque
        torque = np.where(np.isfinite(own_torque), own_torque, described)
    else:
        torque = _per_joint(torque_limit, nv, "torque_limit")
    rate = own_rate if rate_limit is None else _per_joint(rate_limit, nv, "rate_limit")
    command = CommandLimits(
        torque=torque, rate=rate, anti_windup=controller.command_limits.anti_windup
    )
    estimator = controller.estimator
    return RobustTrackingController(
        robot, A_e=controller.A_e, estimator_gains=estimator.gains,
        tracking_gains=TrackingGains(controller.K1, controller.K2), Ts=controller.Ts,
        use_eta=controller.use_eta, hold=estimator.hold, estimate_limits=limits,
        sample_guard=guard, max_period=controller.max_period, name=controller.name,
        command_limits=command, monitor=controller.monitor,
    )  # fmt: skip


def safeguards(controller: RobustTrackingController) -> list[tuple[str, str, np.ndarray]]:
    """Every safeguard of ``controller``'s update, as the exported header lists them.

    Returns:
        ``(description, C name, values)`` rows; ``values`` is per joint ``(nv,)`` (``inf``
        where that joint's safeguard is off) or one number.
    """
    P = controller.law_parameters
    return [
        ("anti-peaking bound on the |z2| the law uses [rad/s or m/s]", "V_MAX",
         np.array(P[kernels.V_MAX])),
        ("anti-peaking bound on the |eta| the law uses [rad/s^2 or m/s^2]", "ETA_MAX",
         np.array(P[kernels.ETA_MAX])),
        ("jump check: a sample further from the prediction than this speed times the time T "
         "since the joint's last good sample (plus the next term) is replaced [rad/s or m/s]",
         "JUMP_SPEED", np.array(controller._jump_speed)),
        ("jump check's allowance for the prediction's acceleration error: 1/2 this times T^2 "
         "is added (0: the speed alone) [rad/s^2 or m/s^2]", "JUMP_ACCELERATION",
         np.array(controller._jump_acceleration)),
        ("bad samples in a row on one joint before status -4 (stop the robot)",
         "MAX_CONSECUTIVE", np.array([float(controller.sample_guard.max_consecutive)])),
        ("longest period before status 1 [s]", "MAX_PERIOD", np.array([controller.max_period])),
        ("torque limit: the command is clipped to +-this [N.m or N]; OFF where the "
         "description states no effort limit or it was turned off (export-c --torque-limit "
         "or CommandLimits(torque=...) sets one)", "TAU_MAX", np.array(P[kernels.TAU_MAX])),
        ("torque-rate limit: the command moves at most this times the period from the last "
         "command [N.m/s or N/s]; OFF by default: no description states a torque rate, and a "
         "rate limit adds a lag the gain window does not account for, so choose one for the "
         "drive (export-c --rate-limit or CommandLimits(rate=...))", "RATE_MAX",
         np.array(P[kernels.RATE_MAX])),
    ] + ([] if controller.monitor is None else [
        ("safety monitor, reference position: lower bound [rad or m]; OFF (-INFINITY) on a "
         "continuous joint or where the description states no limit", "REF_LOW",
         np.array(P[kernels.REF_LOW])),
        ("safety monitor, reference position: upper bound [rad or m]; OFF likewise", "REF_HIGH",
         np.array(P[kernels.REF_HIGH])),
        ("safety monitor, longest time without a good sample [s]", "GOOD_TIMEOUT",
         np.array(P[kernels.GOOD_TIMEOUT])),
        ("safety monitor, sampled position: lower bound [rad or m]; OFF (-INFINITY) on a "
         "continuous joint or where the description states no limit", "POS_LOW",
         np.array(P[kernels.POS_LOW])),
        ("safety monitor, sampled position: upper bound [rad or m]; OFF likewise", "POS_HIGH",
         np.array(P[kernels.POS_HIGH])),
        ("safety monitor, bound on the following error |y - q_r| [rad or m]", "FOLLOW_MAX",
         np.array(P[kernels.FOLLOW_MAX])),
        ("safety monitor, bound on |z2| [rad/s or m/s]", "Z2_BOUND",
         np.array(P[kernels.Z2_BOUND])),
        ("safety monitor, bound on |eta| [rad/s^2 or m/s^2]", "ETA_BOUND",
         np.array(P[kernels.ETA_BOUND])),
        ("safety monitor, time constant of the safe command's decay to zero [s]", "DECAY",
         np.array([controller.monitor.decay])),
    ])  # fmt: skip


ESTIMATE_SAFEGUARDS = ("V_MAX", "ETA_MAX", "JUMP_SPEED")
"""The joint bounds that ``PREFIX_SAFEGUARDS_OFF`` counts when off."""


def _safeguard_lines(controller: RobustTrackingController) -> tuple[str, dict[str, int]]:
    """The header's comment lines on the safeguards and how many joint bounds are off.

    Returns:
        The lines, and per C name of a per-joint bound the number of joints where it is off.
    """
    names = [comment_text(j) for j in controller.joint_names]
    lines, off = [], {}
    for text, symbol, values in safeguards(controller):
        wrapped = textwrap.wrap(f"{symbol}: {text}:", 84)
        lines += [f" *   {wrapped[0]}"] + [f" *     {part}" for part in wrapped[1:]]
        if values.size == 1:
            value = int(values[0]) if symbol == "MAX_CONSECUTIVE" else _number(values[0])
            lines.append(f" *       {value}")
            continue
        missing = ~np.isfinite(values)
        off[symbol] = int(missing.sum())
        if missing.all():
            lines.append(" *       OFF on every joint (INFINITY: no bound)")
        elif np.all(values == values[0]):
            lines.append(f" *       {_number(values[0])} on every joint")
        else:
            for name, value in zip(names, values, strict=True):
                shown = "OFF (INFINITY: no bound)" if not np.isfinite(value) else _number(value)
                lines.append(f" *       {name}: {shown}")
    return "\n".join(lines), off


def c_source(
    controller: RobustTrackingController, *, prefix: str = "lumptrack", limiter=None
) -> tuple[str, str]:
    """The C99 header and source of ``controller``'s update.

    Args:
        controller: A configured :class:`RobustTrackingController`.
        prefix: Prefix of every exported name (a C identifier).
        limiter: A :class:`~lumptrack.references.limiter.ReferenceLimiter` of the same
            robot and period to export too (``PREFIX_limit_reference``), or None.

    Returns:
        ``(header, source)`` texts; the source includes ``"<prefix>.h"``.

    Raises:
        SettingsError: Not a robust controller, a prefix :func:`check_prefix` refuses,
            or joint names that collide (or are too long) once mapped to C names.
    """
    if not isinstance(controller, RobustTrackingController):
        raise SettingsError(
            f"only a RobustTrackingController can be exported to C, got {type(controller).__name__}"
        )
    check_prefix(prefix)
    c = controller
    if not c.command_limits.anti_windup:
        raise SettingsError(
            "this controller's command limits have the anti-windup off (the estimator fed "
            "the command before its limits), which is kept only for comparisons and is not "
            "exported: build it with CommandLimits(..., anti_windup=True)"
        )
    est = c.estimator
    P = c.law_parameters
    macros = _joint_macros(prefix, c.joint_names)
    joints = "".join(
        f"#define {macro} {k}  /* {comment_text(joint)} */\n"
        for k, (macro, joint) in enumerate(macros)
    )
    listing, off_by_symbol = _safeguard_lines(c)
    off = sum(off_by_symbol[symbol] for symbol in ESTIMATE_SAFEGUARDS)
    limiter_header, limiter_source = _limiter_texts(c, limiter, prefix)
    header = _HEADER.format(
        P=prefix, U=prefix.upper(), NQ=c.nq, NV=c.nv, name=comment_text(c.name),
        joints=", ".join(comment_text(j) for j in c.joint_names), Ts=_number(c.Ts),
        joint_macros=joints, safeguards=listing, OFF=off, FLAGS=" ".join(COMPILE_FLAGS),
        TORQUEOFF=off_by_symbol["TAU_MAX"], RATEOFF=off_by_symbol["RATE_MAX"],
        MONITOR=0 if c.monitor is None else 1, TRIP_REASONS=_trip_reasons(prefix),
        MONITORTEXT=_MONITOR_TEXT[c.monitor is not None].replace("PREFIX", prefix),
        NOTINEXPORT=_not_in_export(c.monitor is None, limiter is None),
        NONE="none" if off == 0 else f"{off} joint bound(s) OFF, listed above",
        TOLTEXT=f"{PERIOD_TOLERANCE:g} Ts", BAND=_number(c.near_nominal_band),
        ORDER=kernels.NEAR_ORDER, ERROR=f"{kernels.NEAR_ERROR:g}",
        LIMITER=limiter_header,
    )  # fmt: skip
    source = _SOURCE.format(
        P=prefix,
        U=prefix.upper(),
        layout_q=_ints(est.layout[:, 0]),
        layout_c=_ints(est.layout[:, 1]),
        K1=_array(P[kernels.K1]),
        K2=_array(P[kernels.K2]),
        VMAX=_array(P[kernels.V_MAX]),
        ETAMAX=_array(P[kernels.ETA_MAX]),
        USEETA=_array(P[kernels.USE_ETA]),
        TAUMAX=_array(P[kernels.TAU_MAX]),
        RATEMAX=_array(P[kernels.RATE_MAX]),
        MONITOR=0 if c.monitor is None else 1,
        REFLOW=_array(P[kernels.REF_LOW]),
        REFHIGH=_array(P[kernels.REF_HIGH]),
        GOODTIMEOUT=_array(P[kernels.GOOD_TIMEOUT]),
        POSLOW=_array(P[kernels.POS_LOW]),
        POSHIGH=_array(P[kernels.POS_HIGH]),
        FOLLOWMAX=_array(P[kernels.FOLLOW_MAX]),
        Z2BOUND=_array(P[kernels.Z2_BOUND]),
        ETABOUND=_array(P[kernels.ETA_BOUND]),
        DECAY=_number(P[kernels.DECAY, 0]),
        C=_array(est.coefficients),
        AE=_array(c.A_e),
        AEI=_array(c.A_e_inv),
        LAM=_array(est.lam),
        KAPPA=_array(c._kappa),
        LINEAR=1 if c._linear else 0,
        JUMP=_array(c._jump_speed),
        JUMPACC=_array(c._jump_acceleration),
        MAXBAD=c.sample_guard.max_consecutive,
        Ts=_number(c.Ts),
        MAXPERIOD=_number(c.max_period),
        TOL=_number(PERIOD_TOLERANCE),
        FLUSH=_number(kernels.FLUSH_BELOW),
        DEGREE=kernels.TAYLOR_DEGREE,
        NEARORDER=kernels.NEAR_ORDER,
        NEARBAND=_number(c._near[kernels.NEAR_BAND, 0]),
        TAYLOR=_array(
            c._near[kernels.NEAR_COEFFICIENTS :]
            .reshape(kernels.NEAR_ORDER + 1, 15, c.nv)
            .T.transpose(0, 2, 1)
        ),
        FLAGS=" ".join(COMPILE_FLAGS),
        SAMPLELIMIT=_number(kernels.SAMPLE_LIMIT),
        REFERENCELIMIT=_number(kernels.REFERENCE_LIMIT),
        TORQUELIMIT=_number(kernels.TORQUE_LIMIT),
        LONGEST=_number(kernels.LONGEST_PERIOD * c.Ts),
        PAIRTOL=_number(kernels.PAIR_TOLERANCE),
        NAME=c_string(c.name),
        JOINT_NAMES="{" + ", ".join(c_string(j) for j in c.joint_names) + "}",
    )
    return header, source + limiter_source


_MONITOR_TEXT = {
    False: "Safety monitor: none (no MONITOR bounds above; a run of bad samples is status -4).",
    True: "Safety monitor (the bounds REF_LOW ... DECAY above), after the command limits, in\n"
    " * the order listed; once tripped (status 2, PREFIX_trip says why) the command is the\n"
    " * applied torque decaying to zero, tau <- tau_applied * exp(-dt / DECAY), until\n"
    " * PREFIX_activate re-arms it; a run of bad samples is then a trip, not status -4.",
}


def _not_in_export(no_monitor: bool, no_limiter: bool) -> str:
    """What the header says the export leaves out."""
    parts = (("a safety monitor", no_monitor), ("a limiter of the reference", no_limiter))
    missing = [name for name, out in parts if out]
    return ", ".join(missing) + "." if missing else "none of the optional parts (both are in)."


def _trip_reasons(prefix: str) -> str:
    """The C enum's lines of :class:`~lumptrack.control.controllers.TripReason`."""
    U = prefix.upper()
    return ",\n".join(f"    {U}_TRIP_{reason.name} = {int(reason)}" for reason in TripReason)


def _limiter_texts(c, limiter, prefix: str) -> tuple[str, str]:
    """The header and source parts of ``PREFIX_limit_reference`` (empty without one)."""
    if limiter is None:
        return "", ""
    # what a ReferenceLimiter has (references sit above control: no import of it here)
    if not all(hasattr(limiter, name) for name in ("nq", "nv", "Ts", "velocity", "acceleration")):
        raise SettingsError(f"limiter must be a ReferenceLimiter, got {type(limiter).__name__}")
    if (limiter.nq, limiter.nv, limiter.Ts) != (c.nq, c.nv, c.Ts):
        raise SettingsError(
            f"the limiter is for nq = {limiter.nq}, nv = {limiter.nv}, Ts = {limiter.Ts:g} s, "
            f"the controller for {c.nq}, {c.nv}, {c.Ts:g} s: build it for the same robot and Ts"
        )
    names = [comment_text(j) for j in c.joint_names]
    values = ", ".join(
        f"{n} {_number(v)}/{_number(a)}"
        for n, v, a in zip(names, limiter.velocity, limiter.acceleration, strict=True)
    )
    U = prefix.upper()
    header = _LIMITER_HEADER.format(P=prefix, U=U, values=values)
    source = _LIMITER_SOURCE.format(
        P=prefix, U=U, VLIM=_array(limiter.velocity), ALIM=_array(limiter.acceleration),
        H=_number(limiter.Ts),
    )  # fmt: skip
    return header, source


_LIMITER_HEADER = """
/* The reference limiter (lumptrack.references.limiter): per joint |velocity| and
 * |acceleration| bounds (INFINITY: none), {values}.
 * PREFIX_limiter_reset once with the arm's configuration (velocity NULL: at rest), then
 * PREFIX_limit_reference once per period with the newest target: it writes the reference
 * sample to give PREFIX_update; -1 (nothing changed) for a target that is not finite. */
typedef struct {{
    double q[{U}_NQ];
    double v[{U}_NV];
}} {P}_limiter;

void {P}_limiter_reset({P}_limiter *l, const double q[{U}_NQ], const double *velocity);
int {P}_limit_reference({P}_limiter *l, const double target[{U}_NQ], double q_r[{U}_NQ],
    double v_r[{U}_NV], double a_r[{U}_NV]);
"""

_LIMITER_SOURCE = """
/* -- the reference limiter -- */

static const double LIMIT_V[NV] = {VLIM};
static const double LIMIT_A[NV] = {ALIM};
static const double LIMIT_H = {H};

void {P}_limiter_reset({P}_limiter *l, const double q[NQ], const double *velocity) {{
    memcpy(l->q, q, sizeof l->q);
    for (int k = 0; k < NV; ++k) l->v[k] = velocity != NULL ? velocity[k] : 0.0;
}}

int {P}_limit_reference({P}_limiter *l, const double target[NQ], double q_r[NQ],
    double v_r[NV], double a_r[NV]) {{
    double e[NV], step[NV];
    if (!all_finite(target, NQ)) return {U}_BAD_REFERENCE;
    difference(l->q, target, e);
    for (int k = 0; k < NV; ++k) {{
        double distance = fabs(e[k]), wanted = distance / LIMIT_H;
        if (LIMIT_A[k] < INFINITY) {{
            double change = LIMIT_A[k] * LIMIT_H;
            double n = floor(sqrt(0.25 + 2.0 * distance / (change * LIMIT_H)) - 0.5);
            double brake = distance / (LIMIT_H * (n + 1)) + change * n / 2.0;
            wanted = brake < wanted ? brake : wanted;
        }}
        wanted = LIMIT_V[k] < wanted ? LIMIT_V[k] : wanted;
        if (e[k] < 0.0) wanted = -wanted;
        double change = LIMIT_A[k] * LIMIT_H;
        double low = l->v[k] - change, high = l->v[k] + change;
        double next = low > wanted ? low : wanted;
        next = high < next ? high : next;
        a_r[k] = (next - l->v[k]) / LIMIT_H;
        l->v[k] = next;
        v_r[k] = next;
        step[k] = next * LIMIT_H;
    }}
    integrate(l->q, step, l->q);
    memcpy(q_r, l->q, sizeof l->q);
    return {U}_OK;
}}
"""


def export_c(
    controller: RobustTrackingController,
    directory: str | Path,
    *,
    prefix: str = "lumptrack",
    limiter=None,
) -> tuple[Path, Path]:
    """Write ``<prefix>.h`` and ``<prefix>.c`` for ``controller`` into ``directory``.

    Both files are written whole to temporaries beside them and moved into place only
    then: a failure (a full disk) leaves an
    earlier export as it was, and its error names the file.

    Args:
        controller: A configured :class:`RobustTrackingController`.
        directory: Output folder (created if missing).
        prefix: File and symbol prefix (see :func:`check_prefix`).
        limiter: A reference limiter to export too (see :func:`c_source`).

    Returns:
        The paths of the header and the source.

    Raises:
        SettingsError: See :func:`c_source`.
        OSError: Writing failed (it names the file); nothing was replaced.
    """
    header, source = c_source(controller, prefix=prefix, limiter=limiter)
    h, s = _write_together(directory, {f"{prefix}.h": header, f"{prefix}.c": source})
    return h, s


def _write_together(folder: str | os.PathLike[str], texts: dict[str, str]) -> list[Path]:
    """Write several text files into ``folder`` so that either all of them or none change.

    Every file is first written whole to a temporary sibling (flushed to disk); only when
    all are written are they moved into place, one :func:`os.replace` each. A failure
    while writing (a full disk) removes the temporaries and leaves every earlier file as
    it was. The folder is not swapped whole: it may hold the user's other files (a C
    export goes into a source tree).

    Args:
        folder: The folder (created if missing).
        texts: File name → text.

    Returns:
        The paths written, in the order of ``texts``.

    Raises:
        SettingsError: A target exists and is not a regular file.
        OSError: Writing failed; it names the file. Nothing was replaced.
    """
    folder = Path(folder)
    targets = []
    for name in texts:
        path = folder / name
        if path.is_symlink():
            path = path.resolve()
        if path.exists() and not path.is_file():
            raise SettingsError(f"'{path}' exists and is not a regular file: give another folder")
        targets.append(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _naming(exc, folder) from exc
    written: list[tuple[str, Path]] = []
    try:
        umask = os.umask(0)
        os.umask(umask)
        for path, text in zip(targets, texts.values(), strict=True):
            try:
                fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
                written.append((tmp, path))
                os.chmod(tmp, 0o666 & ~umask)
                with os.fdopen(fd, "w") as file:
                    file.write(text)
                    file.flush()
                    os.fsync(file.fileno())
            except OSError as exc:
                raise _naming(exc, path) from exc
        for tmp, path in written:
            try:
                os.replace(tmp, path)
            except OSError as exc:
                raise _naming(exc, path) from exc
    finally:
        for tmp, _ in written:
            Path(tmp).unlink(missing_ok=True)
    return targets


def _naming(exc: OSError, path: Path) -> OSError:
    """The same error, naming ``path`` if it named no file."""
    if exc.filename is None:
        new = type(exc)(exc.errno, exc.strerror or str(exc), str(path))
        new.__cause__ = exc
        return new
    return exc


_HEADER = """\
/* The robust tracking controller "{name}" exported by lumptrack (C99, no allocation).
 * Joints (velocity order): {joints}. Control period Ts = {Ts} s.
 * Compile with: cc {FLAGS} -c {P}.c   and link with -lm.
 * Never with -ffast-math, -Ofast or -ffinite-math-only: they delete the NaN and
 * infinity guards ({P}.c refuses to compile under them).
 *
 * Safeguards (per joint in velocity order; OFF: that joint has none):
{safeguards}
 * Safeguards off: {NONE}.
 *
 * Measured periods: within {TOLTEXT} of Ts the nominal coefficients; within {BAND} s of Ts
 * a degree-{ORDER} Taylor polynomial of the exact discretization (truncation error below
 * {ERROR} of each coefficient's scale); beyond, one 6 x 6 matrix exponential per run of
 * equal gains.
 * Command limits (TAU_MAX, RATE_MAX above), inside the update: first the rate, from the
 * last command (not on the first command after a start or a take-over), then the size;
 * the estimator is fed the applied torque, so it does not absorb the clipping.
 * {MONITORTEXT}
 * Not in this export: {NOTINEXPORT}
 * The drives must still enforce their own limits. */
#ifndef {U}_H
#define {U}_H

/* Joint bounds above that are OFF (0: every anti-peaking bound and jump check is on). */
#define {U}_SAFEGUARDS_OFF {OFF}
/* Joints without a torque limit, and without a torque-rate limit (0: every joint has one). */
#define {U}_TORQUE_LIMITS_OFF {TORQUEOFF}
#define {U}_RATE_LIMITS_OFF {RATEOFF}

#define {U}_NQ {NQ}
#define {U}_NV {NV}
#define {U}_STATE_SIZE (2 * {U}_NQ + 3 * {U}_NV + 1)
/* 1: the update runs the safety monitor listed above (0: none). */
#define {U}_MONITOR {MONITOR}

/* Velocity index of each joint (names mapped to C identifiers; see lumptrack's
 * c_export.c_identifier). */
{joint_macros}
enum {{
    {U}_OK = 0,
    {U}_LONG_PERIOD = 1,
    {U}_BAD_REFERENCE = -1,
    {U}_BAD_FIRST_SAMPLE = -2,
    {U}_BAD_TIME = -3,
    {U}_TOO_MANY_BAD = -4,
    {U}_INACTIVE = -5,
    {U}_BAD_ARGUMENT = -6,
    {U}_TRIPPED = 2  /* the monitor has tripped: tau is the safe command */
}};

/* Why the safety monitor tripped ({P}_trip), in the order its checks run (lumptrack's
 * TripReason, the same numbers). */
enum {{
{TRIP_REASONS}
}};

typedef struct {{
    double z1[{U}_NQ];        /* estimated configuration */
    double z2[{U}_NV];        /* estimated velocity */
    double eta[{U}_NV];       /* estimated lumped uncertainty */
    double y_prev[{U}_NQ];    /* the last sample used */
    double tau_last[{U}_NV];  /* the last command */
    double t_prev;            /* time of the last sample, NAN if unknown */
    int mode;
    double consecutive_bad[{U}_NV];
    double bad_samples[{U}_NV];
    double since_good[{U}_NV];
    double torque_fallbacks[{U}_NV];
    int trip_reason;          /* {U}_TRIP_NONE until the monitor trips */
    int trip_joint;           /* the joint whose check failed */
    double trip_value, trip_bound, trip_time;
    double coefficients[5][3][{U}_NV]; /* scratch for a measured period */
}} {P}_state;

void {P}_init({P}_state *s);
int {P}_update({P}_state *s, double t, const double y[{U}_NQ], const double q_r[{U}_NQ],
    const double v_r[{U}_NV], const double a_r[{U}_NV], const double tau_applied[{U}_NV],
    double tau[{U}_NV]);
int {P}_activate({P}_state *s, double t, const double y[{U}_NQ], const double q_r[{U}_NQ],
    const double v_r[{U}_NV], const double a_r[{U}_NV], const double tau_applied[{U}_NV],
    const double *velocity, double tau[{U}_NV]);
void {P}_deactivate({P}_state *s);
int {P}_get_state(const {P}_state *s, double x[{U}_STATE_SIZE]);
int {P}_set_state({P}_state *s, const double x[{U}_STATE_SIZE]);
int {P}_bad_joint(const {P}_state *s);
int {P}_trip(const {P}_state *s, int *joint, double *time, double *value, double *bound);
const char *{P}_joint_name(int k);
const char *{P}_name(void);
{LIMITER}
#endif
"""

_SOURCE = """\
/* Generated by lumptrack: the robust controller's update, operation for operation. */
#if defined(__FAST_MATH__) || (defined(__FINITE_MATH_ONLY__) && __FINITE_MATH_ONLY__)
#error "{P}.c needs IEEE arithmetic for its NaN and infinity guards: compile it \\
without -ffast-math, -Ofast or -ffinite-math-only, with cc {FLAGS} -c {P}.c (link with -lm)"
#endif
#include <math.h>
#include <string.h>
#include "{P}.h"

#define NQ {U}_NQ
#define NV {U}_NV
enum {{ ADVANCE = 0, START = 1, BUMPLESS = 2, INACTIVE = -2, BUMPLESS_AGAIN = -3 }};

static const int layout_q[NV] = {layout_q};
static const int layout_c[NV] = {layout_c};
static const double K1[NV] = {K1};
static const double K2[NV] = {K2};
static const double V_MAX[NV] = {VMAX};
static const double ETA_MAX[NV] = {ETAMAX};
static const double USE_ETA[NV] = {USEETA};
static const double TAU_MAX[NV] = {TAUMAX};
static const double RATE_MAX[NV] = {RATEMAX};
static const int MONITOR = {MONITOR};
static const double REF_LOW[NV] = {REFLOW};
static const double REF_HIGH[NV] = {REFHIGH};
static const double GOOD_TIMEOUT[NV] = {GOODTIMEOUT};
static const double POS_LOW[NV] = {POSLOW};
static const double POS_HIGH[NV] = {POSHIGH};
static const double FOLLOW_MAX[NV] = {FOLLOWMAX};
static const double Z2_BOUND[NV] = {Z2BOUND};
static const double ETA_BOUND[NV] = {ETABOUND};
static const double DECAY = {DECAY};
static const double C_NOMINAL[5][3][NV] = {C};
static const double A_E[NV][NV] = {AE};
static const double A_E_INV[NV][NV] = {AEI};
static const double LAM[NV] = {LAM};
static const double KAPPA[3] = {KAPPA};
static const int LINEAR = {LINEAR};
static const double JUMP_SPEED[NV] = {JUMP};
static const double JUMP_ACCELERATION[NV] = {JUMPACC};
static const double MAX_CONSECUTIVE = {MAXBAD};
static const double TS = {Ts};
static const double MAX_PERIOD = {MAXPERIOD};
static const double PERIOD_TOLERANCE = {TOL};
static const double FLUSH_BELOW = {FLUSH};
static const double SAMPLE_LIMIT = {SAMPLELIMIT};
static const double REFERENCE_LIMIT = {REFERENCELIMIT};
static const double TORQUE_LIMIT = {TORQUELIMIT};
static const double LONGEST_PERIOD = {LONGEST};
static const double PAIR_TOLERANCE = {PAIRTOL};
#define TAYLOR_DEGREE {DEGREE}
#define NEAR_ORDER {NEARORDER}
static const double NEAR_BAND = {NEARBAND};
static const double TAYLOR[NV][NEAR_ORDER + 1][15] = {TAYLOR};
static const char *const NAME = {NAME};
static const char *const JOINT_NAMES[NV] = {JOINT_NAMES};

const char *{P}_joint_name(int k) {{ return k >= 0 && k < NV ? JOINT_NAMES[k] : NULL; }}

const char *{P}_name(void) {{ return NAME; }}

static int all_finite(const double *x, int n) {{
    for (int i = 0; i < n; ++i) if (!isfinite(x[i])) return 0;
    return 1;
}}

static int all_within(const double *x, int n, double bound) {{
    for (int i = 0; i < n; ++i) if (!(fabs(x[i]) <= bound)) return 0;
    return 1;
}}

/* each continuous joint's (cos, sin) rescaled onto the unit circle where its norm is off
 * 1 by more than PAIR_TOLERANCE; 0 (y untouched) if a pair is (0, 0) or not finite */
static int unit_pairs(double y[NQ]) {{
    for (int j = 0; j < NV; ++j) {{
        if (!layout_c[j]) continue;
        double norm = hypot(y[layout_q[j]], y[layout_q[j] + 1]);
        if (!(norm > 0.0 && norm < INFINITY)) return 0;
    }}
    for (int j = 0; j < NV; ++j) {{
        if (!layout_c[j]) continue;
        int iq = layout_q[j];
        double norm = hypot(y[iq], y[iq + 1]);
        if (fabs(norm - 1.0) > PAIR_TOLERANCE) {{
            y[iq] = y[iq] / norm;
            y[iq + 1] = y[iq + 1] / norm;
        }}
    }}
    return 1;
}}

static void flush_tiny(double *x, int n) {{
    for (int i = 0; i < n; ++i) if (fabs(x[i]) < FLUSH_BELOW) x[i] = 0.0;
}}

static void integrate(const double q[NQ], const double dq[NV], double out[NQ]) {{
    for (int j = 0; j < NV; ++j) {{
        int iq = layout_q[j];
        double w = dq[j];
        if (layout_c[j]) {{
            double c = q[iq], s = q[iq + 1];
            double cw = cos(w), sw = sin(w);
            double x = cw * c - sw * s;
            double y = sw * c + cw * s;
            double renormalize = (3.0 - (x * x + y * y)) / 2.0;
            out[iq] = x * renormalize;
            out[iq + 1] = y * renormalize;
        }} else {{
            out[iq] = q[iq] + w;
        }}
    }}
}}

static void difference(const double q0[NQ], const double q1[NQ], double out[NV]) {{
    for (int j = 0; j < NV; ++j) {{
        int iq = layout_q[j];
        if (layout_c[j]) {{
            double c0 = q0[iq], s0 = q0[iq + 1], c1 = q1[iq], s1 = q1[iq + 1];
            out[j] = atan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1);
        }} else {{
            out[j] = q1[iq] - q0[iq];
        }}
    }}
}}

static void matvec(const double A[NV][NV], const double x[NV], double out[NV]) {{
    for (int i = 0; i < NV; ++i) {{
        double total = 0.0;
        for (int j = 0; j < NV; ++j) total += A[i][j] * x[j];
        out[i] = total;
    }}
}}

static double clip(double x, double bound) {{
    if (x > bound) return bound;
    if (x < -bound) return -bound;
    return x;
}}

/* -- the exact discretization for a measured period -- */

/* out = A B for 6 x 6 matrices with a zero lower-left 3 x 3 block (exact zeros skipped) */
static void matmul6(double A[6][6], double B[6][6], double out[6][6]) {{
    for (int i = 0; i < 3; ++i) {{
        for (int j = 0; j < 3; ++j) {{
            double total = 0.0;
            for (int m = 0; m < 3; ++m) total += A[i][m] * B[m][j];
            out[i][j] = total;
        }}
        for (int j = 3; j < 6; ++j) {{
            double total = 0.0;
            for (int m = 0; m < 6; ++m) total += A[i][m] * B[m][j];
            out[i][j] = total;
        }}
    }}
    for (int i = 3; i < 6; ++i) {{
        for (int j = 0; j < 3; ++j) out[i][j] = 0.0;
        for (int j = 3; j < 6; ++j) {{
            double total = 0.0;
            for (int m = 3; m < 6; ++m) total += A[i][m] * B[m][j];
            out[i][j] = total;
        }}
    }}
}}

static void expm6(double G[6][6], double out[6][6]) {{
    double norm = 0.0, scale = 1.0;
    int s = 0;
    for (int j = 0; j < 6; ++j) {{
        double column = 0.0;
        for (int i = 0; i < 6; ++i) column += fabs(G[i][j]);
        if (column > norm) norm = column;
    }}
    while (norm * scale > 0.5) {{ scale *= 0.5; ++s; }}
    double X[6][6], P[6][6], T[6][6];
    for (int i = 0; i < 6; ++i)
        for (int j = 0; j < 6; ++j) {{
            X[i][j] = G[i][j] * scale;
            P[i][j] = i == j ? 1.0 : 0.0;
        }}
    for (int degree = TAYLOR_DEGREE; degree > 0; --degree) {{
        matmul6(X, P, T);
        for (int i = 0; i < 6; ++i)
            for (int j = 0; j < 6; ++j) P[i][j] = T[i][j] / degree + (i == j ? 1.0 : 0.0);
    }}
    for (int k = 0; k < s; ++k) {{
        matmul6(P, P, T);
        memcpy(P, T, sizeof P);
    }}
    memcpy(out, P, sizeof P);
}}

static void joint_coefficients(double lam, double dt, double C[5][3][NV], int k) {{
    double theta = lam * dt;
    double G[6][6] = {{{{0.0}}}}, X[6][6];
    for (int r = 0; r < 3; ++r) {{
        G[r][0] = -KAPPA[r] * theta;
        G[r][3] = KAPPA[r] * theta;
    }}
    G[0][1] = theta;
    G[1][2] = theta;
    G[1][5] = theta;
    G[3][4] = 1.0;
    expm6(G, X);
    double S[6] = {{1.0, 1.0 / lam, 1.0 / (lam * lam), 1.0, dt, 1.0 / (lam * lam)}};
    for (int r = 0; r < 3; ++r) {{
        C[0][r][k] = X[r][1] * S[1] / S[r];
        C[1][r][k] = X[r][2] * S[2] / S[r];
        C[2][r][k] = X[r][3] * S[3] / S[r];
        C[3][r][k] = LINEAR ? (X[r][4] * S[4] / S[r]) / dt : 0.0;
        C[4][r][k] = X[r][5] * S[5] / S[r];
    }}
}}

static void period_coefficients(double dt, double C[5][3][NV]) {{
    for (int k = 0; k < NV; ++k) {{
        if (k > 0 && LAM[k] == LAM[k - 1]) {{
            for (int b = 0; b < 5; ++b)
                for (int r = 0; r < 3; ++r) C[b][r][k] = C[b][r][k - 1];
        }} else {{
            joint_coefficients(LAM[k], dt, C, k);
        }}
    }}
}}

/* a period near TS: the Taylor polynomial in LAM (dt - TS) of the exact coefficients,
 * TAYLOR[k][m][3 b + r] the coefficient of order m of C[b][r][k] (Horner's rule, the 15
 * coefficients side by side) */
static int near_nominal_coefficients(double dt, double C[5][3][NV]) {{
    double delta = dt - TS;
    if (!(fabs(delta) <= NEAR_BAND)) return 0;
    for (int k = 0; k < NV; ++k) {{
        if (k > 0 && LAM[k] == LAM[k - 1]) {{
            for (int b = 0; b < 5; ++b)
                for (int r = 0; r < 3; ++r) C[b][r][k] = C[b][r][k - 1];
            continue;
        }}
        double x = LAM[k] * delta, value[15];
        for (int i = 0; i < 15; ++i) value[i] = TAYLOR[k][NEAR_ORDER][i];
        for (int m = NEAR_ORDER - 1; m >= 0; --m)
            for (int i = 0; i < 15; ++i) value[i] = value[i] * x + TAYLOR[k][m][i];
        for (int b = 0; b < 5; ++b)
            for (int r = 0; r < 3; ++r) C[b][r][k] = value[3 * b + r];
        for (int r = 0; r < 3; ++r) C[3][r][k] = C[3][r][k] / dt;
    }}
    return 1;
}}

/* -- the estimator and the law -- */

/* the command limits, in place: first the rate (advancing only: tau_last is then the
 * torque the drives hold), then the size, so the command is within +-TAU_MAX even where
 * tau_last was not; an infinite bound skips its step */
static void limit_command(double tau[NV], const double tau_last[NV], double dt,
                          int rate_limited) {{
    for (int k = 0; k < NV; ++k) {{
        double x = tau[k];
        if (rate_limited && RATE_MAX[k] < INFINITY) {{
            double step = RATE_MAX[k] * dt;
            double low = tau_last[k] - step, high = tau_last[k] + step;
            x = low > x ? low : x;
            x = high < x ? high : x;
        }}
        if (TAU_MAX[k] < INFINITY) {{
            x = -TAU_MAX[k] > x ? -TAU_MAX[k] : x;
            x = TAU_MAX[k] < x ? TAU_MAX[k] : x;
        }}
        tau[k] = x;
    }}
}}

static void estimate_and_law({P}_state *s, const double y[NQ], const double q_r[NQ],
                             const double v_r[NV], const double a_r[NV], double u[NV],
                             const double C[5][3][NV], int mode, double dt, double out[NV]) {{
    if (mode == START) {{
        memcpy(s->z1, y, sizeof s->z1);
        for (int k = 0; k < NV; ++k) {{ s->z2[k] = 0.0; s->eta[k] = 0.0; }}
    }} else if (mode == BUMPLESS) {{
        memcpy(s->z1, y, sizeof s->z1);
    }} else {{
        double innovation[NV], increment[NV], dz1[NV];
        difference(s->z1, s->y_prev, innovation);
        difference(s->y_prev, y, increment);
        for (int k = 0; k < NV; ++k) {{
            double x[5] = {{s->z2[k], s->eta[k], innovation[k], increment[k], u[k]}};
            double next[3];
            for (int r = 0; r < 3; ++r) {{
                double total = C[0][r][k] * x[0];
                total += C[1][r][k] * x[1];
                total += C[2][r][k] * x[2];
                total += C[3][r][k] * x[3];
                next[r] = total + C[4][r][k] * x[4];
            }}
            dz1[k] = next[0];
            s->z2[k] = next[1];
            s->eta[k] = next[2];
        }}
        integrate(s->z1, dz1, s->z1);
    }}
    flush_tiny(s->z2, NV);
    flush_tiny(s->eta, NV);
    flush_tiny(s->z1, NQ);
    memcpy(s->y_prev, y, sizeof s->y_prev);
    difference(q_r, y, out);
    for (int k = 0; k < NV; ++k) {{
        double velocity = clip(s->z2[k], V_MAX[k]);
        double nu = -K1[k] * out[k] - K2[k] * (velocity - v_r[k]);
        if (mode == BUMPLESS) s->eta[k] = (a_r[k] + nu) - u[k];
        if (USE_ETA[k] != 0.0)
            u[k] = a_r[k] + nu - clip(s->eta[k], ETA_MAX[k]);
        else
            u[k] = a_r[k] + nu;
    }}
    matvec(A_E_INV, u, out);
    flush_tiny(out, NV);
    limit_command(out, s->tau_last, dt, mode == ADVANCE);
}}

/* -- the safety monitor -- */

static int trip(
    {P}_state *s, int reason, int k, double value, double bound, double t) {{
    s->trip_reason = reason;
    s->trip_joint = k;
    s->trip_value = value;
    s->trip_bound = bound;
    s->trip_time = t;
    return reason;
}}

/* the checks, in order; the first failure trips the monitor (a NaN fails every one) */
static int monitor_checks({P}_state *s, const double y[NQ], const double q_r[NQ], double t) {{
    for (int k = 0; k < NV; ++k) {{
        if (layout_c[k]) continue;
        double x = q_r[layout_q[k]];
        if (!(x >= REF_LOW[k]))
            return trip(s, {U}_TRIP_REFERENCE_OUT_OF_LIMITS, k, x, REF_LOW[k], t);
        if (!(x <= REF_HIGH[k]))
            return trip(s, {U}_TRIP_REFERENCE_OUT_OF_LIMITS, k, x, REF_HIGH[k], t);
    }}
    for (int k = 0; k < NV; ++k)
        if (!(s->since_good[k] <= GOOD_TIMEOUT[k]))
            return trip(s, {U}_TRIP_NO_GOOD_SAMPLE, k, s->since_good[k], GOOD_TIMEOUT[k], t);
    for (int k = 0; k < NV; ++k)
        if (!(s->consecutive_bad[k] < MAX_CONSECUTIVE))
            return trip(s, {U}_TRIP_BAD_SAMPLE_RUN, k, s->consecutive_bad[k], MAX_CONSECUTIVE, t);
    for (int k = 0; k < NV; ++k) {{
        if (layout_c[k]) continue;
        double x = y[layout_q[k]];
        if (!(x >= POS_LOW[k]))
            return trip(s, {U}_TRIP_POSITION_OUT_OF_BOUNDS, k, x, POS_LOW[k], t);
        if (!(x <= POS_HIGH[k]))
            return trip(s, {U}_TRIP_POSITION_OUT_OF_BOUNDS, k, x, POS_HIGH[k], t);
    }}
    double e[NV];
    difference(q_r, y, e);
    for (int k = 0; k < NV; ++k)
        if (!(fabs(e[k]) <= FOLLOW_MAX[k]))
            return trip(s, {U}_TRIP_FOLLOWING_ERROR, k, e[k], FOLLOW_MAX[k], t);
    for (int k = 0; k < NV; ++k)
        if (!(fabs(s->z2[k]) <= Z2_BOUND[k]))
            return trip(s, {U}_TRIP_VELOCITY_OUT_OF_BOUNDS, k, s->z2[k], Z2_BOUND[k], t);
    for (int k = 0; k < NV; ++k)
        if (!(fabs(s->eta[k]) <= ETA_BOUND[k]))
            return trip(s, {U}_TRIP_ESTIMATE_OUT_OF_BOUNDS, k, s->eta[k], ETA_BOUND[k], t);
    return {U}_TRIP_NONE;
}}

/* after the law: the checks, then, once tripped, the safe command in tau: the applied
 * torque times exp(-dt / DECAY) (0 for DECAY 0), within the command limits */
static int monitor(
    {P}_state *s, const double y[NQ], const double q_r[NQ], const double applied[NV],
    double dt, int mode, double t, double tau[NV]) {{
    if (s->trip_reason == {U}_TRIP_NONE && monitor_checks(s, y, q_r, t) == {U}_TRIP_NONE)
        return 0;
    for (int k = 0; k < NV; ++k) tau[k] = DECAY > 0.0 ? applied[k] * exp(-dt / DECAY) : 0.0;
    limit_command(tau, s->tau_last, dt, mode == ADVANCE);
    flush_tiny(tau, NV);
    return 1;
}}

int {P}_trip(const {P}_state *s, int *joint, double *time, double *value, double *bound) {{
    if (joint != NULL) *joint = s->trip_joint;
    if (time != NULL) *time = s->trip_time;
    if (value != NULL) *value = s->trip_value;
    if (bound != NULL) *bound = s->trip_bound;
    return s->trip_reason;
}}

void {P}_init({P}_state *s) {{
    memset(s, 0, sizeof *s);
    s->mode = START;
    s->t_prev = NAN;
}}

void {P}_deactivate({P}_state *s) {{ s->mode = INACTIVE; }}

int {P}_bad_joint(const {P}_state *s) {{
    int worst = 0;
    for (int k = 1; k < NV; ++k)
        if (s->consecutive_bad[k] > s->consecutive_bad[worst]) worst = k;
    return worst;
}}

int {P}_update({P}_state *s, double t, const double y[NQ], const double q_r[NQ],
    const double v_r[NV], const double a_r[NV], const double tau_applied[NV],
    double tau[NV]) {{
    int mode = s->mode, status = {U}_OK;
    double dt = TS;
    int nominal = 1;
    if (mode == INACTIVE) return {U}_INACTIVE;
    if (!isfinite(t)) return {U}_BAD_TIME;
    if (mode != START && mode != BUMPLESS && !isnan(s->t_prev)) {{
        dt = t - s->t_prev;
        if (!(dt > 0.0)) return {U}_BAD_TIME;
        if (dt > MAX_PERIOD) status = {U}_LONG_PERIOD;
        if (dt > LONGEST_PERIOD) dt = LONGEST_PERIOD;  /* the estimate has long converged */
        nominal = fabs(dt - TS) <= PERIOD_TOLERANCE * TS;
    }}
    double applied[NV], u[NV], sample[NQ];
    if (!(all_within(q_r, NQ, REFERENCE_LIMIT) && all_within(v_r, NV, REFERENCE_LIMIT)
          && all_within(a_r, NV, REFERENCE_LIMIT)))
        return {U}_BAD_REFERENCE;
    memcpy(sample, y, sizeof sample);
    if (mode != ADVANCE && !(all_within(y, NQ, SAMPLE_LIMIT) && unit_pairs(sample)))
        return {U}_BAD_FIRST_SAMPLE;
    if (mode == BUMPLESS_AGAIN) {{  /* second take-over sample: z2 from the difference */
        double step[NV];
        difference(s->y_prev, y, step);
        for (int k = 0; k < NV; ++k) {{
            double velocity = step[k] / dt;  /* within +-REFERENCE_LIMIT, as Python's */
            velocity = velocity > -REFERENCE_LIMIT ? velocity : -REFERENCE_LIMIT;
            s->z2[k] = velocity < REFERENCE_LIMIT ? velocity : REFERENCE_LIMIT;
        }}
        mode = BUMPLESS;
    }}
    for (int k = 0; k < NV; ++k) {{
        if (fabs(tau_applied[k]) <= TORQUE_LIMIT) {{
            applied[k] = tau_applied[k];
        }} else {{
            applied[k] = s->tau_last[k];
            s->torque_fallbacks[k] += 1.0;
        }}
    }}
    matvec(A_E, applied, u);
    const double (*C)[3][NV] = C_NOMINAL;
    if (mode == ADVANCE) {{
        double step[NV], predicted[NQ], deviation[NV];
        for (int k = 0; k < NV; ++k)
            step[k] = s->z2[k] * dt + 0.5 * (s->eta[k] + u[k]) * (dt * dt);
        integrate(s->z1, step, predicted);
        difference(predicted, y, deviation);
        for (int k = 0; k < NV; ++k) {{
            int iq = layout_q[k], width = 1 + layout_c[k];
            double elapsed = s->since_good[k] + dt;
            double allowed = JUMP_SPEED[k] * elapsed
                             + 0.5 * JUMP_ACCELERATION[k] * (elapsed * elapsed);
            int good = fabs(deviation[k]) <= allowed;
            for (int i = iq; i < iq + width; ++i) good = good && fabs(y[i]) <= SAMPLE_LIMIT;
            if (width == 2) good = good && hypot(y[iq], y[iq + 1]) > 0.0;
            if (good) {{
                s->consecutive_bad[k] = 0.0;
                s->since_good[k] = 0.0;
            }} else {{
                for (int i = iq; i < iq + width; ++i) sample[i] = predicted[i];
                s->consecutive_bad[k] += 1.0;
                s->bad_samples[k] += 1.0;
                s->since_good[k] += dt;
            }}
        }}
        unit_pairs(sample);
        if (!nominal) {{
            if (!near_nominal_coefficients(dt, s->coefficients))
                period_coefficients(dt, s->coefficients);
            C = (const double (*)[3][NV])s->coefficients;
        }}
    }} else {{
        for (int k = 0; k < NV; ++k) {{ s->consecutive_bad[k] = 0.0; s->since_good[k] = 0.0; }}
    }}
    estimate_and_law(s, sample, q_r, v_r, a_r, u, C, mode, dt, tau);
    s->t_prev = t;
    s->mode = ADVANCE;
    int tripped = MONITOR && monitor(s, sample, q_r, applied, dt, mode, t, tau);
    memcpy(s->tau_last, tau, sizeof s->tau_last);
    if (tripped) return {U}_TRIPPED;
    for (int k = 0; k < NV; ++k)
        if (!MONITOR && s->consecutive_bad[k] >= MAX_CONSECUTIVE) return {U}_TOO_MANY_BAD;
    return status;
}}

int {P}_activate({P}_state *s, double t, const double y[NQ], const double q_r[NQ],
    const double v_r[NV], const double a_r[NV], const double tau_applied[NV],
    const double *velocity, double tau[NV]) {{
    double pairs[NQ];
    if (!all_within(tau_applied, NV, TORQUE_LIMIT)) return {U}_BAD_ARGUMENT;
    if (velocity != NULL && !all_within(velocity, NV, REFERENCE_LIMIT)) return {U}_BAD_ARGUMENT;
    if (!isfinite(t)) return {U}_BAD_TIME;
    if (!(all_within(q_r, NQ, REFERENCE_LIMIT) && all_within(v_r, NV, REFERENCE_LIMIT)
          && all_within(a_r, NV, REFERENCE_LIMIT)))
        return {U}_BAD_REFERENCE;
    memcpy(pairs, y, sizeof pairs);
    if (!(all_within(y, NQ, SAMPLE_LIMIT) && unit_pairs(pairs))) return {U}_BAD_FIRST_SAMPLE;
    for (int k = 0; k < NV; ++k) s->z2[k] = velocity != NULL ? velocity[k] : 0.0;
    s->mode = BUMPLESS;
    s->trip_reason = {U}_TRIP_NONE;  /* the re-arm of the safety monitor */
    int status = {P}_update(s, t, y, q_r, v_r, a_r, tau_applied, tau);
    if (velocity == NULL) s->mode = BUMPLESS_AGAIN;
    return status;
}}

int {P}_get_state(const {P}_state *s, double x[{U}_STATE_SIZE]) {{
    int i = 0;
    for (int k = 0; k < NQ; ++k) x[i++] = s->z1[k];
    for (int k = 0; k < NV; ++k) x[i++] = s->z2[k];
    for (int k = 0; k < NV; ++k) x[i++] = s->eta[k];
    for (int k = 0; k < NQ; ++k) x[i++] = s->y_prev[k];
    for (int k = 0; k < NV; ++k) x[i++] = s->tau_last[k];
    x[i] = s->t_prev;
    return s->mode == ADVANCE || s->mode == BUMPLESS_AGAIN ? {U}_OK : {U}_INACTIVE;
}}

int {P}_set_state({P}_state *s, const double x[{U}_STATE_SIZE]) {{
    if (!all_finite(x, {U}_STATE_SIZE - 1) || isinf(x[{U}_STATE_SIZE - 1]))
        return {U}_BAD_ARGUMENT;
    int i = 0;
    for (int k = 0; k < NQ; ++k) s->z1[k] = x[i++];
    for (int k = 0; k < NV; ++k) s->z2[k] = x[i++];
    for (int k = 0; k < NV; ++k) s->eta[k] = x[i++];
    for (int k = 0; k < NQ; ++k) s->y_prev[k] = x[i++];
    for (int k = 0; k < NV; ++k) s->tau_last[k] = x[i++];
    s->t_prev = x[i];
    for (int k = 0; k < NV; ++k) {{
        s->consecutive_bad[k] = s->bad_samples[k] = s->since_good[k] = 0.0;
        s->torque_fallbacks[k] = 0.0;
    }}
    s->trip_reason = {U}_TRIP_NONE;
    s->mode = ADVANCE;
    return {U}_OK;
}}
"""
