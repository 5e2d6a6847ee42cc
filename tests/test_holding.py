"""A start pose the joints can hold: the scenario's search, its refusal and the amplitude check.

Small generated descriptions, each built so that the fact tested is known in closed form:
a two-link arm stretched out horizontally at its home (zero) pose with a shoulder too weak
to hold it there but strong enough upright; a vertical prismatic joint that carries more
than its limit whatever the pose; a pendulum that holds its start pose but cannot follow
the swing of the reference towards the horizontal.
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.errors import StartPoseWarning, TorqueBudgetError, TorqueLimitWarning
from lumptrack.model.robots import load_robot
from lumptrack.sim.metrics import tracking_metrics
from lumptrack.sim.plant import perturbed_model
from lumptrack.sim.simulate import simulate
from lumptrack.studies.holding import _Search, holding_ratios, reference_holding_ratio
from lumptrack.studies.scenarios import (
    LIMIT_ROOM,
    SINGULAR_CONDITION,
    _budgeted_scale,
    arm_tracking_scenario,
    holding_torque,
    pose_condition,
    torque_scale,
)

G = 9.81  # [m/s²]


def _link(name: str, mass: float, com: str) -> str:
    return (
        f'<link name="{name}"><inertial><origin xyz="{com}"/><mass value="{mass}"/>'
        '<inertia ixx="0.002" iyy="0.002" izz="0.002" ixy="0" ixz="0" iyz="0"/>'
        "</inertial></link>"
    )


def _revolute(name, parent, child, origin, effort, lower=-2.5, upper=2.5) -> str:
    return (
        f'<joint name="{name}" type="revolute"><parent link="{parent}"/>'
        f'<child link="{child}"/><origin xyz="{origin}"/><axis xyz="0 1 0"/>'
        f'<limit lower="{lower}" upper="{upper}" effort="{effort}" velocity="3"/></joint>'
    )


def _two_link(tmp_path, shoulder_effort: float):
    """Two 1 kg links of 0.4 m along x at zero (mass at their ends), pitch joints about y."""
    xml = (
        '<?xml version="1.0"?><robot name="reach2"><link name="base"/>'
        + _link("l1", 1.0, "0.4 0 0")
        + _link("l2", 1.0, "0.4 0 0")
        + '<link name="tip"/>'
        + _revolute("shoulder", "base", "l1", "0 0 0", shoulder_effort)
        + _revolute("elbow", "l1", "l2", "0.4 0 0", 20.0)
        + '<joint name="tip_joint" type="fixed"><parent link="l2"/><child link="tip"/>'
        '<origin xyz="0.4 0 0"/></joint></robot>'
    )  # fmt: skip
    path = tmp_path / "reach2.urdf"
    path.write_text(xml)
    return load_robot(str(path), end_effector="tip")


def test_the_holding_gradient_agrees_with_finite_differences(tmp_path):
    """The search's descent direction: the gradient of the p-norm, checked by differences."""
    r = _two_link(tmp_path, 10.0)
    model = perturbed_model(r, mass_scale=1.2)
    search = _Search(r, model, LIMIT_ROOM, SINGULAR_CONDITION, lambda t: pose_condition(r, t))
    theta = np.array([0.3, -0.7])

    def pnorm(t):
        ratios = search.ratios(t)
        return np.max(ratios) * np.sum((ratios / np.max(ratios)) ** 8) ** (1 / 8)

    h = 1e-6
    numeric = [(pnorm(theta + h * e) - pnorm(theta - h * e)) / (2 * h) for e in np.eye(2)]
    analytic = search.gradient(theta) * np.sum((search.ratios(theta) / np.max(
        search.ratios(theta))) ** 8) ** (1 / 8 - 1)  # fmt: skip
    np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-9)


def test_a_home_the_shoulder_cannot_hold_is_replaced_by_one_it_holds(tmp_path):
    """Stretched out, the shoulder carries 1.2·(0.4 + 0.8 + 0.4)·g; its limit is 70 % of it."""
    need = 1.2 * G * (1.0 * 0.4 + 1.0 * 0.8 + 0.4 * 0)  # link 1 at 0.4 m, link 2 at 0.8 m
    r = _two_link(tmp_path, 0.7 * need)
    np.testing.assert_array_equal(r.home_theta, np.zeros(2))
    model = perturbed_model(r, mass_scale=1.2)
    assert holding_ratios(r, model, r.home_theta)[0] == pytest.approx(1 / 0.7)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sc = arm_tracking_scenario(r, duration=3.0, tuned=False)
    moved = [w for w in caught if w.category is StartPoseWarning]
    assert len(moved) == 1
    # the shoulder's budget also bounds the swing about the pose: at most a shrunk amplitude
    assert {w.category for w in caught} <= {StartPoseWarning, TorqueLimitWarning}
    message = str(moved[0].message)
    assert "joint 'shoulder' cannot hold the start pose [0.0, 0.0]" in message
    assert str(np.round(sc.home, 3).tolist()) in message  # names both poses
    # the pose kept holds: gravity of the heavier plant by RNEA at rest, an independent route
    q = r.configuration(sc.home)
    rest = np.zeros(r.nv)
    tau = np.abs(pin.rnea(sc.plant.model, sc.plant.model.createData(), q, rest, rest))
    np.testing.assert_allclose(tau, holding_torque(sc.plant, q))
    assert np.all(tau <= 0.5 * r.effort_limits + 1e-9)  # the search's target
    assert pose_condition(r, sc.home) >= SINGULAR_CONDITION
    assert np.all(sc.home > r.lower_limits + LIMIT_ROOM * 5.0 - 1e-12)
    assert np.all(sc.home < r.upper_limits - LIMIT_ROOM * 5.0 + 1e-12)
    scale = _budgeted_scale(r, torque_scale(r, q))
    assert reference_holding_ratio(r, sc.plant.model, sc.reference, 0.7 * scale)[0] <= 1.0
    # it tracks from there (and the arm falls from home: the verdict says so)
    controller = sc.robust()
    result = simulate(sc.plant, controller, sc.reference, duration=2.0)
    m = tracking_metrics(result, r, transient=1.0, controller=controller)
    assert m.verdict.tracked, m.verdict.reason
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        stay = arm_tracking_scenario(r, duration=3.0, tuned=False, home=np.zeros(2),
                                     check_torque=False)  # fmt: skip
        controller = stay.robust()
        result = simulate(stay.plant, controller, stay.reference, duration=2.0)
        fell = tracking_metrics(result, r, transient=1.0, controller=controller)
    assert not fell.verdict.tracked
    assert np.max(fell.rms_joint_error) > 10 * np.max(m.rms_joint_error)


def test_home_given_is_kept_and_its_refusal_names_a_pose_that_holds(tmp_path):
    need = 1.2 * G * 1.2
    r = _two_link(tmp_path, 0.7 * need)
    with (
        pytest.raises(TorqueBudgetError, match=r"joint 'shoulder' needs .* effort limit") as err,
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("ignore", TorqueLimitWarning)
        arm_tracking_scenario(r, duration=3.0, tuned=False, home=np.zeros(2))
    found = re.search(r"the pose (\[[^\]]+\]) \(found by the scenario's own search", str(err.value))
    assert found, str(err.value)
    pose = np.array(eval(found.group(1)))  # the remedy names a pose: it holds
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TorqueLimitWarning)  # the uncertainty sized to it
        sc = arm_tracking_scenario(r, duration=3.0, tuned=False, home=pose)
    np.testing.assert_allclose(sc.home, pose)


def _lift(tmp_path, effort: float):
    """A vertical prismatic joint carrying 5 kg, then a pitch joint with a light link."""
    xml = (
        '<?xml version="1.0"?><robot name="lift"><link name="base"/>'
        + _link("carriage", 5.0, "0 0 0")
        + _link("arm", 0.2, "0.2 0 0")
        + '<joint name="lift" type="prismatic"><parent link="base"/><child link="carriage"/>'
        '<axis xyz="0 0 1"/>'
        f'<limit lower="-0.1" upper="0.1" effort="{effort}" velocity="1"/></joint>'
        + _revolute("pitch", "carriage", "arm", "0 0 0", 20.0)
        + "</robot>"
    )  # fmt: skip
    path = tmp_path / "lift.urdf"
    path.write_text(xml)
    return load_robot(str(path), end_effector="arm")


def test_an_arm_that_holds_no_pose_is_refused_and_its_remedies_work(tmp_path):
    """The lift carries (5 + 0.2)·g·1.2 whatever the pose; its limit is 80 % of that."""
    need = 1.2 * G * 5.2
    r = _lift(tmp_path, 0.8 * need)
    with pytest.raises(TorqueBudgetError, match=r"no pose the search reached") as err:
        arm_tracking_scenario(r, duration=3.0, tuned=False)
    assert err.value.joint == "lift"
    assert err.value.need == pytest.approx(need, rel=1e-9)
    assert err.value.limit == pytest.approx(0.8 * need)
    bound = float(re.search(r"mass_scale ≤ ([\d.]+)", str(err.value)).group(1))
    assert bound == pytest.approx(0.5 * 1.2 * 0.8, rel=1e-2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StartPoseWarning)
        warnings.simplefilter("ignore", TorqueLimitWarning)
        light = arm_tracking_scenario(r, duration=3.0, tuned=False, mass_scale=bound)
    assert holding_ratios(r, light.plant.model, light.home).max() <= 1.0
    built = arm_tracking_scenario(r, duration=3.0, tuned=False, check_torque=False)
    assert holding_ratios(r, built.plant.model, built.home).max() > 1.0


def _pendulum(tmp_path, effort: float):
    xml = (
        '<?xml version="1.0"?><robot name="pend"><link name="base"/>'
        + _link("bob", 1.0, "0.5 0 0")
        + _revolute("swing", "base", "bob", "0 0 0", effort, -2.0, 2.0)
        + "</robot>"
    )  # fmt: skip
    path = tmp_path / f"pend{effort:g}.urdf"
    path.write_text(xml)
    return load_robot(str(path), end_effector="bob")


def test_a_reference_the_joint_cannot_follow_is_shrunk_with_a_warning(tmp_path):
    """A pendulum at −0.6 rad whose limit is its need held horizontal, uncertainty included.

    Need at a sample: ``|RNEA| + 0.7 s`` (the scenario's disturbance and friction bound);
    the limit is that of the horizontal at rest, so the pose holds (|G| ∝ cos θ) and the
    asked swing, which comes near the horizontal with some acceleration, does not.
    """
    home = np.array([-0.6])
    probe = _pendulum(tmp_path, 1e3)
    s = torque_scale(probe, probe.configuration(home))[0]
    limit = 1.2 * G * 0.5 + 0.7 * s  # horizontal, at rest, with the uncertainty bound
    r = _pendulum(tmp_path, limit)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sc = arm_tracking_scenario(r, duration=3.0, tuned=False, home=home, amplitude=0.6)
    messages = [str(w.message) for w in caught if w.category is TorqueLimitWarning]
    shrunk = [m for m in messages if "amplitude is reduced to" in m]
    assert len(caught) == len(messages) == len(shrunk) == 1, messages
    factor = float(re.search(r"reduced to ([\d.]+)", shrunk[0]).group(1))
    assert 0 < factor < 1
    # the kept reference stays within the limit: RNEA at each sample, by hand
    t = np.linspace(0.0, 10.0, 200)
    model = sc.plant.model
    data = model.createData()

    def peak(reference):
        q, v, a = reference.evaluate(t)
        return max(abs(pin.rnea(model, data, *x)[0]) for x in zip(q, v, a, strict=True))

    assert peak(sc.reference) + 0.7 * s <= limit
    kept = arm_tracking_scenario(
        r, duration=3.0, tuned=False, home=home, amplitude=0.6, check_torque=False
    )
    assert peak(kept.reference) + 0.7 * s > limit
    assert reference_holding_ratio(r, model, kept.reference, np.array([0.7 * s]))[0] > 1.0


def test_an_uncertainty_beyond_the_actuator_is_sized_to_its_limit(tmp_path):
    """Torque scale above the effort limit: disturbance and friction sized to half the limit."""
    home = np.array([-1.2])
    probe = _pendulum(tmp_path, 1e3)
    s = torque_scale(probe, probe.configuration(home))[0]
    r = _pendulum(tmp_path, 0.8 * s)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sc = arm_tracking_scenario(r, duration=3.0, tuned=False, home=home)
    assert any("exceeds their effort limits" in str(w.message) for w in caught)
    assert sc.plant.disturbance.amplitude[0] == pytest.approx(0.5 * 0.5 * 0.8 * s)
    assert sc.plant.friction.coulomb[0] == pytest.approx(0.1 * 0.5 * 0.8 * s)
    kept = arm_tracking_scenario(r, duration=3.0, tuned=False, home=home, check_torque=False)
    assert kept.plant.disturbance.amplitude[0] == pytest.approx(0.5 * s)


def test_a_tuner_refusal_is_retried_on_a_smaller_reference(tmp_path, monkeypatch):
    """The scenario takes the tuner's remedy "shrink the region": half, then a quarter."""
    import lumptrack.control.tuner as tuner
    from lumptrack.errors import LumptrackWarning, TuningError

    r = _two_link(tmp_path, 200.0)
    real = tuner.tune
    asked = []

    def picky(robot, reference, **options):  # refuses swings above 0.2 rad
        swing = np.ptp(reference.evaluate(np.linspace(0, 10, 400))[0], axis=0).max() / 2
        asked.append(swing)
        if swing > 0.2:
            raise TuningError("no stable choice (test)", joint="shoulder", configuration=None)
        return real(robot, reference, **options)

    monkeypatch.setattr(tuner, "tune", picky)
    with pytest.warns(LumptrackWarning, match=r"amplitude is reduced to 0.5 of the one"):
        sc = arm_tracking_scenario(r, duration=3.0)
    assert len(asked) == 2 and asked[1] == pytest.approx(asked[0] / 2, rel=1e-9)
    assert sc.tuning is not None
    full = arm_tracking_scenario(r, duration=3.0, tuned=False).reference
    t = np.array([0.7, 1.9])
    np.testing.assert_allclose(
        sc.reference.evaluate(t)[0] - sc.home, 0.5 * (full.evaluate(t)[0] - sc.home)
    )

    def never(robot, reference, **options):
        raise TuningError("never (test)", joint="shoulder", configuration=None)

    monkeypatch.setattr(tuner, "tune", never)
    with pytest.raises(TuningError, match="never"):
        arm_tracking_scenario(r, duration=3.0)
