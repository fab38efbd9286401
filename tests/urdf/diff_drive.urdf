<?xml version="1.0"?>
<!-- A TurtleBot-class differential drive (numbers of that class, not a vendor's file): two
     driven wheels on one axle, a ball castor behind, a battery to the left of the centreline
     (so that the left wheel carries more), a lidar on top and a massless camera frame.  The
     wheel frames are turned by rpy -1.5708 about x (as in the common ROS descriptions): the
     wheel's own z axis is the axle, so its spin inertia is its izz, its yaw inertia its iyy. -->
<robot name="tb_class">
  <link name="base_footprint"/>

  <joint name="base_joint" type="fixed">
    <parent link="base_footprint"/>
    <child link="base_link"/>
    <origin xyz="0 0 0.010" rpy="0 0 0"/>
  </joint>

  <link name="base_link">
    <!-- the chassis' mass centre behind the axle, its principal axes pitched by 0.2 rad -->
    <inertial>
      <origin xyz="-0.032 0 0.070" rpy="0 0.2 0"/>
      <mass value="1.80"/>
      <inertia ixx="0.0125" ixy="0" ixz="0" iyy="0.0140" iyz="0" izz="0.0185"/>
    </inertial>
    <collision>
      <origin xyz="-0.064 0 0.047" rpy="0 0 0"/>
      <geometry><box size="0.266 0.266 0.094"/></geometry>
    </collision>
  </link>

  <joint name="wheel_left_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_left_link"/>
    <origin xyz="0 0.144 0.023" rpy="-1.5708 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="wheel_left_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.10"/>
      <inertia ixx="2.9e-5" ixy="0" ixz="0" iyy="3.1e-5" iyz="0" izz="5.4e-5"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder length="0.018" radius="0.033"/></geometry>
    </collision>
  </link>

  <joint name="wheel_right_joint" type="continuous">
    <parent link="base_link"/>
    <child link="wheel_right_link"/>
    <origin xyz="0 -0.144 0.023" rpy="-1.5708 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="wheel_right_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.10"/>
      <inertia ixx="2.9e-5" ixy="0" ixz="0" iyy="3.1e-5" iyz="0" izz="5.4e-5"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder length="0.018" radius="0.033"/></geometry>
    </collision>
  </link>

  <!-- a ball castor: its sphere's bottom on the ground (base_link is 0.010 m up) -->
  <joint name="caster_back_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster_back_link"/>
    <origin xyz="-0.177 0 0" rpy="0 0 0"/>
  </joint>

  <link name="caster_back_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.010"/>
      <inertia ixx="4e-7" ixy="0" ixz="0" iyy="4e-7" iyz="0" izz="4e-7"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.010"/></geometry>
    </collision>
  </link>

  <joint name="battery_joint" type="fixed">
    <parent link="base_link"/>
    <child link="battery_link"/>
    <origin xyz="-0.050 0.050 0.030" rpy="0 0 0"/>
  </joint>

  <link name="battery_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.90"/>
      <inertia ixx="0.0006" ixy="0" ixz="0" iyy="0.0009" iyz="0" izz="0.0008"/>
    </inertial>
  </link>

  <joint name="scan_joint" type="fixed">
    <parent link="base_link"/>
    <child link="base_scan"/>
    <origin xyz="-0.032 0 0.172" rpy="0 0 0"/>
  </joint>

  <link name="base_scan">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.125"/>
      <inertia ixx="1.0e-4" ixy="0" ixz="0" iyy="1.0e-4" iyz="0" izz="1.2e-4"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.0065" rpy="0 0 0"/>
      <geometry><cylinder length="0.0315" radius="0.055"/></geometry>
    </collision>
  </link>

  <joint name="camera_joint" type="fixed">
    <parent link="base_link"/>
    <child link="camera_link"/>
    <origin xyz="0.064 0 0.122" rpy="0 0 0"/>
  </joint>

  <link name="camera_link"/>
</robot>
