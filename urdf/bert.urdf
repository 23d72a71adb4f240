<?xml version="1.0"?>
<!-- DLR bert, simplified: see docs/model.md for the source of every number. -->
<robot name="bert">
  <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>
  <material name="blue"><color rgba="0.2 0.3 0.8 1"/></material>
  <material name="purple"><color rgba="0.6 0.2 0.6 1"/></material>
  <material name="green"><color rgba="0.1 0.6 0.2 1"/></material>
  <link name="trunk">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="5.513e-03" ixy="0" ixz="0" iyy="2.135e-02" iyz="0" izz="2.466e-02"/>
    </inertial>
    <visual><geometry><box size="0.30 0.14 0.07"/></geometry><material name="grey"/></visual>
    <collision><geometry><box size="0.30 0.14 0.07"/></geometry></collision>
  </link>
  <link name="FR_thigh">
    <inertial>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <mass value="0.06"/>
      <inertia ixx="3.350e-05" ixy="0" ixz="0" iyy="3.350e-05" iyz="0" izz="3.000e-06"/>
    </inertial>
    <visual><origin xyz="0 0 -0.04"/><geometry><cylinder radius="0.01" length="0.08"/></geometry><material name="blue"/></visual>
    <collision><origin xyz="0 0 -0.04"/><geometry><cylinder radius="0.01" length="0.08"/></geometry></collision>
  </link>
  <joint name="FR_hip" type="revolute">
    <parent link="trunk"/><child link="FR_thigh"/>
    <origin xyz="0.12 -0.09 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.0" upper="1.6" effort="4.0" velocity="100.0"/>
  </joint>
  <link name="FR_shank">
    <inertial>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <mass value="0.025"/>
      <inertia ixx="1.356e-05" ixy="0" ixz="0" iyy="1.356e-05" iyz="0" izz="4.500e-07"/>
    </inertial>
    <visual><origin xyz="0 0 -0.04"/><geometry><cylinder radius="0.006" length="0.08"/></geometry><material name="purple"/></visual>
  </link>
  <joint name="FR_knee" type="revolute">
    <parent link="FR_thigh"/><child link="FR_shank"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="0.0" effort="4.0" velocity="100.0"/>
  </joint>
  <link name="FR_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="8.640e-07" ixy="0" ixz="0" iyy="8.640e-07" iyz="0" izz="8.640e-07"/>
    </inertial>
    <visual><geometry><sphere radius="0.012"/></geometry><material name="green"/></visual>
    <collision><geometry><sphere radius="0.012"/></geometry></collision>
    <contact><lateral_friction value="0.9"/><spinning_friction value="0.005"/><rolling_friction value="0.0001"/></contact>
  </link>
  <joint name="FR_foot_fixed" type="fixed">
    <parent link="FR_shank"/><child link="FR_foot"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/>
  </joint>
  <link name="FL_thigh">
    <inertial>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <mass value="0.06"/>
      <inertia ixx="3.350e-05" ixy="0" ixz="0" iyy="3.350e-05" iyz="0" izz="3.000e-06"/>
    </inertial>
    <visual><origin xyz="0 0 -0.04"/><geometry><cylinder radius="0.01" length="0.08"/></geometry><material name="blue"/></visual>
    <collision><origin xyz="0 0 -0.04"/><geometry><cylinder radius="0.01" length="0.08"/></geometry></collision>
  </link>
  <joint name="FL_hip" type="revolute">
    <parent link="trunk"/><child link="FL_thigh"/>
    <origin xyz="0.12 0.09 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.0" upper="1.6" effort="4.0" velocity="100.0"/>
  </joint>
  <link name="FL_shank">
    <inertial>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <mass value="0.025"/>
      <inertia ixx="1.356e-05" ixy="0" ixz="0" iyy="1.356e-05" iyz="0" izz="4.500e-07"/>
    </inertial>
    <visual><origin xyz="0 0 -0.04"/><geometry><cylinder radius="0.006" length="0.08"/></geometry><material name="purple"/></visual>
  </link>
  <joint name="FL_knee" type="revolute">
    <parent link="FL_thigh"/><child link="FL_shank"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="0.0" effort="4.0" velocity="100.0"/>
  </joint>
  <link name="FL_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="8.640e-07" ixy="0" ixz="0" iyy="8.640e-07" iyz="0" izz="8.640e-07"/>
    </inertial>
    <visual><geometry><sphere radius="0.012"/></geometry><material name="green"/></visual>
    <collision><geometry><sphere radius="0.012"/></geometry></collision>
    <contact><lateral_friction value="0.9"/><spinning_friction value="0.005"/><rolling_friction value="0.0001"/></contact>
  </link>
  <joint name="FL_foot_fixed" type="fixed">
    <parent link="FL_shank"/><child link="FL_foot"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/>
  </joint>
  <link name="HR_thigh">
    <inertial>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <mass value="0.06"/>
      <inertia ixx="3.350e-05" ixy="0" ixz="0" iyy="3.350e-05" iyz="0" izz="3.000e-06"/>
    </inertial>
    <visual><origin xyz="0 0 -0.04"/><geometry><cylinder radius="0.01" length="0.08"/></geometry><material name="blue"/></visual>
    <collision><origin xyz="0 0 -0.04"/><geometry><cylinder radius="0.01" length="0.08"/></geometry></collision>
  </link>
  <joint name="HR_hip" type="revolute">
    <parent link="trunk"/><child link="HR_thigh"/>
    <origin xyz="-0.12 -0.09 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.0" upper="1.6" effort="4.0" velocity="100.0"/>
  </joint>
  <link name="HR_shank">
    <inertial>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <mass value="0.025"/>
      <inertia ixx="1.356e-05" ixy="0" ixz="0" iyy="1.356e-05" iyz="0" izz="4.500e-07"/>
    </inertial>
    <visual><origin xyz="0 0 -0.04"/><geometry><cylinder radius="0.006" length="0.08"/></geometry><material name="purple"/></visual>
  </link>
  <joint name="HR_knee" type="revolute">
    <parent link="HR_thigh"/><child link="HR_shank"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="0.0" effort="4.0" velocity="100.0"/>
  </joint>
  <link name="HR_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="8.640e-07" ixy="0" ixz="0" iyy="8.640e-07" iyz="0" izz="8.640e-07"/>
    </inertial>
    <visual><geometry><sphere radius="0.012"/></geometry><material name="green"/></visual>
    <collision><geometry><sphere radius="0.012"/></geometry></collision>
    <contact><lateral_friction value="0.9"/><spinning_friction value="0.005"/><rolling_friction value="0.0001"/></contact>
  </link>
  <joint name="HR_foot_fixed" type="fixed">
    <parent link="HR_shank"/><child link="HR_foot"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/>
  </joint>
  <link name="HL_thigh">
    <inertial>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <mass value="0.06"/>
      <inertia ixx="3.350e-05" ixy="0" ixz="0" iyy="3.350e-05" iyz="0" izz="3.000e-06"/>
    </inertial>
    <visual><origin xyz="0 0 -0.04"/><geometry><cylinder radius="0.01" length="0.08"/></geometry><material name="blue"/></visual>
    <collision><origin xyz="0 0 -0.04"/><geometry><cylinder radius="0.01" length="0.08"/></geometry></collision>
  </link>
  <joint name="HL_hip" type="revolute">
    <parent link="trunk"/><child link="HL_thigh"/>
    <origin xyz="-0.12 0.09 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.0" upper="1.6" effort="4.0" velocity="100.0"/>
  </joint>
  <link name="HL_shank">
    <inertial>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <mass value="0.025"/>
      <inertia ixx="1.356e-05" ixy="0" ixz="0" iyy="1.356e-05" iyz="0" izz="4.500e-07"/>
    </inertial>
    <visual><origin xyz="0 0 -0.04"/><geometry><cylinder radius="0.006" length="0.08"/></geometry><material name="purple"/></visual>
  </link>
  <joint name="HL_knee" type="revolute">
    <parent link="HL_thigh"/><child link="HL_shank"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="0.0" effort="4.0" velocity="100.0"/>
  </joint>
  <link name="HL_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.015"/>
      <inertia ixx="8.640e-07" ixy="0" ixz="0" iyy="8.640e-07" iyz="0" izz="8.640e-07"/>
    </inertial>
    <visual><geometry><sphere radius="0.012"/></geometry><material name="green"/></visual>
    <collision><geometry><sphere radius="0.012"/></geometry></collision>
    <contact><lateral_friction value="0.9"/><spinning_friction value="0.005"/><rolling_friction value="0.0001"/></contact>
  </link>
  <joint name="HL_foot_fixed" type="fixed">
    <parent link="HL_shank"/><child link="HL_foot"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/>
  </joint>
</robot>
