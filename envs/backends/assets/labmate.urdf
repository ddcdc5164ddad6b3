<?xml version="1.0"?>
<!-- A Labmate-like base (TRC LABMATE, thesis section 1.6): 0.76 m square body, two driven
     wheels on one axle through the centre, a caster in front and one behind, and a mast with
     the camera.  The base frame is on the axle, 0.10 m above the floor.  Visuals are boxes
     only (TinyRenderer pays for every triangle); the camera never sees the robot. -->
<robot name="labmate">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0.10"/>
      <mass value="60.0"/>
      <inertia ixx="3.34" ixy="0" ixz="0" iyy="3.34" iyz="0" izz="5.78"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.10"/>
      <geometry><box size="0.76 0.76 0.30"/></geometry>
      <material name="body"><color rgba="0.55 0.56 0.60 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0.10"/>
      <geometry><box size="0.76 0.76 0.30"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.05 0 0.75"/>
      <geometry><box size="0.05 0.05 1.0"/></geometry>
      <material name="mast"><color rgba="0.2 0.2 0.2 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.10 0 1.22"/>
      <geometry><box size="0.10 0.08 0.08"/></geometry>
      <material name="camera"><color rgba="0.1 0.1 0.1 1"/></material>
    </visual>
  </link>

  <link name="wheel_left">
    <inertial><mass value="1.5"/><inertia ixx="0.004" ixy="0" ixz="0" iyy="0.0075" iyz="0" izz="0.004"/></inertial>
    <collision><origin rpy="1.5707963 0 0"/><geometry><cylinder radius="0.10" length="0.05"/></geometry></collision>
  </link>
  <joint name="left_wheel" type="continuous">
    <parent link="base"/><child link="wheel_left"/>
    <origin xyz="0 0.30 0"/><axis xyz="0 1 0"/>
  </joint>

  <link name="wheel_right">
    <inertial><mass value="1.5"/><inertia ixx="0.004" ixy="0" ixz="0" iyy="0.0075" iyz="0" izz="0.004"/></inertial>
    <collision><origin rpy="1.5707963 0 0"/><geometry><cylinder radius="0.10" length="0.05"/></geometry></collision>
  </link>
  <joint name="right_wheel" type="continuous">
    <parent link="base"/><child link="wheel_right"/>
    <origin xyz="0 -0.30 0"/><axis xyz="0 1 0"/>
  </joint>

  <link name="caster_front">
    <inertial><mass value="0.5"/><inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.0005"/></inertial>
    <collision><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <joint name="caster_front_mount" type="fixed">
    <parent link="base"/><child link="caster_front"/><origin xyz="0.30 0 -0.05"/>
  </joint>
  <link name="caster_back">
    <inertial><mass value="0.5"/><inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.0005"/></inertial>
    <collision><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <joint name="caster_back_mount" type="fixed">
    <parent link="base"/><child link="caster_back"/><origin xyz="-0.30 0 -0.05"/>
  </joint>
</robot>
