"""The command line's manners: -q/-v, --json, one-line warnings, a quiet broken pipe,
output extensions that match the format, progress that honours TQDM_DISABLE."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lumptrack.cli import EXIT_USAGE, main

URDF = Path(__file__).resolve().parents[1] / "urdf" / "rr_arm.urdf"
LUMPTRACK = [sys.executable, "-m", "lumptrack"]
DEMO = ["demo", "--robot", "rr", "--duration", "0.3"]


def _run(*argv, env=None, **kwargs):
    return subprocess.run(
        [*LUMPTRACK, *argv], capture_output=True, text=True, timeout=300,
        env={**os.environ, **(env or {})}, **kwargs,
    )  # fmt: skip


def test_demo_json_parses_and_holds_the_metrics(capsys, tmp_path):
    out = tmp_path / "rr.npz"
    assert main([*DEMO, "--json", "--out", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)  # the whole of stdout is one document
    assert data["robot"] == "rr" and data["joints"] == ["joint1", "joint2"]
    assert len(data["rms_joint_error_rad"]) == 2 and 0 < data["rms_ee_error_m"] < 0.05
    assert data["result_file"] == str(out) and out.exists()
    assert data["settings"]["duration_s"] == 0.3


def test_tune_json_is_the_demos_tuning_and_its_file_reads_back(capsys, tmp_path):
    from lumptrack.control.controllers import RobustLawSettings
    from lumptrack.model.robots import load_robot
    from lumptrack.studies.scenarios import arm_tracking_scenario

    out = tmp_path / "rr.json"
    assert main(["tune", "--robot", "rr", "--duration", "0.3", "--json", "--out", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    demo = arm_tracking_scenario(load_robot("rr"), duration=0.3, tuned=True).tuning
    assert (data["lambda_rad_s"], data["omega_c_rad_s"]) == (demo.lam, demo.omega_c)
    assert data["certificate"]["stable"] and data["certificate"]["margin"] > 0
    assert data["limited_by"] == demo.limited_by and data["settings_file"] == str(out)
    read = RobustLawSettings.from_dict(json.loads(out.read_text()))
    np.testing.assert_array_equal(read.A_e, demo.A_e)
    assert read.to_dict() == demo.settings.to_dict() == data["settings"]
    assert main(["tune", "--robot", "rr", "--out", str(tmp_path / "x.yaml")]) == EXIT_USAGE
    assert "x.json" in capsys.readouterr().err


@pytest.mark.slow
def test_paper_json_is_metrics_json(tmp_path):
    done = _run("paper", "--duration", "0.3", "--no-lambda-study", "--payload", "0",
                "--out", str(tmp_path / "out"), "--json")  # fmt: skip
    assert done.returncode == 0, done.stderr
    printed = json.loads(done.stdout)
    assert printed == json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert "robust" in printed["controllers"] or "robust" in json.dumps(printed)
    # in a pipe: a line or two per run, not a bar redrawn ~50 times
    bars = [line for line in done.stderr.splitlines() if "%" in line]
    assert 4 <= len(bars) <= 2 * 4, done.stderr  # robust, perfect, no_eta, computed torque
    assert len(done.stderr.splitlines()) <= 25, done.stderr


def test_warnings_print_as_one_line():
    done = _run("demo", "--robot", str(URDF), "--duration", "0.2")
    assert done.returncode == 0, done.stderr
    warnings = [line for line in done.stderr.splitlines() if "warning" in line.lower()]
    assert len(warnings) == 1, done.stderr
    assert warnings[0].startswith("lumptrack: warning: robot 'rr_arm': no end_effector given")
    assert "cli.py" not in done.stderr and "warnings.warn" not in done.stderr
    verbose = _run("-v", "demo", "--robot", str(URDF), "--duration", "0.2")
    assert "[EndEffectorWarning, " in verbose.stderr
    quiet = _run("demo", "-q", "--robot", str(URDF), "--duration", "0.2")
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr  # nothing but results
    assert "RMS end-effector error" in quiet.stdout


@pytest.mark.parametrize("reader", ["head -1", "true"])
def test_a_reader_that_goes_away_ends_the_command_quietly(reader):
    command = " ".join([*LUMPTRACK, *DEMO])
    done = subprocess.run(
        ["bash", "-c", f"set -o pipefail; {command} 2>err.txt | {reader}; echo $?; cat err.txt"],
        capture_output=True, text=True, timeout=300, cwd=os.environ.get("TMPDIR", "/tmp"),
    )  # fmt: skip
    lines = done.stdout.splitlines()
    code_line = next(i for i, line in enumerate(lines) if line.strip().isdigit())
    assert lines[code_line] == "0", done.stdout
    errors = lines[code_line + 1 :]
    assert not any("error" in line.lower() or "Broken pipe" in line for line in errors), errors


@pytest.mark.parametrize(
    ("argv", "wanted"),
    [(["demo", "--robot", "rr", "--out", "{}/x.csv"], "x.npz"),
     (["snapshot", "{result}", "--out", "{}/x.png"], "x.html")],
)  # fmt: skip
def test_an_output_extension_of_another_format_is_refused(capsys, tmp_path, argv, wanted):
    result = tmp_path / "r.npz"
    result.write_bytes(b"")  # never read: the output is refused first
    argv = [a.replace("{result}", str(result)).format(tmp_path) for a in argv]
    assert main(argv) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith("lumptrack: error: --out ") and wanted in err, err
    assert not (tmp_path / "x.csv").exists() and not (tmp_path / "x.png").exists()


def test_tqdm_disable_silences_progress_in_a_pipe():
    shown = _run(*DEMO)
    assert "rr robust: 100%" in shown.stderr
    hidden = _run(*DEMO, env={"TQDM_DISABLE": "1"})
    assert hidden.returncode == 0 and "robust" not in hidden.stderr, hidden.stderr
    assert len(shown.stderr.splitlines()) <= 2  # a short run in a pipe: one line
