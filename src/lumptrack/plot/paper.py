"""Figures of the paper's RR example, built on :mod:`lumptrack.plot`.

The paper's Figures 1–5 (reference, Cartesian tracking, workspace error, friction and
disturbance torques, control torques), η̂ against η and the λ study.
:func:`save_paper_figures` writes them all under the names of :data:`FIGURES`.

Curves that coincide are kept apart: each controller has its own line style and
z-order (the robust controller, the subject, on top), and where two curves lie within a
line width of each other a difference panel beneath shows how far apart they are.
Colours are Okabe and Ito's colour-blind-safe ones (:data:`lumptrack.plot.PALETTE`),
legends sit below the panels, outside the data, and every panel is scaled to its own
data (Fig. 4 draws the friction torque beside the disturbance, not on its ±8 N·m scale).

Sizes: every figure takes ``size=`` — ``"column"`` (3.5 in wide), ``"page"`` (7 in, the
default) or ``"slide"`` (10 in), or (width, height) [in].
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from lumptrack.model.rr_arm import PAPER_RR, forward_kinematics
from lumptrack.plot import (
    PALETTE,
    TRUE_STYLE,
    _axes,
    _handles,
    _scale_past_transient,
    _size,
    eta_estimate,
    lambda_study,
    legend_outside,
    save_figure,
    sized,
)
from lumptrack.sim.simulate import SimulationResult
from lumptrack.studies.paper import LambdaPoint, workspace_error

LABELS = {
    "robust": "robust, the paper's law",
    "perfect": "perfect: full knowledge",
    "no_eta": "η̂ = 0 ablation",
    "computed_torque": "computed torque, 30 % mass error",
    "robust_payload": "robust, payload picked up",
}
"""Legend label of each controller."""

STYLES = {
    "robust": {"color": PALETTE[0], "ls": "-", "lw": 1.6, "zorder": 4},
    "perfect": {"color": PALETTE[2], "ls": (0, (5, 3)), "lw": 1.2, "zorder": 5},
    "no_eta": {"color": PALETTE[3], "ls": "-.", "lw": 1.0, "zorder": 2},
    "computed_torque": {"color": PALETTE[1], "ls": ":", "lw": 1.4, "zorder": 3},
    "robust_payload": {"color": PALETTE[7], "ls": (0, (2, 2)), "lw": 1.2, "zorder": 6},
}
"""Line style of each controller: colour, dash pattern, width and z-order.

The robust run is a wide solid line; the runs that can lie on it (perfect, payload) are
dashed and drawn above it, so it shows through their gaps wherever they coincide. The
payload run is black: it sits beside computed torque (orange, dotted) in Fig. 3, and
vermilion was too near that orange to tell the two apart."""

JOINTS = ("joint 1", "joint 2")

SizeOption = str | tuple[float, float] | None


def _paper_size(size: SizeOption, rows: float) -> tuple[float, float]:
    """A paper figure's size [in] for ``rows`` rows of panels: ``size`` or a page width."""
    return _size("page" if size is None else size, (0.0, 0.0), rows)


LEGEND_ENTRY_WIDTH = 3.2
"""Width one legend entry takes below a figure [in] (the longest labels, small font)."""


def _legend_below(fig: Figure) -> None:
    """The figure's one legend, below its panels (none sits on the data), as wide as it."""
    legend_outside(fig, *_handles(fig.axes))
    legend = fig.legends[0]
    entries = len(legend.get_texts())
    columns = max(1, min(entries, int(fig.get_figwidth() // LEGEND_ENTRY_WIDTH)))
    legend.remove()
    handles, labels = legend.legend_handles, [t.get_text() for t in legend.get_texts()]
    fig.legend(
        handles, labels, loc="outside lower center", fontsize="small", ncols=columns,
        frameon=False,
    )  # fmt: skip


def _label(name: str) -> str:
    return LABELS.get(name, name)


def _style(name: str) -> dict:
    return STYLES.get(name, {"lw": 1.0, "zorder": 2})


def _joint(j: int) -> str:
    return JOINTS[j] if j < len(JOINTS) else f"joint {j + 1}"


@sized
def reference_figure(result: SimulationResult, *, size: SizeOption = None, ax=None) -> Figure:
    """Figure 1: the reference, Cartesian Y_R(t) [m] and joint q_r(t) [rad].

    ``ax``: two axes to draw into (tip, joints); default a new figure.
    """
    fig, axes = _axes(ax, 2, 1, figsize=_paper_size(size, 2), what="reference_figure",
                      sharex=True)  # fmt: skip
    ax_y, ax_q = axes[:, 0]
    Y = forward_kinematics(result.q_ref, PAPER_RR)
    ax_y.plot(result.t, Y[:, 0], color=PALETTE[0], label="x_R")
    ax_y.plot(result.t, Y[:, 1], color=PALETTE[1], ls="--", label="z_R")
    ax_y.set_ylabel("tip reference [m]")
    ax_y.set_title("Fig. 1: Duffing reference")
    _legend_right(ax_y)
    for j in range(result.q_ref.shape[1]):
        ax_q.plot(result.t, result.q_ref[:, j], color=PALETTE[j % len(PALETTE)],
                  ls=("-", "--")[j % 2], label=f"q_r,{j + 1}")  # fmt: skip
    ax_q.set_ylabel("joint reference [rad]")
    ax_q.set_xlabel("time [s]")
    _legend_right(ax_q)
    return fig


def _legend_right(ax) -> None:
    """The panel's legend to the right of it, outside the data."""
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small", frameon=False)


@sized
def cartesian_tracking_figure(
    results: Mapping[str, SimulationResult], *, size: SizeOption = None, ax=None
) -> Figure:
    """Figure 2: tip path Y against Y_R in the arm's (x, z) plane [m], and |Y − Y_R| [mm].

    At the scale of the path the robust and the perfect runs lie on the reference, so
    the lower panel shows each run's distance from it against time. ``ax``: two axes to
    draw into (path, distance); default a new figure.
    """
    fig, axes = _axes(ax, 2, 1, figsize=_paper_size(size, 2.5), what="cartesian_tracking_figure",
                      height_ratios=(2.2, 1))  # fmt: skip
    ax, ax_d = axes[:, 0]
    first = next(iter(results.values()))
    Y_R = forward_kinematics(first.q_ref, PAPER_RR)
    ax.plot(Y_R[:, 0], Y_R[:, 1], **TRUE_STYLE, label="reference Y_R")
    for name, result in results.items():
        Y = forward_kinematics(result.q, PAPER_RR)
        ax.plot(Y[:, 0], Y[:, 1], **_style(name), label=_label(name))
        err = np.linalg.norm(workspace_error(result), axis=1) * 1e3
        ax_d.semilogy(result.t, np.maximum(err, 1e-6), **_style(name), label=_label(name))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Fig. 2: Cartesian tracking")
    ax_d.set_xlabel("time [s]")
    ax_d.set_ylabel("|Y − Y_R| [mm]")
    ax_d.grid(True, which="both", alpha=0.3)
    ax_d.set_title("distance from the reference (the curves above coincide)", fontsize="small")
    _legend_below(fig)
    return fig


@sized
def workspace_error_figure(
    results: Mapping[str, SimulationResult], *, size: SizeOption = None, ax=None
) -> Figure:
    """Figure 3: workspace error |Y − Y_R| [mm] against time, log scale.

    With a payload run, a lower panel shows its difference from the robust run, which
    it follows exactly until the payload is picked up. ``ax``: the axes to draw into
    (two with a payload run, else one); default a new figure.
    """
    loaded = "robust_payload" in results and "robust" in results
    fig, axes = _axes(
        ax, 2 if loaded else 1, 1, figsize=_paper_size(size, 1.5 if loaded else 1),
        what="workspace_error_figure", sharex=True,
        **({"height_ratios": (2, 1)} if loaded else {}),
    )  # fmt: skip
    ax = axes[0, 0]
    errors = {}
    for name, result in results.items():
        errors[name] = np.linalg.norm(workspace_error(result), axis=1) * 1e3
        ax.semilogy(result.t, np.maximum(errors[name], 1e-6), **_style(name), label=_label(name))
    ax.set_ylabel("|Y − Y_R| [mm]")
    ax.set_title("Fig. 3: workspace error")
    ax.grid(True, which="both", alpha=0.3)
    if loaded:
        ax_d = axes[1, 0]
        t = results["robust"].t
        n = min(len(t), len(errors["robust_payload"]))
        diff = errors["robust_payload"][:n] - errors["robust"][:n]
        ax_d.plot(t[:n], diff, **_style("robust_payload"))
        ax_d.axhline(0.0, color="k", lw=0.5)
        ax_d.set_ylabel("Δ [mm]")
        ax_d.set_title(
            "Δ: payload run minus robust run (identical before the pick-up)", fontsize="small"
        )
    axes[-1, 0].set_xlabel("time [s]")
    _legend_below(fig)
    return fig


@sized
def friction_disturbance_figure(
    result: SimulationResult, *, size: SizeOption = None, ax=None
) -> Figure:
    """Figure 4: friction B(q̇) and disturbance τ_d per joint [N·m], each on its own scale.

    The friction torque (tenths of a N·m to a few N·m) and the disturbance (±8 and ±7 N·m
    in the paper) sit side by side, one row per joint, so the friction is not a flat
    line on the disturbance's scale; where the start-up spike of the friction dwarfs the
    rest, its axis is scaled past it (the title says from when). ``ax``: ``n × 2`` axes to
    draw into; default a new figure.
    """
    n = result.friction.shape[1]
    fig, axes = _axes(ax, n, 2, figsize=_paper_size(size, n),
                      what="friction_disturbance_figure", sharex=True)  # fmt: skip
    for j in range(n):
        ax_f, ax_d = axes[j]
        ax_f.plot(result.t, result.friction[:, j], color=PALETTE[0], label="friction B(q̇)")
        ax_d.plot(result.t, result.disturbance[:, j], color=PALETTE[1], ls="--",
                  label="disturbance τ_d")  # fmt: skip
        ax_f.set_ylabel(f"B, {_joint(j)} [N·m]")
        ax_d.set_ylabel(f"τ_d, {_joint(j)} [N·m]")
    scaled_from = _scale_past_transient(axes[:, 0], result.t, 0.0)  # the start-up spike
    axes[0, 0].set_title(
        "friction B(q̇)" + (f" (axis: t ≥ {scaled_from:.3g} s)" if scaled_from else ""),
        fontsize="medium",
    )
    axes[0, 1].set_title("disturbance τ_d", fontsize="medium")
    fig.suptitle(f"Fig. 4: friction and disturbance torques, {_label(result.controller)}")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    _legend_below(fig)
    return fig


@sized
def control_torque_figure(
    results: Mapping[str, SimulationResult], *, size: SizeOption = None, ax=None
) -> Figure:
    """Figure 5: applied control torques per joint [N·m], and their difference from robust.

    The controllers need nearly the same torque (the arm's own dynamics dominate), so
    the lower panel of each joint shows each one minus the robust controller's. ``ax``:
    the axes to draw into (two per joint when runs other than robust are given, else
    one); default a new figure.
    """
    n = next(iter(results.values())).tau.shape[1]
    others = [k for k in results if k != "robust"] if "robust" in results else []
    rows = 2 * n if others else n
    ratios = (2, 1) * n if others else None
    fig, axes = _axes(ax, rows, 1, figsize=_paper_size(size, n * (1.5 if others else 1)),
                      what="control_torque_figure", sharex=True,
                      **({"height_ratios": ratios} if ratios else {}))  # fmt: skip
    for j in range(n):
        ax = axes[2 * j if others else j, 0]
        for name, result in results.items():
            ax.plot(result.t, result.tau[:, j], **_style(name), label=_label(name))
        ax.set_ylabel(f"τ {_joint(j)} [N·m]")
        if others:
            ax_d = axes[2 * j + 1, 0]
            base = results["robust"].tau[:, j]
            for name in others:
                tau = results[name].tau[: len(base), j]
                ax_d.plot(results[name].t[: len(tau)], tau - base[: len(tau)], **_style(name))
            ax_d.axhline(0.0, color="k", lw=0.5)
            ax_d.set_ylabel("Δτ [N·m]")
            ax_d.set_title(f"Δτ, {_joint(j)}: each run minus robust", fontsize="small")
    axes[0, 0].set_title("Fig. 5: control torques")
    axes[-1, 0].set_xlabel("time [s]")
    _legend_below(fig)  # outside the panels: the t ≈ 0 transient stays in view
    return fig


def eta_figure(result: SimulationResult, *, size: SizeOption = None, ax=None) -> Figure:
    """η̂ against the true η = q̈ − A_e τ per joint [rad/s²], the error on its own panel.

    The error's RMS is taken over metrics.json's window (after the paper's transient).
    ``size`` and ``ax`` as in :func:`lumptrack.plot.eta_estimate`.
    """
    from lumptrack.studies.paper import TRANSIENT

    return eta_estimate(
        result, title=f"η and its estimate η̂, {_label(result.controller)}",
        transient=min(TRANSIENT, float(result.t[-1]) / 2),  # metrics.json's RMS window
        size=size, ax=ax,
    )  # fmt: skip


def lambda_study_figure(
    points: Sequence[LambdaPoint], *, Ts: float, size: SizeOption = None, ax=None
) -> Figure:
    """RMS workspace error [mm] against λ [rad/s], log-log, with a 1/λ guide.

    ``size`` and ``ax`` as in :func:`lumptrack.plot.lambda_study`.
    """
    return lambda_study(points, Ts=Ts, size=size, ax=ax)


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


def paper_figures(
    results: Mapping[str, SimulationResult],
    points: Sequence[LambdaPoint] | None = None,
    *,
    size: SizeOption = None,
) -> dict[str, Figure]:
    """All figures of the reproduction, by file name (:data:`FIGURES`).

    Args:
        results: Runs by controller name; ``"robust"`` must be among them.
        points: The λ study; its figure is left out when ``None``.
        size: ``"column"``, ``"page"`` (default) or ``"slide"``, or (width, height) [in],
            for every figure.
    """
    robust = results["robust"]
    compared = {k: v for k, v in results.items() if k in ("robust", "perfect", "computed_torque")}
    figures = {
        FIGURES[0]: reference_figure(robust, size=size),
        FIGURES[1]: cartesian_tracking_figure(compared, size=size),
        FIGURES[2]: workspace_error_figure(results, size=size),
        FIGURES[3]: friction_disturbance_figure(robust, size=size),
        FIGURES[4]: control_torque_figure(compared, size=size),
        FIGURES[5]: eta_figure(robust, size=_paper_size(size, 2)),
    }
    if points is not None:
        figures[FIGURES[6]] = lambda_study_figure(points, Ts=robust.Ts, size=size or "page")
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


__all__ = [
    "FIGURES",
    "LABELS",
    "STYLES",
    "cartesian_tracking_figure",
    "control_torque_figure",
    "eta_figure",
    "friction_disturbance_figure",
    "lambda_study_figure",
    "paper_figures",
    "reference_figure",
    "save_paper_figures",
    "workspace_error_figure",
]
