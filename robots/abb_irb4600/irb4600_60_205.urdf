<?xml version="1.0"?>
<!--
  ABB IRB 4600-60/2.05, written for this project from the kinematic facts of ROS-Industrial's
  abb_irb4600_support/urdf/irb4600_60_205_macro.xacro (Apache-2.0; limits and speeds from ABB datasheet
  ROB0109EN_H). Every joint frame has its parent's orientation at q = 0; offsets in metres.
  Geometry is simple boxes and cylinders sized like the real links (for collision checks, not looks).

  Frames: flange (the J6 frame), tool0 (flange rotated rpy (0, pi/2, 0): z out of the flange),
  lidar and rope_tcp. The lidar and rope_tcp placements below are those of robots/abb_irb4600/config.toml
  ([mount.lidar], [gripper]), which the loader applies: after editing them there, rewrite them here with
  robots.export's sync-urdf option (see robots/export.py; tests/test_export.py checks that they agree).
-->
<robot name="abb_irb4600_60_205">
  <material name="abb_orange"><color rgba="1.0 0.43 0.0 1.0"/></material>
  <material name="dark_grey"><color rgba="0.25 0.25 0.25 1.0"/></material>
  <material name="sensor_black"><color rgba="0.1 0.1 0.1 1.0"/></material>

  <!-- Base: a column about 0.5 m across under the turret. -->
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.55 0.50 0.30"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.55 0.50 0.30"/></geometry>
    </collision>
  </link>

  <!-- Turret: rotates about z, carries the shoulder (J2) 0.175 m in front of the J1 axis. -->
  <link name="link_1">
    <visual>
      <origin xyz="0.05 0 -0.05" rpy="0 0 0"/>
      <geometry><box size="0.50 0.45 0.30"/></geometry>
      <material name="abb_orange"/>
    </visual>
    <collision>
      <origin xyz="0.05 0 -0.05" rpy="0 0 0"/>
      <geometry><box size="0.50 0.45 0.30"/></geometry>
    </collision>
  </link>

  <!-- Upper arm: 0.9 m from J2 to J3, about 0.25 m thick. -->
  <link name="link_2">
    <visual>
      <origin xyz="0 0 0.45" rpy="0 0 0"/>
      <geometry><box size="0.25 0.25 0.90"/></geometry>
      <material name="abb_orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.45" rpy="0 0 0"/>
      <geometry><box size="0.25 0.25 0.90"/></geometry>
    </collision>
  </link>

  <!-- Elbow housing: from J3 up to the forearm axis (J4, 0.175 m above J3), with the rear counterweight. -->
  <link name="link_3">
    <visual>
      <origin xyz="-0.05 0 0.09" rpy="0 0 0"/>
      <geometry><box size="0.40 0.30 0.35"/></geometry>
      <material name="abb_orange"/>
    </visual>
    <collision>
      <origin xyz="-0.05 0 0.09" rpy="0 0 0"/>
      <geometry><box size="0.40 0.30 0.35"/></geometry>
    </collision>
  </link>

  <!-- Forearm: a tube along x, about 0.8 m of the 0.96 m from J4 to the wrist (J5). -->
  <link name="link_4">
    <visual>
      <origin xyz="0.46 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.11" length="0.80"/></geometry>
      <material name="abb_orange"/>
    </visual>
    <collision>
      <origin xyz="0.46 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.11" length="0.80"/></geometry>
    </collision>
  </link>

  <!-- Wrist: a cylinder along the J5 axis (y) at the wrist centre. -->
  <link name="link_5">
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.085" length="0.20"/></geometry>
      <material name="abb_orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.085" length="0.20"/></geometry>
    </collision>
  </link>

  <!-- Flange disc, behind the flange face (the J6 frame origin). -->
  <link name="link_6">
    <visual>
      <origin xyz="-0.02 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.065" length="0.04"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="-0.02 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.065" length="0.04"/></geometry>
    </collision>
  </link>

  <link name="flange"/>
  <link name="tool0"/>

  <!-- Rope gripper body: a 0.10 m square bar along tool z up to just short of the rope's eye. -->
  <link name="gripper">
    <visual>
      <origin xyz="0 0 0.19" rpy="0 0 0"/>
      <geometry><box size="0.10 0.10 0.38"/></geometry>
      <material name="dark_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.19" rpy="0 0 0"/>
      <geometry><box size="0.10 0.10 0.38"/></geometry>
    </collision>
  </link>

  <!-- Ouster OS1: a cylinder about its spin axis (lidar z), 87 mm across, 74 mm tall. -->
  <link name="lidar">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0435" length="0.074"/></geometry>
      <material name="sensor_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0435" length="0.074"/></geometry>
    </collision>
  </link>

  <link name="rope_tcp"/>

  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.495" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141" upper="3.141" velocity="3.054" effort="0"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.175 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.570" upper="2.617" velocity="3.054" effort="0"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0.900" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.141" upper="1.308" velocity="3.054" effort="0"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0 0 0.175" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-6.981" upper="6.981" velocity="4.363" effort="0"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0.960 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.181" upper="2.094" velocity="4.363" effort="0"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0.135 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-6.981" upper="6.981" velocity="6.283" effort="0"/>
  </joint>

  <joint name="joint_6-flange" type="fixed">
    <parent link="link_6"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>
  <joint name="tool0-gripper" type="fixed">
    <parent link="tool0"/>
    <child link="gripper"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <!-- Lidar mount (= config.toml [mount.lidar]): beside the gripper on the tool plate; columns of
       R_tool0_lidar are (-y_tool, -z_tool, x_tool), so lidar -y looks along tool +z. -->
  <joint name="tool0-lidar" type="fixed">
    <parent link="tool0"/>
    <child link="lidar"/>
    <origin xyz="0 0.15 0.06" rpy="-1.5707963267949 0 -1.5707963267949"/>
  </joint>
  <!-- Rope TCP (= config.toml [gripper]): the centre of the rope's eye, 0.65 m out along tool z. -->
  <joint name="tool0-rope_tcp" type="fixed">
    <parent link="tool0"/>
    <child link="rope_tcp"/>
    <origin xyz="0 0 0.65" rpy="0 0 0"/>
  </joint>
</robot>
