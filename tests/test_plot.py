"""lumptrack.plot: what each figure draws is the run's data, for any arm; `lumptrack plot`."""

import dataclasses
import re

import numpy as np
import pytest
from matplotlib.figure import Figure

import lumptrack as lt
from lumptrack import plot
from lumptrack.cli import main
from lumptrack.errors import SaturationWarning, SettingsError, TorqueLimitWarning
from lumptrack.plot import paper as paper_plots
from lumptrack.sim.metrics import frame_positions, joint_errors
from lumptrack.studies.paper import paper_scenario

from conftest import robot


def _run(name: str, *, duration: float = 0.3, limits=None) -> lt.SimulationResult:
    r = robot(name)
    controller = lt.RobustTrackingController(
        r,
        A_e=lt.nominal_diagonal_A_e(r),
        estimator_gains=lt.EstimatorGains(200.0),
        tracking_gains=lt.TrackingGains.from_bandwidth(15.0),
        Ts=1e-3,
    )
    plant = lt.Plant(r, torque_limits=limits, disturbance=lt.SinusoidalDisturbance(
        np.full(r.nv, 1.0), frequency=2.0))  # fmt: skip
    reference = lt.SinusoidalJointReference(r, np.full(r.nv, 0.2), 1.5)
    return lt.simulate(plant, controller, reference, duration=duration)


@pytest.fixture(scope="module")
def rr_saturating():
    # limits below gravity at the start: the run saturates on purpose, and says so
    with (
        pytest.warns(TorqueLimitWarning, match="cannot hold the arm against gravity"),
        pytest.warns(SaturationWarning, match="'joint1'"),
    ):
        return _run("rr", limits=np.array([2.0, 0.2]))


def test_saturated_spans_cover_the_held_periods():
    t = np.arange(8) * 0.1
    mask = np.array([0, 1, 1, 0, 0, 1, 0, 1], dtype=bool)
    spans = plot.saturated_spans(t, mask, 0.1)
    assert np.allclose(spans, [(0.1, 0.3), (0.5, 0.6), (0.7, 0.8)])
    assert plot.saturated_spans(t, np.zeros(8, bool), 0.1) == []


def test_torques_show_the_limits_and_shade_exactly_the_saturated_periods(rr_saturating):
    result = rr_saturating
    saturated = plot.saturated_samples(result)
    assert saturated.any(axis=0).all()  # both joints hit their limit
    fig = plot.torques(result, robot("rr"))
    assert isinstance(fig, Figure)
    for j, ax in enumerate(fig.axes):
        limit = (2.0, 0.2)[j]
        levels = sorted(line.get_ydata()[0] for line in ax.lines if line.get_linestyle() == ":")
        assert levels == pytest.approx([-limit, limit])
        shaded = sum(p.get_window_extent().width > 0 for p in ax.patches)
        assert shaded == len(plot.saturated_spans(result.t, saturated[:, j], result.Ts)) > 0
        spans = plot.saturated_spans(result.t, saturated[:, j], result.Ts)
        assert sum(e - s for s, e in spans) == pytest.approx(saturated[:, j].sum() * result.Ts)
        applied = ax.lines[0].get_ydata()
        assert np.array_equal(applied, result.tau[:, j])
        assert np.abs(applied).max() <= limit + 1e-12


def test_eta_figure_draws_the_error_on_a_second_axis(rr_saturating):
    result = rr_saturating
    fig = plot.eta_estimate(result)
    main_axes = [ax for ax in fig.axes if ax.get_ylabel().startswith("joint")]
    twins = [ax for ax in fig.axes if ax.get_ylabel() == "η̂ − η [rad/s²]"]
    assert len(main_axes) == len(twins) == 2
    for j, ax in enumerate(twins):
        assert np.allclose(ax.lines[0].get_ydata(), result.eta_hat[:, j] - result.eta[:, j])
        assert "RMS" in ax.lines[0].get_label()


def test_eta_figure_refuses_a_run_without_an_estimate():
    s = paper_scenario(duration=0.2)
    perfect = s.run(s.controllers()["perfect"], duration=0.05)
    with pytest.raises(SettingsError, match="perfect"):
        plot.eta_estimate(perfect)


@pytest.mark.parametrize("name", ["rr", "kinova", "ur5"])  # kinova: continuous joints
def test_joint_and_end_effector_figures_draw_the_runs_errors(name):
    r = robot(name)
    result = _run(name, duration=0.1)
    fig = plot.joint_tracking(result, r)
    assert len(fig.axes) == 2 * r.nv
    err = joint_errors(result, r) * 1e3
    for j in range(r.nv):
        assert np.allclose(fig.axes[2 * j + 1].lines[0].get_ydata(), err[:, j])
    fig = plot.end_effector(result, r)
    path_ax, err_ax = fig.axes
    distance = (
        np.linalg.norm(frame_positions(r, result.q) - frame_positions(r, result.q_ref), axis=1)
        * 1e3
    )
    drawn = err_ax.lines[0].get_ydata()
    big = distance > distance.max() * 1e-3
    assert np.allclose(drawn[big], distance[big])
    assert "[m]" in path_ax.get_xlabel() and "[mm]" in err_ax.get_ylabel()


def test_a_result_and_a_wrong_robot_are_refused(rr_saturating):
    with pytest.raises(SettingsError, match="joints"):
        plot.joint_tracking(rr_saturating, robot("ur5"))


def test_lumptrack_plot_is_there_on_demand():
    assert lt.plot is plot


def test_lumptrack_plot_writes_the_figures_of_a_ur5_and_an_rr_result(tmp_path, capsys):
    ur5 = tmp_path / "ur5.npz"
    assert main(["demo", "--duration", "0.2", "--out", str(ur5)]) == 0
    assert main(["plot", str(ur5)]) == 0
    rr = tmp_path / "rr.npz"
    _run("rr", duration=0.2).save(rr)
    assert main(["plot", str(rr), "--out", str(tmp_path / "rr_figures")]) == 0
    for folder in (tmp_path / "ur5", tmp_path / "rr_figures"):
        for name in plot.RESULT_FIGURES:
            data = (folder / name).read_bytes()
            assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, (folder, name)
    out = capsys.readouterr().out
    assert "wrote joint_tracking.png" in out


def test_lumptrack_plot_of_a_missing_file_is_a_clear_error(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "nothing.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_paper_figures_keep_coinciding_curves_apart(rr_saturating):
    s = paper_scenario(duration=0.5)
    controllers = s.controllers()
    results = {n: s.run(controllers[n], duration=0.3) for n in ("robust", "perfect")}
    results["robust_payload"] = dataclasses.replace(results["robust"], controller="robust_payload")
    figures = paper_plots.paper_figures(results)
    title = figures["fig4_friction_disturbance.png"].axes[0].get_title()
    assert not re.search(r"\([^)]*\(", title), title  # no nested parentheses
    fig2 = figures["fig2_cartesian_tracking.png"]
    assert len(fig2.axes) == 2 and "|Y − Y_R| [mm]" in fig2.axes[1].get_ylabel()
    fig3 = figures["fig3_workspace_error.png"]
    assert len(fig3.axes) == 2  # the payload run's difference panel
    assert np.allclose(fig3.axes[1].lines[0].get_ydata(), 0.0)  # identical runs: zero
    styles = {line.get_label(): line for line in fig3.axes[0].lines}
    robust, payload = styles[paper_plots.LABELS["robust"]], styles[paper_plots.LABELS[
        "robust_payload"]]  # fmt: skip
    assert robust.get_linestyle() != payload.get_linestyle()
    perfect = styles[paper_plots.LABELS["perfect"]]
    assert perfect.get_linestyle() != robust.get_linestyle()
