<?xml version="1.0"?>
<!-- A planar five-bar in the XZ plane: two motors 0.3 m apart on the X axis, two
     0.25 m cranks, two 0.35 m distal links whose tips meet at the end effector.
     URDF holds only trees, so the loop is cut at the tip: the right distal link
     ends in a frame (right_tip) that the closures file pins to left_tip.
     Revolute axes are -Y, so angles turn +X toward +Z. Units: m, kg, kg m^2. -->
<robot name="five_bar">
  <link name="world"/>

  <link name="left_crank">
    <inertial><origin xyz="0.125 0 0"/><mass value="1.0"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="5.2e-3" iyz="0" izz="5.2e-3"/></inertial>
    <visual><origin xyz="0.125 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.01" length="0.25"/></geometry></visual>
  </link>
  <joint name="left_motor" type="revolute">
    <parent link="world"/><child link="left_crank"/>
    <origin xyz="-0.15 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-6.3" upper="6.3" effort="50" velocity="20"/>
  </joint>

  <link name="left_distal">
    <inertial><origin xyz="0.175 0 0"/><mass value="1.5"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1.53e-2" iyz="0" izz="1.53e-2"/></inertial>
    <visual><origin xyz="0.175 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.01" length="0.35"/></geometry></visual>
  </link>
  <joint name="left_elbow" type="revolute">
    <parent link="left_crank"/><child link="left_distal"/>
    <origin xyz="0.25 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-6.3" upper="6.3" effort="0" velocity="20"/>
  </joint>
  <link name="left_tip"/>
  <joint name="left_tip_fixed" type="fixed">
    <parent link="left_distal"/><child link="left_tip"/><origin xyz="0.35 0 0"/>
  </joint>

  <link name="right_crank">
    <inertial><origin xyz="0.125 0 0"/><mass value="1.0"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="5.2e-3" iyz="0" izz="5.2e-3"/></inertial>
    <visual><origin xyz="0.125 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.01" length="0.25"/></geometry></visual>
  </link>
  <joint name="right_motor" type="revolute">
    <parent link="world"/><child link="right_crank"/>
    <origin xyz="0.15 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-6.3" upper="6.3" effort="50" velocity="20"/>
  </joint>

  <link name="right_distal">
    <inertial><origin xyz="0.175 0 0"/><mass value="1.5"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1.53e-2" iyz="0" izz="1.53e-2"/></inertial>
    <visual><origin xyz="0.175 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.01" length="0.35"/></geometry></visual>
  </link>
  <joint name="right_elbow" type="revolute">
    <parent link="right_crank"/><child link="right_distal"/>
    <origin xyz="0.25 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-6.3" upper="6.3" effort="0" velocity="20"/>
  </joint>
  <link name="right_tip"/>
  <joint name="right_tip_fixed" type="fixed">
    <parent link="right_distal"/><child link="right_tip"/><origin xyz="0.35 0 0"/>
  </joint>
</robot>
