"""A_e from data: identify_A_e recovers M⁻¹ from a dithered run, and refuses a run without."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.control.identification import DitheredController, identify_A_e
from lumptrack.errors import SettingsError
from lumptrack.model.robots import load_robot
from lumptrack.sim.simulate import simulate
from lumptrack.studies.scenarios import arm_tracking_scenario, torque_scale


def _true_inverse_inertia(plant, q):
    Minv = pin.computeMinverse(plant.model, plant.model.createData(), q)
    return np.triu(Minv) + np.triu(Minv, 1).T


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_identify_A_e_recovers_inverse_inertia_and_its_certificate_agrees(name, tmp_path):
    robot = load_robot(name)
    # the true arm is 20 % heavier
    scenario = arm_tracking_scenario(robot, duration=3.0, tuned=False)
    dithered = DitheredController(scenario.robust(), 0.1 * torque_scale(robot), seed=1)
    run = simulate(scenario.plant, dithered, scenario.reference, duration=3.0)
    saved = type(run).load(run.save(tmp_path / "run.npz"))
    found = identify_A_e(
        saved, robot, estimator_gains=scenario.estimator_gains,
        tracking_gains=scenario.tracking_gains, Ts=scenario.Ts, model=scenario.plant.model,
    )  # fmt: skip
    true = _true_inverse_inertia(scenario.plant, found.mean_q)
    ratio = np.diag(found.A_e) / np.diag(true)
    print(f"{name}: identified / true diag M⁻¹ at the mean configuration {np.round(ratio, 3)}")
    assert np.all(np.abs(ratio - 1) < 0.2), ratio
    assert np.all(found.relative_error < 0.05)
    # the errors it states cover the error it makes, within a few standard errors plus
    # the run's spread of M⁻¹(q) about its mean configuration
    assert found.full is not None, found.full_reason
    np.testing.assert_allclose(found.full, found.full.T)
    scale = np.sqrt(np.outer(np.diag(true), np.diag(true)))
    assert np.max(np.abs(found.full - true) / scale) < 0.3
    # certified on the run's configurations (the true model's M(q)); every estimate the
    # certificate calls stable tracks in simulation, as it says
    certified = [(A, c) for A, c in ((found.A_e, found.certificate),
                                     (found.full, found.full_certificate)) if c.stable]  # fmt: skip
    assert found.configurations.shape == (50, robot.nq)
    assert certified, (found.certificate.summary(), found.full_certificate.summary())
    for A_e, _ in certified:
        with_A_e = dataclasses.replace(scenario, settings=scenario.settings.replace(A_e=A_e))
        check = simulate(scenario.plant, with_A_e.robust(), scenario.reference, duration=2.0)
        error = check.q[check.t > 1.0] - check.q_ref[check.t > 1.0]
        assert np.sqrt(np.mean(error**2)) < 0.01


def test_a_run_without_dither_is_refused_with_the_remedy():
    robot = load_robot("ur5")
    scenario = arm_tracking_scenario(robot, duration=2.0, tuned=False)
    run = simulate(scenario.plant, scenario.robust(), scenario.reference, duration=2.0)
    with pytest.raises(SettingsError, match="dither"):
        identify_A_e(run, robot)
