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
from lumptrack.studies import paper as paper_module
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


def test_eta_figure_draws_the_error_on_its_own_panel(rr_saturating):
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
    column = tmp_path / "rr_column"
    assert main(["plot", str(rr), "--out", str(column), "--size", "column"]) == 0
    from PIL import Image

    with Image.open(column / "torques.png") as png:
        assert png.size[0] == 420  # 3.5 in at 120 dpi
    assert main(["plot", str(rr), "--out", str(tmp_path / "no"), "--transient", "9"]) == 2
    assert "transient must be in [0, " in capsys.readouterr().err
    assert not (tmp_path / "no").exists()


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


def test_runs_overlay_on_the_axes_of_an_earlier_figure():
    first, second = _run("rr"), dataclasses.replace(_run("rr", duration=0.2), controller="other")
    for kind, panels in (("joint_tracking", 4), ("end_effector", 2), ("torques", 2)):
        fig = plot.plot(first, kind)
        counts = [len(ax.lines) for ax in fig.axes]
        again = plot.plot(second, kind, ax=fig.axes)
        assert again is fig and len(fig.axes) == panels, kind
        assert all(len(ax.lines) > n for ax, n in zip(fig.axes, counts, strict=True)), kind
        labels = [t.get_text() for legend in fig.legends for t in legend.get_texts()]
        assert len(fig.legends) == 1 and any("other" in label for label in labels), (kind, labels)
    fig = plot.plot(first, "eta_estimate")
    assert plot.plot(second, "eta_estimate", ax=fig.axes) is fig
    with pytest.raises(SettingsError, match="kind must be one of"):
        plot.plot(first, "bode")
    with pytest.raises(SettingsError, match="ax= holds 1"):
        plot.joint_tracking(first, ax=fig.axes[:1])


def test_legends_sit_outside_the_data():
    result = _run("rr")
    for fig in (*plot.result_figures(result).values(), plot.eta_estimate(result)):
        assert all(ax.get_legend() is None for ax in fig.axes)
        assert len(fig.legends) == 1 and fig.legends[0]._outside_loc == "lower"


def test_torque_panels_are_scaled_to_their_data_and_far_limits_left_out():
    result = _run("ur5", duration=0.3)
    fig = plot.torques(result)
    for j, ax in enumerate(fig.axes):
        peak = float(np.abs(np.r_[result.tau[:, j], result.tau_command[:, j]]).max())
        low, high = ax.get_ylim()
        limit = robot("ur5").effort_limits[j]
        drawn = any(line.get_linestyle() == ":" for line in ax.lines)
        assert drawn == (limit <= 1.5 * peak), j
        if not drawn:
            assert high - low < 3 * peak, (j, ax.get_ylim(), peak)  # not ±limit


def test_the_eta_error_has_its_own_panel_scaled_to_it_with_its_rms_window():
    scenario = paper_scenario(duration=1.0)
    result = scenario.run(scenario.robust(), duration=1.0)
    fig = plot.eta_estimate(result, transient=0.5)
    errors = [ax for ax in fig.axes if ax.get_ylabel() == "η̂ − η [rad/s²]"]
    assert len(errors) == 2
    for j, ax in enumerate(errors):
        err = result.eta_hat[:, j] - result.eta[:, j]
        late = np.abs(err[result.t >= 0.5]).max()
        low, high = ax.get_ylim()
        assert high - low < 3 * late < np.abs(err).max()  # the t = 0 spike is off the scale
        settled = err[result.t >= 0.5]
        assert high - settled.max() > 0.15 * (high - low)  # a band above the data for the RMS
        assert ax.texts[0].get_position()[1] > 0.85  # [axes fraction]: the text is in it
        rms = np.sqrt(np.mean(err[result.t >= 0.5] ** 2))
        text = ax.texts[0].get_text()
        assert f"RMS {rms:.3g} rad/s²" in text and "(0.5–" in text
    metrics = lt.tracking_metrics(result, robot("rr"), transient=0.5)
    assert f"RMS {metrics.rms_eta_error[0]:.3g}" in errors[0].texts[0].get_text()


def _deuteranopia(rgb: np.ndarray) -> np.ndarray:
    """Machado, Oliveira and Fernandes (2009), full-severity deuteranopia, on linear RGB."""
    m = np.array([[0.367, 0.861, -0.228], [0.280, 0.673, 0.047], [-0.012, 0.043, 0.969]])
    linear = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    return np.clip(linear @ m.T, 0, 1)


def test_the_palette_stays_distinct_under_deuteranopia_and_in_styles():
    from matplotlib.colors import to_rgb

    colors = np.array([to_rgb(c) for c in plot.PALETTE[:6]])
    seen = _deuteranopia(colors)
    gaps = [np.linalg.norm(seen[i] - seen[k]) for i in range(6) for k in range(i + 1, 6)]
    assert min(gaps) > 0.05, min(gaps)
    assert len({str(plot.style(k)["ls"]) for k in range(6)}) == 6


def test_sizes_for_a_column_and_a_slide():
    result = _run("rr")
    assert tuple(plot.eta_estimate(result, size="column").get_size_inches())[0] == 3.5
    assert tuple(plot.joint_tracking(result, size="slide").get_size_inches())[0] == 10.0
    with pytest.raises(SettingsError, match="size must be one of"):
        plot.torques(result, size="poster")


def test_a_result_plots_itself_and_overlays_a_second_run_on_the_same_axes():
    first, second = _run("rr"), dataclasses.replace(_run("rr", duration=0.2), controller="other")
    for kind in plot.KINDS:
        fig = first.plot(kind)
        assert isinstance(fig, Figure)
        reference = plot.plot(first, kind)  # the method is lumptrack.plot.plot
        assert [len(a.lines) for a in fig.axes] == [len(a.lines) for a in reference.axes]
        before = [len(a.lines) for a in fig.axes]
        assert second.plot(kind, ax=fig.axes) is fig
        after = [len(a.lines) for a in fig.axes]
        assert all(n > m for n, m in zip(after, before, strict=True)), (kind, before, after)
        drawn = {tuple(np.round(line.get_xdata()[-1:], 6)) for a in fig.axes for line in a.lines}
        if kind != "end_effector":  # the second, shorter run ends at its own time
            ends = {(round(float(r.t[-1]), 6),) for r in (first, second)}
            assert ends <= drawn, (kind, drawn)
    with pytest.raises(SettingsError, match="kind must be one of"):
        first.plot("nyquist")


def test_import_lumptrack_leaves_matplotlib_out_until_a_result_is_plotted():
    import subprocess
    import sys

    code = (
        "import sys, numpy as np, lumptrack as lt\n"
        "before = 'matplotlib' in sys.modules\n"
        "z = np.zeros((3, 2)); t = np.arange(3) * 1e-3\n"
        "r = lt.SimulationResult(t=t, q=z, v=z, q_ref=z, v_ref=z, a_ref=z, tau=z,\n"
        "    tau_command=z, v_hat=z, eta_hat=z, eta=z, qdd=z, friction=z, disturbance=z,\n"
        "    y=z, Ts=1e-3, robot='rr', controller='robust', joint_names=['joint1', 'joint2'])\n"
        "fig = r.plot('torques')\n"
        "print(before, 'matplotlib' in sys.modules, type(fig).__name__, len(fig.axes))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["False", "True", "Figure", "2"]


def _figure_functions():
    import inspect

    found = []
    for module in (plot, paper_plots):
        for name in module.__all__:
            fn = getattr(module, name)
            if inspect.isfunction(fn) and inspect.signature(fn).return_annotation in (
                "Figure", Figure, "dict[str, Figure]",
            ):  # fmt: skip
                found.append((module.__name__, name, fn))
    return found


def test_every_figure_function_takes_ax_and_draws_into_the_callers_axes():
    import inspect

    functions = _figure_functions()
    assert len(functions) >= 15  # a run's four, λ, plot, the two sets; Figs. 1-5, η̂, λ
    for module, name, fn in functions:
        if inspect.signature(fn).return_annotation == "dict[str, Figure]":
            continue  # several figures at once (result_figures, paper_figures)
        assert "ax" in inspect.signature(fn).parameters, f"{module}.{name} has no ax="
    s = paper_scenario(duration=0.5)
    controllers = s.controllers()
    runs = {n: s.run(controllers[n], duration=0.3) for n in ("robust", "perfect")}
    robust = runs["robust"]
    points = [
        paper_module.LambdaPoint(lam, err, None if err else 0.1)
        for lam, err in ((50.0, 1.0), (100.0, 0.5), (200.0, None))
    ]
    calls = {
        "reference_figure": (lambda ax: paper_plots.reference_figure(robust, ax=ax), (2, 1)),
        "cartesian_tracking_figure": (
            lambda ax: paper_plots.cartesian_tracking_figure(runs, ax=ax), (2, 1)),
        "workspace_error_figure": (
            lambda ax: paper_plots.workspace_error_figure(runs, ax=ax), (1, 1)),
        "friction_disturbance_figure": (
            lambda ax: paper_plots.friction_disturbance_figure(robust, ax=ax), (2, 2)),
        "control_torque_figure": (
            lambda ax: paper_plots.control_torque_figure(runs, ax=ax), (4, 1)),
        "eta_figure": (lambda ax: paper_plots.eta_figure(robust, ax=ax), (2, 2)),
        "lambda_study_figure": (
            lambda ax: paper_plots.lambda_study_figure(points, Ts=1e-3, ax=ax), (1, 1)),
        "lambda_study": (lambda ax: plot.lambda_study(points, Ts=1e-3, ax=ax), (1, 1)),
        "joint_tracking": (lambda ax: plot.joint_tracking(robust, ax=ax), (2, 2)),
        "end_effector": (lambda ax: plot.end_effector(robust, ax=ax), (1, 2)),
        "torques": (lambda ax: plot.torques(robust, ax=ax), (2, 1)),
        "eta_estimate": (lambda ax: plot.eta_estimate(robust, ax=ax), (2, 2)),
        "plot": (lambda ax: plot.plot(robust, "torques", ax=ax), (2, 1)),
    }  # fmt: skip
    named = {name for _, name, fn in functions if "ax" in str(inspect.signature(fn))}
    assert named == set(calls), named ^ set(calls)  # each one is drawn below
    for name, (draw, shape) in calls.items():
        own = Figure(figsize=(6, 4))
        axes = own.subplots(*shape, squeeze=False)
        assert draw(axes) is own, name
        assert all(a.lines for a in own.axes), name  # every given axes was drawn into
        assert len(own.axes) == shape[0] * shape[1], name  # and none was added
    with pytest.raises(SettingsError, match="ax= holds 1"):
        paper_plots.friction_disturbance_figure(robust, ax=Figure().subplots(1, 1))
    overlaid = paper_plots.workspace_error_figure({"robust": robust})
    paper_plots.workspace_error_figure({"perfect": runs["perfect"]}, ax=overlaid.axes)
    assert len(overlaid.axes[0].lines) == 2


def test_a_start_up_spike_does_not_squash_the_error_panels_and_the_title_says_so():
    from support.video import kinematic_run

    r = robot("rr")
    calm = kinematic_run(r, 2.0)
    t = calm.t
    error = np.outer(1e-4 * np.sin(3 * t) + 1e-2 * np.exp(-t / 0.02), [1.0, -1.0])  # [rad]
    spiky = dataclasses.replace(calm, q=calm.q_ref + error)
    fig = plot.joint_tracking(spiky, r, transient=1.0)
    assert "(axis scaled to t ≥ 1 s)" in fig.axes[1].get_title()
    for j in range(2):
        low, high = fig.axes[2 * j + 1].get_ylim()
        late = np.abs(error[t >= 1.0, j]).max() * 1e3  # [mrad]
        assert late < high - low < 3 * late, (j, low, high, late)
        assert np.allclose(fig.axes[2 * j + 1].lines[0].get_ydata(), error[:, j] * 1e3)
    steady = dataclasses.replace(calm, q=calm.q_ref + np.outer(1e-4 * np.sin(3 * t), [1, 1]))
    assert "axis scaled" not in plot.joint_tracking(steady, r).axes[1].get_title()
    figures = plot.result_figures(spiky, r)  # the default window: 1 s, as lumptrack demo's
    assert "t ≥ 1 s" in figures["joint_tracking.png"].axes[1].get_title()
    with pytest.raises(SettingsError, match="transient must be in"):
        plot.result_figures(spiky, r, transient=5.0)
