<?xml version="1.0"?>
<!--
  The paper's planar two-link arm (Table II), as momsafe_cli/robot/arm.py's TABLE_II:
  l1 = 0.160 m, l2 = 0.210 m, m1 = 1.580 kg, m2 = 0.970 kg, point masses at the distal end of
  each link (r_i = l_i, no rotational inertia: a decision of docs/model.md §3).

  Frames (docs/model.md §10.2): both joint axes are +z, so the arm moves in the x-y plane;
  theta1 is measured from +x, theta2 relative to link 1, as in arm.py.  A URDF states no
  gravity: the robot registry gives this arm gravity along -y (9.807 m/s^2, arm.py's g), the
  vertical plane of the paper; other URDF arms get -z.  The joints are continuous: the paper's
  arm has no joint limits.  The link named "tool" is the end effector (the controller's point).

  Source: written for momsafe from the paper's Table II.  Licence: MIT (momsafe's).
-->
<robot name="paper_2r">
  <link name="base"/>
  <joint name="joint1" type="continuous">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.160 0 0" rpy="0 0 0"/>
      <mass value="1.580"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.160 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.210 0 0" rpy="0 0 0"/>
      <mass value="0.970"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="link2"/>
    <child link="tool"/>
    <origin xyz="0.210 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
