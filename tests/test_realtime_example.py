"""The real-time rehearsal example runs for a couple of seconds and cleans up after itself.

No timing is asserted (the machine is shared): only that the run completes, reports every
figure, survives the NaN burst with finite torques and leaves no process behind.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "realtime_rehearsal.py"


@pytest.mark.slow
def test_rehearsal_short_horizon_survives_a_nan_burst_and_leaves_no_process(tmp_path):
    report_file = tmp_path / "report.json"
    run = subprocess.run(
        [sys.executable, str(EXAMPLE), "--duration", "2", "--nan-at", "0.8",
         "--nan-samples", "15", "--json", str(report_file)],
        capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads(report_file.read_text())
    assert report["stopped"] is None and report["torques_finite"]
    assert report["plant_exit_code"] == 0
    assert 0 < report["updates"] <= report["periods"] == 2000
    assert sum(report["bad_samples"]) >= 2  # both joints of at least one NaN sample
    for key in ("update_us", "period_work_us", "jitter_us"):
        assert set(report[key]) == {"median", "p99", "max"}
    assert report["rms_workspace_error_mm"] < 50.0  # finite and not diverged
    for label in ("controller.update", "wake-up lateness", "deadline misses", "bad samples"):
        assert label in run.stdout
    with pytest.raises(ProcessLookupError):  # the plant process is gone
        os.kill(report["plant_pid"], 0)
