"""The tuner, the tuned defaults of the scenario and export-c, and the start pose.

The tuner's settings are certified on the task's region (checked again here with the
certificate itself, also with the inertia off by the stated factor); what it maximizes is
the bandwidth, bounded by what it says; it refuses with the joint and the configuration.
"""

from __future__ import annotations

import dataclasses
import re
import warnings

import numpy as np
import pytest

from lumptrack import cli, tune
from lumptrack.control.tuner import MAX_OMEGA_TS, TunedSettings
from lumptrack.control.tuning import certify_A_e, reference_region
from lumptrack.errors import SettingsError, StartPoseWarning, TuningError
from lumptrack.model.robots import load_robot
from lumptrack.sim.metrics import tracking_metrics
from lumptrack.sim.simulate import simulate
from lumptrack.studies.scenarios import (
    SINGULAR_CONDITION,
    arm_tracking_scenario,
    pose_condition,
    start_pose,
)

from conftest import robot

TS = 1e-3


def _certify(r, settings: TunedSettings, **options):
    return certify_A_e(r, settings.settings, region=settings.region, **options)


@pytest.mark.parametrize("name", ["rr", "ur5", "panda"])
def test_tuned_settings_are_certified_on_the_task_region_with_the_inertia_off(name):
    r = robot(name)
    reference = arm_tracking_scenario(r).reference
    settings = tune(r, reference, Ts=TS)
    assert settings.certificate.stable and not settings.certificate.is_global
    assert settings.region.description.startswith("the reference's 80 samples")
    for scale in (1.0, settings.inertia_margin, 1.0 / settings.inertia_margin):
        assert _certify(r, settings, inertia_scale=scale, window=False).stable, scale
    # the gains are the critically damped ones of the bandwidth chosen
    np.testing.assert_allclose(settings.tracking_gains.K1, settings.omega_c**2)
    np.testing.assert_allclose(settings.tracking_gains.K2, 2 * settings.omega_c)
    assert settings.lam == pytest.approx(float(settings.estimator_gains.lam[0]))
    assert "maximized the largest tracking bandwidth" in settings.summary()
    assert settings.controller(r).A_e.shape == (r.nv, r.nv)


def test_the_bandwidth_is_the_largest_allowed_and_says_what_bounds_it():
    rr = robot("rr")
    free = tune(rr, Ts=TS)  # the RR has no effort limits: the period bounds it
    assert free.limited_by == "period" and free.omega_c == pytest.approx(MAX_OMEGA_TS / TS)
    capped = tune(rr, Ts=TS, omega_max=12.0)
    assert capped.limited_by == "omega_max" and capped.omega_c <= 12.0 + 1e-9
    ur5 = robot("ur5")
    limited = tune(ur5, arm_tracking_scenario(ur5).reference, Ts=TS)
    assert limited.limited_by.startswith("torque limit of joint '")
    assert limited.omega_c < MAX_OMEGA_TS / TS


def test_the_tuner_takes_a_box_or_configurations_and_refuses_both_a_reference_and_a_region():
    rr = robot("rr")
    box = tune(rr, Ts=TS, region=(rr.home_theta - 0.2, rr.home_theta + 0.2))
    assert box.certificate.stable and "joint box" in box.region.description
    poses = np.array([rr.home_theta, rr.home_theta + 0.1])
    given = tune(rr, Ts=TS, region=poses)
    assert given.certificate.samples == 2
    with pytest.raises(SettingsError, match="either a reference or a region"):
        tune(rr, poses, Ts=TS, region=poses)
    with pytest.raises(SettingsError, match="inertia_margin"):
        tune(rr, Ts=TS, inertia_margin=0.5)


def test_the_tuner_refuses_with_the_joint_and_the_configuration():
    rr = robot("rr")
    with pytest.raises(TuningError) as info:
        tune(rr, Ts=TS, inertia_margin=1e3)  # no loop stands an inertia off ×1000
    error = info.value
    assert error.joint in rr.joint_names and error.configuration.shape == (rr.nq,)
    assert f"mostly in joint '{error.joint}'" in str(error) and "θ = [" in str(error)
    assert isinstance(error, SettingsError)  # the CLI maps it to a usage error
    assert re.search(r"inverse inertia of joint '\w+' varies ×[\d.]+", str(error))


def test_full_candidates_are_exactly_symmetric_so_their_modes_decide():
    """The full A_e candidates go to the modal check, which agrees with the whole loops."""
    from lumptrack.control.tuner import _full_structures, _radii_on
    from lumptrack.control.tuning import _inverse_inertia, loop_factors, modal_radii

    panda = robot("panda")
    region = reference_region(panda, arm_tracking_scenario(panda, tuned=False).reference,
                              samples=6)  # fmt: skip
    data = panda.model.createData()
    minv = np.array([_inverse_inertia(panda.model, data, q) for q in region.configurations])
    lam, omega = 300.0, 10.0
    for A_e in _full_structures(minv):
        assert np.array_equal(A_e, A_e.T)
        modal = modal_radii(minv, A_e, lam, omega**2, 2 * omega, TS)
        assert modal is not None
        factors = loop_factors(panda.nv, A_e, lam, omega**2, 2 * omega, TS)
        whole = _radii_on([minv], factors)
        assert whole is not None  # stable at these slow gains
        np.testing.assert_allclose(modal, whole[0], rtol=1e-7)


def test_tuned_scenario_tracks_with_its_certificate():
    ur5 = robot("ur5")
    sc = arm_tracking_scenario(ur5, tuned=True, duration=2.0)
    assert sc.tuning is not None and np.array_equal(sc.A_e, sc.tuning.A_e)
    result = simulate(sc.plant, sc.robust(), sc.reference, duration=2.0)
    m = tracking_metrics(result, ur5, transient=1.0, controller=sc.robust())
    assert m.verdict.tracked and m.rms_joint_error.max() < 10e-3 and m.rms_ee_error < 5e-3
    # the default is the tuned scenario; both gains given (or tuned=False) keep the nominal
    # diagonal A_e and run no tuner; one gain given: the other and A_e are the tuner's
    default = arm_tracking_scenario(ur5, duration=2.0)
    assert np.array_equal(default.A_e, sc.A_e) and default.tuning.lam == sc.tuning.lam
    fixed = arm_tracking_scenario(ur5, tuned=False)
    assert fixed.tuning is None and np.allclose(fixed.A_e, np.diag(np.diag(fixed.A_e)))
    assert fixed.estimator_gains.lam[0] == 400.0 and fixed.tracking_gains.K2[0] == 20.0
    given = arm_tracking_scenario(ur5, lam=300.0, omega_c=15.0)
    assert given.tuning is None and np.array_equal(given.A_e, fixed.A_e)
    assert given.estimator_gains.lam[0] == 300.0 and given.tracking_gains.K2[0] == 30.0
    both = arm_tracking_scenario(ur5, tuned=True, lam=400.0, omega_c=10.0)
    assert both.tuning is not None and np.array_equal(both.A_e, fixed.A_e)
    one = arm_tracking_scenario(ur5, lam=300.0)
    assert one.estimator_gains.lam[0] == 300.0 and np.array_equal(one.A_e, sc.A_e)
    assert one.tracking_gains.K2[0] == 2.0 * sc.tuning.omega_c


def test_export_c_refuses_an_unstable_controller_unless_forced(tmp_path, capsys):
    args = ["export-c", "--robot", "rr", "--lam", "20000", "--out", str(tmp_path)]
    assert cli.main(args) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert "export-c refused" in err and "beyond the largest stable λ" in err
    assert not list(tmp_path.iterdir())
    assert cli.main([*args, "--force"]) == 0
    captured = capsys.readouterr()
    assert "WARNING: writing an UNSTABLE controller" in captured.err
    assert (tmp_path / "lumptrack.c").is_file()
    assert cli.main(["export-c", "--robot", "rr", "--out", str(tmp_path), "--prefix", "t"]) == 0
    assert "tuned λ" in capsys.readouterr().out


COLLINEAR_URDF = """<?xml version="1.0"?>
<robot name="collinear4">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0 0 0.15"/><mass value="2.0"/>
    <inertia ixx="0.02" iyy="0.02" izz="0.005" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0 0 0.15"/><mass value="1.5"/>
    <inertia ixx="0.015" iyy="0.015" izz="0.004" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0.1 0 0"/><mass value="1.0"/>
    <inertia ixx="0.003" iyy="0.008" izz="0.008" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l4"><inertial><origin xyz="0 0 0.1"/><mass value="0.5"/>
    <inertia ixx="0.002" iyy="0.002" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-2.8" upper="2.8" effort="80" velocity="2"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-1.7" upper="1.7" effort="80" velocity="2"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="40" velocity="2"/></joint>
  <joint name="j4" type="revolute"><parent link="l3"/><child link="l4"/>
    <origin xyz="0.2 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="20" velocity="2"/></joint>
  <joint name="tip_joint" type="fixed"><parent link="l4"/><child link="tip"/>
    <origin xyz="0 0 0.2"/></joint>
</robot>
"""


def _collinear(tmp_path):
    path = tmp_path / "collinear.urdf"
    path.write_text(COLLINEAR_URDF)
    return load_robot(str(path), end_effector="tip")


def _run(sc, r):
    controller = sc.robust()
    result = simulate(sc.plant, controller, sc.reference, duration=3.0)
    return result, tracking_metrics(result, r, transient=1.0, controller=controller)


def test_a_singular_home_gets_a_warning_and_a_start_pose_that_works(tmp_path):
    """Joints 1 and 3 of the generated arm are collinear at its zero (home) pose."""
    r = _collinear(tmp_path)
    np.testing.assert_array_equal(r.home_theta, np.zeros(4))
    assert pose_condition(r, r.home_theta) < 1e-10  # two equal Jacobian columns
    with pytest.warns(StartPoseWarning) as caught:
        sc = arm_tracking_scenario(r, tuned=True, duration=3.0)
    message = str(caught[0].message)
    assert "is singular (Jacobian condition" in message
    assert "[0.0, 0.0, 0.0, 0.0]" in message  # names both poses
    assert str(np.round(sc.home, 3).tolist()) in message
    # the start pose: well conditioned, inside the limits with room, near home
    assert pose_condition(r, sc.home) >= SINGULAR_CONDITION
    assert np.all(sc.home > r.lower_limits) and np.all(sc.home < r.upper_limits)
    assert np.max(np.abs(sc.home)) <= 0.8 + 1e-12
    np.testing.assert_array_equal(r.home_theta, np.zeros(4))  # robot.home() unchanged
    np.testing.assert_array_equal(start_pose(r, warn=False), sc.home)
    # with it, every joint moves and the arm tracks
    result, with_start = _run(sc, r)
    theta_ref = np.array([r.joint_coordinates(q) for q in result.q_ref])
    assert np.all(np.ptp(theta_ref, axis=0) > 0.01)
    assert with_start.verdict.tracked
    assert with_start.rms_joint_error.max() < 10e-3 and with_start.rms_ee_error < 5e-3
    # home= overrides it without a warning
    with warnings.catch_warnings():
        warnings.simplefilter("error", StartPoseWarning)
        at_zero = arm_tracking_scenario(r, tuned=True, duration=3.0, home=np.zeros(4))
    np.testing.assert_array_equal(at_zero.home, np.zeros(4))
    # what the singular home degrades, measured by forward kinematics (not the Jacobian):
    # a 10 mrad joint error along j1 − j3 does not move the end effector at all (the two
    # turns about one line cancel), so no end-effector criterion can see it; at the start
    # pose every 10 mrad error moves it by millimetres
    blind = _end_effector_shift(r, np.zeros(4), 0.01 * np.array([1, 0, -1, 0]) / np.sqrt(2))
    sensitivity = min(_end_effector_shift(r, sc.home, 0.01 * d) for d in _directions(r, sc.home))
    assert blind < 1e-6 and sensitivity > 100 * blind and sensitivity > 1e-4
    # what it does not degrade, and the start pose does not either: the inertia's conditioning,
    # and at the fixed, untuned 400 / 10 gains the certificate's margin and the joint tracking
    cond_zero, cond_start = (_inertia_condition(r, theta) for theta in (np.zeros(4), sc.home))
    assert cond_start < 1.5 * cond_zero
    assert sc.tuning.certificate.stable and at_zero.tuning.certificate.stable
    scenarios = [
        arm_tracking_scenario(r, tuned=False, duration=3.0, home=home)
        for home in (sc.home, np.zeros(4))
    ]
    margins = [
        certify_A_e(r, s.settings, region=reference_region(r, s.reference)).margin
        for s in scenarios
    ]  # fmt: skip
    assert margins[0] > 0.5 * margins[1] > 0
    fixed = [_run(s, r)[1] for s in scenarios]
    assert all(m.verdict.tracked and m.rms_joint_error.max() < 10e-3 for m in fixed)
    print(
        f"end effector moved by a 10 mrad joint error: ≥ {1e6 * sensitivity:.0f} µm about the "
        f"start pose, {1e6 * blind:.3f} µm along j1 − j3 about zero; cond M {cond_start:.3g} "
        f"vs {cond_zero:.3g}; at 400 / 10 margin {margins[0]:.3g} vs {margins[1]:.3g}, RMS joint "
        "error "
        f"{1e3 * fixed[0].rms_joint_error.max():.2f} vs "
        f"{1e3 * fixed[1].rms_joint_error.max():.2f} mrad"
    )


def _end_effector_shift(r, theta, delta) -> float:
    """How far a joint error δ moves the end effector's frame at θ (twist norm [m and rad])."""
    import pinocchio as pin

    model, data = r.model, r.model.createData()
    frame = r.frame_id(r.end_effector)
    placements = []
    for t in (theta, theta + delta):
        pin.framesForwardKinematics(model, data, r.configuration(t))
        placements.append(data.oMf[frame].copy())
    return float(np.linalg.norm(pin.log6(placements[0].actInv(placements[1])).vector))


def _directions(r, theta, count: int = 64) -> np.ndarray:
    """Unit joint-error directions: the axes, and seeded random ones."""
    rng = np.random.default_rng(0)
    random = rng.normal(size=(count, r.nv))
    return np.vstack([np.eye(r.nv), random / np.linalg.norm(random, axis=1, keepdims=True)])


def _inertia_condition(r, theta) -> float:
    import pinocchio as pin

    return float(np.linalg.cond(pin.crba(r.model, r.model.createData(), r.configuration(theta))))


def test_a_home_at_a_joint_limit_is_moved_inside(tmp_path):
    r = _collinear(tmp_path)
    at_limit = dataclasses.replace(r, home_theta=np.array([0.5, 0.4, 0.3, -2.0]))
    with pytest.warns(StartPoseWarning, match=r"at the limit of joints \['j4'\]"):
        theta = start_pose(at_limit)
    span = r.upper_limits - r.lower_limits
    assert np.all(theta - r.lower_limits >= 0.05 * span - 1e-12)
    assert pose_condition(r, theta) >= SINGULAR_CONDITION
    sc = arm_tracking_scenario(at_limit, home=theta, duration=1.0)
    theta_ref = sc.reference.joint_coordinates(np.linspace(0, 1, 50))[0]
    assert np.ptp(theta_ref[:, 3]) > 0.01  # the joint has room to move


def test_registry_homes_are_kept():
    for name in ("ur5", "panda", "so101"):
        r = robot(name)
        with warnings.catch_warnings():
            warnings.simplefilter("error", StartPoseWarning)
            np.testing.assert_array_equal(start_pose(r), r.home_theta)


def test_an_end_effector_named_like_a_joint_still_has_its_link_frame():
    """so100's chosen end effector 'gripper' is a link and a joint: the link's frame is used."""
    from lumptrack.model.robots import example_robot_data_share
    from lumptrack.sim.metrics import frame_positions

    path = (
        example_robot_data_share() / "example-robot-data/robots/so_arm_description/urdf/so100.urdf"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        so100 = load_robot(path)
    assert pose_condition(so100, so100.home_theta) > 0
    positions = frame_positions(so100, np.array([so100.home()]))
    assert positions.shape == (1, 3) and np.all(np.isfinite(positions))


def test_an_arm_that_cannot_hold_its_start_pose_is_refused_with_the_joint(tmp_path):
    """Effort limits below the gravity of the heavier plant: refused, typed, with a remedy."""
    from lumptrack.errors import TorqueBudgetError, TorqueLimitWarning
    from lumptrack.studies.scenarios import holding_torque

    r = _collinear(tmp_path)
    home = np.array([0.0, 0.8, 0.0, 0.3])  # j2 carries the arm sideways
    sc = arm_tracking_scenario(r, home=home, tuned=False, duration=1.0)
    need = holding_torque(sc.plant, r.configuration(home))
    import pinocchio as pin

    model = sc.plant.model  # the heavier plant's gravity: RNEA at rest, an independent route
    rest = np.zeros(r.nv)
    np.testing.assert_allclose(
        need, np.abs(pin.rnea(model, model.createData(), r.configuration(home), rest, rest))
    )
    assert need[1] == need.max() > 0
    path = tmp_path / "weak.urdf"
    path.write_text(
        COLLINEAR_URDF.replace(
            'lower="-1.7" upper="1.7" effort="80"',
            f'lower="-1.7" upper="1.7" effort="{0.5 * need[1]}"',
        )
    )
    weak = load_robot(str(path), end_effector="tip")
    with pytest.raises(TorqueBudgetError, match=r"joint 'j2' needs .* effort limit") as caught:
        arm_tracking_scenario(weak, home=home, duration=1.0)
    assert caught.value.joint == "j2" and caught.value.need == pytest.approx(need[1])
    assert caught.value.limit == pytest.approx(0.5 * need[1])
    # the remedies it names work: a lighter plant holds the pose; check_torque=False builds
    # the scenario anyway
    assert "check_torque=False" in str(caught.value)
    bound = float(re.search(r"mass_scale ≤ ([\d.]+)", str(caught.value)).group(1))
    assert bound == pytest.approx(0.5 * 1.2 * 0.5, rel=1e-2)
    with warnings.catch_warnings():
        # the weak joint's disturbance and friction are sized to its limit: said, not refused
        warnings.simplefilter("ignore", TorqueLimitWarning)
        light = arm_tracking_scenario(weak, home=home, tuned=False, duration=1.0,
                                      mass_scale=bound)  # fmt: skip
    assert np.all(holding_torque(light.plant, weak.configuration(home)) <= weak.effort_limits)
    built = arm_tracking_scenario(weak, home=home, tuned=False, duration=1.0, check_torque=False)
    assert built.plant.model is not None
