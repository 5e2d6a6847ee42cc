"""Joint limits in the plant: a warning when the state leaves them, optional hard stops,
and a warning when a torque limit cannot hold the arm against gravity."""

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.control.controllers import Controller
from lumptrack.errors import JointLimitWarning, SettingsError, TorqueLimitWarning
from lumptrack.model.robots import load_robot
from lumptrack.references.trajectories import Reference
from lumptrack.sim.plant import Plant
from lumptrack.sim.simulate import simulate

# their small URDFs give no end effector: the automatic choice is announced, and fine here
pytestmark = pytest.mark.filterwarnings("ignore::lumptrack.errors.EndEffectorWarning")

SLIDER = """<robot name="slider">
  <link name="base"/>
  <link name="carriage"><inertial><mass value="1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="lift" type="prismatic"><parent link="base"/><child link="carriage"/>
    <axis xyz="0 0 1"/><limit lower="-0.5" upper="0.5" effort="0" velocity="1"/></joint>
</robot>"""


class Limp(Controller):
    """No torque at all: the arm falls under gravity."""

    name = "limp"

    def __init__(self, nv):
        self.nv = nv

    def update(self, t, y, reference, *, applied_torque=None, true_state=None):
        return np.zeros(self.nv)


class Hold(Reference):
    """Stand still at q0."""

    def __init__(self, q0, nv):
        self.q0, self.nv = np.asarray(q0, dtype=float), nv

    def evaluate(self, t):
        n = np.size(t)
        return np.tile(self.q0, (n, 1)), np.zeros((n, self.nv)), np.zeros((n, self.nv))


@pytest.fixture(scope="module")
def slider(tmp_path_factory):
    path = tmp_path_factory.mktemp("slider") / "slider.urdf"
    path.write_text(SLIDER)
    return load_robot(path)


def _fall(robot, plant, duration=20.0, Ts=1e-2):
    return simulate(plant, Limp(robot.nv), Hold(robot.home(), robot.nv), duration=duration,
                    Ts=Ts)  # fmt: skip


def test_prismatic_joint_falling_through_its_limit_warns_with_time_and_joint(slider):
    with pytest.warns(JointLimitWarning, match=r"joint 'lift' left its limits \[-0.5, 0.5\]"
                      r" by more than 0.05 at t = 0\.[0-9]+ s") as record:  # fmt: skip
        result = _fall(slider, Plant(slider))
    assert result.q[-1, 0] < -1900  # free fall for 20 s: ½ g t² = 1962 m
    # the time named is when it first passed the margin: ½ g t² = 0.55 m
    t_named = float(str(record[0].message).split("at t = ")[1].split(" s")[0])
    assert t_named == pytest.approx(np.sqrt(2 * 0.55 / 9.81), abs=0.02)


def test_hard_stops_hold_the_slider_on_its_lower_stop(slider):
    result = _fall(slider, Plant(slider, hard_stops=True), duration=2.0)
    assert np.all(result.q[:, 0] >= -0.5) and result.q[-1, 0] == -0.5
    assert result.v[-1, 0] == 0.0  # plastic impact: it rests on the stop


def test_revolute_arm_spinning_past_pi_warns_and_stops_hold_it():
    rr = load_robot("rr")
    with pytest.warns(JointLimitWarning, match="joint 'joint"):
        free = _fall(rr, Plant(rr), duration=3.0, Ts=1e-3)
    assert np.abs(free.q).max() > np.pi + 0.05
    held = _fall(rr, Plant(rr, hard_stops=True), duration=3.0, Ts=1e-3)
    assert np.all(np.abs(held.q) <= np.pi)


def test_the_stop_impulse_is_a_plastic_impact_through_the_inertia():
    rr = load_robot("rr")
    plant = Plant(rr, hard_stops=True)
    q = np.array([np.pi + 0.01, 0.4])  # joint 1 just past its upper stop, moving into it
    v = np.array([2.0, -1.0])
    M = pin.crba(rr.model, rr.model.createData(), np.array([np.pi, 0.4]))
    M = np.triu(M) + np.triu(M, 1).T
    q1, v1 = q.copy(), v.copy()
    plant._stop_at_limits(q1, v1, rr.model)
    assert q1[0] == np.pi and q1[1] == 0.4
    assert v1[0] == 0.0
    impulse = M @ (v1 - v)  # an impulse on joint 1 only: none on joint 2
    assert abs(impulse[1]) < 1e-12 * np.abs(M).max() * np.abs(v).max()
    assert impulse[0] < 0  # pushing back, out of the stop
    assert v1 @ M @ v1 < v @ M @ v  # energy is lost, not gained
    v2 = np.array([-2.0, -1.0])  # moving away from the stop: only the position is reset
    q2 = q.copy()
    plant._stop_at_limits(q2, v2, rr.model)
    assert q2[0] == np.pi and np.array_equal(v2, [-2.0, -1.0])


def test_hard_stops_must_be_a_boolean():
    rr = load_robot("rr")
    with pytest.raises(SettingsError, match="hard_stops must be True or False"):
        Plant(rr, hard_stops="yes")


def test_a_torque_limit_that_cannot_hold_the_arm_warns_at_the_start():
    rr = load_robot("rr")
    with pytest.warns(TorqueLimitWarning, match=r"joint 'joint1', 1e-06 N·m .* cannot hold"):
        with pytest.warns(JointLimitWarning):  # and then it falls past its limits
            _fall(rr, Plant(rr, torque_limits=1e-6), duration=3.0, Ts=1e-3)
