<?xml version="1.0"?>
<!--
  strokelab humanoid: fixed torso (pedestal, chest, head) and a 7-DOF right arm
  (shoulder pitch/roll/yaw, elbow, wrist yaw/pitch/roll) holding a table-tennis paddle.
  Units SI (m, kg, rad, rad/s, N m).  Base frame "base" (pedestal): origin on the floor under the
  chest centre, x forward (the robot faces +x), y to the robot's left, z up.  Ready stance: the
  chest leans 0.35 rad (20 deg) forward at the waist (0.86 m above the floor), which puts the
  shoulder 1.29 m above the floor (1.40 m when standing upright); the shoulder frame is upright.
  Zero pose: the arm hangs straight down, palm facing the body (+y).
  See README.md in this folder for the dimensions and the paddle frame.
-->
<robot name="strokelab_humanoid">
  <material name="body"><color rgba="0.75 0.78 0.82 1"/></material>
  <material name="joint"><color rgba="0.25 0.28 0.32 1"/></material>
  <material name="arm"><color rgba="0.90 0.91 0.93 1"/></material>
  <material name="red"><color rgba="0.80 0.10 0.10 1"/></material>
  <material name="black"><color rgba="0.08 0.08 0.08 1"/></material>
  <material name="wood"><color rgba="0.72 0.53 0.30 1"/></material>

  <!-- ===== pedestal (fixed base; inertial origin = link origin, so pybullet's base pose = URDF pose) ===== -->
  <link name="base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="20.0"/>
      <inertia ixx="2.0" ixy="0" ixz="0" iyy="2.0" iyz="0" izz="0.5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.43" rpy="0 0 0"/>
      <geometry><cylinder radius="0.12" length="0.86"/></geometry>
      <material name="joint"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.25" length="0.04"/></geometry>
      <material name="joint"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.43" rpy="0 0 0"/>
      <geometry><cylinder radius="0.12" length="0.86"/></geometry>
    </collision>
  </link>

  <!-- ===== torso (chest), leaning 20 degrees forward in a crouched ready stance ===== -->
  <joint name="waist_fixed" type="fixed">
    <parent link="base"/>
    <child link="torso"/>
    <origin xyz="0 0 0.86" rpy="0 0.35 0"/>
  </joint>
  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.25" rpy="0 0 0"/>
      <mass value="15.0"/>
      <inertia ixx="0.4" ixy="0" ixz="0" iyy="0.35" iyz="0" izz="0.2"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.25" rpy="0 0 0"/>
      <geometry><box size="0.22 0.28 0.50"/></geometry>
      <material name="body"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.535" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.07"/></geometry>
      <material name="joint"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.25" rpy="0 0 0"/>
      <geometry><box size="0.22 0.28 0.50"/></geometry>
    </collision>
  </link>

  <!-- ===== head (fixed on the neck) ===== -->
  <joint name="neck_fixed" type="fixed">
    <parent link="torso"/>
    <child link="head"/>
    <origin xyz="0 0 0.68" rpy="0 -0.35 0"/>
  </joint>
  <link name="head">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.015" ixy="0" ixz="0" iyy="0.015" iyz="0" izz="0.015"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.11"/></geometry>
      <material name="body"/>
    </visual>
    <visual>
      <origin xyz="0.085 0.035 0.02" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.018" length="0.04"/></geometry>
      <material name="black"/>
    </visual>
    <visual>
      <origin xyz="0.085 -0.035 0.02" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.018" length="0.04"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.11"/></geometry>
    </collision>
  </link>

  <!-- ===== right shoulder (3 DOF, intersecting axes at the shoulder centre) ===== -->
  <joint name="r_shoulder_pitch" type="revolute">
    <parent link="torso"/>
    <child link="r_shoulder_pitch_link"/>
    <origin xyz="0 -0.22 0.46" rpy="0 -0.35 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.0" upper="3.0" effort="90" velocity="3.0"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="r_shoulder_pitch_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.0005"/>
    </inertial>
    <visual>
      <origin xyz="0 0.03 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.05" length="0.06"/></geometry>
      <material name="joint"/>
    </visual>
  </link>

  <joint name="r_shoulder_roll" type="revolute">
    <parent link="r_shoulder_pitch_link"/>
    <child link="r_shoulder_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-1.0" upper="2.6" effort="90" velocity="3.0"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="r_shoulder_roll_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.0005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
      <material name="joint"/>
    </visual>
  </link>

  <joint name="r_shoulder_yaw" type="revolute">
    <parent link="r_shoulder_roll_link"/>
    <child link="r_upper_arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0" upper="2.0" effort="60" velocity="3.5"/>
    <dynamics damping="0.3" friction="0.0"/>
  </joint>
  <link name="r_upper_arm">
    <inertial>
      <origin xyz="0 0 -0.16" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.022" ixy="0" ixz="0" iyy="0.022" iyz="0" izz="0.002"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.18" rpy="0 0 0"/>
      <geometry><capsule radius="0.045" length="0.26"/></geometry>
      <material name="arm"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.20" rpy="0 0 0"/>
      <geometry><capsule radius="0.045" length="0.18"/></geometry>
    </collision>
  </link>

  <!-- ===== elbow (1 DOF) ===== -->
  <joint name="r_elbow" type="revolute">
    <parent link="r_upper_arm"/>
    <child link="r_elbow_link"/>
    <origin xyz="0 0 -0.36" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="2.5" effort="60" velocity="3.5"/>
    <dynamics damping="0.3" friction="0.0"/>
  </joint>
  <link name="r_elbow_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0003"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
      <material name="joint"/>
    </visual>
  </link>

  <!-- ===== wrist (3 DOF: forearm yaw, then pitch and roll intersecting at the wrist centre) ===== -->
  <joint name="r_wrist_yaw" type="revolute">
    <parent link="r_elbow_link"/>
    <child link="r_forearm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0" upper="2.0" effort="20" velocity="5.0"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <link name="r_forearm">
    <inertial>
      <origin xyz="0 0 -0.12" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.008" ixy="0" ixz="0" iyy="0.008" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.145" rpy="0 0 0"/>
      <geometry><capsule radius="0.038" length="0.21"/></geometry>
      <material name="arm"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.16" rpy="0 0 0"/>
      <geometry><capsule radius="0.038" length="0.17"/></geometry>
    </collision>
  </link>

  <joint name="r_wrist_pitch" type="revolute">
    <parent link="r_forearm"/>
    <child link="r_wrist_link"/>
    <origin xyz="0 0 -0.29" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.3" upper="1.3" effort="15" velocity="5.0"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <link name="r_wrist_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.03" length="0.07"/></geometry>
      <material name="joint"/>
    </visual>
  </link>

  <joint name="r_wrist_roll" type="revolute">
    <parent link="r_wrist_link"/>
    <child link="r_hand"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.8" upper="0.8" effort="15" velocity="5.0"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <link name="r_hand">
    <inertial>
      <origin xyz="0 0 -0.08" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.0012" ixy="0" ixz="0" iyy="0.0012" iyz="0" izz="0.0003"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><box size="0.085 0.035 0.14"/></geometry>
      <material name="arm"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><box size="0.085 0.035 0.14"/></geometry>
    </collision>
  </link>

  <!-- ===== paddle: link frame = mocap paddle frame (origin blade centre, z forehand normal, y handle→tip).
       Shake-hand grip: the handle is held 0.09 m from the wrist centre, its axis tilted 75 deg from the
       hand axis towards the thumb (+x of the hand), forehand face on the palm side (+y of the hand);
       the blade centre is 0.17 m along the handle axis from the grip point. ===== -->
  <joint name="paddle_fixed" type="fixed">
    <parent link="r_hand"/>
    <child link="paddle"/>
    <origin xyz="0.1642 0 -0.1340" rpy="-1.5707963267948966 -1.3089969389957472 0"/>
  </joint>
  <link name="paddle">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.18"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0007"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0035" rpy="0 0 0"/>
      <geometry><cylinder radius="0.076" length="0.005"/></geometry>
      <material name="red"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.0035" rpy="0 0 0"/>
      <geometry><cylinder radius="0.076" length="0.005"/></geometry>
      <material name="black"/>
    </visual>
    <visual>
      <origin xyz="0 -0.126 0" rpy="0 0 0"/>
      <geometry><box size="0.028 0.10 0.024"/></geometry>
      <material name="wood"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.076" length="0.012"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 -0.126 0" rpy="0 0 0"/>
      <geometry><box size="0.028 0.10 0.024"/></geometry>
    </collision>
  </link>
</robot>
