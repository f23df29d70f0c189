<!-- An SO-100-like arm written for vla0-data: five revolute joints and a one-jaw gripper with
     LeRobot's SO-100/101 joint names and similar ranges (radians), primitive geoms only, position
     actuators named after their joints, a table with a cube to pick, a bowl-like target pad and a
     front camera. Gravity is compensated on the arm bodies, as the servos of the real arm hold
     their pose, so joint tracking is limited by the position gains alone. -->
<mujoco model="vla0_so_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
  </visual>
  <default>
    <joint damping="0.8" armature="0.01" frictionloss="0.01"/>
    <position kp="30" kv="1.2"/>
    <geom contype="1" conaffinity="1" friction="1.2 0.02 0.001" solref="0.004 1"/>
    <default class="link">
      <geom type="capsule" size="0.018" rgba="0.95 0.55 0.15 1" mass="0.08"/>
    </default>
    <default class="jaw">
      <geom type="box" rgba="0.2 0.2 0.22 1" mass="0.02" friction="2.0 0.05 0.001"/>
    </default>
  </default>
  <asset>
    <texture name="wood" type="2d" builtin="checker" width="256" height="256" rgb1="0.55 0.42 0.3" rgb2="0.5 0.38 0.27"/>
    <material name="table" texture="wood" texrepeat="6 6" reflectance="0"/>
  </asset>
  <worldbody>
    <light pos="0.2 -0.3 1.2" dir="-0.1 0.2 -1" diffuse="0.7 0.7 0.7" castshadow="false"/>
    <geom name="table" type="plane" size="0.6 0.6 0.01" material="table"/>
    <camera name="front" pos="0.62 0.0 0.42" xyaxes="0 1 0 -0.55 0 0.835" fovy="55"/>
    <camera name="top" pos="0.2 0 0.8" xyaxes="0 1 0 -1 0 0" fovy="60"/>
    <geom name="target" type="cylinder" pos="0.2 0.14 0.001" size="0.04 0.001" rgba="0.2 0.5 0.9 1" contype="0" conaffinity="0"/>
    <body name="cube" pos="0.22 -0.1 0.015">
      <freejoint name="cube"/>
      <geom name="cube" type="box" size="0.015 0.015 0.015" mass="0.03" rgba="0.85 0.15 0.2 1"/>
    </body>
    <body name="base" pos="0 0 0">
      <geom type="cylinder" size="0.05 0.02" pos="0 0 0.02" rgba="0.25 0.25 0.28 1" mass="0.5"/>
      <body name="pan" pos="0 0 0.04" gravcomp="1">
        <joint name="shoulder_pan" axis="0 0 1" range="-1.92 1.92"/>
        <geom type="box" size="0.03 0.03 0.02" pos="0 0 0.02" rgba="0.95 0.55 0.15 1" mass="0.1"/>
        <body name="upper_arm" pos="0 0 0.05" gravcomp="1">
          <joint name="shoulder_lift" axis="0 1 0" range="-1.75 1.75"/>
          <geom class="link" fromto="0 0 0 0 0 0.116"/>
          <body name="lower_arm" pos="0 0 0.116" gravcomp="1">
            <joint name="elbow_flex" axis="0 1 0" range="-1.69 1.69"/>
            <geom class="link" fromto="0 0 0 0.135 0 0"/>
            <body name="wrist" pos="0.135 0 0" gravcomp="1">
              <joint name="wrist_flex" axis="0 1 0" range="-1.66 1.66"/>
              <geom class="link" fromto="0 0 0 0.04 0 0" size="0.016"/>
              <body name="hand" pos="0.04 0 0" gravcomp="1">
                <joint name="wrist_roll" axis="1 0 0" range="-2.74 2.84"/>
                <geom type="box" size="0.015 0.022 0.012" pos="0.012 0 0" rgba="0.25 0.25 0.28 1" mass="0.05"/>
                <geom class="jaw" size="0.03 0.004 0.01" pos="0.055 -0.02 0"/>
                <site name="ee" pos="0.07 0 0" size="0.004" rgba="0 1 0 1" group="3"/>
                <body name="jaw" pos="0.027 0.012 0" gravcomp="1">
                  <joint name="gripper" axis="0 0 1" range="-0.17 1.75"/>
                  <geom class="jaw" size="0.028 0.004 0.01" pos="0.028 0 0"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="hand" body2="jaw"/>
    <exclude body1="base" body2="pan"/>
  </contact>
  <actuator>
    <position name="shoulder_pan" joint="shoulder_pan" ctrlrange="-1.92 1.92" kp="40" kv="1.5"/>
    <position name="shoulder_lift" joint="shoulder_lift" ctrlrange="-1.75 1.75" kp="40" kv="1.5"/>
    <position name="elbow_flex" joint="elbow_flex" ctrlrange="-1.69 1.69"/>
    <position name="wrist_flex" joint="wrist_flex" ctrlrange="-1.66 1.66"/>
    <position name="wrist_roll" joint="wrist_roll" ctrlrange="-2.74 2.84" kp="10" kv="0.3"/>
    <position name="gripper" joint="gripper" ctrlrange="-0.17 1.75" kp="8" kv="0.2"/>
  </actuator>
</mujoco>
