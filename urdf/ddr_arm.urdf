<?xml version="1.0"?>
<!--
  ddr_arm: a differential-drive mobile base carrying a 6-DOF revolute arm.
  Part of the ptm_drake_models package (package://ptm_drake_models/ddr_arm.urdf).

  Base: the frame base_link sits on the ground, midway between the two drive
  wheels (the base's centre of rotation). Its pose in the plane (x, y, theta)
  is one Drake planar joint to the world (<drake:joint type="planar">); the
  two drive wheels spin on continuous joints with motors (transmissions
  left_wheel_motor, right_wheel_motor, declared before the arm's, so they are
  actuators 0 and 1); two ball casters are welded to the chassis. The
  non-holonomic rolling constraint is not a joint: the simulation applies
  wheel-ground traction forces (systems/ddr_drive.py, docs/robot.md).
  Positions: 3 (planar) + 2 (wheels) + 6 (arm) = 11.
    chassis  box 0.60 x 0.40 x 0.20 m, 20 kg, centre (-0.10, 0, 0.15)
    wheels   cylinders r 0.10 m, width 0.05 m, 1.0 kg, at y = +-0.225 (track 0.45 m)
    casters  spheres r 0.05 m, 0.3 kg, at (-0.32, 0, 0.05) and (0.15, 0, 0.05)
  Footprint seen from above: x in [-0.40, 0.20], y in [-0.25, 0.25]
  (largest inscribed disc about base_link: r 0.20 m; circumscribed: 0.447 m).

  Arm: six revolute joints (z, y, y, y, z, y, as a UR-style arm) on top of
  the chassis at (-0.05, 0, 0.25); reach from the shoulder about 0.9 m;
  6.3 kg in all (robot total 28.9 kg). Inertias are those of the solid collision
  primitives (tests/test_robot_model.py checks each against Drake's CalcSpatialInertia).
  Tool frame: link tool0, 0.10 m beyond the last joint along its z axis.
  Geometry is simple boxes, cylinders and spheres; visual = collision.
-->
<robot name="ddr_arm" xmlns:drake="http://drake.mit.edu">
  <material name="grey"><color rgba="0.55 0.57 0.60 1"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.17 1"/></material>
  <material name="orange"><color rgba="0.95 0.55 0.15 1"/></material>
  <material name="blue"><color rgba="0.20 0.40 0.80 1"/></material>

  <!-- Mobile base: chassis; driven wheels and ball casters below. -->
  <link name="base_link">
    <inertial>
      <origin xyz="-0.1 0 0.15" rpy="0 0 0"/>
      <mass value="20"/>
      <inertia ixx="0.333333" ixy="0" ixz="0" iyy="0.666667" iyz="0" izz="0.866667"/>
    </inertial>
    <visual>
      <origin xyz="-0.1 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.6 0.4 0.2"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="-0.1 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.6 0.4 0.2"/></geometry>
    </collision>
  </link>

  <!-- The base's pose in the plane: x, y, theta about the world z axis. -->
  <drake:joint name="base_planar" type="planar">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </drake:joint>

  <link name="left_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.00270833" ixy="0" ixz="0" iyy="0.00270833" iyz="0" izz="0.005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.1" length="0.05"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.1" length="0.05"/></geometry>
    </collision>
  </link>
  <!-- Driven wheel: spins about the axle (base y axis); positive spin drives the base forward. -->
  <joint name="left_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="left_wheel"/>
    <origin xyz="0 0.225 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" velocity="25"/>
    <dynamics damping="0.01"/>
  </joint>
  <transmission type="SimpleTransmission" name="left_wheel_transmission">
    <joint name="left_wheel_joint"/>
    <actuator name="left_wheel_motor"/>
  </transmission>

  <link name="right_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.00270833" ixy="0" ixz="0" iyy="0.00270833" iyz="0" izz="0.005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.1" length="0.05"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.1" length="0.05"/></geometry>
    </collision>
  </link>
  <!-- Driven wheel: spins about the axle (base y axis); positive spin drives the base forward. -->
  <joint name="right_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="right_wheel"/>
    <origin xyz="0 -0.225 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" velocity="25"/>
    <dynamics damping="0.01"/>
  </joint>
  <transmission type="SimpleTransmission" name="right_wheel_transmission">
    <joint name="right_wheel_joint"/>
    <actuator name="right_wheel_motor"/>
  </transmission>

  <!-- Ball casters (passive, frictionless support: a ball caster has no swivel to model). -->
  <link name="caster_rear">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0003"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <joint name="caster_rear_mount" type="fixed">
    <parent link="base_link"/>
    <child link="caster_rear"/>
    <origin xyz="-0.32 0 0.05" rpy="0 0 0"/>
  </joint>

  <link name="caster_front">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0003"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <joint name="caster_front_mount" type="fixed">
    <parent link="base_link"/>
    <child link="caster_front"/>
    <origin xyz="0.15 0 0.05" rpy="0 0 0"/>
  </joint>

  <!-- 6-DOF arm. Limits: position (rad), effort (N m), velocity (rad/s). -->
  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="1.8"/>
      <inertia ixx="0.00312" ixy="0" ixz="0" iyy="0.00312" iyz="0" izz="0.00324"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1"/></geometry>
    </collision>
  </link>
  <joint name="shoulder_pan" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="-0.05 0 0.25" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" effort="56" velocity="3.14"/>
    <dynamics damping="0.1"/>
  </joint>
  <transmission type="SimpleTransmission" name="shoulder_pan_transmission">
    <joint name="shoulder_pan"/>
    <actuator name="shoulder_pan_motor"/>
  </transmission>

  <link name="upper_arm_link">
    <inertial>
      <origin xyz="0 0 0.175" rpy="0 0 0"/>
      <mass value="2"/>
      <inertia ixx="0.0214292" ixy="0" ixz="0" iyy="0.0214292" iyz="0" izz="0.002025"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.35"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.35"/></geometry>
    </collision>
  </link>
  <joint name="shoulder_lift" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0.10" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0000" upper="2.0000" effort="56" velocity="3.14"/>
    <dynamics damping="0.1"/>
  </joint>
  <transmission type="SimpleTransmission" name="shoulder_lift_transmission">
    <joint name="shoulder_lift"/>
    <actuator name="shoulder_lift_motor"/>
  </transmission>

  <link name="forearm_link">
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.00948" ixy="0" ixz="0" iyy="0.00948" iyz="0" izz="0.00096"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.3"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.3"/></geometry>
    </collision>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="0 0 0.35" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8000" upper="2.8000" effort="28" velocity="3.14"/>
    <dynamics damping="0.1"/>
  </joint>
  <transmission type="SimpleTransmission" name="elbow_transmission">
    <joint name="elbow"/>
    <actuator name="elbow_motor"/>
  </transmission>

  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000419792" ixy="0" ixz="0" iyy="0.000419792" iyz="0" izz="0.00030625"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.08"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.08"/></geometry>
    </collision>
  </link>
  <joint name="wrist_1" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="0 0 0.30" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" effort="12" velocity="6.28"/>
    <dynamics damping="0.1"/>
  </joint>
  <transmission type="SimpleTransmission" name="wrist_1_transmission">
    <joint name="wrist_1"/>
    <actuator name="wrist_1_motor"/>
  </transmission>

  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000419792" ixy="0" ixz="0" iyy="0.000419792" iyz="0" izz="0.00030625"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.08"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.08"/></geometry>
    </collision>
  </link>
  <joint name="wrist_2" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" effort="12" velocity="6.28"/>
    <dynamics damping="0.1"/>
  </joint>
  <transmission type="SimpleTransmission" name="wrist_2_transmission">
    <joint name="wrist_2"/>
    <actuator name="wrist_2_motor"/>
  </transmission>

  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.00025" ixy="0" ixz="0" iyy="0.00025" iyz="0" izz="0.00032"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><box size="0.08 0.08 0.06"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><box size="0.08 0.08 0.06"/></geometry>
    </collision>
  </link>
  <joint name="wrist_3" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" effort="12" velocity="6.28"/>
    <dynamics damping="0.1"/>
  </joint>
  <transmission type="SimpleTransmission" name="wrist_3_transmission">
    <joint name="wrist_3"/>
    <actuator name="wrist_3_motor"/>
  </transmission>

  <!-- Tool frame: a massless link welded to the last arm link. -->
  <link name="tool0"/>
  <joint name="tool0_mount" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.10" rpy="0 0 0"/>
  </joint>
</robot>
