<?xml version="1.0"?>
<!-- KUKA LBR iiwa 14 R820, written for cstr from the published kinematics:
     base to joint 2 0.36 m, joint 2 to joint 4 0.42 m, joint 4 to joint 6 0.4 m,
     joint 6 to flange 0.126 m; joint limits +-170/120/170/120/170/120/175 deg;
     velocity limits 85/85/100/75/130/135/135 deg/s. All joint frames are aligned
     with the base at the zero configuration (the arm points straight up).
     Collision and visual geometry: capsules (a cylinder and two end spheres) per link,
     since the URDF parser has no capsule element. Masses are rough estimates. -->
<robot name="iiwa14">
  <link name="iiwa_link_0">
    <inertial><origin xyz="0 0 0.07875"/><mass value="5"/><inertia ixx="0.0254609375" ixy="0" ixz="0" iyy="0.0254609375" iyz="0" izz="0.03025"/></inertial>
    <visual><origin xyz="0 0 0.07875"/><geometry><cylinder radius="0.11" length="0.1575"/></geometry></visual>
    <collision><origin xyz="0 0 0.07875"/><geometry><cylinder radius="0.11" length="0.1575"/></geometry></collision>
  </link>
  <link name="iiwa_link_1">
    <inertial><origin xyz="0 0 0.10125"/><mass value="4"/><inertia ixx="0.01929375" ixy="0" ixz="0" iyy="0.01929375" iyz="0" izz="0.01125"/></inertial>
    <visual><origin xyz="0 0 0.10125"/><geometry><cylinder radius="0.075" length="0.2025"/></geometry></visual>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.075"/></geometry></visual>
    <visual><origin xyz="0 0 0.2025"/><geometry><sphere radius="0.075"/></geometry></visual>
    <collision><origin xyz="0 0 0.10125"/><geometry><cylinder radius="0.075" length="0.2025"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><sphere radius="0.075"/></geometry></collision>
    <collision><origin xyz="0 0 0.2025"/><geometry><sphere radius="0.075"/></geometry></collision>
  </link>
  <link name="iiwa_link_2">
    <inertial><origin xyz="0 0 0.10225"/><mass value="4"/><inertia ixx="0.0195650833333" ixy="0" ixz="0" iyy="0.0195650833333" iyz="0" izz="0.01125"/></inertial>
    <visual><origin xyz="0 0 0.10225"/><geometry><cylinder radius="0.075" length="0.2045"/></geometry></visual>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.075"/></geometry></visual>
    <visual><origin xyz="0 0 0.2045"/><geometry><sphere radius="0.075"/></geometry></visual>
    <collision><origin xyz="0 0 0.10225"/><geometry><cylinder radius="0.075" length="0.2045"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><sphere radius="0.075"/></geometry></collision>
    <collision><origin xyz="0 0 0.2045"/><geometry><sphere radius="0.075"/></geometry></collision>
  </link>
  <link name="iiwa_link_3">
    <inertial><origin xyz="0 0 0.10775"/><mass value="3"/><inertia ixx="0.0152850625" ixy="0" ixz="0" iyy="0.0152850625" iyz="0" izz="0.00735"/></inertial>
    <visual><origin xyz="0 0 0.10775"/><geometry><cylinder radius="0.07" length="0.2155"/></geometry></visual>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.07"/></geometry></visual>
    <visual><origin xyz="0 0 0.2155"/><geometry><sphere radius="0.07"/></geometry></visual>
    <collision><origin xyz="0 0 0.10775"/><geometry><cylinder radius="0.07" length="0.2155"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><sphere radius="0.07"/></geometry></collision>
    <collision><origin xyz="0 0 0.2155"/><geometry><sphere radius="0.07"/></geometry></collision>
  </link>
  <link name="iiwa_link_4">
    <inertial><origin xyz="0 0 0.09225"/><mass value="2.7"/><inertia ixx="0.01096655625" ixy="0" ixz="0" iyy="0.01096655625" iyz="0" izz="0.006615"/></inertial>
    <visual><origin xyz="0 0 0.09225"/><geometry><cylinder radius="0.07" length="0.1845"/></geometry></visual>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.07"/></geometry></visual>
    <visual><origin xyz="0 0 0.1845"/><geometry><sphere radius="0.07"/></geometry></visual>
    <collision><origin xyz="0 0 0.09225"/><geometry><cylinder radius="0.07" length="0.1845"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><sphere radius="0.07"/></geometry></collision>
    <collision><origin xyz="0 0 0.1845"/><geometry><sphere radius="0.07"/></geometry></collision>
  </link>
  <link name="iiwa_link_5">
    <inertial><origin xyz="0 0 0.10775"/><mass value="1.7"/><inertia ixx="0.00837466041667" ixy="0" ixz="0" iyy="0.00837466041667" iyz="0" izz="0.00359125"/></inertial>
    <visual><origin xyz="0 0 0.10775"/><geometry><cylinder radius="0.065" length="0.2155"/></geometry></visual>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.065"/></geometry></visual>
    <visual><origin xyz="0 0 0.2155"/><geometry><sphere radius="0.065"/></geometry></visual>
    <collision><origin xyz="0 0 0.10775"/><geometry><cylinder radius="0.065" length="0.2155"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><sphere radius="0.065"/></geometry></collision>
    <collision><origin xyz="0 0 0.2155"/><geometry><sphere radius="0.065"/></geometry></collision>
  </link>
  <link name="iiwa_link_6">
    <inertial><origin xyz="0 0 0.0405"/><mass value="1.8"/><inertia ixx="0.00260415" ixy="0" ixz="0" iyy="0.00260415" iyz="0" izz="0.00324"/></inertial>
    <visual><origin xyz="0 0 0.0405"/><geometry><cylinder radius="0.06" length="0.081"/></geometry></visual>
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.06"/></geometry></visual>
    <visual><origin xyz="0 0 0.081"/><geometry><sphere radius="0.06"/></geometry></visual>
    <collision><origin xyz="0 0 0.0405"/><geometry><cylinder radius="0.06" length="0.081"/></geometry></collision>
    <collision><origin xyz="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
    <collision><origin xyz="0 0 0.081"/><geometry><sphere radius="0.06"/></geometry></collision>
  </link>
  <link name="iiwa_link_7">
    <inertial><origin xyz="0 0 0.0225"/><mass value="0.3"/><inertia ixx="0.0002025" ixy="0" ixz="0" iyy="0.0002025" iyz="0" izz="0.00030375"/></inertial>
    <visual><origin xyz="0 0 0.0225"/><geometry><cylinder radius="0.045" length="0.045"/></geometry></visual>
    <collision><origin xyz="0 0 0.0225"/><geometry><cylinder radius="0.045" length="0.045"/></geometry></collision>
  </link>
  <joint name="iiwa_joint_1" type="revolute">
    <parent link="iiwa_link_0"/><child link="iiwa_link_1"/>
    <origin xyz="0 0 0.1575" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.96705972839" upper="2.96705972839" velocity="1.4835298642" effort="320"/>
  </joint>
  <joint name="iiwa_joint_2" type="revolute">
    <parent link="iiwa_link_1"/><child link="iiwa_link_2"/>
    <origin xyz="0 0 0.2025" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.09439510239" upper="2.09439510239" velocity="1.4835298642" effort="320"/>
  </joint>
  <joint name="iiwa_joint_3" type="revolute">
    <parent link="iiwa_link_2"/><child link="iiwa_link_3"/>
    <origin xyz="0 0 0.2045" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.96705972839" upper="2.96705972839" velocity="1.74532925199" effort="176"/>
  </joint>
  <joint name="iiwa_joint_4" type="revolute">
    <parent link="iiwa_link_3"/><child link="iiwa_link_4"/>
    <origin xyz="0 0 0.2155" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-2.09439510239" upper="2.09439510239" velocity="1.308996939" effort="176"/>
  </joint>
  <joint name="iiwa_joint_5" type="revolute">
    <parent link="iiwa_link_4"/><child link="iiwa_link_5"/>
    <origin xyz="0 0 0.1845" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.96705972839" upper="2.96705972839" velocity="2.26892802759" effort="110"/>
  </joint>
  <joint name="iiwa_joint_6" type="revolute">
    <parent link="iiwa_link_5"/><child link="iiwa_link_6"/>
    <origin xyz="0 0 0.2155" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.09439510239" upper="2.09439510239" velocity="2.35619449019" effort="40"/>
  </joint>
  <joint name="iiwa_joint_7" type="revolute">
    <parent link="iiwa_link_6"/><child link="iiwa_link_7"/>
    <origin xyz="0 0 0.081" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.05432619099" upper="3.05432619099" velocity="2.35619449019" effort="40"/>
  </joint>
  <link name="iiwa_link_ee"/>
  <joint name="iiwa_joint_ee" type="fixed">
    <parent link="iiwa_link_7"/><child link="iiwa_link_ee"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
  </joint>
</robot>
