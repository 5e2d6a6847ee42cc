"""`lumptrack paper`: the table, metrics.json's schema, the npz files and the figures."""

import io
import json
import sys

import numpy as np
import pytest

from lumptrack.cli import main
from lumptrack.plot.paper import FIGURES, paper_figures
from lumptrack.sim.io import FORMAT_VERSION
from lumptrack.sim.simulate import SimulationResult
from lumptrack.studies.paper import CONTROLLER_NAMES, LAMBDAS

KEYS = {
    "rms_joint_error_rad",
    "rms_workspace_error_mm",
    "max_workspace_error_mm",
    "rms_eta_error",
    "peak_torque_nm",
}


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "results"
    capture = pytest.MonkeyPatch()
    stdout, stderr = io.StringIO(), io.StringIO()
    capture.setattr(sys, "stdout", stdout)
    capture.setattr(sys, "stderr", stderr)
    try:
        code = main(["paper", "--duration", "1.0", "--out", str(out), "--check-substeps"])
    finally:
        capture.undo()
    return code, out, stdout.getvalue(), stderr.getvalue()


def test_metrics_json_has_the_issues_schema(paper_run):
    code, out, _, _ = paper_run
    assert code == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["format_version"] == FORMAT_VERSION
    names = [*CONTROLLER_NAMES, "robust_payload"]
    assert list(doc["controllers"]) == names
    for name, row in doc["controllers"].items():
        assert set(row) == KEYS, name
        assert len(row["rms_joint_error_rad"]) == 2 and len(row["peak_torque_nm"]) == 2
        for key in ("rms_workspace_error_mm", "max_workspace_error_mm"):
            assert isinstance(row[key], float) and np.isfinite(row[key]) and row[key] > 0
        assert row["max_workspace_error_mm"] >= row["rms_workspace_error_mm"]
        has_eta = name not in ("perfect", "computed_torque")
        assert (row["rms_eta_error"] is not None) == has_eta
        if has_eta:
            assert len(row["rms_eta_error"]) == 2
    sweep = doc["lambda_sweep"]
    assert [p["lambda"] for p in sweep] == list(LAMBDAS)
    for p in sweep:
        assert set(p) == {"lambda", "rms_workspace_error_mm"}
        assert p["rms_workspace_error_mm"] is None or p["rms_workspace_error_mm"] > 0
    assert sweep[0]["rms_workspace_error_mm"] > sweep[3]["rms_workspace_error_mm"]
    assert doc["scenario"]["friction"] == "literal" and doc["scenario"]["duration_s"] == 1.0
    check = doc["substep_check"]
    assert check["substeps"] == [1, 2] and check["rms_change"] < 0.01
    assert np.isclose(
        check["rms_workspace_error_mm"][0], doc["controllers"]["robust"]["rms_workspace_error_mm"]
    )


def test_one_npz_per_controller_with_the_time_series(paper_run):
    _, out, _, _ = paper_run
    for name in [*CONTROLLER_NAMES, "robust_payload"]:
        result = SimulationResult.load(out / f"{name}.npz")
        assert result.controller == name and len(result) == 1000
        for key in ("t", "q", "v", "q_ref", "tau", "v_hat", "eta_hat", "eta"):
            assert getattr(result, key).shape[0] == 1000
        assert np.all(np.isfinite(result.eta))


def test_figures_are_written_as_png(paper_run):
    _, out, _, _ = paper_run
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name


def test_every_figure_has_labelled_axes_with_units(paper_run):
    _, out, _, _ = paper_run
    results = {n: SimulationResult.load(out / f"{n}.npz") for n in CONTROLLER_NAMES}
    figures = paper_figures(results)
    assert list(figures) == list(FIGURES[:-1])
    for name, fig in figures.items():
        axes = fig.get_axes()
        assert axes, name
        for ax in axes:
            assert "[" in ax.get_ylabel() and ax.lines, (name, ax.get_ylabel())
        assert any("[" in ax.get_xlabel() for ax in axes), name


def test_table_and_progress_are_printed(paper_run):
    _, out, stdout, stderr = paper_run
    assert "RMS ws [mm]" in stdout and "peak τ [N·m]" in stdout
    for name in CONTROLLER_NAMES:
        assert f"\n{name} " in stdout
    assert "λ study" in stdout and "diverged" in stdout and "substeps 1 → 2" in stdout
    assert "100%" in stderr and "robust" in stderr


def test_bad_options_are_refused_clearly(tmp_path, capsys):
    assert main(["paper", "--duration", "-1", "--out", str(tmp_path)]) == 2
    assert "duration" in capsys.readouterr().err
    assert main(["paper", "--payload", "-0.1", "--out", str(tmp_path)]) == 2
    assert "payload_mass" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["paper", "--friction", "coulomb"])


def test_the_robust_run_is_written_as_an_html_snapshot(paper_run):
    from lumptrack.cli import SNAPSHOT_FILE

    _, out, stdout, _ = paper_run
    page = out / SNAPSHOT_FILE
    html = page.read_text()
    assert SNAPSHOT_FILE == "rr_paper.html" and SNAPSHOT_FILE in stdout
    assert "<html" in html.lower() and "meshcat" in html.lower()
    assert 10_000 < page.stat().st_size < 2_000_000
