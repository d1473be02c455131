<?xml version="1.0"?>
<package format="2">
  <name>ptm_drake_models</name>
  <version>0.1.0</version>
  <description>
    Robot and scene models of ptm-drake: ddr_arm.urdf (a differential-drive
    base with a 6-DOF arm, planar-joint base) and scene_paper2d.urdf (the
    paper's 50 x 30 static map). Refer to them as package://ptm_drake_models/...
  </description>
  <maintainer email="noreply@example.com">ptm-drake</maintainer>
  <license>BSD-3-Clause</license>
</package>
