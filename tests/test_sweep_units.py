"""Sweep tables carry the units of their columns: pint reads every one, and they travel."""

from __future__ import annotations

import concurrent.futures

import numpy as np
import pint
import pytest

from lumptrack.errors import SettingsError
from lumptrack.studies.mujoco_study import run_arm_on_mujoco
from lumptrack.studies.sweep import (
    COLUMN_UNITS,
    COLUMN_UNITS_PRISMATIC,
    Case,
    SweepTable,
    grid_cases,
    run_arm_case,
    run_sweep,
)

UREG = pint.UnitRegistry()

DIMENSIONS = {  # what each known column measures, in pint's dimensions
    "mass_scale": {}, "friction_scale": {}, "armature_ratio": {}, "substeps": {},
    "lam": {"[time]": -1}, "omega_c": {"[time]": -1}, "Ts": {"[time]": 1},
    "duration": {"[time]": 1}, "transient": {"[time]": 1}, "amplitude": {},
    "rms_joint_error": {}, "max_joint_error": {}, "rms_ee_error": {"[length]": 1},
    "max_ee_error": {"[length]": 1},
    "peak_torque": {"[length]": 2, "[mass]": 1, "[time]": -2},
}  # fmt: skip


def seconds_runner(case: Case) -> dict[str, float]:
    """A runner of its own with a declared unit."""
    return {"settling": 0.5 * case.params["lam"] / 100.0, "score": 3.0}


seconds_runner.units = {"settling": "s"}


def test_every_known_column_unit_is_read_by_pint():
    assert set(COLUMN_UNITS) == set(DIMENSIONS)
    for name, text in COLUMN_UNITS.items():
        unit = UREG.parse_units(text)
        assert UREG.parse_units(str(unit)) == unit, name
        assert dict(unit.dimensionality) == DIMENSIONS[name], (name, text)
    prismatic = {"amplitude": {"[length]": 1}, "rms_joint_error": {"[length]": 1},
                 "max_joint_error": {"[length]": 1},
                 "peak_torque": {"[length]": 1, "[mass]": 1, "[time]": -2}}  # fmt: skip
    assert set(COLUMN_UNITS_PRISMATIC) == set(prismatic)
    for name, text in COLUMN_UNITS_PRISMATIC.items():
        assert dict(UREG.parse_units(text).dimensionality) == prismatic[name], name


def test_the_default_runner_gives_only_columns_with_units():
    """Every metric the package's runners return has its unit (none is left bare)."""
    case = Case("rr", {"duration": 0.05, "transient": 0.0, "lam": 200.0, "omega_c": 10.0})
    table = run_sweep([case], executor=concurrent.futures.ThreadPoolExecutor(1), progress=False)
    assert table.failed == []
    numeric = [c for c in table.columns if c not in ("index", "robot", "seed", "status", "error")]
    assert set(numeric) <= set(table.units), set(numeric) - set(table.units)
    assert table.unit("peak_torque") == "N m" and table.unit("rms_ee_error") == "m"
    assert table.unit("lam") == "rad/s" and table.unit("robot") is None
    mujoco_metrics = {"rms_joint_error", "rms_ee_error", "max_ee_error", "peak_torque"}
    assert mujoco_metrics <= set(COLUMN_UNITS), run_arm_on_mujoco.__name__
    assert run_arm_case.__name__ == "run_arm_case"


def test_units_travel_through_json_pandas_xarray_and_markdown(tmp_path):
    cases = grid_cases("rr", {"lam": [100.0, 200.0]})
    table = run_sweep(
        cases, seconds_runner, executor=concurrent.futures.ThreadPoolExecutor(2),
        progress=False, units={"score": "1"},
    )  # fmt: skip
    assert table.units == {"lam": "rad/s", "settling": "s", "score": "1"}
    back = SweepTable.from_json(table.to_json(tmp_path / "t.json"))
    assert back.units == table.units and back.rows == table.rows
    frame = table.to_pandas()
    assert frame.attrs["units"] == table.units
    ds = table.to_xarray()
    assert ds["settling"].attrs["units"] == "s" and "units" not in ds["robot"].attrs
    seconds = UREG.Quantity(ds["settling"].to_numpy(), ds["settling"].attrs["units"])
    np.testing.assert_allclose(seconds.to("ms").magnitude, [500.0, 1000.0])
    assert list(ds["case"].values) == [0, 1] and ds.attrs["Conventions"] == "CF-1.10"
    assert (
        table.to_markdown()
        .splitlines()[0]
        .startswith("| index | robot | seed | lam [rad/s] | status |")
    )
    assert "| settling [s] | score [1] |" in table.to_markdown()


def test_a_prismatic_alternative_is_stated_beside_the_joint_unit():
    rows = ({"index": 0, "robot": "rr", "seed": 0, "status": "ok", "error": "",
             "rms_joint_error": 0.01, "peak_torque": 2.0},)  # fmt: skip
    ds = SweepTable(rows=rows).to_xarray()
    assert ds["rms_joint_error"].attrs == {"units": "rad", "units_prismatic": "m"}
    assert ds["peak_torque"].attrs == {"units": "N m", "units_prismatic": "N"}


def test_an_old_json_without_units_still_reads(tmp_path):
    import json

    path = tmp_path / "old.json"
    rows = [{"index": 0, "robot": "rr", "seed": 0, "lam": 1.0, "status": "ok", "error": ""}]
    document = {"format_version": 1, "kind": "sweep", "columns": list(rows[0]), "rows": rows}
    path.write_text(json.dumps(document))
    assert SweepTable.from_json(path).units == {"lam": "rad/s"}


def test_a_unit_that_is_not_text_is_refused():
    with pytest.raises(SettingsError, match="unit of column 'lam'"):
        SweepTable(rows=({"index": 0, "robot": "rr", "seed": 0, "lam": 1.0},), units={"lam": 3})


def test_the_paper_runner_declares_its_units():
    from lumptrack.studies.paper import run_paper_case

    for name, text in run_paper_case.units.items():
        assert UREG.parse_units(text) == UREG.parse_units(str(UREG.parse_units(text))), name
    assert UREG.Quantity(1, run_paper_case.units["rms_workspace_error_mm"]).to("m").m == 1e-3
