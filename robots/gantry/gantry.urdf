<?xml version="1.0"?>
<!-- A 6-DoF gantry robot written for cstr: a portal (bridge) travels along x over a
     3.4 x 2.4 m table (stroke 3 m), a carriage travels along y on the bridge (stroke 2 m),
     a vertical ram moves down (stroke 1 m), and a 3-axis wrist (z, y, z) carries the flange.
     The world frame is the centre of the table top, z up. At the zero configuration the
     flange is 1.22 m above the table at x = 0.3, y = 0, its z axis pointing down.
     Collision and visual geometry are boxes and cylinders. Masses are rough estimates. -->
<robot name="gantry">
  <link name="gantry_base">
    <visual><origin xyz="0 0 -0.05"/><geometry><box size="3.4 2.4 0.1"/></geometry></visual>
    <visual><origin xyz="0 1.35 -0.05"/><geometry><box size="3.8 0.2 0.1"/></geometry></visual>
    <visual><origin xyz="0 -1.35 -0.05"/><geometry><box size="3.8 0.2 0.1"/></geometry></visual>
    <collision><origin xyz="0 0 -0.05"/><geometry><box size="3.4 2.4 0.1"/></geometry></collision>
    <collision><origin xyz="0 1.35 -0.05"/><geometry><box size="3.8 0.2 0.1"/></geometry></collision>
    <collision><origin xyz="0 -1.35 -0.05"/><geometry><box size="3.8 0.2 0.1"/></geometry></collision>
  </link>
  <link name="gantry_bridge">
    <inertial><origin xyz="0 0 1.3"/><mass value="150"/><inertia ixx="80" ixy="0" ixz="0" iyy="60" iyz="0" izz="80"/></inertial>
    <visual><origin xyz="0 0 1.9"/><geometry><box size="0.25 2.9 0.2"/></geometry></visual>
    <visual><origin xyz="0 1.35 0.95"/><geometry><box size="0.2 0.15 1.9"/></geometry></visual>
    <visual><origin xyz="0 -1.35 0.95"/><geometry><box size="0.2 0.15 1.9"/></geometry></visual>
    <collision><origin xyz="0 0 1.9"/><geometry><box size="0.25 2.9 0.2"/></geometry></collision>
    <collision><origin xyz="0 1.35 0.95"/><geometry><box size="0.2 0.15 1.9"/></geometry></collision>
    <collision><origin xyz="0 -1.35 0.95"/><geometry><box size="0.2 0.15 1.9"/></geometry></collision>
  </link>
  <joint name="gantry_x" type="prismatic">
    <parent link="gantry_base"/><child link="gantry_bridge"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1.5" upper="1.5" velocity="1.0" effort="2000"/>
  </joint>
  <link name="gantry_carriage">
    <inertial><origin xyz="0 0 1.9"/><mass value="40"/><inertia ixx="0.6" ixy="0" ixz="0" iyy="0.6" iyz="0" izz="0.6"/></inertial>
    <visual><origin xyz="0 0 1.9"/><geometry><box size="0.35 0.3 0.3"/></geometry></visual>
    <collision><origin xyz="0 0 1.9"/><geometry><box size="0.35 0.3 0.3"/></geometry></collision>
  </link>
  <joint name="gantry_y" type="prismatic">
    <parent link="gantry_bridge"/><child link="gantry_carriage"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.0" upper="1.0" velocity="1.0" effort="1000"/>
  </joint>
  <link name="gantry_ram">
    <inertial><origin xyz="0 0 0.8"/><mass value="20"/><inertia ixx="2.4" ixy="0" ixz="0" iyy="2.4" iyz="0" izz="0.05"/></inertial>
    <visual><origin xyz="0 0 0.8"/><geometry><box size="0.12 0.12 1.6"/></geometry></visual>
    <collision><origin xyz="0 0 0.8"/><geometry><box size="0.12 0.12 1.6"/></geometry></collision>
  </link>
  <joint name="gantry_z" type="prismatic">
    <parent link="gantry_carriage"/><child link="gantry_ram"/>
    <origin xyz="0 0 1.5" rpy="0 0 0"/><axis xyz="0 0 -1"/>
    <limit lower="0.0" upper="1.0" velocity="0.5" effort="1000"/>
  </joint>
  <link name="gantry_wrist_1">
    <inertial><origin xyz="0 0 -0.06"/><mass value="3"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.006"/></inertial>
    <visual><origin xyz="0 0 -0.06"/><geometry><cylinder radius="0.06" length="0.12"/></geometry></visual>
    <collision><origin xyz="0 0 -0.06"/><geometry><cylinder radius="0.06" length="0.12"/></geometry></collision>
  </link>
  <joint name="gantry_a" type="revolute">
    <parent link="gantry_ram"/><child link="gantry_wrist_1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14159265359" upper="3.14159265359" velocity="3.0" effort="100"/>
  </joint>
  <link name="gantry_wrist_2">
    <inertial><origin xyz="0 0 -0.05"/><mass value="2"/><inertia ixx="0.006" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.003"/></inertial>
    <visual><origin xyz="0 0 0" rpy="1.57079632679 0 0"/><geometry><cylinder radius="0.055" length="0.13"/></geometry></visual>
    <visual><origin xyz="0 0 -0.05"/><geometry><cylinder radius="0.045" length="0.1"/></geometry></visual>
    <collision><origin xyz="0 0 0" rpy="1.57079632679 0 0"/><geometry><cylinder radius="0.055" length="0.13"/></geometry></collision>
    <collision><origin xyz="0 0 -0.05"/><geometry><cylinder radius="0.045" length="0.1"/></geometry></collision>
  </link>
  <joint name="gantry_b" type="revolute">
    <parent link="gantry_wrist_1"/><child link="gantry_wrist_2"/>
    <origin xyz="0 0 -0.12" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.0943951024" upper="2.0943951024" velocity="3.0" effort="60"/>
  </joint>
  <link name="gantry_wrist_3">
    <inertial><origin xyz="0 0 -0.03"/><mass value="1"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial>
    <visual><origin xyz="0 0 -0.03"/><geometry><cylinder radius="0.04" length="0.06"/></geometry></visual>
    <collision><origin xyz="0 0 -0.03"/><geometry><cylinder radius="0.04" length="0.06"/></geometry></collision>
  </link>
  <joint name="gantry_c" type="revolute">
    <parent link="gantry_wrist_2"/><child link="gantry_wrist_3"/>
    <origin xyz="0 0 -0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14159265359" upper="3.14159265359" velocity="4.0" effort="30"/>
  </joint>
  <link name="gantry_flange"/>
  <joint name="gantry_flange_joint" type="fixed">
    <parent link="gantry_wrist_3"/><child link="gantry_flange"/>
    <origin xyz="0 0 -0.06" rpy="3.14159265359 0 0"/>
  </joint>
</robot>
