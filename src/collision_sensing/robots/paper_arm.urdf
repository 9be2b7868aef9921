<?xml version="1.0"?>
<!-- The 3-DOF arm of Leng et al., "Collision Sensing Using Force/Torque Sensor", J. Sensors 2016,
     section 6 (Figure 6, Table 1), as reconstructed in METHOD.md section 7. Solid 1060 aluminium
     (2700 kg/m3) cylinders of radius 40 mm; link 2's centre of mass from the paper's Table 1, the
     others from the geometry (link 3 includes its hemispherical tip). The collision primitives are
     the paper's contact surfaces (equations 29-32): lateral cylinder surfaces only (caps="false"),
     the parts near the joints left out, and the tip hemisphere (hemisphere="true", the half z >= 0
     of its frame, which points along link 3). Both attributes are cs extensions other tools ignore. -->
<robot name="paper_arm">
  <link name="world"/>
  <joint name="world_to_sensor" type="fixed">
    <parent link="world"/>
    <child link="ft_sensor"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <!-- The F/T sensor's measuring frame, on the ground under link 0. -->
  <link name="ft_sensor"/>
  <joint name="sensor_to_link0" type="fixed">
    <parent link="ft_sensor"/>
    <child link="link0"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="link0">
    <inertial>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <mass value="1.62860163"/>
      <inertia ixx="0.00260576261" ixy="0" ixz="0" iyy="0.00260576261" iyz="0" izz="0.00130288131"/>
    </inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="link0"/>
    <child link="link1"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159265" upper="3.14159265" effort="50" velocity="2"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <mass value="2.03575204"/>
      <inertia ixx="0.00463133589" ixy="0" ixz="0" iyy="0.00463133589" iyz="0" izz="0.00162860163"/>
    </inertial>
    <!-- equation 29: x^2 + y^2 = r^2, 0 < z <= l2 - r -->
    <collision name="link1_cylinder">
      <origin xyz="0 0 0.05499999999999999" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.11" caps="false"/></geometry>
    </collision>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="50" velocity="2"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.086256 0 0" rpy="0 0 0"/>
      <mass value="2.71433605"/>
      <inertia ixx="0.00217146884" ixy="0" ixz="0" iyy="0.0101335213" iyz="0" izz="0.0101335213"/>
    </inertial>
    <!-- equation 30: y^2 + z^2 = r^2, r <= x <= l3 - r -->
    <collision name="link2_cylinder">
      <origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.12" caps="false"/></geometry>
    </collision>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="30" velocity="2"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.113529412 0 0" rpy="0 0 0"/>
      <mass value="3.07624753"/>
      <inertia ixx="0.00240309219" ixy="0" ixz="0" iyy="0.0145069021" iyz="0" izz="0.0145069021"/>
    </inertial>
    <!-- equation 31: y^2 + z^2 = r^2, r <= x <= l4 - r -->
    <collision name="link3_cylinder">
      <origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.12" caps="false"/></geometry>
    </collision>
    <!-- equation 32: x^2 + y^2 + z^2 = r^2 about the tip centre, on the far side (x > l4) -->
    <collision name="link3_tip">
      <origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><sphere radius="0.04" hemisphere="true"/></geometry>
    </collision>
  </link>
</robot>
