"""Results as pandas tables and xarray Datasets: shapes, units, attributes, netCDF round trip."""

import json
import sys

import numpy as np
import pytest
import xarray as xr  # the `data` extra, which CI installs

import lumptrack as lt
from lumptrack.errors import MissingDependencyError, SettingsError
from lumptrack.sim._tables import CONFIGURATION, UNITS, VELOCITY
from lumptrack.studies.sweep import SweepTable

from conftest import robot

QUANTITIES = (*CONFIGURATION, *VELOCITY)


def _run(name: str, duration: float = 0.05) -> lt.SimulationResult:
    r = robot(name)
    controller = lt.RobustTrackingController(
        r,
        A_e=lt.nominal_diagonal_A_e(r),
        estimator_gains=lt.EstimatorGains(200.0),
        tracking_gains=lt.TrackingGains.from_bandwidth(10.0),
        Ts=1e-3,
    )
    reference = lt.SinusoidalJointReference(r, np.full(r.nv, 0.1), 1.0)
    return lt.simulate(lt.Plant(r), controller, reference, duration=duration)


@pytest.fixture(scope="module", params=["rr", "kinova"])  # kinova: continuous joints, nq > nv
def result(request):
    return _run(request.param)


def test_wide_table_has_one_row_per_sample_and_a_column_per_quantity_and_joint(result):
    df = result.to_pandas()
    n, nq, nv = len(result), result.q.shape[1], result.v.shape[1]
    assert df.shape == (n, 3 * nq + len(VELOCITY) * nv)
    assert df.index.name == "time" and np.array_equal(df.index.to_numpy(), result.t)
    assert df.columns.names == ["quantity", "joint"]
    for name in QUANTITIES:
        assert np.array_equal(df[name].to_numpy(), getattr(result, name), equal_nan=True), name
    joint = result.joint_names[-1]
    assert np.array_equal(df["tau", joint].to_numpy(), result.tau[:, -1])
    assert df.attrs["units"]["tau"].startswith("N m") and df.attrs["units"]["time"] == "s"
    assert df.attrs["robot"] == result.robot and df.attrs["Ts"] == result.Ts


def test_long_table_has_one_row_per_sample_and_joint(result):
    df = result.to_pandas("long")
    n, nv = len(result), len(result.joint_names)
    same = result.q.shape[1] == nv
    assert len(df) == n * nv
    expected = ["time", "joint", *(CONFIGURATION if same else ()), *VELOCITY]
    assert list(df.columns) == expected
    assert list(df["joint"].cat.categories) == list(result.joint_names)
    one = df[df["joint"] == result.joint_names[0]]
    assert np.array_equal(one["time"].to_numpy(), result.t)
    assert np.array_equal(one["eta_hat"].to_numpy(), result.eta_hat[:, 0])
    by_joint = df.groupby("joint", observed=True)["tau"].max().to_numpy()
    assert np.allclose(by_joint, result.tau.max(axis=0))
    assert set(df.attrs["units"]) == {"time", *expected[2:]}


def test_a_bad_layout_is_refused(result):
    with pytest.raises(SettingsError, match="wide.*long"):
        result.to_pandas("tall")


def test_dataset_has_time_and_joint_dims_units_and_metadata(result):
    ds = result.to_xarray()
    nv, nq = len(result.joint_names), result.q.shape[1]
    assert ds.sizes["time"] == len(result) and ds.sizes["joint"] == nv
    assert list(ds["joint"].values) == list(result.joint_names)
    for name in QUANTITIES:
        var = ds[name]
        assert var.attrs["units"] == UNITS[name] and var.attrs["long_name"]
        configuration_dim = "joint" if nq == nv else "coordinate"
        assert var.dims == ("time", configuration_dim if name in CONFIGURATION else "joint")
        assert np.array_equal(var.values, getattr(result, name), equal_nan=True)
    if nq != nv:
        assert ds.sizes["coordinate"] == nq
    assert ds["time"].attrs["units"] == "s"
    assert ds.attrs["robot"] == result.robot and ds.attrs["controller"] == "robust"
    assert ds.attrs["Ts"] == result.Ts
    assert json.loads(ds.attrs["joint_names"]) == list(result.joint_names)
    assert json.loads(ds.attrs["info"]) == result.info
    assert ds.attrs["lumptrack_version"] == lt.__version__


@pytest.mark.parametrize("engine", ["scipy", "h5netcdf"])  # netCDF3 and netCDF4 (HDF5)
def test_netcdf_round_trip_keeps_values_units_and_metadata(result, tmp_path, engine):
    ds = result.to_xarray()
    path = tmp_path / "run.nc"
    ds.to_netcdf(path, engine=engine)
    back = xr.load_dataset(path, engine=engine)
    assert back.attrs == ds.attrs
    assert list(back["joint"].values) == list(result.joint_names)
    for name in QUANTITIES:
        assert back[name].attrs == ds[name].attrs
        assert np.array_equal(back[name].values, getattr(result, name), equal_nan=True)
    assert np.array_equal(back["time"].values, result.t)


def test_sweep_table_to_pandas_keeps_rows_columns_and_failures():
    rows = (
        {"index": 0, "robot": "rr", "seed": 1, "lam": 200.0, "status": "ok", "error": "",
         "rms": 0.5},
        {"index": 1, "robot": "rr", "seed": 2, "lam": 400.0, "status": "failed",
         "error": "SimulationDivergedError: t = 0.1 s"},
    )  # fmt: skip
    table = SweepTable(rows=rows)
    df = table.to_pandas()
    assert list(df.index) == [0, 1] and df.index.name == "index"
    assert list(df.columns) == [c for c in table.columns if c != "index"]
    assert df["rms"].dtype == float and np.isnan(df.loc[1, "rms"]) and df.loc[0, "rms"] == 0.5
    assert df.loc[1, "status"] == "failed" and df["lam"].tolist() == [200.0, 400.0]


def test_a_missing_package_gives_a_clear_error(result, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)
    monkeypatch.setitem(sys.modules, "xarray", None)
    with pytest.raises(MissingDependencyError, match=r"lumptrack\[data\]"):
        result.to_pandas()
    with pytest.raises(MissingDependencyError, match="xarray"):
        result.to_xarray()
    with pytest.raises(MissingDependencyError, match="pandas"):
        SweepTable(rows=({"index": 0, "robot": "rr", "seed": 0, "status": "ok"},)).to_pandas()


def test_pandas_and_xarray_are_imported_only_by_the_conversions():
    import subprocess

    code = (
        "import sys, lumptrack, lumptrack.studies.sweep, lumptrack.sim._tables; "
        "print(sorted({'pandas', 'xarray', 'matplotlib'} & set(sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
