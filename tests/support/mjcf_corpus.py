"""MJCF arms written by the suite in the MuJoCo Menagerie's style.

Each model uses what real Menagerie files use and the old reader got wrong: actuator
classes in ``<default>``, position servos whose torque limit is a ``forcerange`` given
in a class (their ``ctrlrange`` is a position), a gripper with a tendon and an equality
constraint, a mesh geom with a density in an ``assets`` folder (``meshdir``), a base
placed away from the origin, a joint ``ref``, an unlimited hinge about an unaligned axis,
a ``scene.xml`` that includes the robot, and two arms under one world.

:func:`write_corpus` writes them into a folder and returns ``name -> (path, expected
torque limits [N·m or N] of the moving joints, in order)``.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np


def box_stl(path: Path, lower, upper) -> None:
    """A closed box mesh as a binary STL (outward normals) [m]."""
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    corners = np.array([[(hi if (i >> k) & 1 else lo)[k] for k in range(3)] for i in range(8)])
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    triangles = []
    for a, b, c, d in quads:
        triangles += [(a, b, c), (a, c, d)]
    out = bytearray(80) + struct.pack("<I", len(triangles))
    for tri in triangles:
        p = corners[list(tri)]
        normal = np.cross(p[1] - p[0], p[2] - p[0])
        length = np.linalg.norm(normal)
        normal = normal / length if length > 0 else normal  # a flat box: no normal
        out += struct.pack("<12fH", *normal, *p.ravel(), 0)
    path.write_bytes(bytes(out))


SERVO_ARM = """<mujoco model="servo_arm">
  <compiler angle="radian" meshdir="assets" autolimits="true"/>
  <option timestep="0.002"/>
  <default>
    <default class="servo_arm">
      <joint armature="0.1" damping="1"/>
      <position kp="2000" kv="100" forcerange="-87 87"/>
      <default class="wrist">
        <joint armature="0.02"/>
        <position kp="500" kv="20" forcerange="-12 12"/>
      </default>
      <default class="finger">
        <joint type="slide" range="0 0.04" armature="0"/>
      </default>
    </default>
  </default>
  <asset>
    <mesh name="link1" file="link1.stl"/>
  </asset>
  <worldbody>
    <body name="base" pos="0.3 -0.2 0.1" quat="0.9238795 0 0 0.3826834" childclass="servo_arm">
      <inertial mass="4" pos="0 0 0.05" diaginertia="0.02 0.02 0.01"/>
      <body name="link1" pos="0 0 0.15">
        <joint name="joint1" axis="0 0 1" range="-2.8 2.8"/>
        <geom type="mesh" mesh="link1" density="2700"/>
        <body name="link2" pos="0 0 0.2" quat="0.7071068 -0.7071068 0 0">
          <joint name="joint2" axis="0 0 1" range="-1.7 1.7"/>
          <geom type="capsule" fromto="0 0 0 0 -0.3 0" size="0.05" mass="2.5"/>
          <body name="link3" pos="0 -0.3 0">
            <joint name="joint3" axis="0 0 1" range="-2.5 2.5" ref="0.3"/>
            <geom type="box" size="0.03 0.12 0.03" pos="0 -0.12 0" mass="1.5"/>
            <body name="link4" pos="0 -0.25 0" euler="1.5707963 0 0">
              <joint name="joint4" class="wrist" axis="0 0.6 0.8" limited="false"/>
              <geom type="cylinder" size="0.03 0.04" mass="0.6" pos="0.01 0 0"/>
              <body name="hand" pos="0 0 0.06" euler="0 0 0.3">
                <geom type="box" size="0.02 0.08 0.02" mass="0.4"/>
                <site name="tcp" pos="0 0 0.08"/>
                <body name="left_finger" pos="0 0 0.05">
                  <joint name="finger_joint1" class="finger" axis="0 1 0"/>
                  <geom type="box" size="0.01 0.01 0.02" mass="0.02"/>
                </body>
                <body name="right_finger" pos="0 0 0.05">
                  <joint name="finger_joint2" class="finger" axis="0 -1 0"/>
                  <geom type="box" size="0.01 0.01 0.02" mass="0.02"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="split">
      <joint joint="finger_joint1" coef="0.5"/>
      <joint joint="finger_joint2" coef="0.5"/>
    </fixed>
  </tendon>
  <equality>
    <joint joint1="finger_joint1" joint2="finger_joint2" solimp="0.95 0.99 0.001"/>
  </equality>
  <actuator>
    <position class="servo_arm" name="actuator1" joint="joint1" ctrlrange="-2.8 2.8"/>
    <position class="servo_arm" name="actuator2" joint="joint2" ctrlrange="-1.7 1.7"/>
    <position class="servo_arm" name="actuator3" joint="joint3" ctrlrange="-2.5 2.5"/>
    <position class="wrist" name="actuator4" joint="joint4" ctrlrange="-3 3"/>
    <general name="gripper" tendon="split" forcerange="-100 100" ctrlrange="0 255"
      gainprm="0.01568627 0 0" biastype="affine" biasprm="0 -100 -10"/>
  </actuator>
  <sensor>
    <jointpos joint="joint1"/>
  </sensor>
  <keyframe>
    <key name="home" qpos="0 0.3 0.6 0 0 0"/>
  </keyframe>
</mujoco>
"""

SCENE = """<mujoco model="servo_arm scene">
  <include file="servo_arm.xml"/>
  <statistic center="0.3 0 0.4" extent="1"/>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane"/>
  </worldbody>
</mujoco>
"""

MOTOR_ARM = """<mujoco model="motor_arm">
  <compiler angle="degree"/>
  <default>
    <motor ctrlrange="-1 1"/>
    <default class="big"><motor gear="150"/></default>
  </default>
  <worldbody>
    <body name="pedestal">
      <geom type="cylinder" size="0.1 0.1" pos="0 0 0.1" mass="10"/>
      <body name="turret" pos="0 0 0.2">
        <joint name="base_yaw" axis="0 0 1" range="-170 170" damping="0.5"/>
        <geom type="sphere" size="0.06" mass="3"/>
        <body name="upper" pos="0.05 0 0.05" euler="0 0 10">
          <joint name="shoulder" axis="0 1 0" pos="-0.01 0 0" range="-90 90"
            actuatorfrcrange="-120 120"/>
          <geom type="capsule" fromto="0 0 0 0.35 0 0" size="0.04" mass="3"/>
          <body name="bracket" pos="0.35 0 0">
            <geom type="box" size="0.03 0.05 0.03" mass="0.7"/>
            <body name="fore" pos="0.02 0 0">
              <joint name="elbow" axis="0 1 0" range="-150 150"/>
              <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1.8"/>
              <body name="slider" pos="0.3 0 0">
                <joint name="extend" type="slide" axis="1 0 0" range="0 0.1" armature="0.5"/>
                <geom type="box" size="0.04 0.02 0.02" mass="0.5"/>
                <site name="tool" pos="0.05 0 0"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor class="big" name="yaw" joint="base_yaw"/>
    <motor class="big" name="shoulder" joint="shoulder"/>
    <motor name="elbow" joint="elbow" gear="60" forcerange="-0.5 0.5"/>
    <motor name="extend" joint="extend" gear="200" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""

TWO_ARMS = """<mujoco model="two_arms">
  <default>
    <joint range="-2 2" armature="0.05"/>
    <motor ctrlrange="-30 30"/>
  </default>
  <worldbody>
    ARMS
  </worldbody>
  <actuator>
    <motor joint="left_shoulder"/><motor joint="left_elbow"/>
    <motor joint="right_shoulder"/><motor joint="right_elbow"/>
  </actuator>
</mujoco>
"""

ARM = """<body name="{side}_base" pos="0 {y} 0.3" euler="{roll} 0 0">
      <body name="{side}_upper">
        <joint name="{side}_shoulder" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.3" size="0.03" mass="{m1}"/>
        <body name="{side}_fore" pos="0 0 0.3">
          <joint name="{side}_elbow" axis="1 0 0"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.25" size="0.025" mass="{m2}"/>
          <site name="{side}_tip" pos="0 0 0.25"/>
        </body>
      </body>
    </body>"""


def write_corpus(folder: Path) -> dict[str, tuple[Path, list[float]]]:
    """Write the corpus into ``folder``: ``name -> (file, expected torque limits)``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "assets").mkdir(exist_ok=True)
    box_stl(folder / "assets" / "link1.stl", [-0.04, -0.05, 0.0], [0.06, 0.05, 0.18])
    (folder / "servo_arm.xml").write_text(SERVO_ARM)
    (folder / "scene.xml").write_text(SCENE)
    (folder / "motor_arm.xml").write_text(MOTOR_ARM)
    arms = ARM.format(side="left", y=0.4, roll=0.2, m1=1.0, m2=0.6) + ARM.format(
        side="right", y=-0.4, roll=-0.3, m1=1.4, m2=0.5
    )
    (folder / "two_arms.xml").write_text(TWO_ARMS.replace("ARMS", arms))
    servo = [87.0, 87.0, 87.0, 12.0]  # forcerange × gear 1; never the ctrlrange
    return {
        "servo_arm": (folder / "servo_arm.xml", servo),
        "scene": (folder / "scene.xml", servo),
        # ctrlrange × gear; the shoulder's actuatorfrcrange; the elbow's forcerange × gear
        "motor_arm": (folder / "motor_arm.xml", [150.0, 120.0, 30.0, 200.0]),
        "two_arms": (folder / "two_arms.xml", [30.0] * 4),
    }
