"""The real-time rehearsal example runs for a couple of seconds and cleans up after itself.

No timing decides a test here (the machine is shared): the runs are given bounds loose
enough to pass on any load, and assert that the run completes, reports every figure,
survives the NaN burst with finite torques, sees every sample and leaves no process
behind. The pass criterion itself is tested on reports made up for the purpose.
"""

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "realtime_rehearsal.py"


def _example():
    spec = importlib.util.spec_from_file_location("realtime_rehearsal", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.slow
def test_rehearsal_short_horizon_survives_a_nan_burst_and_leaves_no_process(tmp_path):
    report_file = tmp_path / "report.json"
    run = subprocess.run(
        [sys.executable, str(EXAMPLE), "--duration", "2", "--nan-at", "0.8",
         "--nan-samples", "15", "--json", str(report_file),
         "--max-rms-mm", "1e9", "--max-miss-fraction", "1"],
        capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads(report_file.read_text())
    assert report["passed"] and report["failures"] == []
    assert report["stopped"] is None and report["torques_finite"]
    assert report["plant_exit_code"] == 0
    assert 0 < report["updates"] <= report["periods"] == 2000
    # every sample of the burst was read and replaced, none dropped by a drain of the socket
    assert report["bad_samples"] == [15, 15]
    assert report["samples_received"] >= report["updates"] - report["periods_without_new_sample"]
    for key in ("update_us", "period_work_us", "jitter_us"):
        assert set(report[key]) == {"median", "p99", "max"}
    assert report["rms_workspace_error_mm"] is not None
    labels = ("controller.update", "wake-up lateness", "deadline misses", "bad samples", "PASS")
    for label in labels:
        assert label in run.stdout
    assert _gone(report["plant_pid"])


def test_rehearsal_verdict_names_each_broken_bound():
    verdict = _example().verdict
    good = {"stopped": None, "plant_exit_code": 0, "rms_workspace_error_mm": 3.0,
            "deadline_misses": 10, "periods": 1000}  # fmt: skip
    assert verdict(good, max_rms_mm=20.0, max_miss_fraction=0.05) == []
    failures = verdict(good, max_rms_mm=2.0, max_miss_fraction=0.005)
    assert len(failures) == 2
    assert "3.0 mm above the bound 2 mm" in failures[0]
    assert "10 deadline misses (1.0% of the periods)" in failures[1]
    bad = dict(good, stopped="a measurement was refused", plant_exit_code=1,
               rms_workspace_error_mm=None)  # fmt: skip
    failures = verdict(bad, max_rms_mm=1e9, max_miss_fraction=1.0)
    assert [f.split(" ")[0] for f in failures] == ["stopped:", "the", "RMS"]


@pytest.mark.slow
def test_rehearsal_plant_ends_soon_after_its_controller_is_killed():
    run = subprocess.Popen(
        [sys.executable, str(EXAMPLE), "--duration", "30"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        first = run.stdout.readline()
        plant_pid = int(first.split("plant pid")[1])
        time.sleep(1.0)  # into start-up or the run: either way the plant must follow
        run.send_signal(signal.SIGKILL)
        run.wait(timeout=10)
        killed = time.monotonic()
        while not _gone(plant_pid) and time.monotonic() - killed < 60.0:
            time.sleep(0.02)
        took = time.monotonic() - killed
        # by design within PARENT_POLL (0.1 s); the 60 s only bound a hang: no speed is checked
        assert _gone(plant_pid), f"the plant still runs {took:.1f} s after its controller died"
    finally:
        if run.poll() is None:
            run.kill()
        run.stdout.close()
