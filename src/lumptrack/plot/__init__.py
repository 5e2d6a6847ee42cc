"""Figures of any run on any arm (matplotlib).

Every function returns a :class:`matplotlib.figure.Figure` built directly, never
through ``pyplot``: no global backend, current figure or figure registry is touched, so
they are safe in scripts, servers and notebooks alike (a notebook shows a returned
``Figure``; :func:`save_figure` writes PNG through the Agg canvas every figure has).

- :func:`joint_tracking`: each joint against its reference, and the error ``q ⊖ q_r``;
- :func:`end_effector`: the end-effector path against the reference's, and the error;
- :func:`torques`: applied and commanded torques, torque limits, saturated spans;
- :func:`eta_estimate`: η̂ against the true η, with the error ``η̂ − η`` on a second axis;
- :func:`lambda_study`: RMS error against the estimator gain λ;
- :func:`result_figures` / :func:`save_result_figures`: the first four for one result
  (what ``lumptrack plot RESULT.npz`` writes).

This package is imported only when asked for (``import lumptrack.plot`` or
``lumptrack.plot``): ``import lumptrack`` never imports matplotlib.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from lumptrack.errors import SettingsError
from lumptrack.files import atomic_write
from lumptrack.model.robots import Robot, robot_for_result
from lumptrack.sim.metrics import frame_positions, joint_errors
from lumptrack.sim.simulate import SimulationResult
from lumptrack.studies.paper import LambdaPoint

TRUE_STYLE = {"color": "0.55", "lw": 2.6, "alpha": 0.6, "zorder": 1}
"""Style of a reference or true signal: a thick grey line drawn under the others."""

PALETTE = (
    "#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442", "#000000",
)  # fmt: skip
"""Okabe and Ito's colour-blind-safe palette: blue, orange, bluish green, reddish purple,
sky blue, vermilion, yellow, black. Curves that share a panel also differ by line style
(:data:`LINESTYLES`), so they stay apart under any colour-vision deficiency or in grey."""

LINESTYLES = ("-", "--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1, 1, 1)))
"""Line styles cycled with :data:`PALETTE`."""

ERROR_COLOR = "#D55E00"
"""Colour of an error trace (vermilion, from :data:`PALETTE`)."""

SIZES = {"column": (3.5, 2.6), "page": (7.0, 4.5), "slide": (10.0, 5.6)}
"""Figure sizes [in] (width, height of a one-row figure): a paper column, a page width, a
16:9 slide. Rows beyond the first add :data:`PER_JOINT_HEIGHT` scaled to the width."""


SMALL_FONTS = {
    "font.size": 7.0, "axes.titlesize": 7.5, "axes.labelsize": 7.0, "xtick.labelsize": 6.5,
    "ytick.labelsize": 6.5, "legend.fontsize": 7.0, "figure.titlesize": 8.0,
}  # fmt: skip
"""Font sizes [pt] of a figure less than 5 in wide (a paper column): a column's own text
size, so that labels neither overlap nor run off the figure."""


def sized(draw):
    """Decorate a figure function: below 5 in wide it draws in :data:`SMALL_FONTS`.

    ``size="column"`` is such a width. Fonts are fixed when the text is made, so the
    function runs inside ``matplotlib.rc_context`` (restored when it returns). Drawing
    into given axes (``ax=``) keeps the fonts of the figure they belong to.
    """

    @functools.wraps(draw)
    def drawn(*args, **kwargs):
        size = kwargs.get("size")
        if isinstance(size, str):
            width = SIZES.get(size, (float("inf"),))[0]  # an unknown name: the function says
        else:
            width = float("inf") if size is None else float(size[0])
        if kwargs.get("ax") is None and width < 5.0:
            import matplotlib

            with matplotlib.rc_context(SMALL_FONTS):
                return draw(*args, **kwargs)
        return draw(*args, **kwargs)

    return drawn


def style(k: int) -> dict:
    """Colour and line style of a panel's ``k``-th curve (:data:`PALETTE`, :data:`LINESTYLES`)."""
    return {"color": PALETTE[k % len(PALETTE)], "ls": LINESTYLES[k % len(LINESTYLES)]}


PER_JOINT_HEIGHT = 2.1
"""Height of one joint's row [in]."""


def legend_outside(fig, handles, labels) -> None:
    """One legend for the figure, below its panels, outside the data (none hides a curve).

    A legend drawn before (an overlaid run's) is replaced by this one.
    """
    for old in list(fig.legends):
        old.remove()
    seen = {}
    for handle, label in zip(handles, labels, strict=True):
        if label and not label.startswith("_"):
            seen.setdefault(label, handle)
    fig.legend(
        list(seen.values()), list(seen), loc="outside lower center", fontsize="small",
        ncols=min(len(seen), 4) or 1, frameon=False,
    )  # fmt: skip


def _handles(axes) -> tuple[list, list]:
    """Every labelled line of ``axes``, once per label."""
    handles, labels = [], []
    for ax in np.ravel(axes):
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label not in labels:
                handles.append(h)
                labels.append(label)
    return handles, labels


def figure(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float], **kwargs):
    """A constrained-layout :class:`Figure` and its axes (``Figure.subplots`` arguments)."""
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.subplots(nrows, ncols, squeeze=False, **kwargs)


def _size(size: str | tuple[float, float] | None, default: tuple[float, float], rows: int):
    """The size [in] for ``rows`` rows: a name of :data:`SIZES`, (width, height), or the default."""
    if size is None:
        return default
    if isinstance(size, str):
        if size not in SIZES:
            raise SettingsError(
                f"size must be one of {sorted(SIZES)} or (width, height), got {size!r}"
            )
        width, height = SIZES[size]
        return (width, height + (rows - 1) * PER_JOINT_HEIGHT * width / 10.0)
    return tuple(size)


def _axes(ax, nrows: int, ncols: int, *, figsize, what: str, **kwargs):
    """``(figure, axes[nrows, ncols])``: a new figure, or the axes given as ``ax=``.

    Axes given by the caller are drawn into as they are (another run's curves stay), so
    runs can be overlaid: ``ax=`` takes the axes of a figure this function made before
    (``fig.axes``) or any ``nrows × ncols`` axes of the caller's own.
    """
    if ax is None:
        return figure(nrows, ncols, figsize=figsize, **kwargs)
    flat = list(np.ravel(np.asarray(ax, dtype=object)))
    if len(flat) < nrows * ncols:
        raise SettingsError(
            f"{what} draws {nrows * ncols} panels ({nrows} × {ncols}); ax= holds {len(flat)}"
        )
    axes = np.empty((nrows, ncols), dtype=object)
    for k, a in enumerate(flat[: nrows * ncols]):
        axes[k // ncols, k % ncols] = a
    return axes[0, 0].figure, axes


def _fit(ax, *series, limits=(), margin: float = 0.08) -> None:
    """Scale ``ax``'s y axis to the data (finite values), and to ``limits`` drawn near it."""
    values = np.concatenate([np.ravel(s)[np.isfinite(np.ravel(s))] for s in series] or [[0.0]])
    if values.size == 0:
        return
    low, high = float(values.min()), float(values.max())
    for limit in limits:
        low, high = min(low, limit), max(high, limit)
    pad = margin * (high - low) or max(abs(high), 1e-12) * margin
    ax.set_ylim(low - pad, high + pad)


def _scale_past_transient(axes, t: np.ndarray, transient: float) -> float | None:
    """Scale each of ``axes`` to its curves after the start-up, when the start-up dwarfs them.

    The start-up is ``t < max(transient, T / 10)``; each axes is rescaled only where its
    curves' start-up peak exceeds three times their peak after it. Returns the time the
    scale starts from, or ``None`` when no axes was rescaled.
    """
    t = np.asarray(t)
    start = max(float(transient), 0.1 * float(t[-1] - t[0]) + float(t[0]))
    late = t >= start
    if late.all() or not late.any():
        return None
    rescaled = False
    for ax in np.ravel(axes):
        curves = [np.asarray(line.get_ydata(), dtype=float) for line in ax.lines]
        curves = [c for c in curves if c.shape == t.shape]
        if not curves:
            continue
        after = np.concatenate([c[late] for c in curves])
        before = np.concatenate([c[~late] for c in curves])
        peak_after = float(np.nanmax(np.abs(after))) if np.isfinite(after).any() else 0.0
        peak_before = float(np.nanmax(np.abs(before))) if np.isfinite(before).any() else 0.0
        if peak_after > 0.0 and peak_before > 3.0 * peak_after:
            _fit(ax, after)
            rescaled = True
    return start if rescaled else None


def save_figure(fig: Figure, path: str | Path, *, dpi: int = 120) -> Path:
    """Write ``fig`` as PNG atomically (no half-written file is left); returns the path."""
    path = Path(path)
    with atomic_write(path) as file:
        fig.savefig(file, format="png", dpi=dpi)
    return path


def _robot(result: SimulationResult, robot: Robot | str | None) -> Robot:
    if isinstance(robot, Robot):
        if robot.joint_names != list(result.joint_names):
            raise SettingsError(
                f"robot '{robot.name}' has joints {robot.joint_names}, the result "
                f"{list(result.joint_names)}: pass the robot the result was run on"
            )
        return robot
    # as a snapshot does: the robot rebuilt from the result's record (or the one given),
    # refused when its joints differ from the result's
    chosen, _ = robot_for_result(result.info, result.robot, result.joint_names, robot=robot)
    return chosen


def _joint_label(result: SimulationResult, j: int) -> str:
    names = result.joint_names
    return names[j] if j < len(names) else f"joint {j + 1}"


def _title(result: SimulationResult) -> str:
    return f"{result.robot}, {result.controller} controller"


@sized
def joint_tracking(
    result: SimulationResult,
    robot: Robot | str | None = None,
    *,
    ax=None,
    label: str | None = None,
    size: str | tuple[float, float] | None = None,
    transient: float = 0.0,
) -> Figure:
    """Each joint against its reference (left) and the tracking error ``q ⊖ q_r`` (right).

    Where the start-up transient (before ``transient`` and the first tenth of the run)
    is more than three times larger than the error after it, the error panels are scaled
    to the error after it, and their title says from when: the settled error is what a
    reader compares, and the transient would squash it into a flat line.

    Args:
        result: The run.
        robot: The arm it ran on (a :class:`Robot` or a registry name / URDF path);
            default the registry robot named in the result. Continuous joints are
            drawn as angles, and their error taken on the circle.
        ax: Axes to draw into, ``nv × 2`` (``fig.axes`` of an earlier call overlays
            this run on it); default a new figure.
        label: Legend label of this run's curves; default ``"joint"`` on a new figure,
            the controller's name when overlaid.
        size: A name of :data:`SIZES` or (width, height) [in]; default 10 in wide.
        transient: Start-up window the error panels' scale may leave out [s].

    Returns:
        One row per joint: position [rad or m] and error [mrad or mm].
    """
    robot = _robot(result, robot)
    theta = np.array([robot.joint_coordinates(q) for q in result.q])
    theta_ref = theta - joint_errors(result, robot)
    err = joint_errors(result, robot) * 1e3
    nv = robot.nv
    overlay = ax is not None
    fig, axes = _axes(
        ax, nv, 2, figsize=_size(size, (10, 1.2 + PER_JOINT_HEIGHT * nv), nv),
        what="joint_tracking", sharex=True,
    )  # fmt: skip
    k = len(axes[0, 1].lines) if overlay else 0  # curves already there: the next style
    name = label or (result.controller if overlay else "joint")
    for j in range(nv):
        unit = "m" if robot.joints[j].kind == "prismatic" else "rad"
        ax, ax_e = axes[j]
        if not overlay:
            ax.plot(result.t, theta_ref[:, j], **TRUE_STYLE, label="reference")
        ax.plot(result.t, theta[:, j], lw=1.0, zorder=2, label=name, **style(k))
        ax.set_ylabel(f"{_joint_label(result, j)} [{unit}]")
        ax_e.plot(
            result.t, err[:, j], lw=0.9, label=name,
            **({"color": ERROR_COLOR, "ls": "-"} if not overlay else style(k)),
        )  # fmt: skip
        if not overlay:
            ax_e.axhline(0.0, color="k", lw=0.5)
        ax_e.set_ylabel(f"error [m{unit}]")
    scaled_from = _scale_past_transient(axes[:, 1], result.t, transient)
    legend_outside(fig, *_handles(axes))
    axes[0, 0].set_title("joint and reference")
    axes[0, 1].set_title(
        "tracking error q ⊖ q_r"
        + (f" (axis scaled to t ≥ {scaled_from:.3g} s)" if scaled_from is not None else "")
    )
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(_title(result))
    return fig


def _path_axes(reference: np.ndarray) -> tuple[int, int]:
    """The two world axes along which the reference path spreads most (x, y or z)."""
    spread = np.ptp(reference, axis=0)
    a, b = sorted(np.argsort(spread)[::-1][:2])
    return int(a), int(b)


@sized
def end_effector(
    result: SimulationResult,
    robot: Robot | str | None = None,
    *,
    frame: str | None = None,
    ax=None,
    label: str | None = None,
    size: str | tuple[float, float] | None = None,
) -> Figure:
    """The end-effector path against the reference's (left) and its error (right).

    The path is drawn in the plane of the two world axes along which the reference
    moves most (the arm's plane for a planar arm), the start marked; the error is the
    distance ``|p − p_ref|`` [mm] on a log scale, with its components.

    Args:
        result: The run.
        robot: As in :func:`joint_tracking`.
        frame: Frame to follow; default the robot's end effector.
        ax: Two axes to draw into (path, error); an earlier call's ``fig.axes`` overlays
            this run (its path and the distance only); default a new figure.
        label: Legend label of this run; default ``"end effector"``, or the
            controller's name when overlaid.
        size: A name of :data:`SIZES` or (width, height) [in]; default 11 × 4.6 in.
    """
    robot = _robot(result, robot)
    p = frame_positions(robot, result.q, frame)
    p_ref = frame_positions(robot, result.q_ref, frame)
    a, b = _path_axes(p_ref)
    names = "xyz"
    overlay = ax is not None
    fig, axes = _axes(
        ax, 1, 2, figsize=_size(size, (11, 4.6), 1), what="end_effector",
        **({} if overlay else {"width_ratios": (1, 1.4)}),
    )  # fmt: skip
    ax, ax_e = axes[0]
    k = len(ax.lines) - 2 if overlay else 0  # reference and start are there already
    name = label or (result.controller if overlay else "end effector")
    err = (p - p_ref) * 1e3
    norm = np.linalg.norm(err, axis=1)
    floor = max(float(norm.max()) * 1e-4, 1e-9)  # keep the log scale on what matters
    if not overlay:
        ax.plot(p_ref[:, a], p_ref[:, b], **TRUE_STYLE, label="reference")
        ax.plot(p[0, a], p[0, b], "o", ms=5, color="k", zorder=3, label="start")
    ax.plot(p[:, a], p[:, b], lw=0.9, zorder=2, label=name, **style(k))
    ax.set_xlabel(f"{names[a]} [m]")
    ax.set_ylabel(f"{names[b]} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"path of {frame or robot.end_effector}")
    ax_e.semilogy(
        result.t, np.maximum(norm, floor), lw=1.2, label=f"|p − p_ref|, {name}",
        **({"color": "k", "ls": "-"} if not overlay else style(k)),
    )  # fmt: skip
    if not overlay:
        for i, ls in zip(range(3), ("-", "--", ":"), strict=True):
            ax_e.semilogy(
                result.t, np.maximum(np.abs(err[:, i]), floor), ls=ls, lw=0.7,
                color=PALETTE[i + 1], label=f"|{names[i]} − {names[i]}_ref|",
            )  # fmt: skip
    ax_e.set_xlabel("time [s]")
    ax_e.set_ylabel("end-effector error [mm]")
    ax_e.grid(True, which="both", alpha=0.3)
    ax_e.set_title("end-effector error")
    legend_outside(fig, *_handles(axes))
    fig.suptitle(_title(result))
    return fig


def saturated_spans(t: np.ndarray, saturated: np.ndarray, Ts: float) -> list[tuple[float, float]]:
    """Time intervals ``[start, end)`` [s] over which ``saturated`` (one bool per sample) holds.

    A sample's torque is held over ``[t_k, t_k + Ts)``, so a span ends one period after
    its last saturated sample.
    """
    saturated = np.asarray(saturated, dtype=bool)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], saturated.astype(np.int8), [0]))))
    return [
        (float(t[i]), float(t[k - 1]) + Ts) for i, k in zip(edges[::2], edges[1::2], strict=True)
    ]


def saturated_samples(result: SimulationResult) -> np.ndarray:
    """``(N, nv)`` bools: where the applied torque is not the commanded one (saturation)."""
    command, applied = result.tau_command, result.tau
    scale = np.maximum(1.0, np.abs(command))
    with np.errstate(invalid="ignore"):
        return np.abs(command - applied) > 1e-9 * scale


@sized
def torques(
    result: SimulationResult,
    robot: Robot | str | None = None,
    *,
    limits: Sequence[float] | np.ndarray | None = None,
    ax=None,
    size: str | tuple[float, float] | None = None,
) -> Figure:
    """Applied and commanded torque per joint [N·m], torque limits and saturated spans.

    The commanded torque (dashed) leaves the applied one (solid) where the actuator
    saturates; those spans (read from the run: applied ≠ commanded) are shaded. Each
    panel is scaled to its joint's torques, so a small wrist torque is not a flat line;
    the limits ``±limit`` are drawn (dotted) when they are near the data, within
    1.5 times its largest magnitude.

    Args:
        result: The run.
        robot: As in :func:`joint_tracking`.
        limits: Torque limits to draw [N·m], ``(nv,)``. Default: on a joint that
            saturated, the torque it was held at; elsewhere the robot's effort limit
            (none drawn where that is infinite).
        ax: ``nv`` axes to draw into (overlays this run); default a new figure.
        size: A name of :data:`SIZES` or (width, height) [in]; default 9 in wide.
    """
    robot = _robot(result, robot)
    nv = robot.nv
    saturated = saturated_samples(result)
    if limits is None:
        limits = robot.effort_limits.astype(float)
        for j in range(nv):
            if saturated[:, j].any():
                limits[j] = float(np.nanmax(np.abs(result.tau[saturated[:, j], j])))
    limits = np.broadcast_to(np.asarray(limits, dtype=float), (nv,))
    overlay = ax is not None
    fig, axes = _axes(
        ax, nv, 1, figsize=_size(size, (9, 1.2 + PER_JOINT_HEIGHT * nv), nv),
        what="torques", sharex=True,
    )  # fmt: skip
    k = len([x for x in axes[0, 0].lines if x.get_label().startswith("applied")]) if overlay else 0
    suffix = f" ({result.controller})" if overlay else ""
    for j, (ax,) in enumerate(axes):
        unit = "N" if robot.joints[j].kind == "prismatic" else "N·m"
        color = PALETTE[(2 * k) % len(PALETTE)]
        ax.plot(
            result.t, result.tau[:, j], lw=1.0, zorder=3, color=color, ls="-",
            label=f"applied τ{suffix}",
        )  # fmt: skip
        ax.plot(
            result.t, result.tau_command[:, j], ls="--", lw=0.8, zorder=2,
            color=PALETTE[(2 * k + 1) % len(PALETTE)], label=f"commanded{suffix}",
        )  # fmt: skip
        peak = float(np.nanmax(np.abs(np.r_[result.tau[:, j], result.tau_command[:, j], 0.0])))
        near = np.isfinite(limits[j]) and limits[j] <= 1.5 * max(peak, 1e-12)
        if near:
            for sign in (1, -1):
                ax.axhline(
                    sign * limits[j], color="k", ls=":", lw=0.8, zorder=1,
                    label="torque limit" if sign > 0 else None,
                )  # fmt: skip
        for n, (start, end) in enumerate(saturated_spans(result.t, saturated[:, j], result.Ts)):
            ax.axvspan(
                start, end, color=ERROR_COLOR, alpha=0.15, lw=0, zorder=0,
                label="saturated" if n == 0 else None,
            )  # fmt: skip
        drawn = [line.get_ydata() for line in ax.lines if len(np.shape(line.get_ydata())) and
                 np.size(line.get_ydata()) > 2]  # fmt: skip
        _fit(ax, *drawn, limits=(limits[j], -limits[j]) if near else ())
        ax.set_ylabel(f"{_joint_label(result, j)} [{unit}]")
    legend_outside(fig, *_handles(axes))
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"torques: {_title(result)}")
    return fig


@sized
def eta_estimate(
    result: SimulationResult,
    *,
    title: str | None = None,
    transient: float = 0.0,
    ax=None,
    size: str | tuple[float, float] | None = None,
) -> Figure:
    """η̂ against the true η per joint [rad/s²] (left), and the error ``η̂ − η`` (right).

    η (thick grey) and η̂ (thin) coincide to the eye when the estimate is good, so the
    error has its own panel, scaled to the error after ``transient`` and the first tenth
    of the run (the start-up spike of a high-gain estimator would squash it), with its
    RMS from ``transient`` on written in the panel: ``transient`` equal to the metrics'
    (``lumptrack paper``: 2 s) gives ``metrics.json``'s figure.

    Args:
        result: The run.
        title: Figure title; default one naming the run.
        transient: Start of the RMS window and of the error panel's scale [s].
        ax: ``nv × 2`` axes to draw into; default a new figure.
        size: A name of :data:`SIZES` or (width, height) [in]; default 10 in wide.

    Raises:
        SettingsError: The result holds no estimate (a controller without η̂) or no η.
    """
    if not (np.isfinite(result.eta_hat).any() and np.isfinite(result.eta).any()):
        raise SettingsError(
            f"result of controller '{result.controller}' holds no η̂ or no η (its "
            "controller keeps no estimate, or the run had no A_e): nothing to compare"
        )
    nv = result.eta.shape[1]
    fig, axes = _axes(
        ax, nv, 2, figsize=_size(size, (10, 1.2 + PER_JOINT_HEIGHT * nv), nv),
        what="eta_estimate", sharex=True,
    )  # fmt: skip
    window = result.t >= transient
    if not window.any():
        raise SettingsError(f"transient {transient} s leaves no sample of the run")
    span = f"{result.t[window][0]:.3g}–{result.t[-1]:.3g} s"
    scale_from = max(transient, 0.1 * float(result.t[-1]))
    for j in range(nv):
        ax, ax_e = axes[j]
        err = result.eta_hat[:, j] - result.eta[:, j]
        ax.plot(result.t, result.eta[:, j], **TRUE_STYLE, label="true η")
        ax.plot(result.t, result.eta_hat[:, j], lw=0.8, color=PALETTE[0], zorder=2, label="η̂")
        ax.set_ylabel(f"{_joint_label(result, j)} η [rad/s²]")
        rms = float(np.sqrt(np.nanmean(err[window] ** 2)))
        ax_e.plot(
            result.t, err, color=ERROR_COLOR, lw=0.6, zorder=3,
            label=f"η̂ − η, RMS over {span}",
        )  # fmt: skip
        ax_e.text(
            0.99, 0.95, f"RMS {rms:.3g} rad/s² ({span})", transform=ax_e.transAxes,
            ha="right", va="top", fontsize="small",
        )  # fmt: skip
        ax_e.axhline(0.0, color="k", lw=0.5)
        ax_e.set_ylabel("η̂ − η [rad/s²]")
        settled = err[window & (result.t >= scale_from)]
        _fit(ax_e, settled if settled.size else err[window])
        low, high = ax_e.get_ylim()
        ax_e.set_ylim(low, high + 0.22 * (high - low))  # a band above the data for the RMS
    axes[0, 0].set_title("η and its estimate η̂")
    axes[0, 1].set_title(f"η̂ − η (axis: t ≥ {scale_from:.3g} s)")
    legend_outside(fig, *_handles(axes))
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    fig.suptitle(title or f"lumped uncertainty η and its estimate η̂: {_title(result)}")
    return fig


@sized
def lambda_study(
    points: Sequence[LambdaPoint],
    *,
    Ts: float,
    ax=None,
    label: str = "robust controller",
    size: str | tuple[float, float] | None = None,
) -> Figure:
    """RMS workspace error [mm] against λ [rad/s], log-log, a 1/λ guide, the divergence.

    Args:
        points: The study's points (:func:`lumptrack.studies.paper.lambda_study`).
        Ts: Control period of the study [s].
        ax: One axes to draw into (another study's overlays on it); default a new figure.
        label: Legend label of this study's curve.
        size: A name of :data:`SIZES` or (width, height) [in]; default 7 × 4.5 in.
    """
    overlay = ax is not None
    fig, axes = _axes(ax, 1, 1, figsize=_size(size, (7, 4.5), 1), what="lambda_study")
    ax = axes[0, 0]
    k = len([x for x in ax.lines if x.get_marker() == "o"]) if overlay else 0
    ok = [p for p in points if p.rms_workspace_error_mm is not None]
    lam = np.array([p.lam for p in ok])
    err = np.array([p.rms_workspace_error_mm for p in ok])
    ax.loglog(lam, err, marker="o", label=label, **{**style(k), "ls": "-"})
    if lam.size and not overlay:
        ax.loglog(lam, err[0] * lam[0] / lam, "k--", lw=0.8, label="∝ 1/λ")
    diverged = [p.lam for p in points if p.rms_workspace_error_mm is None]
    if diverged:
        ax.axvline(
            min(diverged), color=ERROR_COLOR if not overlay else style(k)["color"], ls=":",
            label=f"diverges at λ·Ts = {min(diverged) * Ts:g}",
        )  # fmt: skip
    ax.set_xlabel("estimator gain λ [rad/s]")
    ax.set_ylabel("RMS workspace error [mm]")
    ax.set_title(f"λ study, Ts = {Ts * 1e3:g} ms")
    ax.grid(True, which="both", alpha=0.3)
    legend_outside(fig, *_handles(axes))
    return fig


KINDS = ("joint_tracking", "end_effector", "torques", "eta_estimate")
"""The figures of one run that :func:`plot` draws, by name."""


def plot(
    result: SimulationResult, kind: str = "joint_tracking", *, ax=None, robot=None, **options
) -> Figure:
    """Draw one figure of a run by name, into new axes or into ``ax`` (overlays).

    ``plot(second, "torques", ax=plot(first, "torques").axes)`` draws two runs on the same
    axes, as python-control's ``response.plot(ax=...)`` does.

    Args:
        result: The run.
        kind: One of :data:`KINDS`.
        ax: Axes to draw into (``fig.axes`` of an earlier figure of the same kind);
            default a new figure.
        robot: As in :func:`joint_tracking` (not used by ``"eta_estimate"``).
        **options: Passed to the figure function (``size=``, ``label=``, ...).

    Returns:
        The :class:`~matplotlib.figure.Figure` drawn into.

    Raises:
        SettingsError: ``kind`` names no figure.
    """
    if kind not in KINDS:
        raise SettingsError(f"kind must be one of {KINDS}, got {kind!r}")
    if kind == "eta_estimate":
        return eta_estimate(result, ax=ax, **options)
    return globals()[kind](result, robot, ax=ax, **options)


RESULT_FIGURES = ("joint_tracking.png", "end_effector.png", "torques.png", "eta_estimate.png")
"""File names :func:`save_result_figures` writes (the η̂ one only when the run has η̂)."""


def default_transient(result: SimulationResult) -> float:
    """The start-up window ``lumptrack demo`` leaves out of its metrics [s].

    1 s, or half of a run shorter than 2 s.
    """
    return min(1.0, float(result.t[-1] - result.t[0]) / 2)


def result_figures(
    result: SimulationResult,
    robot: Robot | str | None = None,
    *,
    transient: float | None = None,
    size: str | tuple[float, float] | None = None,
) -> dict[str, Figure]:
    """The figures of one run, by file name (:data:`RESULT_FIGURES`).

    Args:
        result: The run.
        robot: As in :func:`joint_tracking`.
        transient: Start of the η̂ error's RMS window and of the error panels' scale [s];
            default :func:`default_transient` (the window of ``lumptrack demo``'s metrics).
        size: A name of :data:`SIZES` or (width, height) [in] for every figure.
    """
    robot = _robot(result, robot)
    transient = default_transient(result) if transient is None else float(transient)
    if not (np.isfinite(transient) and 0.0 <= transient < float(result.t[-1] - result.t[0])):
        raise SettingsError(
            f"transient must be in [0, {float(result.t[-1] - result.t[0]):g}) s, the run's "
            f"length, got {transient:g}"
        )
    figures = {
        RESULT_FIGURES[0]: joint_tracking(result, robot, size=size, transient=transient),
        RESULT_FIGURES[1]: end_effector(result, robot, size=size),
        RESULT_FIGURES[2]: torques(result, robot, size=size),
    }
    if np.isfinite(result.eta_hat).any() and np.isfinite(result.eta).any():
        figures[RESULT_FIGURES[3]] = eta_estimate(result, transient=transient, size=size)
    return figures


def save_result_figures(
    result: SimulationResult,
    out_dir: str | Path,
    robot: Robot | str | None = None,
    *,
    transient: float | None = None,
    size: str | tuple[float, float] | None = None,
) -> list[Path]:
    """Write :func:`result_figures` as PNG into ``out_dir``; returns the paths."""
    out_dir = Path(out_dir)
    figures = result_figures(result, robot, transient=transient, size=size)
    return [save_figure(f, out_dir / n) for n, f in figures.items()]


__all__ = [
    "KINDS",
    "PALETTE",
    "SIZES",
    "SMALL_FONTS",
    "default_transient",
    "end_effector",
    "eta_estimate",
    "figure",
    "joint_tracking",
    "lambda_study",
    "legend_outside",
    "plot",
    "result_figures",
    "save_figure",
    "save_result_figures",
    "saturated_samples",
    "saturated_spans",
    "sized",
    "style",
    "torques",
]
