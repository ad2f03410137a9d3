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
  <link name="iiwa_link_0"/>
  <link name="iiwa_link_1"/>
  <link name="iiwa_link_2"/>
  <link name="iiwa_link_3"/>
  <link name="iiwa_link_4"/>
  <link name="iiwa_link_5"/>
  <link name="iiwa_link_6"/>
  <link name="iiwa_link_7"/>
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
