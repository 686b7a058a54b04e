<?xml version="1.0"?>
<!--
  Yaskawa Motoman HC10DT P (HC10DTP-B00, model 1-06VXCP10-B0*): kinematic model for medportd.

  Written from the joint table of ros-industrial/motoman (kinetic-devel, 433be15)
  motoman_hc10_support/urdf/hc10dtp_b00_macro.xacro, macro motoman_hc10dtp_b00, which
  adv4ncr/motoman_ROS2 hc10dt_b10_macro.xacro (d044ff1 on) repeats block for block.
  Joint values are the controller pulse counts divided by pulses/rad, no offsets: the axes
  below are Yaskawa's positive directions.

  No meshes and no inertias: medportd uses the chain for kinematics only.
  Frames: base_link (floor of the robot), base (Yaskawa ROBOT frame, 0.275 m up: the S/L axis
  height), link_1_s .. link_6_t, flange (x out of the flange), tool0 (z out of the tool plate).
-->
<robot name="motoman_hc10dtp">
  <link name="base_link"/>
  <link name="link_1_s"/>
  <link name="link_2_l"/>
  <link name="link_3_u"/>
  <link name="link_4_r"/>
  <link name="link_5_b"/>
  <link name="link_6_t"/>
  <link name="flange"/>
  <link name="tool0"/>
  <link name="base"/>

  <joint name="joint_1_s" type="revolute">
    <parent link="base_link"/>
    <child link="link_1_s"/>
    <origin xyz="0 0 0.275" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.66519" upper="3.66519" effort="368.48" velocity="2.26893"/>
  </joint>
  <joint name="joint_2_l" type="revolute">
    <parent link="link_1_s"/>
    <child link="link_2_l"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="414.54" velocity="2.26893"/>
  </joint>
  <joint name="joint_3_u" type="revolute">
    <parent link="link_2_l"/>
    <child link="link_3_u"/>
    <origin xyz="0 0 0.700" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-5.06145" upper="5.06145" effort="158.76" velocity="3.14159"/>
  </joint>
  <joint name="joint_4_r" type="revolute">
    <parent link="link_3_u"/>
    <child link="link_4_r"/>
    <origin xyz="0.500 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-3.66519" upper="3.66519" effort="41.16" velocity="3.14159"/>
  </joint>
  <joint name="joint_5_b" type="revolute">
    <parent link="link_4_r"/>
    <child link="link_5_b"/>
    <origin xyz="0 0.162 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="33.32" velocity="4.36332"/>
  </joint>
  <joint name="joint_6_t" type="revolute">
    <parent link="link_5_b"/>
    <child link="link_6_t"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-3.66519" upper="3.66519" effort="31.36" velocity="4.36332"/>
  </joint>

  <joint name="joint_6_t-flange" type="fixed">
    <parent link="link_6_t"/>
    <child link="flange"/>
    <origin xyz="0.170 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="3.141592653589793 -1.5707963267948966 0"/>
  </joint>
  <joint name="base_link-base" type="fixed">
    <parent link="base_link"/>
    <child link="base"/>
    <origin xyz="0 0 0.275" rpy="0 0 0"/>
  </joint>
</robot>
