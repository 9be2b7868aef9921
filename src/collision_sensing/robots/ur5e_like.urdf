<?xml version="1.0"?>
<!-- A UR5-class 6R arm for cs simulate (built-in robot name ur5e-like). Kinematics, masses and
     centres of mass from example-robot-data's ur_description/urdf/ur5_joint_limited_robot.urdf
     (Universal Robots' ur_description, BSD licence; example-robot-data, BSD-3-Clause; see
     LICENSES.md here). Changed: the wrist links' inertia tensors (the source's 0.11-0.22 kg m² for
     1.2 kg links are not physical) are solid cylinders of the links' size; visuals, meshes and
     transmissions removed; collision geometry is primitives (cylinders with caps) approximating the
     housings, written here (mesh support is separate); an F/T sensor link `ft_sensor` under
     base_link (base_link's 4 kg is measured by it). -->
<robot name="ur5e_like">
  <link name="world" />
  <joint name="world_to_sensor" type="fixed">
    <parent link="world" />
    <child link="ft_sensor" />
    <origin xyz="0 0 0" rpy="0 0 0" />
  </joint>
  <link name="ft_sensor" />
  <joint name="sensor_to_base" type="fixed">
    <parent link="ft_sensor" />
    <child link="base_link" />
    <origin xyz="0 0 0" rpy="0 0 0" />
  </joint>
  <link name="base_link">
    <inertial>
      <mass value="4.0" />
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0" />
      <inertia ixx="0.00443333156" ixy="0.0" ixz="0.0" iyy="0.00443333156" iyz="0.0" izz="0.0072" />
    </inertial>
    <collision>
      <origin xyz="0 0 0.04" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.075" length="0.08" />
      </geometry>
    </collision>
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link" />
    <child link="shoulder_link" />
    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.089159" />
    <axis xyz="0 0 1" />
    <limit effort="150.0" lower="-3.14159265359" upper="3.14159265359" velocity="3.15" />
  </joint>
  <link name="shoulder_link">
    <inertial>
      <mass value="3.7" />
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0" />
      <inertia ixx="0.010267495893" ixy="0.0" ixz="0.0" iyy="0.010267495893" iyz="0.0" izz="0.00666" />
    </inertial>
    <collision>
      <origin xyz="0 0 0.0" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.06" length="0.12" />
      </geometry>
    </collision>
    <collision>
      <origin xyz="0 0.07 0" rpy="-1.5707963267948966 0 0" />
      <geometry>
        <cylinder radius="0.06" length="0.14" />
      </geometry>
    </collision>
  </link>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link" />
    <child link="upper_arm_link" />
    <origin rpy="0.0 1.57079632679 0.0" xyz="0.0 0.13585 0.0" />
    <axis xyz="0 1 0" />
    <limit effort="150.0" lower="-3.14159265359" upper="3.14159265359" velocity="3.15" />
  </joint>
  <link name="upper_arm_link">
    <inertial>
      <mass value="8.393" />
      <origin rpy="0 0 0" xyz="0.0 0.0 0.28" />
      <inertia ixx="0.22689067591" ixy="0.0" ixz="0.0" iyy="0.22689067591" iyz="0.0" izz="0.0151074" />
    </inertial>
    <collision>
      <origin xyz="0 0 0.2125" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.054" length="0.31" />
      </geometry>
    </collision>
    <collision>
      <origin xyz="0 -0.06 0.425" rpy="-1.5707963267948966 0 0" />
      <geometry>
        <cylinder radius="0.055" length="0.12" />
      </geometry>
    </collision>
  </link>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link" />
    <child link="forearm_link" />
    <origin rpy="0.0 0.0 0.0" xyz="0.0 -0.1197 0.425" />
    <axis xyz="0 1 0" />
    <limit effort="150.0" lower="-3.14159265359" upper="3.14159265359" velocity="3.15" />
  </joint>
  <link name="forearm_link">
    <inertial>
      <mass value="2.275" />
      <origin rpy="0 0 0" xyz="0.0 0.0 0.25" />
      <inertia ixx="0.049443313556" ixy="0.0" ixz="0.0" iyy="0.049443313556" iyz="0.0" izz="0.004095" />
    </inertial>
    <collision>
      <origin xyz="0 0 0.196" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.04" length="0.28" />
      </geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.39225" rpy="-1.5707963267948966 0 0" />
      <geometry>
        <cylinder radius="0.045" length="0.09" />
      </geometry>
    </collision>
  </link>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link" />
    <child link="wrist_1_link" />
    <origin rpy="0.0 1.57079632679 0.0" xyz="0.0 0.0 0.39225" />
    <axis xyz="0 1 0" />
    <limit effort="28.0" lower="-3.14159265359" upper="3.14159265359" velocity="3.2" />
  </joint>
  <link name="wrist_1_link">
    <inertial>
      <mass value="1.219" />
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0" />
      <inertia ixx="0.00207992" ixy="0" ixz="0" iyy="0.00123424" iyz="0" izz="0.00207992" />
    </inertial>
    <collision>
      <origin xyz="0 0.093 0" rpy="0 0 0" />
      <geometry>
        <cylinder radius="0.045" length="0.09" />
      </geometry>
    </collision>
  </link>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link" />
    <child link="wrist_2_link" />
    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.093 0.0" />
    <axis xyz="0 0 1" />
    <limit effort="28.0" lower="-3.14159265359" upper="3.14159265359" velocity="3.2" />
  </joint>
  <link name="wrist_2_link">
    <inertial>
      <mass value="1.219" />
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0" />
      <inertia ixx="0.00207992" ixy="0" ixz="0" iyy="0.00207992" iyz="0" izz="0.00123424" />
    </inertial>
    <collision>
      <origin xyz="0 0 0.09465" rpy="-1.5707963267948966 0 0" />
      <geometry>
        <cylinder radius="0.045" length="0.09" />
      </geometry>
    </collision>
  </link>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link" />
    <child link="wrist_3_link" />
    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.09465" />
    <axis xyz="0 1 0" />
    <limit effort="28.0" lower="-3.14159265359" upper="3.14159265359" velocity="3.2" />
  </joint>
  <link name="wrist_3_link">
    <inertial>
      <mass value="0.1879" />
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0" />
      <inertia ixx="9.777e-05" ixy="0" ixz="0" iyy="0.00013212" iyz="0" izz="9.777e-05" />
    </inertial>
    <collision>
      <origin xyz="0 0.07 0" rpy="-1.5707963267948966 0 0" />
      <geometry>
        <cylinder radius="0.0375" length="0.03" />
      </geometry>
    </collision>
  </link>
</robot>
