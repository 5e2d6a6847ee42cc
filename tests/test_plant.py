import numpy as np
import pinocchio as pin
import pytest

from lumptrack.errors import SettingsError
from lumptrack.model import rr_arm
from lumptrack.sim.disturbances import SinusoidalDisturbance
from lumptrack.sim.friction import JointFriction
from lumptrack.sim.plant import ModelChange, Payload, Plant, perturbed_model

from conftest import robot


def _free_run(plant, q, v, duration, Ts):
    tau = np.zeros(plant.nv)
    t = 0.0
    for _ in range(int(round(duration / Ts))):
        q, v, _ = plant.step(t, q, v, tau, Ts)
        t += Ts
    return q, v


@pytest.mark.parametrize("name", ["rr", "ur5", "kinova"])
def test_energy_is_conserved_without_friction_or_torque(name):
    r = robot(name)
    plant = Plant(r, substeps=2)
    q = r.home()
    v = np.full(r.nv, 0.5)
    e0 = plant.energy(q, v)
    q1, v1 = _free_run(plant, q, v, 1.0, 1e-3)
    assert abs(plant.energy(q1, v1) - e0) < 1e-6 * max(1.0, abs(e0))


def test_rk4_converges_at_fourth_order():
    r = robot("rr")
    plant_of = lambda n: Plant(  # noqa: E731
        r,
        friction=JointFriction.paper("literal"),
        disturbance=SinusoidalDisturbance.paper(),
        substeps=n,
    )
    q0, v0 = np.array([0.3, 0.6]), np.array([1.0, -2.0])
    Ts = 0.01  # coarse on purpose, so the error is measurable
    ref_q, _ = _free_run(plant_of(128), q0, v0, 0.5, Ts)
    errors = [np.linalg.norm(_free_run(plant_of(n), q0, v0, 0.5, Ts)[0] - ref_q) for n in (2, 4, 8)]
    orders = np.log2([errors[0] / errors[1], errors[1] / errors[2]])
    assert np.all((orders > 3.6) & (orders < 4.5)), (errors, orders)


def test_acceleration_matches_the_closed_form_with_friction_and_disturbance():
    r = robot("rr")
    friction = JointFriction.paper("sharp")
    disturbance = SinusoidalDisturbance.paper()
    plant = Plant(r, friction=friction, disturbance=disturbance)
    q, v, tau, t = np.array([0.2, 0.9]), np.array([0.01, -0.3]), np.array([1.0, 0.5]), 0.7
    rhs = tau + disturbance.torque(t) - friction.torque(v)
    expected = np.linalg.solve(
        rr_arm.mass_matrix(q), rhs - rr_arm.coriolis_vector(q, v) - rr_arm.gravity_vector(q)
    )
    assert np.allclose(plant.acceleration(t, q, v, tau), expected, atol=1e-10)


def test_paper_friction_readings():
    literal, sharp = JointFriction.paper("literal"), JointFriction.paper("sharp")
    v = np.array([0.5, -0.5])
    assert np.allclose(
        literal.torque(v),
        0.45 * v + [0.1, 1.0] * np.tanh(0.005 * v) + [0.27, 2.7] * np.tanh(0.0025 * v),
    )
    assert np.allclose(sharp.torque(v), 0.45 * v + np.sign(v) * [0.37, 3.7], atol=1e-12)
    assert sharp.slope(np.zeros(2))[1] == pytest.approx(0.45 + 1.0 * 200 + 2.7 * 400)
    V = np.random.default_rng(0).normal(size=(10, 2))
    assert literal.torque(V).shape == (10, 2)
    with pytest.raises(SettingsError, match="friction reading"):
        JointFriction.paper("blunt")


def test_mass_scale_and_payload_change_the_true_model():
    r = robot("ur5")
    heavier = perturbed_model(r, mass_scale=1.2)
    masses = [i.mass for i in r.model.inertias][1:]
    assert np.allclose([i.mass for i in heavier.inertias][1:], 1.2 * np.array(masses))
    assert r.model.inertias[1].mass == masses[0]  # nominal untouched
    loaded = perturbed_model(r, payloads=[Payload("tool0", 2.0)])
    assert sum(i.mass for i in loaded.inertias[1:]) == pytest.approx(sum(masses) + 2.0)
    # a point mass at the tool adds exactly its gravity torque
    q = r.home()
    g0 = pin.computeGeneralizedGravity(r.model, r.model.createData(), q)
    g1 = pin.computeGeneralizedGravity(loaded, loaded.createData(), q)
    J = pin.computeFrameJacobian(
        r.model, r.model.createData(), q, r.frame_id("tool0"), pin.LOCAL_WORLD_ALIGNED
    )[:3]
    assert np.allclose(g1 - g0, J.T @ np.array([0, 0, 2.0 * 9.81]), atol=1e-9)
    with pytest.raises(SettingsError, match="unknown joints"):
        perturbed_model(r, mass_scale={"elbow": 2.0})


def test_torque_limits_saturate_and_default_to_urdf():
    r = robot("ur5")
    plant = Plant(r)
    assert np.allclose(plant.torque_limits, [150, 150, 150, 28, 28, 28])
    assert np.allclose(plant.saturate(np.full(6, 1e3)), plant.torque_limits)
    assert np.all(np.isinf(Plant(robot("rr")).torque_limits))
    with pytest.raises(SettingsError, match="torque_limits"):
        Plant(r, torque_limits=-1.0)
    with pytest.raises(SettingsError, match="substeps"):
        Plant(r, substeps=0)


def test_model_change_takes_effect_at_its_time():
    r = robot("rr")
    heavy = perturbed_model(r, payloads=[Payload("tip", 0.5)])
    plant = Plant(r, changes=[ModelChange(1.0, heavy)])
    q, v, tau = r.home(), np.zeros(2), np.zeros(2)
    before, after = plant.acceleration(0.5, q, v, tau), plant.acceleration(1.5, q, v, tau)
    assert np.allclose(before, pin.aba(r.model, r.model.createData(), q, v, tau))
    assert np.allclose(after, pin.aba(heavy, heavy.createData(), q, v, tau))


def test_disturbance_precomputed_for_many_periods_is_what_a_step_evaluates():
    from lumptrack.sim.plant import stage_times

    r = robot("rr")
    plant = Plant(r, disturbance=SinusoidalDisturbance.paper(), substeps=3)
    t = np.arange(7) * 1e-3
    many = plant.disturbance_at_stages(t, 1e-3)
    assert many.shape == (7, 9, 2)
    for k, tk in enumerate(t):
        assert np.array_equal(stage_times(t, 1e-3 / 3, 3)[k], stage_times(tk, 1e-3 / 3, 3))
        assert np.array_equal(many[k], plant.disturbance.torque(stage_times(tk, 1e-3 / 3, 3)))
        q, v, tau = r.home(), np.array([0.1, -0.2]), np.array([0.3, 0.4])
        a = plant.step(tk, q, v, tau, 1e-3)
        b = plant.step(tk, q, v, tau, 1e-3, disturbance=many[k])
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
