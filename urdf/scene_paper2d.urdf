<?xml version="1.0"?>
<!--
  scene_paper2d: the paper's 50 x 30 static map (ptm_drake/scenarios/paper-2d.yaml)
  as anchored collision geometry for ddr_arm. Each obstacle of the scenario is
  one link, in the scenario's order: four boundary walls, four rectangles
  (boxes) and five circles (vertical cylinders), all 1.0 m tall standing on
  z = 0. The root link "map" carries no geometry; its frame is the scenario's
  origin and is welded to the world by the code that loads the scene
  (systems/collision.py). The scenario's safe_distance (0.5, for a point
  robot) is not part of the geometry: the robot's own shape replaces it.
  There is deliberately no floor: the wheels touch z = 0.
-->
<robot name="scene_paper2d">
  <material name="obstacle"><color rgba="0.45 0.30 0.25 1"/></material>
  <material name="wall"><color rgba="0.30 0.30 0.32 1"/></material>
  <link name="map"/>

  <!-- box [0, 0] - [1, 30] -->
  <link name="wall_left">
    <visual><origin xyz="0 0 0.5"/><geometry><box size="1 30 1"/></geometry><material name="wall"/></visual>
    <collision><origin xyz="0 0 0.5"/><geometry><box size="1 30 1"/></geometry></collision>
  </link>
  <joint name="wall_left_anchor" type="fixed">
    <parent link="map"/><child link="wall_left"/><origin xyz="0.5 15 0"/>
  </joint>

  <!-- box [0, 30] - [50, 31] -->
  <link name="wall_top">
    <visual><origin xyz="0 0 0.5"/><geometry><box size="50 1 1"/></geometry><material name="wall"/></visual>
    <collision><origin xyz="0 0 0.5"/><geometry><box size="50 1 1"/></geometry></collision>
  </link>
  <joint name="wall_top_anchor" type="fixed">
    <parent link="map"/><child link="wall_top"/><origin xyz="25 30.5 0"/>
  </joint>

  <!-- box [1, 0] - [51, 1] -->
  <link name="wall_bottom">
    <visual><origin xyz="0 0 0.5"/><geometry><box size="50 1 1"/></geometry><material name="wall"/></visual>
    <collision><origin xyz="0 0 0.5"/><geometry><box size="50 1 1"/></geometry></collision>
  </link>
  <joint name="wall_bottom_anchor" type="fixed">
    <parent link="map"/><child link="wall_bottom"/><origin xyz="26 0.5 0"/>
  </joint>

  <!-- box [50, 1] - [51, 31] -->
  <link name="wall_right">
    <visual><origin xyz="0 0 0.5"/><geometry><box size="1 30 1"/></geometry><material name="wall"/></visual>
    <collision><origin xyz="0 0 0.5"/><geometry><box size="1 30 1"/></geometry></collision>
  </link>
  <joint name="wall_right_anchor" type="fixed">
    <parent link="map"/><child link="wall_right"/><origin xyz="50.5 16 0"/>
  </joint>

  <!-- box [14, 12] - [22, 14] -->
  <link name="box_1">
    <visual><origin xyz="0 0 0.5"/><geometry><box size="8 2 1"/></geometry><material name="obstacle"/></visual>
    <collision><origin xyz="0 0 0.5"/><geometry><box size="8 2 1"/></geometry></collision>
  </link>
  <joint name="box_1_anchor" type="fixed">
    <parent link="map"/><child link="box_1"/><origin xyz="18 13 0"/>
  </joint>

  <!-- box [18, 22] - [26, 25] -->
  <link name="box_2">
    <visual><origin xyz="0 0 0.5"/><geometry><box size="8 3 1"/></geometry><material name="obstacle"/></visual>
    <collision><origin xyz="0 0 0.5"/><geometry><box size="8 3 1"/></geometry></collision>
  </link>
  <joint name="box_2_anchor" type="fixed">
    <parent link="map"/><child link="box_2"/><origin xyz="22 23.5 0"/>
  </joint>

  <!-- box [26, 7] - [28, 19] -->
  <link name="box_3">
    <visual><origin xyz="0 0 0.5"/><geometry><box size="2 12 1"/></geometry><material name="obstacle"/></visual>
    <collision><origin xyz="0 0 0.5"/><geometry><box size="2 12 1"/></geometry></collision>
  </link>
  <joint name="box_3_anchor" type="fixed">
    <parent link="map"/><child link="box_3"/><origin xyz="27 13 0"/>
  </joint>

  <!-- box [32, 14] - [42, 16] -->
  <link name="box_4">
    <visual><origin xyz="0 0 0.5"/><geometry><box size="10 2 1"/></geometry><material name="obstacle"/></visual>
    <collision><origin xyz="0 0 0.5"/><geometry><box size="10 2 1"/></geometry></collision>
  </link>
  <joint name="box_4_anchor" type="fixed">
    <parent link="map"/><child link="box_4"/><origin xyz="37 15 0"/>
  </joint>

  <!-- circle centre (7, 12) radius 3 -->
  <link name="circle_1">
    <visual><origin xyz="0 0 0.5"/><geometry><cylinder radius="3" length="1"/></geometry><material name="obstacle"/></visual>
    <collision><origin xyz="0 0 0.5"/><geometry><cylinder radius="3" length="1"/></geometry></collision>
  </link>
  <joint name="circle_1_anchor" type="fixed">
    <parent link="map"/><child link="circle_1"/><origin xyz="7 12 0"/>
  </joint>

  <!-- circle centre (46, 20) radius 2 -->
  <link name="circle_2">
    <visual><origin xyz="0 0 0.5"/><geometry><cylinder radius="2" length="1"/></geometry><material name="obstacle"/></visual>
    <collision><origin xyz="0 0 0.5"/><geometry><cylinder radius="2" length="1"/></geometry></collision>
  </link>
  <joint name="circle_2_anchor" type="fixed">
    <parent link="map"/><child link="circle_2"/><origin xyz="46 20 0"/>
  </joint>

  <!-- circle centre (15, 5) radius 2 -->
  <link name="circle_3">
    <visual><origin xyz="0 0 0.5"/><geometry><cylinder radius="2" length="1"/></geometry><material name="obstacle"/></visual>
    <collision><origin xyz="0 0 0.5"/><geometry><cylinder radius="2" length="1"/></geometry></collision>
  </link>
  <joint name="circle_3_anchor" type="fixed">
    <parent link="map"/><child link="circle_3"/><origin xyz="15 5 0"/>
  </joint>

  <!-- circle centre (37, 7) radius 3 -->
  <link name="circle_4">
    <visual><origin xyz="0 0 0.5"/><geometry><cylinder radius="3" length="1"/></geometry><material name="obstacle"/></visual>
    <collision><origin xyz="0 0 0.5"/><geometry><cylinder radius="3" length="1"/></geometry></collision>
  </link>
  <joint name="circle_4_anchor" type="fixed">
    <parent link="map"/><child link="circle_4"/><origin xyz="37 7 0"/>
  </joint>

  <!-- circle centre (37, 23) radius 3 -->
  <link name="circle_5">
    <visual><origin xyz="0 0 0.5"/><geometry><cylinder radius="3" length="1"/></geometry><material name="obstacle"/></visual>
    <collision><origin xyz="0 0 0.5"/><geometry><cylinder radius="3" length="1"/></geometry></collision>
  </link>
  <joint name="circle_5_anchor" type="fixed">
    <parent link="map"/><child link="circle_5"/><origin xyz="37 23 0"/>
  </joint>
</robot>
