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

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from lumptrack.errors import SettingsError
from lumptrack.model.robots import Robot, robot_for_result
from lumptrack.sim.io import atomic_write
from lumptrack.sim.metrics import frame_positions, joint_errors
from lumptrack.sim.simulate import SimulationResult
from lumptrack.studies.paper import LambdaPoint

TRUE_STYLE = {"color": "0.55", "lw": 2.6, "alpha": 0.6, "zorder": 1}
"""Style of a reference or true signal: a thick grey line drawn under the others."""

ERROR_COLOR = "tab:red"
"""Colour of an error trace on a second axis."""

PER_JOINT_HEIGHT = 2.1
"""Height of one joint's row [in]."""


def figure(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float], **kwargs):
    """A constrained-layout :class:`Figure` and its axes (``Figure.subplots`` arguments)."""
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.subplots(nrows, ncols, squeeze=False, **kwargs)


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


def joint_tracking(result: SimulationResult, robot: Robot | str | None = None) -> Figure:
    """Each joint against its reference (left) and the tracking error ``q ⊖ q_r`` (right).

    Args:
        result: The run.
        robot: The arm it ran on (a :class:`Robot` or a registry name / URDF path);
            default the registry robot named in the result. Continuous joints are
            drawn as angles, and their error taken on the circle.

    Returns:
        One row per joint: position [rad or m] and error [mrad or mm].
    """
    robot = _robot(result, robot)
    theta = np.array([robot.joint_coordinates(q) for q in result.q])
    theta_ref = theta - joint_errors(result, robot)
    err = joint_errors(result, robot) * 1e3
    nv = robot.nv
    fig, axes = figure(nv, 2, figsize=(10, 1.2 + PER_JOINT_HEIGHT * nv), sharex=True)
    for j in range(nv):
        unit = "m" if robot.joints[j].kind == "prismatic" else "rad"
        ax, ax_e = axes[j]
        ax.plot(result.t, theta_ref[:, j], **TRUE_STYLE, label="reference")
        ax.plot(result.t, theta[:, j], lw=1.0, zorder=2, label="joint")
        ax.set_ylabel(f"{_joint_label(result, j)} [{unit}]")
        ax_e.plot(result.t, err[:, j], color=ERROR_COLOR, lw=0.9)
        ax_e.axhline(0.0, color="k", lw=0.5)
        ax_e.set_ylabel(f"error [m{unit}]")
    axes[0, 0].legend(fontsize="small", loc="best")
    axes[0, 0].set_title("joint and reference")
    axes[0, 1].set_title("tracking error q ⊖ q_r")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(_title(result))
    return fig


def _path_axes(reference: np.ndarray) -> tuple[int, int]:
    """The two world axes along which the reference path spreads most (x, y or z)."""
    spread = np.ptp(reference, axis=0)
    a, b = sorted(np.argsort(spread)[::-1][:2])
    return int(a), int(b)


def end_effector(
    result: SimulationResult, robot: Robot | str | None = None, *, frame: str | None = None
) -> Figure:
    """The end-effector path against the reference's (left) and its error (right).

    The path is drawn in the plane of the two world axes along which the reference
    moves most (the arm's plane for a planar arm), the start marked; the error is the
    distance ``|p − p_ref|`` [mm] on a log scale, with its components.

    Args:
        result: The run.
        robot: As in :func:`joint_tracking`.
        frame: Frame to follow; default the robot's end effector.
    """
    robot = _robot(result, robot)
    p = frame_positions(robot, result.q, frame)
    p_ref = frame_positions(robot, result.q_ref, frame)
    a, b = _path_axes(p_ref)
    names = "xyz"
    fig, axes = figure(1, 2, figsize=(11, 4.6), width_ratios=(1, 1.4))
    ax, ax_e = axes[0]
    ax.plot(p_ref[:, a], p_ref[:, b], **TRUE_STYLE, label="reference")
    ax.plot(p[:, a], p[:, b], lw=0.9, zorder=2, label="end effector")
    ax.plot(p[0, a], p[0, b], "o", ms=5, color="k", zorder=3, label="start")
    ax.set_xlabel(f"{names[a]} [m]")
    ax.set_ylabel(f"{names[b]} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize="small")
    ax.set_title(f"path of {frame or robot.end_effector}")
    err = (p - p_ref) * 1e3
    norm = np.linalg.norm(err, axis=1)
    floor = max(float(norm.max()) * 1e-4, 1e-9)  # keep the log scale on what matters
    ax_e.semilogy(result.t, np.maximum(norm, floor), color="k", lw=1.2, label="|p − p_ref|")
    for i, style in zip(range(3), ("-", "--", ":"), strict=True):
        ax_e.semilogy(
            result.t, np.maximum(np.abs(err[:, i]), floor), ls=style, lw=0.7, alpha=0.8,
            label=f"|{names[i]} − {names[i]}_ref|",
        )  # fmt: skip
    ax_e.set_xlabel("time [s]")
    ax_e.set_ylabel("end-effector error [mm]")
    ax_e.grid(True, which="both", alpha=0.3)
    ax_e.legend(fontsize="small", ncols=2)
    ax_e.set_title("end-effector error")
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


def torques(
    result: SimulationResult,
    robot: Robot | str | None = None,
    *,
    limits: Sequence[float] | np.ndarray | None = None,
) -> Figure:
    """Applied and commanded torque per joint [N·m], torque limits and saturated spans.

    The commanded torque (dashed) leaves the applied one (solid) where the actuator
    saturates; those spans (read from the run: applied ≠ commanded) are shaded, and the
    limits ``±limit`` drawn as dotted lines.

    Args:
        result: The run.
        robot: As in :func:`joint_tracking`.
        limits: Torque limits to draw [N·m], ``(nv,)``. Default: on a joint that
            saturated, the torque it was held at; elsewhere the robot's effort limit
            (none drawn where that is infinite).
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
    fig, axes = figure(nv, 1, figsize=(9, 1.2 + PER_JOINT_HEIGHT * nv), sharex=True)
    for j, (ax,) in enumerate(axes):
        unit = "N" if robot.joints[j].kind == "prismatic" else "N·m"
        ax.plot(result.t, result.tau[:, j], lw=1.0, zorder=3, label="applied τ")
        ax.plot(
            result.t, result.tau_command[:, j], ls="--", lw=0.8, color="tab:orange", zorder=2,
            label="commanded",
        )  # fmt: skip
        if np.isfinite(limits[j]):
            for sign in (1, -1):
                ax.axhline(
                    sign * limits[j], color="k", ls=":", lw=0.8, zorder=1,
                    label="torque limit" if sign > 0 else None,
                )  # fmt: skip
        for k, (start, end) in enumerate(saturated_spans(result.t, saturated[:, j], result.Ts)):
            ax.axvspan(
                start, end, color=ERROR_COLOR, alpha=0.15, lw=0, zorder=0,
                label="saturated" if k == 0 else None,
            )  # fmt: skip
        ax.set_ylabel(f"{_joint_label(result, j)} [{unit}]")
    handles, labels = [], []
    for (ax,) in axes:  # one legend with every kind of line that appears anywhere
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label not in labels:
                handles.append(h)
                labels.append(label)
    axes[0, 0].legend(handles, labels, fontsize="small", ncols=4, loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"torques: {_title(result)}")
    return fig


def eta_estimate(result: SimulationResult, *, title: str | None = None) -> Figure:
    """η̂ against the true η per joint [rad/s²], with the error ``η̂ − η`` on a second axis.

    η (thick grey) and η̂ (thin) are on the left axis; they coincide to the eye when the
    estimate is good, so the error is drawn in red against the right axis, on its own
    scale, with its RMS in the legend.

    Raises:
        SettingsError: The result holds no estimate (a controller without η̂) or no η.
    """
    if not (np.isfinite(result.eta_hat).any() and np.isfinite(result.eta).any()):
        raise SettingsError(
            f"result of controller '{result.controller}' holds no η̂ or no η (its "
            "controller keeps no estimate, or the run had no A_e): nothing to compare"
        )
    nv = result.eta.shape[1]
    fig, axes = figure(nv, 1, figsize=(9, 1.2 + PER_JOINT_HEIGHT * nv), sharex=True)
    for j, (ax,) in enumerate(axes):
        err = result.eta_hat[:, j] - result.eta[:, j]
        ax.plot(result.t, result.eta[:, j], **TRUE_STYLE, label="true η")
        ax.plot(result.t, result.eta_hat[:, j], lw=0.8, color="tab:blue", zorder=2, label="η̂")
        ax.set_ylabel(f"{_joint_label(result, j)} η [rad/s²]")
        ax_e = ax.twinx()
        rms = float(np.sqrt(np.nanmean(err**2)))
        ax_e.plot(
            result.t, err, color=ERROR_COLOR, lw=0.6, alpha=0.85, zorder=3,
            label=f"η̂ − η (RMS {rms:.3g})",
        )  # fmt: skip
        ax_e.set_ylabel("η̂ − η [rad/s²]", color=ERROR_COLOR)
        ax_e.tick_params(axis="y", colors=ERROR_COLOR)
        lines = ax.get_lines() + ax_e.get_lines()
        ax.legend(lines, [line.get_label() for line in lines], fontsize="small", ncols=3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title or f"lumped uncertainty η and its estimate η̂: {_title(result)}")
    return fig


def lambda_study(points: Sequence[LambdaPoint], *, Ts: float) -> Figure:
    """RMS workspace error [mm] against λ [rad/s], log-log, a 1/λ guide, the divergence."""
    fig, axes = figure(figsize=(7, 4.5))
    ax = axes[0, 0]
    ok = [p for p in points if p.rms_workspace_error_mm is not None]
    lam = np.array([p.lam for p in ok])
    err = np.array([p.rms_workspace_error_mm for p in ok])
    ax.loglog(lam, err, "o-", label="robust controller")
    if lam.size:
        ax.loglog(lam, err[0] * lam[0] / lam, "k--", lw=0.8, label="∝ 1/λ")
    diverged = [p.lam for p in points if p.rms_workspace_error_mm is None]
    if diverged:
        ax.axvline(
            min(diverged), color="r", ls=":", label=f"diverges at λ·Ts = {min(diverged) * Ts:g}"
        )
    ax.set_xlabel("estimator gain λ [rad/s]")
    ax.set_ylabel("RMS workspace error [mm]")
    ax.set_title(f"λ study, Ts = {Ts * 1e3:g} ms")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return fig


RESULT_FIGURES = ("joint_tracking.png", "end_effector.png", "torques.png", "eta_estimate.png")
"""File names :func:`save_result_figures` writes (the η̂ one only when the run has η̂)."""


def result_figures(result: SimulationResult, robot: Robot | str | None = None) -> dict[str, Figure]:
    """The figures of one run, by file name (:data:`RESULT_FIGURES`)."""
    robot = _robot(result, robot)
    figures = {
        RESULT_FIGURES[0]: joint_tracking(result, robot),
        RESULT_FIGURES[1]: end_effector(result, robot),
        RESULT_FIGURES[2]: torques(result, robot),
    }
    if np.isfinite(result.eta_hat).any() and np.isfinite(result.eta).any():
        figures[RESULT_FIGURES[3]] = eta_estimate(result)
    return figures


def save_result_figures(
    result: SimulationResult, out_dir: str | Path, robot: Robot | str | None = None
) -> list[Path]:
    """Write :func:`result_figures` as PNG into ``out_dir``; returns the paths."""
    out_dir = Path(out_dir)
    return [save_figure(f, out_dir / n) for n, f in result_figures(result, robot).items()]


__all__ = [
    "end_effector",
    "eta_estimate",
    "figure",
    "joint_tracking",
    "lambda_study",
    "result_figures",
    "save_figure",
    "save_result_figures",
    "saturated_samples",
    "saturated_spans",
    "torques",
]
