"""A start pose the joints can hold: the scenario's search, its refusal and the amplitude check.

Small generated descriptions, each built so that the fact tested is known in closed form:
a two-link arm stretched out horizontally at its home (zero) pose with a shoulder too weak
to hold it there but strong enough upright; a vertical prismatic joint that carries more
than its limit whatever the pose; a pendulum that holds its start pose but not the swing
of the reference towards the horizontal.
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
    arm_tracking_scenario,
    holding_torque,
    pose_condition,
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
    with pytest.warns(StartPoseWarning) as caught:
        sc = arm_tracking_scenario(r, duration=3.0, tuned=False)
    message = str(caught[0].message)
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
    assert reference_holding_ratio(r, sc.plant.model, sc.reference)[0] <= 1.0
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
    with pytest.raises(TorqueBudgetError, match=r"joint 'shoulder' needs .* effort limit") as err:
        arm_tracking_scenario(r, duration=3.0, tuned=False, home=np.zeros(2))
    found = re.search(r"the pose (\[[^\]]+\]) \(found by the scenario's own search", str(err.value))
    assert found, str(err.value)
    pose = np.array(eval(found.group(1)))  # the remedy names a pose: it holds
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
        light = arm_tracking_scenario(r, duration=3.0, tuned=False, mass_scale=bound)
    assert holding_ratios(r, light.plant.model, light.home).max() <= 1.0
    built = arm_tracking_scenario(r, duration=3.0, tuned=False, check_torque=False)
    assert holding_ratios(r, built.plant.model, built.home).max() > 1.0


def test_a_reference_the_joint_cannot_hold_is_shrunk_with_a_warning(tmp_path):
    """A pendulum held at −0.6 rad (below the horizontal) by 95 % of its horizontal need."""
    xml = (
        '<?xml version="1.0"?><robot name="pend"><link name="base"/>'
        + _link("bob", 1.0, "0.5 0 0")
        + _revolute("swing", "base", "bob", "0 0 0", 0.95 * 1.2 * G * 0.5, -2.0, 2.0)
        + "</robot>"
    )  # fmt: skip
    path = tmp_path / "pend.urdf"
    path.write_text(xml)
    r = load_robot(str(path), end_effector="bob")
    home = np.array([-0.6])  # |G| ∝ cos θ: 0.83 of the horizontal need, held
    with pytest.warns(TorqueLimitWarning, match=r"amplitude is reduced to ([\d.]+)") as caught:
        sc = arm_tracking_scenario(r, duration=3.0, tuned=False, home=home, amplitude=0.6)
    factor = float(re.search(r"reduced to ([\d.]+)", str(caught[0].message)).group(1))
    assert 0 < factor < 1
    assert reference_holding_ratio(r, sc.plant.model, sc.reference)[0] <= 1.0
    t = np.linspace(0.0, 10.0, 2001)
    swing = sc.reference.evaluate(t)[0][:, 0] - home[0]
    # the asked swing reaches the horizontal (cos θ = 1 > 0.95): the kept one stays below it
    assert np.max(swing) < 0.6 and np.max(np.cos(home[0] + swing)) < 0.95
    kept = arm_tracking_scenario(
        r, duration=3.0, tuned=False, home=home, amplitude=0.6, check_torque=False
    )
    assert reference_holding_ratio(r, kept.plant.model, kept.reference)[0] > 1.0
