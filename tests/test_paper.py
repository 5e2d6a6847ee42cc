"""The paper's RR example: scenario defaults, every baseline, the λ study, sharp friction."""

from functools import cache

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.control.controllers import (
    ComputedTorqueController,
    PerfectController,
    RobustTrackingController,
)
from lumptrack.errors import SettingsError
from lumptrack.model import rr_arm
from lumptrack.sim.friction import JointFriction
from lumptrack.studies import paper

DURATION = 3.0  # [s] short runs; the 10 s figures are in docs/guide/paper.md (lumptrack paper)
TRANSIENT = 1.0


@cache
def scenario(friction="literal"):
    return paper.paper_scenario(friction_reading=friction, duration=DURATION + 1.0)


@cache
def runs():
    s = scenario()
    return {
        name: paper.summary(s.run(c, duration=DURATION), s.robot, transient=TRANSIENT)
        for name, c in s.controllers().items()
    }


def test_scenario_defaults_are_the_documented_ones():
    s = scenario()
    assert s.robot.name == "rr" and s.Ts == 1e-3 and s.friction_reading == "literal"
    literal = JointFriction.paper("literal")
    for field in ("viscous", "coulomb", "coulomb_sharpness", "stribeck", "stribeck_sharpness"):
        assert np.array_equal(getattr(s.plant.friction, field), getattr(literal, field))
    assert np.allclose(s.plant.disturbance.amplitude, [8.0, 7.0])
    assert np.allclose(s.plant.disturbance.frequency, 1.0)
    assert s.plant.model is s.robot.model and s.plant.changes == ()
    # A_e = diag(M⁻¹) of the nominal arm at the path's centre, from the closed form too
    q_mid = rr_arm.inverse_kinematics(np.array([0.30, 0.25]), elbow=-1)
    assert np.allclose(s.A_e, np.diag(np.diag(np.linalg.inv(rr_arm.mass_matrix(q_mid)))))
    assert np.all(np.diag(s.A_e) > 0) and s.A_e[0, 1] == 0
    # initial state off the reference, at rest
    assert np.allclose(s.q0 - s.reference.sample(0.0).q, [0.05, -0.05]) and not s.v0.any()
    assert s.estimator_gains.lam[0] == 1000.0 and s.estimator_gains.kappa == (3.0, 3.0, 1.0)
    assert np.allclose(s.tracking_gains.K1, 1600.0) and np.allclose(s.tracking_gains.K2, 80.0)
    assert s.plant.substeps == paper.SUBSTEPS["literal"]


def test_sharp_and_payload_variants_and_bad_settings():
    sharp = scenario("sharp")
    assert np.allclose(sharp.plant.friction.coulomb_sharpness, 200.0)
    assert np.allclose(sharp.plant.friction.stribeck_sharpness, 400.0)
    assert sharp.plant.friction.slope(np.zeros(2))[1] > 1e3  # the stiffness of the sharp reading
    assert sharp.plant.substeps == paper.SUBSTEPS["sharp"]
    loaded = paper.paper_scenario(payload_mass=0.3, payload_time=1.5, duration=5.0)
    (change,) = loaded.plant.changes
    assert change.time == 1.5
    assert loaded.plant.model_at(1.4) is loaded.robot.model
    q = np.array([0.3, -1.2])
    M0 = pin.crba(loaded.robot.model, loaded.robot.model.createData(), q)
    M1 = pin.crba(change.model, change.model.createData(), q)
    tip = rr_arm.jacobian(q)
    assert np.allclose(np.triu(M1 - M0), np.triu(0.3 * tip.T @ tip), atol=1e-12)
    assert np.array_equal(loaded.A_e, scenario().A_e)  # nothing retuned
    with pytest.raises(SettingsError, match="friction"):
        paper.paper_scenario(friction_reading="coulomb")
    with pytest.raises(SettingsError, match="payload_mass"):
        paper.paper_scenario(payload_mass=-1.0)


def test_every_baseline_is_built_under_identical_conditions():
    s = scenario()
    cs = s.controllers()
    assert list(cs) == list(paper.CONTROLLER_NAMES)
    assert isinstance(cs["robust"], RobustTrackingController) and cs["robust"].use_eta
    assert isinstance(cs["no_eta"], RobustTrackingController) and not cs["no_eta"].use_eta
    assert np.array_equal(cs["no_eta"].A_e, cs["robust"].A_e)
    assert isinstance(cs["perfect"], PerfectController) and cs["perfect"].plant is s.plant
    ct = cs["computed_torque"]
    assert isinstance(ct, ComputedTorqueController)
    masses = [ct.model.inertias[j].mass / s.robot.model.inertias[j].mass for j in (1, 2)]
    assert np.allclose(masses, 1.3)
    for c in cs.values():
        assert np.array_equal(c.K1, cs["robust"].K1) and np.array_equal(c.K2, cs["robust"].K2)


def test_robust_controller_meets_the_papers_targets_and_beats_every_baseline():
    m = runs()
    robust = m["robust"]["rms_workspace_error_mm"]
    assert robust <= 0.5  # the paper scenario's bound: ≤ 1.0 mm, aim 0.5 mm
    assert m["perfect"]["rms_workspace_error_mm"] <= 0.1
    assert m["no_eta"]["rms_workspace_error_mm"] >= 10 * robust
    assert m["computed_torque"]["rms_workspace_error_mm"] >= 10 * robust
    for row in m.values():  # physical scale: the disturbances are 8 and 7 N·m
        assert np.all(np.array(row["peak_torque_nm"]) < 15.0)
    # the estimate of η is good to a fraction of a percent of η (several hundred rad/s²)
    assert np.all(np.array(m["robust"]["rms_eta_error"]) < 5.0)
    assert m["perfect"]["rms_eta_error"] is None


def test_payload_picked_up_mid_run_is_tolerated_without_retuning():
    s = paper.paper_scenario(payload_mass=0.3, payload_time=1.5, duration=DURATION + 1.0)
    row = paper.summary(s.run(s.robust(), duration=DURATION), s.robot, transient=TRANSIENT)
    assert row["rms_workspace_error_mm"] < 0.5
    assert row["max_workspace_error_mm"] < 2.0


def test_lambda_study_falls_by_1_5_per_doubling_until_sampling_ends_it():
    s = scenario()
    points = paper.lambda_study(s, (250.0, 500.0, 1000.0, 16000.0), duration=2.0, transient=1.0)
    ratios = paper.decrease_per_doubling(points)
    assert [lam for lam, _ in ratios] == [500.0, 1000.0]
    assert all(r >= 1.5 for _, r in ratios), ratios
    last = points[-1]  # λ·Ts = 16: beyond the sampled stability limit
    assert last.rms_workspace_error_mm is None and 0 < last.diverged_at < 2.0
    with pytest.raises(SettingsError, match="transient"):
        paper.lambda_study(s, (500.0,), duration=1.0, transient=1.0)


def test_sharp_friction_is_integrated_accurately_and_still_tracked():
    # The window [2.5, 4.2] s holds velocity reversals of both joints (t ≈ 3.16 s and
    # 4.03 s), where the sharp friction is stiff; before them the friction is saturated
    # and smooth, and any substep count would pass. With 2 substeps instead of 8 the RMS
    # changes by 3 % when doubled, so this check can fail.
    s = paper.paper_scenario(friction_reading="sharp", duration=5.0)
    check = paper.substep_check(s, duration=4.2, transient=2.5)
    assert check.rms_change < 0.01 and check.max_change < 0.01, check
    assert check.base["rms_workspace_error_mm"] < 1.0
    assert check.base["max_workspace_error_mm"] < 3.0


def test_the_core_and_the_paper_module_never_import_matplotlib():
    import subprocess
    import sys

    code = "import sys, lumptrack, lumptrack.studies.paper; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
