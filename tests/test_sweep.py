"""Sweeps: the same table on any executor, failures recorded, tables saved and read back."""

import concurrent.futures
import csv

import numpy as np
import pytest

from lumptrack.errors import ResultFileError, SettingsError
from lumptrack.studies.paper import run_paper_case
from lumptrack.studies.sweep import (
    Case,
    SweepTable,
    grid_cases,
    monte_carlo_cases,
    run_arm_case,
    run_sweep,
)

# Cheap runs (the table is under test, not the physics): 200 samples of 2 ms, one RK4 step each.
SHORT = {"duration": 0.4, "transient": 0.1, "Ts": 2e-3, "substeps": 1, "lam": 200.0}
RANGES = {"mass_scale": (0.7, 1.5), "friction_scale": (0.5, 2.0)}


def _mc64():
    """64 draws of mass and friction error on the paper's RR scenario (0.4 s runs)."""
    return monte_carlo_cases(
        "rr", 64, seed=7, ranges=RANGES, fixed={"duration": 0.4, "transient": 0.2}
    )


@pytest.fixture(scope="module")
def serial_table():
    return run_sweep(_mc64(), run_paper_case, max_workers=1, progress=False)


def test_monte_carlo_64_cases_one_worker(serial_table):
    assert len(serial_table) == 64 and not serial_table.failed
    assert list(serial_table.column("index")) == list(range(64))
    mass = serial_table.column("mass_scale")
    friction = serial_table.column("friction_scale")
    assert mass.min() >= 0.7 and mass.max() <= 1.5 and mass.std() > 0.1
    rms = serial_table.column("rms_workspace_error_mm")
    # The paper's claim, drawn 64 times: nothing retuned, masses −30 … +50 %, friction
    # ×0.5 … 2, and the tip stays within the 1 mm target, the draws barely moving it.
    assert np.all(np.isfinite(rms)) and rms.max() < 1.0
    assert friction.min() >= 0.5 and friction.max() <= 2.0
    assert rms.max() / rms.min() < 1.5 and rms.std() > 0


def test_monte_carlo_64_cases_is_the_same_on_two_workers(serial_table):
    table = run_sweep(_mc64(), run_paper_case, max_workers=2, progress=False)
    assert table == serial_table


def test_monte_carlo_64_cases_is_the_same_on_dask(serial_table):
    distributed = pytest.importorskip("distributed")  # the optional extra 'dask'
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        table = run_sweep(_mc64(), run_paper_case, executor=client.get_executor(), progress=False)
    assert table == serial_table


def test_rows_are_the_runner_results():
    case = monte_carlo_cases("rr", 1, seed=3, ranges=RANGES, fixed=SHORT)[0]
    (row,) = run_sweep(
        [case], executor=concurrent.futures.ThreadPoolExecutor(1), progress=False
    ).rows
    direct = run_arm_case(case)
    assert {k: row[k] for k in direct} == direct
    assert row["status"] == "ok" and row["mass_scale"] == case.params["mass_scale"]


def test_failures_are_recorded_and_the_rest_completes(capsys):
    cases = [
        Case("rr", {**SHORT, "mass_scale": 1.1}),
        Case("rr", {**SHORT, "omega_c": 3000.0}),  # sampled PD loop far too fast: diverges
        Case("rr", {**SHORT, "bogus": 1.0}),
        Case("no_such_arm", SHORT),
        Case("rr", {**SHORT, "mass_scale": -1.0}),  # negative mass
        Case("rr", {**SHORT, "mass_scale": 1.2}),
    ]
    table = run_sweep(cases, max_workers=2)
    status = list(table.column("status"))
    assert status == ["ok", "failed", "failed", "failed", "failed", "ok"]
    errors = list(table.column("error"))
    assert errors[1].startswith("SimulationDivergedError") and "t = " in errors[1]
    assert "bogus" in errors[2] and "understands" in errors[2]
    assert "UnknownRobotError" in errors[3]
    assert "SettingsError" in errors[4] and "mass_scale" in errors[4]
    assert np.isnan(table.column("rms_joint_error")[1])
    assert np.isfinite(table.column("rms_joint_error")[[0, 5]]).all()
    err = capsys.readouterr().err
    assert "sweep: 100% 6/6 [" in err and "4 failed]" in err


def test_run_sweep_refuses_bad_arguments():
    with pytest.raises(SettingsError, match="max_workers"):
        run_sweep([Case("rr")], max_workers=0)
    with pytest.raises(SettingsError, match="size that executor"):
        run_sweep([Case("rr")], executor=concurrent.futures.ThreadPoolExecutor(1), max_workers=2)
    with pytest.raises(SettingsError, match="Case"):
        run_sweep([("rr", {})])


def test_draws_depend_only_on_seed_and_index():
    a = monte_carlo_cases("rr", 10, seed=5, ranges=RANGES)
    b = monte_carlo_cases("rr", 4, seed=5, ranges=RANGES)
    c = monte_carlo_cases("rr", 4, seed=6, ranges=RANGES)
    assert a[:4] == b and a[:4] != c
    with pytest.raises(SettingsError, match="low ≤ high"):
        monte_carlo_cases("rr", 3, ranges={"mass_scale": (2.0, 1.0)})


def test_grid_is_the_full_product_robots_slowest():
    cases = grid_cases(["rr", "ur5"], {"lam": [200.0, 400.0], "omega_c": [5.0, 10.0, 20.0]})
    assert len(cases) == 12
    assert [c.robot for c in cases] == ["rr"] * 6 + ["ur5"] * 6
    assert cases[1].params == {"lam": 200.0, "omega_c": 10.0}


def test_case_refuses_what_cannot_be_shipped_or_tabled():
    with pytest.raises(SettingsError, match="number, string or boolean"):
        Case("rr", {"mass_scale": [1.1, 1.2]})
    with pytest.raises(SettingsError, match="reserved"):
        Case("rr", {"status": 1.0})
    with pytest.raises(SettingsError, match="seed"):
        Case("rr", seed=-1)
    assert Case("rr", {"b": np.float64(1.0), "a": 2}).parameters == (("a", 2), ("b", 1.0))


def test_table_round_trips_through_json_and_csv(tmp_path):
    rows = (
        {"index": 0, "robot": "rr", "seed": 0, "lam": 400.0, "status": "ok", "error": "",
         "rms_joint_error": 0.01},
        {"index": 1, "robot": "rr", "seed": 0, "lam": 9e9, "status": "failed",
         "error": "SimulationDivergedError: boom"},
    )  # fmt: skip
    table = SweepTable(rows=rows)
    assert table.columns == ("index", "robot", "seed", "lam", "status", "error", "rms_joint_error")
    assert SweepTable.from_json(table.to_json(tmp_path / "t.json")) == table
    with open(table.to_csv(tmp_path / "t.csv")) as file:
        read = list(csv.DictReader(file))
    assert read[0]["rms_joint_error"] == "0.01" and read[1]["rms_joint_error"] == ""
    assert read[1]["error"] == "SimulationDivergedError: boom"
    assert "| rr | 0 | 400 | ok | 0.01 |" in table.to_markdown()
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ResultFileError):
        SweepTable.from_json(tmp_path / "bad.json")
    with pytest.raises(SettingsError, match="no column"):
        table.column("nope")


def test_paper_runner_refuses_other_robots_and_unknown_parameters():
    with pytest.raises(SettingsError, match="RR paper scenario"):
        run_paper_case(Case("ur5", {}))
    with pytest.raises(SettingsError, match="unknown case parameters \\['gain'\\]"):
        run_paper_case(Case("rr", {"gain": 1.0}))


def test_batched_sweep_equals_the_case_by_case_sweep():
    # Two robots, a case whose substeps differ (it cannot share a batch: run alone) and a
    # failing case inside a chunk: the batched rows equal the per-case rows bit for bit.
    cases = [
        *grid_cases(["rr", "ur5"], {"mass_scale": [0.8, 1.2, 1.4]}, fixed=SHORT),
        Case("rr", {**SHORT, "substeps": 2, "mass_scale": 1.1}),
        Case("rr", {**SHORT, "mass_scale": -1.0}),
    ]
    one_by_one = run_sweep(cases, max_workers=1, progress=False, batch=False)
    batched = run_sweep(cases, max_workers=1, progress=False)
    assert batched.rows == one_by_one.rows and batched.columns == one_by_one.columns
    assert [r["status"] for r in batched.rows] == ["ok"] * 7 + ["failed"]
    assert one_by_one.info == {"batched": 0, "alone": 8, "alone_why": {"batch=False": 8}}
    assert batched.info["batched"] == 6 and batched.info["alone"] == 2
    assert set(batched.info["alone_why"]) == {
        "no other case of its chunk shares its robot, duration, period and substeps",
        "its set-up failed (SettingsError)",
    }


def test_batched_sweep_on_two_workers_is_the_same():
    cases = grid_cases("rr", {"mass_scale": [0.8, 1.0, 1.2, 1.4]}, fixed=SHORT)
    two = run_sweep(cases, max_workers=2, progress=False)
    assert two.rows == run_sweep(cases, max_workers=1, progress=False, batch=False).rows
    assert two.info["batched"] == 4


def test_a_runner_without_batch_form_runs_alone_and_says_why():
    cases = grid_cases("rr", {"mass_scale": [0.9, 1.1]}, fixed={"duration": 0.2})
    table = run_sweep(cases, run_paper_case, max_workers=1, progress=False)
    assert table.info["alone_why"] == {"the runner has no batch form (a batch attribute)": 2}
