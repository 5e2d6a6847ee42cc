"""The paper's figures read well: panels scaled to their data, legends off the data, sizes."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from lumptrack.errors import SettingsError
from lumptrack.plot import PALETTE
from lumptrack.plot import paper as paper_plots
from lumptrack.studies.paper import paper_scenario


@cache
def runs():
    s = paper_scenario(duration=0.6)
    controllers = s.controllers()
    return {n: s.run(controllers[n], duration=0.4) for n in ("robust", "perfect")}


def test_fig4_draws_the_friction_on_its_own_scale():
    result = runs()["robust"]
    fig = paper_plots.friction_disturbance_figure(result)
    for j in range(result.friction.shape[1]):
        ax_f, ax_d = fig.axes[2 * j], fig.axes[2 * j + 1]
        friction = np.abs(result.friction[:, j]).max()
        disturbance = np.abs(result.disturbance[:, j]).max()
        assert friction < 0.2 * disturbance  # the case the figure is for
        low, high = ax_f.get_ylim()
        assert high - low < 3 * friction, (j, ax_f.get_ylim(), friction)  # not ±8 N·m
        assert np.allclose(ax_f.lines[0].get_ydata(), result.friction[:, j])
        assert np.allclose(ax_d.lines[0].get_ydata(), result.disturbance[:, j])
        assert "[N·m]" in ax_f.get_ylabel() and "[N·m]" in ax_d.get_ylabel()


@pytest.mark.parametrize(
    "draw",
    [
        paper_plots.control_torque_figure,
        paper_plots.workspace_error_figure,
        paper_plots.cartesian_tracking_figure,
    ],
)
def test_the_legend_sits_below_the_panels_not_on_the_data(draw):
    fig = draw(runs())
    assert all(ax.get_legend() is None for ax in fig.axes)
    assert len(fig.legends) == 1 and fig.legends[0]._outside_loc == "lower"
    labels = {t.get_text() for t in fig.legends[0].get_texts()}
    assert {paper_plots.LABELS["robust"], paper_plots.LABELS["perfect"]} <= labels


def test_fig4_legend_is_outside_too():
    fig = paper_plots.friction_disturbance_figure(runs()["robust"])
    assert all(ax.get_legend() is None for ax in fig.axes) and len(fig.legends) == 1


def test_paper_figures_fit_a_page_and_a_column_and_a_slide():
    for name, fig in paper_plots.paper_figures(runs()).items():
        width, height = fig.get_size_inches()
        if name.startswith("fig"):
            assert width == 7.0 and height <= 9.0, (name, width, height)
    figures = paper_plots.paper_figures(runs(), size="column")
    widths = {n: f.get_size_inches()[0] for n, f in figures.items() if n.startswith("fig")}
    assert set(widths.values()) == {3.5}, widths
    assert paper_plots.control_torque_figure(runs(), size="slide").get_size_inches()[0] == 10.0
    with pytest.raises(SettingsError, match="size must be one of"):
        paper_plots.reference_figure(runs()["robust"], size="poster")


def test_the_controllers_use_the_colour_blind_safe_palette():
    assert {style["color"] for style in paper_plots.STYLES.values()} <= set(PALETTE)
    assert len({str(style["ls"]) for style in paper_plots.STYLES.values()}) == len(
        paper_plots.STYLES
    )


@pytest.mark.parametrize("size", ["column", "page", "slide"])
def test_the_legend_fits_inside_the_figure(size, tmp_path):
    from lumptrack.plot import save_figure

    fig = paper_plots.cartesian_tracking_figure(runs(), size=size)
    save_figure(fig, tmp_path / "fig2.png")  # drawn: the layout has placed the legend
    box = fig.legends[0].get_window_extent()
    width = fig.get_figwidth() * fig.dpi
    assert box.x0 >= -1 and box.x1 <= width + 1, (size, box.x0, box.x1, width)
