"""Data conventions: units that pint parses and round-trips, CF attributes, a short repr,
friction defaults, and the moving mass of describe()."""

import numpy as np
import pinocchio as pin
import pint
import pytest

import lumptrack as lt
from lumptrack.sim._tables import CONFIGURATION, PRISMATIC_UNITS, UNITS, VELOCITY

from conftest import robot

UREG = pint.UnitRegistry()

# the physical dimension of every quantity on a revolute joint (rad is dimensionless)
DIMENSIONS = {
    **dict.fromkeys(("q", "q_ref", "y"), {}),
    **dict.fromkeys(("v", "v_ref", "v_hat"), {"[time]": -1}),
    **dict.fromkeys(("a_ref", "qdd", "eta", "eta_hat"), {"[time]": -2}),
    **dict.fromkeys(
        ("tau", "tau_command", "friction", "disturbance"),
        {"[mass]": 1, "[length]": 2, "[time]": -2},
    ),
}


def _run(name: str) -> lt.SimulationResult:
    r = robot(name)
    controller = lt.RobustTrackingController(
        r, A_e=lt.nominal_diagonal_A_e(r), estimator_gains=lt.EstimatorGains(200.0),
        tracking_gains=lt.TrackingGains.from_bandwidth(10.0), Ts=1e-3,
    )  # fmt: skip
    reference = lt.SinusoidalJointReference(r, np.full(r.nv, 0.05), 1.0)
    return lt.simulate(lt.Plant(r), controller, reference, duration=0.02)


@pytest.fixture(scope="module")
def dataset():
    return _run("ur5").to_xarray()


def test_every_variable_unit_round_trips_through_pint(dataset):
    assert set(DIMENSIONS) == set(CONFIGURATION) | set(VELOCITY)
    for name in (*CONFIGURATION, *VELOCITY, "time"):
        text = dataset[name].attrs["units"]
        unit = UREG.parse_units(text)
        assert UREG.parse_units(str(unit)) == unit, name  # pint's own spelling reads back
        expected = {"[time]": 1} if name == "time" else DIMENSIONS[name]
        assert dict(unit.dimensionality) == expected, (name, text, unit.dimensionality)
        values = dataset[name].to_numpy()
        back = UREG.Quantity(
            UREG.Quantity(values, unit).to_base_units().magnitude,
            UREG.Quantity(1, unit).to_base_units().units,
        ).to(unit)
        assert np.allclose(back.magnitude, values, equal_nan=True), name  # fmt: skip
    for name in (*CONFIGURATION, *VELOCITY):
        prismatic = UREG.parse_units(dataset[name].attrs["units_prismatic"])
        assert prismatic == UREG.parse_units(PRISMATIC_UNITS[name])
        # the prismatic unit is the revolute one with rad → m and N m → N
        revolute = UREG.parse_units(UNITS[name]).dimensionality["[length]"]
        step = -1 if "N" in UNITS[name] else 1
        assert prismatic.dimensionality["[length]"] == revolute + step, name


def test_the_dataset_says_its_conventions(dataset, tmp_path):
    assert dataset.attrs["Conventions"] == "CF-1.10"
    dataset.to_netcdf(tmp_path / "run.nc", engine="h5netcdf")
    import xarray as xr

    with xr.open_dataset(tmp_path / "run.nc", engine="h5netcdf") as back:
        assert back.attrs["Conventions"] == "CF-1.10"
        assert back["tau"].attrs["units"] == "N m"


def test_the_repr_is_short_and_says_what_ran():
    result = _run("ur5")
    text = repr(result)
    assert len(text.splitlines()) <= 8 and len(text) < 800, text
    assert text.startswith("<SimulationResult: ") and "robust" in text and "ur5" in text
    assert "20 samples" in text and "Ts = 1 ms" in text and "tau[20×6]" in text
    assert "array(" not in text


def test_joint_friction_defaults_to_none_and_takes_one_term():
    zero = lt.JointFriction()
    assert zero.nv == 1 and np.all(zero.torque(np.array([3.0])) == 0.0)
    viscous = lt.JointFriction(viscous=0.5)
    assert viscous.torque(np.array([2.0]))[0] == pytest.approx(1.0)  # [N·m]
    coulomb = lt.JointFriction(coulomb=[1.0, 2.0])
    assert coulomb.nv == 2
    # a smoothed step: 76 % of its height at 0.1 rad/s, the full height at 1 rad/s
    np.testing.assert_allclose(coulomb.torque(np.array([0.1, 0.1])), [np.tanh(1), 2 * np.tanh(1)])
    np.testing.assert_allclose(coulomb.torque(np.array([-1.0, 1.0])), [-1.0, 2.0], rtol=1e-8)
    assert lt.JointFriction(0.1, 0.2, 3.0, 0.4, 5.0).coulomb_sharpness[0] == 3.0  # positional


@pytest.mark.parametrize("name", ["ur5", "panda", "rr"])
def test_describe_counts_the_mass_the_joints_move(name):
    r = robot(name)
    model = r.model
    moving = pin.computeTotalMass(model)  # Pinocchio's: the bodies of joints 1…, not the base
    assert moving < sum(i.mass for i in model.inertias) or model.inertias[0].mass == 0
    line = next(l for l in r.describe().splitlines() if l.startswith("moving mass"))
    assert float(line.split()[2]) == pytest.approx(moving, rel=1e-3), line
    if name == "ur5":
        assert "16.99 kg" in line  # the base's 4 kg is not moved by any joint
