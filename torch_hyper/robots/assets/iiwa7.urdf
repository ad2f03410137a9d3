<?xml version="1.0"?>
<!--
  KUKA LBR iiwa 7 R800: kinematic model written for torch_hyper from the public datasheet facts
  (not derived from any other URDF file).

  Geometry (metres), all link frames parallel to the base frame at the zero configuration:
    axis 2 at 0.340 m above the base (datasheet: base to A2 = 340 mm),
    axis 4 at 0.740 m (A2 to A4 = 400 mm), axis 6 at 1.140 m (A4 to A6 = 400 mm),
    flange (iiwa_link_ee) at 1.266 m (A6 to flange = 126 mm).
  A1, A3, A5 and A7 are vertical and coincide with the base z axis at zero configuration; their
  frames sit at the midpoints of their segments (0.170, 0.540, 0.940, 1.203 m): any point on the
  axis gives the same kinematics, the midpoints only place the link frames along the arm.
  Axis directions (base frame, zero configuration), the usual iiwa sign convention:
    A1 +z, A2 +y, A3 +z, A4 -y, A5 +z, A6 +y, A7 +z.
  Joint limits (datasheet): A1, A3, A5 +-170 deg; A2, A4, A6 +-120 deg; A7 +-175 deg.
  Max joint speeds (datasheet): 98, 98, 100, 130, 140, 180, 180 deg/s.
  Max torques (datasheet): 176, 176, 110, 110, 110, 40, 40 N m.
  Angles are given in radians, speeds in rad/s, as the shortest decimals that round-trip in
  float64. Link frames stay parallel to the base at the zero configuration (unlike descriptions
  that rotate each link frame so that every joint turns about its local z); joint axes are
  therefore written directly as the base-frame directions above.
  Not the iiwa 14 R820 (360/420/400/126 mm).
-->
<robot name="iiwa7">
  <!--
    Inertial parameters (<inertial> elements only): from IFL-CAMP/iiwa_stack,
    iiwa_description/urdf/iiwa7.xacro (commit 44f9d13c1b444d5dc9fd3e43ba60b7d3b2ea2bbb,
    BSD 2-Clause licence, (c) 2016-2019 S. Virga, M. Esposito, TU Muenchen; (c) 2015 R. Krug,
    T. Stoyanov, Orebro University). That file rotates each link frame so that its joint turns
    about local z and places some frames elsewhere on the axis; its centres of mass and inertia
    tensors were therefore re-expressed in the link frames here (parallel to the base at zero
    configuration): c = R c_src + p_src - p, I = R I_src R^T, with (R, p_src) the source link
    frame's pose at zero configuration and p this file's link origin. Its kinematics agree with
    the datasheet geometry above (axes 2, 4, 6 at 0.34, 0.74, 1.14 m; flange at 1.266 m).
    Masses [kg], centres of mass [m] in the link frame, inertia about the centre of mass [kg m^2].
  -->
  <link name="iiwa_link_0">
    <inertial>
      <origin xyz="-0.1 0 0.07" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.06" iyz="0" izz="0.03"/>
    </inertial>
  </link>
  <link name="iiwa_link_1">
    <inertial>
      <origin xyz="0 -0.03 0.1" rpy="0 0 0"/>
      <mass value="3.4525"/>
      <inertia ixx="0.02183" ixy="0" ixz="0" iyy="0.007703" iyz="-0.003887" izz="0.02083"/>
    </inertial>
  </link>
  <link name="iiwa_link_2">
    <inertial>
      <origin xyz="-0.0003 0.042 0.059" rpy="0 0 0"/>
      <mass value="3.4821"/>
      <inertia ixx="0.02076" ixy="0.003626" ixz="0" iyy="0.00779" iyz="0" izz="0.02179"/>
    </inertial>
  </link>
  <link name="iiwa_link_3">
    <inertial>
      <origin xyz="0 0.03 0.14" rpy="0 0 0"/>
      <mass value="4.05623"/>
      <inertia ixx="0.03204" ixy="0" ixz="0" iyy="0.00972" iyz="0.006227" izz="0.03042"/>
    </inertial>
  </link>
  <link name="iiwa_link_4">
    <inertial>
      <origin xyz="0 -0.034 0.067" rpy="0 0 0"/>
      <mass value="3.4822"/>
      <inertia ixx="0.02178" ixy="0" ixz="0" iyy="0.007785" iyz="0.003625" izz="0.02075"/>
    </inertial>
  </link>
  <link name="iiwa_link_5">
    <inertial>
      <origin xyz="-0.0001 -0.021 0.086" rpy="0 0 0"/>
      <mass value="2.1633"/>
      <inertia ixx="0.01287" ixy="0" ixz="0" iyy="0.005708" iyz="0.003946" izz="0.01112"/>
    </inertial>
  </link>
  <link name="iiwa_link_6">
    <inertial>
      <origin xyz="0 -0.0603 0.0006" rpy="0 0 0"/>
      <mass value="2.3466"/>
      <inertia ixx="0.006509" ixy="0" ixz="0" iyy="0.004527" iyz="0.00031891" izz="0.006259"/>
    </inertial>
  </link>
  <link name="iiwa_link_7">
    <inertial>
      <origin xyz="0 0 0.038" rpy="0 0 0"/>
      <mass value="3.129"/>
      <inertia ixx="0.01464" ixy="0.0005912" ixz="0" iyy="0.01465" iyz="0" izz="0.002872"/>
    </inertial>
  </link>
  <link name="iiwa_link_ee"/>
  <joint name="iiwa_joint_1" type="revolute">
    <parent link="iiwa_link_0"/>
    <child link="iiwa_link_1"/>
    <origin xyz="0 0 0.170" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.710422666954443" effort="176"/>
  </joint>
  <joint name="iiwa_joint_2" type="revolute">
    <parent link="iiwa_link_1"/>
    <child link="iiwa_link_2"/>
    <origin xyz="0 0 0.170" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="1.710422666954443" effort="176"/>
  </joint>
  <joint name="iiwa_joint_3" type="revolute">
    <parent link="iiwa_link_2"/>
    <child link="iiwa_link_3"/>
    <origin xyz="0 0 0.200" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.7453292519943295" effort="110"/>
  </joint>
  <joint name="iiwa_joint_4" type="revolute">
    <parent link="iiwa_link_3"/>
    <child link="iiwa_link_4"/>
    <origin xyz="0 0 0.200" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="2.2689280275926285" effort="110"/>
  </joint>
  <joint name="iiwa_joint_5" type="revolute">
    <parent link="iiwa_link_4"/>
    <child link="iiwa_link_5"/>
    <origin xyz="0 0 0.200" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="2.443460952792061" effort="110"/>
  </joint>
  <joint name="iiwa_joint_6" type="revolute">
    <parent link="iiwa_link_5"/>
    <child link="iiwa_link_6"/>
    <origin xyz="0 0 0.200" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="3.141592653589793" effort="40"/>
  </joint>
  <joint name="iiwa_joint_7" type="revolute">
    <parent link="iiwa_link_6"/>
    <child link="iiwa_link_7"/>
    <origin xyz="0 0 0.063" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0543261909900767" upper="3.0543261909900767" velocity="3.141592653589793" effort="40"/>
  </joint>
  <joint name="iiwa_joint_ee" type="fixed">
    <parent link="iiwa_link_7"/>
    <child link="iiwa_link_ee"/>
    <origin xyz="0 0 0.063" rpy="0 0 0"/>
  </joint>
</robot>
