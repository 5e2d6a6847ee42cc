"""Sweeps keep every completed row whatever a case does: bad metrics, dead workers, Ctrl-C."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from lumptrack.errors import SettingsError
from lumptrack.studies.sweep import (
    WORKER_DIED,
    Case,
    run_sweep,
)


class CaseStop(BaseException):  # noqa: N818 - a BaseException of the user's own
    """A BaseException that is neither SystemExit nor KeyboardInterrupt."""


def hostile_runner(case: Case) -> dict:
    """Case 'kind' decides: a string metric, a dead worker, a divergence, an exit of the
    whole process, a Ctrl-C of its own, another BaseException, or a good row."""
    kind = case.params["kind"]
    if kind == "sys.exit":
        sys.exit(4)
    if kind == "keyboard":
        raise KeyboardInterrupt
    if kind == "base":
        raise CaseStop("the case stopped itself")
    if kind == "string":
        return {"error_mm": "1.5 mm"}
    if kind == "exit":
        os._exit(3)
    if kind == "diverge":
        from lumptrack.errors import SimulationDivergedError

        raise SimulationDivergedError("diverged at t = 0.1 s", time=0.1)
    if kind == "complex":
        return {"error_mm": 1 + 2j}
    return {"error_mm": float(case.seed), "peak": 2.0}


def _cases(kinds):
    return [Case("rr", {"kind": k}, seed=i) for i, k in enumerate(kinds)]


def test_string_dead_worker_and_divergence_fail_their_rows_only():
    kinds = ["ok", "string", "ok", "exit", "ok", "diverge", "ok", "complex", "ok", "ok"]
    table = run_sweep(_cases(kinds), hostile_runner, max_workers=2, progress=False)
    assert [row["index"] for row in table.rows] == list(range(len(kinds)))
    status = {row["index"]: row["status"] for row in table.rows}
    for i, kind in enumerate(kinds):
        assert status[i] == ("ok" if kind == "ok" else "failed"), (i, kind, table.rows[i])
    assert table.rows[0]["error_mm"] == 0.0 and table.rows[9]["error_mm"] == 9.0
    assert "'error_mm' = '1.5 mm'" in table.rows[1]["error"]
    assert table.rows[3]["error"].startswith(WORKER_DIED)
    assert "SimulationDivergedError" in table.rows[5]["error"]
    assert "complex" in table.rows[7]["error"]


def test_dead_worker_on_a_single_worker_pool():
    table = run_sweep(_cases(["exit", "ok", "ok"]), hostile_runner, max_workers=1, progress=False)
    assert [row["status"] for row in table.rows] == ["failed", "ok", "ok"]


def test_unpicklable_runner_or_case_refused_before_anything_starts():
    with pytest.raises(SettingsError, match="runner .* cannot be sent to worker processes"):
        run_sweep(_cases(["ok"]), lambda case: {"x": 1.0}, max_workers=1, progress=False)
    with pytest.raises(SettingsError, match="case 1 .* cannot be sent"):
        run_sweep(
            [Case("rr", {"kind": "ok"}), _Unpicklable("rr", {"kind": "ok"})],
            hostile_runner, max_workers=1, progress=False,
        )  # fmt: skip


class _Unpicklable(Case):
    def __reduce__(self):
        raise TypeError("cannot pickle this case")


def test_thread_pool_accepts_a_lambda():
    import concurrent.futures

    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        table = run_sweep(_cases(["ok"]), lambda c: {"x": 1.0}, executor=pool, progress=False)
    assert table.rows[0]["x"] == 1.0


SCRIPT = textwrap.dedent(
    """
    import signal, sys, time
    signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal
    from lumptrack.studies.sweep import Case, SweepInterrupted, run_sweep
    sys.path.insert(0, {tests!r})
    from test_sweep_faults import slow_runner
    cases = [Case("rr", {{"slow": float(i >= 2)}}, seed=i) for i in range(6)]
    try:
        run_sweep(cases, slow_runner, max_workers=2, progress=False)
    except SweepInterrupted as stop:
        print("rows", [r["status"] for r in stop.table.rows], flush=True)
    """
)


def slow_runner(case: Case) -> dict:
    if case.params["slow"]:
        # one write: with PYTHONUNBUFFERED print's pieces of two workers can interleave
        sys.stdout.write(f"slow {case.seed}\n")
        sys.stdout.flush()
        time.sleep(60)
    return {"x": float(case.seed)}


def test_ctrl_c_keeps_completed_rows_and_leaves_no_worker():
    tests = os.path.dirname(__file__)
    proc = subprocess.Popen(
        [sys.executable, "-c", SCRIPT.format(tests=tests)],
        stdout=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        # both workers are in slow cases: cases 0 and 1 were returned before they began
        assert proc.stdout.readline().startswith("slow")
        assert proc.stdout.readline().startswith("slow")
        time.sleep(1.0)  # for the parent to collect those two results
        children = _children(proc.pid)
        assert children
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        proc.stdout.close()
    statuses = eval(out.split("rows", 1)[1])  # noqa: S307 - our own script's output
    assert statuses[:2] == ["ok", "ok"] and set(statuses[2:]) <= {"interrupted", "ok"}
    assert "interrupted" in statuses
    deadline = time.monotonic() + 60  # a bound against a hang, not a speed
    while any(_alive(pid) for pid in children) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(pid) for pid in children)


def _children(pid: int) -> list[int]:
    deadline = time.monotonic() + 60  # a bound against a hang, not a speed
    while time.monotonic() < deadline:
        found = [int(p) for p in os.listdir("/proc") if p.isdigit() and _ppid(int(p)) == pid]
        if found:
            return found
        time.sleep(0.05)
    return []


def _ppid(pid: int) -> int:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return -1
    return int(stat[stat.rindex(")") + 2 :].split()[1])


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2 :].split()[0] != "Z"


def test_killing_the_caller_leaves_no_worker():
    tests = os.path.dirname(__file__)
    proc = subprocess.Popen(
        [sys.executable, "-c", SCRIPT.format(tests=tests)],
        stdout=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        assert proc.stdout.readline().startswith("slow")
        children = _children(proc.pid)
        assert children
        proc.kill()  # SIGKILL: no cleanup runs in the caller
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stdout.close()
    deadline = time.monotonic() + 60  # a bound against a hang, not a speed
    while any(_alive(pid) for pid in children) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(pid) for pid in children)  # the parent-death signal ended them


BASE_EXITS = ["ok", "sys.exit", "ok", "keyboard", "ok", "base", "ok"]


def _check_base_exits(table):
    status = [row["status"] for row in table.rows]
    assert status == ["ok" if k == "ok" else "failed" for k in BASE_EXITS], table.rows
    assert table.rows[1]["error"].startswith("SystemExit: 4")
    assert table.rows[3]["error"].startswith("KeyboardInterrupt")
    assert table.rows[5]["error"].startswith("CaseStop: the case stopped itself")
    assert [table.rows[i]["error_mm"] for i in (0, 2, 4, 6)] == [0.0, 2.0, 4.0, 6.0]


def test_a_case_s_exit_ctrl_c_or_base_exception_fails_its_row_only():
    """A worker's sys.exit or KeyboardInterrupt is not the user's: the sweep goes on."""
    _check_base_exits(run_sweep(_cases(BASE_EXITS), hostile_runner, max_workers=2,
                                progress=False))  # fmt: skip


def test_the_same_on_threads_where_the_case_runs_in_the_caller():
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        table = run_sweep(_cases(BASE_EXITS), hostile_runner, executor=pool, progress=False)
    _check_base_exits(table)


_STOPPING = {}


def stalling_runner(case: Case) -> dict:
    """Case 'stall' tells the test to shut the cluster down, then waits for it."""
    if case.params["kind"] == "stall":
        _STOPPING["event"].set()
        time.sleep(3.0)
    return {"error_mm": float(case.seed)}


def test_a_dask_cluster_shut_down_mid_sweep_gives_the_completed_rows():
    import threading

    distributed = pytest.importorskip("distributed")  # the optional extra 'dask'
    from lumptrack.errors import SweepExecutorError

    _STOPPING["event"] = threading.Event()
    kinds = ["ok", "ok", "ok", "stall", *["ok"] * 6]
    cluster = distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    )
    client = distributed.Client(cluster)

    def shut_down():
        _STOPPING["event"].wait(60)
        client.close()
        cluster.close()

    stopper = threading.Thread(target=shut_down)
    stopper.start()
    try:
        with pytest.raises(SweepExecutorError, match="executor was lost after") as lost:
            run_sweep(_cases(kinds), stalling_runner, executor=client.get_executor(),
                      progress=False)  # fmt: skip
    finally:
        stopper.join(60)
        client.close()
        cluster.close()
    table = lost.value.table
    assert len(table) == len(kinds)
    status = [row["status"] for row in table.rows]
    assert set(status) <= {"ok", "lost"} and status[3] == "lost", status  # Dask's own order
    assert all(row["error_mm"] == row["seed"] for row in table.rows if row["status"] == "ok")
    done = status.count("ok")
    assert f"after {done} of {len(kinds)} cases" in str(lost.value)
    lost_rows = [row for row in table.rows if row["status"] == "lost"]
    assert all("the executor was lost" in row["error"] for row in lost_rows)
