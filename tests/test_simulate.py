import numpy as np
import pytest

from lumptrack.control.controllers import (
    RobustTrackingController,
    TrackingGains,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import ResultFileError, SettingsError, SimulationDivergedError
from lumptrack.references.trajectories import SinusoidalJointReference
from lumptrack.sim.metrics import tracking_metrics
from lumptrack.sim.plant import Plant
from lumptrack.sim.sensors import Sensor
from lumptrack.sim.simulate import SimulationResult, simulate

from conftest import robot


def _setup(lam=300.0, A_scale=1.0):
    r = robot("rr")
    A_e = A_scale * nominal_diagonal_A_e(r)
    ctrl = RobustTrackingController(
        r,
        A_e=A_e,
        estimator_gains=EstimatorGains(lam),
        tracking_gains=TrackingGains.from_bandwidth(10.0),
        Ts=1e-3,
    )
    ref = SinusoidalJointReference(r, [0.2, 0.1], [1.0, 2.0])
    return r, Plant(r), ctrl, ref


def test_result_is_time_major_with_documented_shapes():
    r, plant, ctrl, ref = _setup()
    res = simulate(plant, ctrl, ref, duration=0.5)
    n = 500
    assert res.t.shape == (n,) and np.allclose(np.diff(res.t), 1e-3)
    for name in ("q", "q_ref", "y"):
        assert getattr(res, name).shape == (n, r.nq)
    for name in (
        "v",
        "v_ref",
        "a_ref",
        "tau",
        "v_hat",
        "eta_hat",
        "eta",
        "friction",
        "disturbance",
    ):
        assert getattr(res, name).shape == (n, r.nv)
    assert np.all(np.isfinite(res.eta_hat)) and np.all(np.isfinite(res.eta))
    # the recorded η is the plant's q̈ − A_e τ at the sample
    k = 250
    qdd = plant.acceleration(res.t[k], res.q[k], res.v[k], res.tau[k])
    assert np.allclose(res.eta[k], qdd - ctrl.A_e @ res.tau[k])


def test_eta_estimate_follows_the_true_eta():
    r, plant, ctrl, ref = _setup(lam=400.0)
    res = simulate(plant, ctrl, ref, duration=2.0)
    m = tracking_metrics(res, r, transient=0.5)
    scale = np.sqrt(np.mean(res.eta[500:] ** 2, axis=0))
    assert np.all(m.rms_eta_error < 0.1 * scale)
    assert np.all(m.rms_velocity_error < 0.01)


def test_divergence_names_the_time_and_the_joint():
    r, plant, ctrl, ref = _setup(A_scale=1 / 50)  # A_e far too small: the loop is unstable
    with pytest.raises(SimulationDivergedError, match=r"t = \d+\.\d+ s.*joint '") as info:
        simulate(plant, ctrl, ref, duration=2.0)
    assert 0 < info.value.time < 2.0 and info.value.joint in r.joint_names


def test_save_and_load_round_trip(tmp_path):
    r, plant, ctrl, ref = _setup()
    res = simulate(plant, ctrl, ref, duration=0.2)
    path = res.save(tmp_path / "run.npz")
    back = SimulationResult.load(path)
    assert back.robot == "rr" and back.controller == "robust" and back.Ts == 1e-3
    assert np.array_equal(back.q, res.q) and np.array_equal(back.eta_hat, res.eta_hat)
    assert not list(tmp_path.glob("*.tmp"))


def test_corrupt_or_foreign_result_files_are_refused(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ResultFileError, match="corrupt"):
        SimulationResult.load(bad)
    with pytest.raises(ResultFileError, match="does not exist"):
        SimulationResult.load(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ResultFileError):
        SimulationResult.load(tmp_path / "other.npz")


def test_dropouts_are_held_and_counted():
    class Dropping(Sensor):
        def measure(self, t, q):
            return np.full_like(q, np.nan) if 100 <= round(t * 1e3) < 105 else q.copy()

    r, plant, ctrl, ref = _setup()
    res = simulate(plant, ctrl, ref, duration=0.3, sensor=Dropping())
    assert res.info["dropouts"] == 5
    assert np.all(np.isfinite(res.tau)) and np.array_equal(res.y[100], res.y[99])


@pytest.mark.parametrize("kw, match", [({"duration": 0.0}, "duration"), ({"Ts": -1.0}, "Ts")])
def test_bad_run_settings_are_refused(kw, match):
    r, plant, ctrl, ref = _setup()
    args = {"duration": 1.0} | kw
    with pytest.raises(SettingsError, match=match):
        simulate(plant, ctrl, ref, **args)


def test_wrong_initial_state_is_refused():
    r, plant, ctrl, ref = _setup()
    with pytest.raises(SettingsError, match=r"q0 must have shape \(2,\)"):
        simulate(plant, ctrl, ref, duration=0.1, q0=np.zeros(3))


def test_json_files_are_atomic_and_versioned(tmp_path):
    from lumptrack.sim.io import read_json, write_json

    path = write_json(tmp_path / "m.json", {"a": 1.5})
    assert read_json(path) == {"format_version": 1, "a": 1.5}
    path.write_text('{"format_version": 99}')
    with pytest.raises(ResultFileError, match="version 99"):
        read_json(path)
    path.write_text('{"format_version": 1, "a": ')
    with pytest.raises(ResultFileError, match="corrupt"):
        read_json(path)
    with pytest.raises(ValueError):
        write_json(tmp_path / "nan.json", {"a": float("nan")})  # never NaN on disk
    assert not list(tmp_path.glob("*.tmp"))
