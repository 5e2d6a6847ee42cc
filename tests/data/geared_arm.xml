<!-- A hand-written 3-joint arm: harmonic-drive-like motors (gear 100) with reflected
     rotor inertia (armature), viscous damping and actuator ranges. -->
<mujoco model="geared_arm">
  <compiler angle="radian"/>
  <option gravity="0 0 -9.81"/>
  <default>
    <joint armature="0.05" damping="0.2"/>
  </default>
  <worldbody>
    <body name="base" pos="0 0 0.1">
      <inertial pos="0 0 0" mass="2.0" diaginertia="0.01 0.01 0.01"/>
      <joint name="yaw" type="hinge" axis="0 0 1" range="-2.5 2.5"/>
      <body name="upper" pos="0 0 0.1">
        <inertial pos="0.15 0 0" mass="1.5" diaginertia="0.002 0.012 0.012"/>
        <joint name="shoulder" type="hinge" axis="0 1 0" range="-2 2" armature="0.08"/>
        <body name="fore" pos="0.3 0 0">
          <inertial pos="0.12 0 0.01" quat="0.9961947 0 0.0871557 0" mass="0.8" diaginertia="0.001 0.005 0.005"/>
          <joint name="elbow" type="hinge" axis="0 1 0" range="-2.5 2.5"/>
          <body name="tool" pos="0.25 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m_yaw" joint="yaw" gear="100" ctrlrange="-0.4 0.4" ctrllimited="true"/>
    <motor name="m_shoulder" joint="shoulder" gear="100" ctrlrange="-0.6 0.6" ctrllimited="true"/>
    <motor name="m_elbow" joint="elbow" gear="50" ctrlrange="-0.5 0.5" ctrllimited="true"/>
  </actuator>
</mujoco>
