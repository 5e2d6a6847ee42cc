"""Figures of the paper's RR example (matplotlib, PNG).

The paper's Figures 1–5 — reference trajectories, Cartesian tracking, workspace error,
friction and disturbance torques, control torques — plus η̂ against the true η per
joint and the λ study. Every function takes result objects and returns a
:class:`matplotlib.figure.Figure`; :func:`save_paper_figures` writes them all. Figures
are built on ``Figure`` directly, never through ``pyplot``, so no global backend or
figure registry is touched (PNG goes through the Agg canvas every Figure has). This is
the only module of the core that imports matplotlib.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from lumptrack.model.rr_arm import PAPER_RR, forward_kinematics
from lumptrack.sim.io import atomic_write
from lumptrack.sim.simulate import SimulationResult
from lumptrack.studies.paper import LambdaPoint, workspace_error

LABELS = {
    "robust": "robust (paper)",
    "perfect": "perfect (full knowledge)",
    "no_eta": "η̂ = 0 ablation",
    "computed_torque": "computed torque (30 % mass error)",
    "robust_payload": "robust, payload picked up",
}
JOINTS = ("joint 1", "joint 2")


def _subplots(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float], **kwargs):
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.subplots(nrows, ncols, **kwargs)


def _label(name: str) -> str:
    return LABELS.get(name, name)


def reference_figure(result: SimulationResult) -> Figure:
    """Figure 1: the reference, Cartesian Y_R(t) [m] and joint q_r(t) [rad]."""
    fig, (ax_y, ax_q) = _subplots(2, 1, figsize=(8, 6), sharex=True)
    Y = forward_kinematics(result.q_ref, PAPER_RR)
    ax_y.plot(result.t, Y[:, 0], label="x_R")
    ax_y.plot(result.t, Y[:, 1], label="z_R")
    ax_y.set_ylabel("tip reference [m]")
    ax_y.set_title("Fig. 1: Duffing reference")
    ax_y.legend()
    for j in range(result.q_ref.shape[1]):
        ax_q.plot(result.t, result.q_ref[:, j], label=f"q_r,{j + 1}")
    ax_q.set_ylabel("joint reference [rad]")
    ax_q.set_xlabel("time [s]")
    ax_q.legend()
    return fig


def cartesian_tracking_figure(results: Mapping[str, SimulationResult]) -> Figure:
    """Figure 2: tip path Y against Y_R in the arm's (x, z) plane [m]."""
    fig, ax = _subplots(figsize=(7, 6))
    first = next(iter(results.values()))
    Y_R = forward_kinematics(first.q_ref, PAPER_RR)
    ax.plot(Y_R[:, 0], Y_R[:, 1], "k-", lw=2.5, alpha=0.4, label="reference Y_R")
    for name, result in results.items():
        Y = forward_kinematics(result.q, PAPER_RR)
        ax.plot(Y[:, 0], Y[:, 1], lw=1.0, label=_label(name))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Fig. 2: Cartesian tracking")
    ax.legend(fontsize="small")
    return fig


def workspace_error_figure(results: Mapping[str, SimulationResult]) -> Figure:
    """Figure 3: workspace error |Y − Y_R| [mm] against time, log scale."""
    fig, ax = _subplots(figsize=(8, 4.5))
    for name, result in results.items():
        err = np.linalg.norm(workspace_error(result), axis=1) * 1e3
        ax.semilogy(result.t, np.maximum(err, 1e-6), lw=1.0, label=_label(name))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("workspace error |Y − Y_R| [mm]")
    ax.set_title("Fig. 3: workspace error")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return fig


def friction_disturbance_figure(result: SimulationResult) -> Figure:
    """Figure 4: friction B(q̇) and disturbance τ_d per joint [N·m]."""
    n = result.friction.shape[1]
    fig, axes = _subplots(n, 1, figsize=(8, 2.6 * n), sharex=True)
    for j, ax in enumerate(np.atleast_1d(axes)):
        ax.plot(result.t, result.friction[:, j], label="friction B(q̇)")
        ax.plot(result.t, result.disturbance[:, j], label="disturbance τ_d")
        ax.set_ylabel(f"{JOINTS[j] if j < 2 else j + 1} [N·m]")
        ax.legend(fontsize="small")
    axes[0].set_title(f"Fig. 4: friction and disturbance torques ({_label(result.controller)})")
    axes[-1].set_xlabel("time [s]")
    return fig


def control_torque_figure(results: Mapping[str, SimulationResult]) -> Figure:
    """Figure 5: applied control torques per joint [N·m]."""
    n = next(iter(results.values())).tau.shape[1]
    fig, axes = _subplots(n, 1, figsize=(8, 2.6 * n), sharex=True)
    for j, ax in enumerate(np.atleast_1d(axes)):
        for name, result in results.items():
            ax.plot(result.t, result.tau[:, j], lw=1.0, label=_label(name))
        ax.set_ylabel(f"τ {JOINTS[j] if j < 2 else j + 1} [N·m]")
    axes[0].legend(fontsize="small")
    axes[0].set_title("Fig. 5: control torques")
    axes[-1].set_xlabel("time [s]")
    return fig


def eta_figure(result: SimulationResult) -> Figure:
    """η̂ against the true η = q̈ − A_e τ per joint [rad/s²]."""
    n = result.eta.shape[1]
    fig, axes = _subplots(n, 1, figsize=(8, 2.6 * n), sharex=True)
    for j, ax in enumerate(np.atleast_1d(axes)):
        ax.plot(result.t, result.eta[:, j], "k-", lw=2.0, alpha=0.4, label="true η")
        ax.plot(result.t, result.eta_hat[:, j], lw=1.0, label="estimate η̂")
        ax.set_ylabel(f"η {JOINTS[j] if j < 2 else j + 1} [rad/s²]")
        ax.legend(fontsize="small")
    axes[0].set_title(f"lumped uncertainty and its estimate ({_label(result.controller)})")
    axes[-1].set_xlabel("time [s]")
    return fig


def lambda_study_figure(points: Sequence[LambdaPoint], *, Ts: float) -> Figure:
    """RMS workspace error [mm] against λ [rad/s], log-log, with a 1/λ guide."""
    fig, ax = _subplots(figsize=(7, 4.5))
    ok = [p for p in points if p.rms_workspace_error_mm is not None]
    lam = np.array([p.lam for p in ok])
    err = np.array([p.rms_workspace_error_mm for p in ok])
    ax.loglog(lam, err, "o-", label="robust controller")
    if lam.size:
        ax.loglog(lam, err[0] * lam[0] / lam, "k--", lw=0.8, label="∝ 1/λ")
    diverged = [p.lam for p in points if p.rms_workspace_error_mm is None]
    if diverged:
        ax.axvline(
            min(diverged), color="r", ls=":", label=f"diverges (λ·Ts = {min(diverged) * Ts:g})"
        )
    ax.set_xlabel("estimator gain λ [rad/s]")
    ax.set_ylabel("RMS workspace error [mm]")
    ax.set_title(f"λ study at Ts = {Ts * 1e3:g} ms")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return fig


FIGURES = (
    "fig1_reference.png",
    "fig2_cartesian_tracking.png",
    "fig3_workspace_error.png",
    "fig4_friction_disturbance.png",
    "fig5_control_torques.png",
    "eta_estimate.png",
    "lambda_study.png",
)
"""File names :func:`save_paper_figures` writes, in order."""


def save_figure(fig: Figure, path: str | Path, *, dpi: int = 120) -> Path:
    """Write ``fig`` as PNG atomically."""
    path = Path(path)
    with atomic_write(path) as file:
        fig.savefig(file, format="png", dpi=dpi)
    return path


def paper_figures(
    results: Mapping[str, SimulationResult], points: Sequence[LambdaPoint] | None = None
) -> dict[str, Figure]:
    """All figures of the reproduction, by file name (:data:`FIGURES`).

    Args:
        results: Runs by controller name; ``"robust"`` must be among them.
        points: The λ study; its figure is left out when ``None``.
    """
    robust = results["robust"]
    compared = {k: v for k, v in results.items() if k in ("robust", "perfect", "computed_torque")}
    figures = {
        FIGURES[0]: reference_figure(robust),
        FIGURES[1]: cartesian_tracking_figure(compared),
        FIGURES[2]: workspace_error_figure(results),
        FIGURES[3]: friction_disturbance_figure(robust),
        FIGURES[4]: control_torque_figure(compared),
        FIGURES[5]: eta_figure(robust),
    }
    if points is not None:
        figures[FIGURES[6]] = lambda_study_figure(points, Ts=robust.Ts)
    return figures


def save_paper_figures(
    results: Mapping[str, SimulationResult],
    points: Sequence[LambdaPoint] | None,
    out_dir: str | Path,
) -> list[Path]:
    """Write every figure of :func:`paper_figures` into ``out_dir``; returns the paths."""
    out_dir = Path(out_dir)
    return [
        save_figure(fig, out_dir / name) for name, fig in paper_figures(results, points).items()
    ]
