<?xml version="1.0" encoding="utf-8"?>
<robot name="rr_arm">
  <link name="base_link">
    <visual name="base_block">
      <geometry>
        <cylinder radius="0.04" length="0.1"/>
      </geometry>
      <origin xyz="0.0 0.0 -0.06" rpy="0.0 -0.0 0.0"/>
      <material name="base_color">
        <color rgba="0.5 0.5 0.5 1.0"/>
      </material>
    </visual>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="0.175 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <mass value="0.479"/>
      <inertia ixx="1e-05" ixy="0.0" ixz="0.0" iyy="0.0064" iyz="0.0" izz="0.0064"/>
    </inertial>
    <visual name="link1_bar">
      <geometry>
        <cylinder radius="0.015" length="0.35"/>
      </geometry>
      <origin xyz="0.175 0.0 0.0" rpy="-0.0 1.5707963267948966 0.0"/>
      <material name="link1_color">
        <color rgba="0.9 0.45 0.1 1.0"/>
      </material>
    </visual>
    <visual name="link1_joint">
      <geometry>
        <sphere radius="0.025"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <material name="link1_joint_color">
        <color rgba="0.2 0.2 0.2 1.0"/>
      </material>
    </visual>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.145 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <mass value="0.341"/>
      <inertia ixx="1e-05" ixy="0.0" ixz="0.0" iyy="0.004" iyz="0.0" izz="0.004"/>
    </inertial>
    <visual name="link2_bar">
      <geometry>
        <cylinder radius="0.015" length="0.3"/>
      </geometry>
      <origin xyz="0.15 0.0 0.0" rpy="-0.0 1.5707963267948966 0.0"/>
      <material name="link2_color">
        <color rgba="0.1 0.45 0.9 1.0"/>
      </material>
    </visual>
    <visual name="link2_joint">
      <geometry>
        <sphere radius="0.025"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <material name="link2_joint_color">
        <color rgba="0.2 0.2 0.2 1.0"/>
      </material>
    </visual>
  </link>
  <link name="tip">
    <visual name="tip_marker">
      <geometry>
        <sphere radius="0.018"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <material name="tip_color">
        <color rgba="0.9 0.1 0.1 1.0"/>
      </material>
    </visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
    <axis xyz="0.0 -1.0 0.0"/>
    <limit effort="0.0" velocity="0.0" lower="-3.141592653589793" upper="3.141592653589793"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.35 0.0 0.0" rpy="0.0 -0.0 0.0"/>
    <axis xyz="0.0 -1.0 0.0"/>
    <limit effort="0.0" velocity="0.0" lower="-3.141592653589793" upper="3.141592653589793"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="0.3 0.0 0.0" rpy="0.0 -0.0 0.0"/>
  </joint>
</robot>
