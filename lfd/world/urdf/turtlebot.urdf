<?xml version="1.0"?>
<!-- A Turtlebot-2-like (Kobuki base) differential-drive robot for lfd.sim; our own model, SI units.
     base_link sits at wheel-axle height (0.035 m above the ground); x forward, y left, z up (ROS).
     Base radius 0.177 m, wheel radius 0.035 m, wheel separation 0.230 m. Two frictionless casters
     (front and back) keep the base level; the wheels carry the traction. Each wheel collides as a sphere of the
     wheel radius: a single contact point in the wheel's mid-plane makes the drive kinematics exact (a flat
     cylinder's edge contacts make odometry jitter by several per cent); it looks like a cylinder. -->
<robot name="turtlebot">
  <link name="base_link">
    <inertial>
      <!-- COM on the vertical axis so the base position pybullet reports is the robot's centre in x, y -->
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="6.0"/>
      <inertia ixx="0.119" ixy="0" ixz="0" iyy="0.119" iyz="0" izz="0.094"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.177" length="0.38"/></geometry>
      <material name="dark"><color rgba="0.2 0.2 0.2 1"/></material>
    </visual>
    <collision>
      <!-- body from 0.02 m to 0.40 m above the ground -->
      <origin xyz="0 0 0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.177" length="0.38"/></geometry>
    </collision>
  </link>

  <link name="wheel_left_link">
    <contact><lateral_friction value="1.0"/><rolling_friction value="0.0"/><spinning_friction value="0.0"/></contact>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="3.4e-5" ixy="0" ixz="0" iyy="3.4e-5" iyz="0" izz="6.1e-5"/>
    </inertial>
    <visual>
      <geometry><cylinder radius="0.035" length="0.02"/></geometry>
      <material name="black"><color rgba="0 0 0 1"/></material>
    </visual>
    <collision>
      <geometry><sphere radius="0.035"/></geometry>
    </collision>
  </link>
  <joint name="wheel_left_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_left_link"/>
    <!-- rotated so the joint axis is +y: a positive wheel speed rolls the robot forward -->
    <origin xyz="0 0.115 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="wheel_right_link">
    <contact><lateral_friction value="1.0"/><rolling_friction value="0.0"/><spinning_friction value="0.0"/></contact>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="3.4e-5" ixy="0" ixz="0" iyy="3.4e-5" iyz="0" izz="6.1e-5"/>
    </inertial>
    <visual>
      <geometry><cylinder radius="0.035" length="0.02"/></geometry>
      <material name="black"><color rgba="0 0 0 1"/></material>
    </visual>
    <collision>
      <geometry><sphere radius="0.035"/></geometry>
    </collision>
  </link>
  <joint name="wheel_right_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_right_link"/>
    <origin xyz="0 -0.115 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="caster_front_link">
    <contact><lateral_friction value="0.0"/><rolling_friction value="0.0"/><spinning_friction value="0.0"/></contact>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/>
    </inertial>
    <collision><geometry><sphere radius="0.015"/></geometry></collision>
  </link>
  <joint name="caster_front_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster_front_link"/>
    <origin xyz="0.13 0 -0.02" rpy="0 0 0"/>
  </joint>

  <link name="caster_back_link">
    <contact><lateral_friction value="0.0"/><rolling_friction value="0.0"/><spinning_friction value="0.0"/></contact>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/>
    </inertial>
    <collision><geometry><sphere radius="0.015"/></geometry></collision>
  </link>
  <joint name="caster_back_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster_back_link"/>
    <origin xyz="-0.13 0 -0.02" rpy="0 0 0"/>
  </joint>

  <link name="camera_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.06 0.28 0.04"/></geometry>
      <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>
    </visual>
  </link>
  <joint name="camera_joint" type="fixed">
    <parent link="base_link"/>
    <child link="camera_link"/>
    <!-- the depth sensor, 0.3 m above the ground (lfd.maps.Sensor.height) -->
    <origin xyz="0 0 0.265" rpy="0 0 0"/>
  </joint>
</robot>
