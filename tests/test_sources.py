"""Robot sources: MJCF files, pin.Model objects, source records that rebuild a robot."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.errors import (
    EndEffectorWarning,
    UnsupportedJointError,
    UnsupportedModelError,
)
from lumptrack.model.robots import RobotSource, load_robot, robot_from_source

MJCF = """<mujoco model="two_link">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base" pos="0 0 0.1">
      <geom type="cylinder" size="0.05 0.05"/>
      <body name="link1" pos="0 0 0.05">
        <joint name="shoulder" type="hinge" axis="0 1 0" range="-2 2"/>
        <geom name="g1" type="capsule" fromto="0 0 0 0 0 0.3" size="0.03" mass="1"/>
        <body name="link2" pos="0 0 0.3">
          <joint name="elbow" type="hinge" axis="0 1 0" range="-2 2"/>
          <geom name="g2" type="capsule" fromto="0 0 0 0 0 0.25" size="0.025" mass="0.5"/>
          <site name="tip" pos="0 0 0.25"/>
        </body>
      </body>
    </body>
  </worldbody>
  EXTRA
  <actuator>
    <motor joint="shoulder" ctrlrange="-20 20" gear="2"/>
    <motor joint="elbow" ctrlrange="-10 10"/>
  </actuator>
</mujoco>
"""


def _write(tmp_path, text, name="arm.xml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_mjcf_loads_as_an_arm_with_its_actuator_limits(tmp_path):
    path = _write(
        tmp_path,
        MJCF.replace("EXTRA", "")
        .replace(
            '<body name="base" pos="0 0 0.1">', '<body name="root"><body name="base" pos="0 0 0.1">'
        )
        .replace("</worldbody>", "</body></worldbody>"),
    )
    with pytest.warns(EndEffectorWarning, match="frame 'tip'"):
        robot = load_robot(path)
    assert robot.name == "two_link" and robot.joint_names == ["shoulder", "elbow"]
    assert robot.source.kind == "mjcf" and robot.source.location == str(path.resolve())
    # ctrlrange × gear
    assert np.allclose(robot.effort_limits, [40.0, 10.0])
    assert np.allclose(robot.lower_limits, [-2, -2]) and np.allclose(robot.upper_limits, [2, 2])
    # the masses of the geoms, and gravity torque of a point-mass-free check: M positive
    masses = [robot.model.inertias[j].mass for j in (1, 2)]
    assert np.allclose(masses, [1.0, 0.5])
    # tip at 0.1 + 0.05 + 0.3 + 0.25 m above the world origin at q = 0
    assert np.allclose(robot.frame_position(robot.configuration([0, 0]), "tip"), [0, 0, 0.7])
    geom = robot.geometry("visual")
    assert {o.name for o in geom.geometryObjects} >= {"g1", "g2"}


def test_mjcf_world_body_away_from_the_origin_is_kept_where_it_is(tmp_path):
    """MuJoCo's compiler places a joint-less body under <worldbody>: so does lumptrack."""
    with pytest.warns(EndEffectorWarning):
        robot = load_robot(_write(tmp_path, MJCF.replace("EXTRA", "")))
    assert np.allclose(robot.frame_position(robot.configuration([0, 0]), "tip"), [0, 0, 0.7])


@pytest.mark.parametrize(
    ("extra", "error", "fragments"),
    [
        (
            '<tendon><fixed name="coupling"><joint joint="shoulder" coef="1"/></fixed></tendon>',
            UnsupportedModelError,
            ("tendon 'coupling'", "['shoulder']", "locked_joints=['shoulder']"),
        ),
        (
            '<equality><joint name="pair" joint1="shoulder" joint2="elbow"/></equality>',
            UnsupportedModelError,
            ("equality 'pair'", "['shoulder', 'elbow']", "locked_joints=['elbow', 'shoulder']"),
        ),
    ],
)
def test_mjcf_couplings_are_refused_by_name(tmp_path, extra, error, fragments):
    path = _write(tmp_path, MJCF.replace("EXTRA", extra))
    with pytest.raises(error) as info:
        load_robot(path)
    for fragment in fragments:
        assert fragment in str(info.value)


def test_mjcf_floating_base_and_ball_joint_are_refused(tmp_path):
    free = MJCF.replace("EXTRA", "").replace(
        '<body name="base" pos="0 0 0.1">', '<body name="base"><freejoint name="fly"/>'
    )
    with pytest.raises(UnsupportedJointError, match="'fly'.*floating base"):
        load_robot(_write(tmp_path, free, "free.xml"))
    ball = (
        MJCF.replace("EXTRA", "")
        .replace('pos="0 0 0.1"', "")
        .replace('type="hinge" axis="0 1 0" range="-2 2"/>', 'type="ball"/>', 1)
    )
    with pytest.raises(UnsupportedJointError, match="'shoulder'.*Spherical"):
        load_robot(_write(tmp_path, ball, "ball.xml"))


def test_pin_model_source_keeps_its_geometry_and_rebuilds(tmp_path):
    path = _write(tmp_path, MJCF.replace("EXTRA", "").replace('pos="0 0 0.1"', ""))
    model = pin.buildModelFromMJCF(str(path))
    geom = pin.buildGeomFromMJCF(model, str(path), pin.GeometryType.VISUAL)
    robot = load_robot(model, geometry=geom, end_effector="tip", name="mine")
    assert robot.name == "mine" and robot.source.kind == "model"
    assert robot.geometry().ngeoms == geom.ngeoms
    rebuilt, how = robot_from_source(robot.source.to_dict())
    assert "pin.Model" in how and rebuilt.joint_names == robot.joint_names
    q = robot.configuration([0.3, -0.4])
    assert np.allclose(rebuilt.frame_position(q), robot.frame_position(q))


def test_source_record_round_trips_every_option(tmp_path):
    robot = load_robot("panda", locked_positions={"panda_finger_joint1": 0.02})
    record = robot.source.to_dict()
    assert record["kind"] == "registry" and record["options"]["locked_positions"] == {
        "panda_finger_joint1": 0.02
    }
    rebuilt, how = robot_from_source(RobotSource.from_dict(record))
    assert "registry" in how and rebuilt.joint_names == robot.joint_names
    assert np.array_equal(rebuilt._locked_q, robot._locked_q)
