<?xml version="1.0"?>
<!-- Unitree Go1, written for alam from shared/REFERENCE.md section 1 (scripts/gen_go1_urdf.py).
     Leg order FR, FL, RR, RL; joint order hip (x), thigh (y), calf (y). -->
<robot name="go1">
  <link name="trunk">
    <inertial>
      <origin xyz="0.0223 0.002 -0.0005" rpy="0 0 0"/>
      <mass value="5.204"/>
      <inertia ixx="0.01681" ixy="0" ixz="0" iyy="0.06301" iyz="0" izz="0.07165"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.3762 0.0935 0.114"/></geometry>
    </collision>
  </link>
  <link name="FR_hip">
    <inertial>
      <origin xyz="-0.0049 0.0076 -0.0001" rpy="0 0 0"/>
      <mass value="0.68"/>
      <inertia ixx="0.000334" ixy="0" ixz="0" iyy="0.000619" iyz="0" izz="0.000401"/>
    </inertial>
  </link>
  <link name="FR_thigh">
    <inertial>
      <origin xyz="-0.003 0.0193 -0.0305" rpy="0 0 0"/>
      <mass value="1.009"/>
      <inertia ixx="0.00443" ixy="0" ixz="0" iyy="0.00449" iyz="0" izz="0.00074"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1065" rpy="0 0 0"/>
      <geometry><capsule radius="0.022" length="0.15"/></geometry>
    </collision>
  </link>
  <link name="FR_calf">
    <inertial>
      <origin xyz="0.0043 0.001 -0.1462" rpy="0 0 0"/>
      <mass value="0.196"/>
      <inertia ixx="0.00149" ixy="0" ixz="0" iyy="0.00148" iyz="0" izz="3.6e-05"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><capsule radius="0.013" length="0.14"/></geometry>
    </collision>
  </link>
  <link name="FR_foot">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>
  <joint name="FR_hip_joint" type="revolute">
    <origin xyz="0.1881 -0.04675 0" rpy="0 0 0"/>
    <parent link="trunk"/>
    <child link="FR_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.863" upper="0.863" effort="23.7" velocity="30.1"/>
  </joint>
  <joint name="FR_thigh_joint" type="revolute">
    <origin xyz="0 -0.08 0" rpy="0 0 0"/>
    <parent link="FR_hip"/>
    <child link="FR_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.686" upper="4.501" effort="23.7" velocity="30.1"/>
  </joint>
  <joint name="FR_calf_joint" type="revolute">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="FR_thigh"/>
    <child link="FR_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.818" upper="-0.888" effort="35.55" velocity="20.06"/>
  </joint>
  <joint name="FR_foot_fixed" type="fixed">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="FR_calf"/>
    <child link="FR_foot"/>
  </joint>
  <link name="FL_hip">
    <inertial>
      <origin xyz="-0.0049 -0.0076 -0.0001" rpy="0 0 0"/>
      <mass value="0.68"/>
      <inertia ixx="0.000334" ixy="0" ixz="0" iyy="0.000619" iyz="0" izz="0.000401"/>
    </inertial>
  </link>
  <link name="FL_thigh">
    <inertial>
      <origin xyz="-0.003 -0.0193 -0.0305" rpy="0 0 0"/>
      <mass value="1.009"/>
      <inertia ixx="0.00443" ixy="0" ixz="0" iyy="0.00449" iyz="0" izz="0.00074"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1065" rpy="0 0 0"/>
      <geometry><capsule radius="0.022" length="0.15"/></geometry>
    </collision>
  </link>
  <link name="FL_calf">
    <inertial>
      <origin xyz="0.0043 0.001 -0.1462" rpy="0 0 0"/>
      <mass value="0.196"/>
      <inertia ixx="0.00149" ixy="0" ixz="0" iyy="0.00148" iyz="0" izz="3.6e-05"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><capsule radius="0.013" length="0.14"/></geometry>
    </collision>
  </link>
  <link name="FL_foot">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>
  <joint name="FL_hip_joint" type="revolute">
    <origin xyz="0.1881 0.04675 0" rpy="0 0 0"/>
    <parent link="trunk"/>
    <child link="FL_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.863" upper="0.863" effort="23.7" velocity="30.1"/>
  </joint>
  <joint name="FL_thigh_joint" type="revolute">
    <origin xyz="0 0.08 0" rpy="0 0 0"/>
    <parent link="FL_hip"/>
    <child link="FL_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.686" upper="4.501" effort="23.7" velocity="30.1"/>
  </joint>
  <joint name="FL_calf_joint" type="revolute">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="FL_thigh"/>
    <child link="FL_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.818" upper="-0.888" effort="35.55" velocity="20.06"/>
  </joint>
  <joint name="FL_foot_fixed" type="fixed">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="FL_calf"/>
    <child link="FL_foot"/>
  </joint>
  <link name="RR_hip">
    <inertial>
      <origin xyz="0.0049 0.0076 -0.0001" rpy="0 0 0"/>
      <mass value="0.68"/>
      <inertia ixx="0.000334" ixy="0" ixz="0" iyy="0.000619" iyz="0" izz="0.000401"/>
    </inertial>
  </link>
  <link name="RR_thigh">
    <inertial>
      <origin xyz="-0.003 0.0193 -0.0305" rpy="0 0 0"/>
      <mass value="1.009"/>
      <inertia ixx="0.00443" ixy="0" ixz="0" iyy="0.00449" iyz="0" izz="0.00074"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1065" rpy="0 0 0"/>
      <geometry><capsule radius="0.022" length="0.15"/></geometry>
    </collision>
  </link>
  <link name="RR_calf">
    <inertial>
      <origin xyz="0.0043 0.001 -0.1462" rpy="0 0 0"/>
      <mass value="0.196"/>
      <inertia ixx="0.00149" ixy="0" ixz="0" iyy="0.00148" iyz="0" izz="3.6e-05"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><capsule radius="0.013" length="0.14"/></geometry>
    </collision>
  </link>
  <link name="RR_foot">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>
  <joint name="RR_hip_joint" type="revolute">
    <origin xyz="-0.1881 -0.04675 0" rpy="0 0 0"/>
    <parent link="trunk"/>
    <child link="RR_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.863" upper="0.863" effort="23.7" velocity="30.1"/>
  </joint>
  <joint name="RR_thigh_joint" type="revolute">
    <origin xyz="0 -0.08 0" rpy="0 0 0"/>
    <parent link="RR_hip"/>
    <child link="RR_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.686" upper="4.501" effort="23.7" velocity="30.1"/>
  </joint>
  <joint name="RR_calf_joint" type="revolute">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="RR_thigh"/>
    <child link="RR_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.818" upper="-0.888" effort="35.55" velocity="20.06"/>
  </joint>
  <joint name="RR_foot_fixed" type="fixed">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="RR_calf"/>
    <child link="RR_foot"/>
  </joint>
  <link name="RL_hip">
    <inertial>
      <origin xyz="0.0049 -0.0076 -0.0001" rpy="0 0 0"/>
      <mass value="0.68"/>
      <inertia ixx="0.000334" ixy="0" ixz="0" iyy="0.000619" iyz="0" izz="0.000401"/>
    </inertial>
  </link>
  <link name="RL_thigh">
    <inertial>
      <origin xyz="-0.003 -0.0193 -0.0305" rpy="0 0 0"/>
      <mass value="1.009"/>
      <inertia ixx="0.00443" ixy="0" ixz="0" iyy="0.00449" iyz="0" izz="0.00074"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1065" rpy="0 0 0"/>
      <geometry><capsule radius="0.022" length="0.15"/></geometry>
    </collision>
  </link>
  <link name="RL_calf">
    <inertial>
      <origin xyz="0.0043 0.001 -0.1462" rpy="0 0 0"/>
      <mass value="0.196"/>
      <inertia ixx="0.00149" ixy="0" ixz="0" iyy="0.00148" iyz="0" izz="3.6e-05"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><capsule radius="0.013" length="0.14"/></geometry>
    </collision>
  </link>
  <link name="RL_foot">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>
  <joint name="RL_hip_joint" type="revolute">
    <origin xyz="-0.1881 0.04675 0" rpy="0 0 0"/>
    <parent link="trunk"/>
    <child link="RL_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.863" upper="0.863" effort="23.7" velocity="30.1"/>
  </joint>
  <joint name="RL_thigh_joint" type="revolute">
    <origin xyz="0 0.08 0" rpy="0 0 0"/>
    <parent link="RL_hip"/>
    <child link="RL_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.686" upper="4.501" effort="23.7" velocity="30.1"/>
  </joint>
  <joint name="RL_calf_joint" type="revolute">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="RL_thigh"/>
    <child link="RL_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.818" upper="-0.888" effort="35.55" velocity="20.06"/>
  </joint>
  <joint name="RL_foot_fixed" type="fixed">
    <origin xyz="0 0 -0.213" rpy="0 0 0"/>
    <parent link="RL_calf"/>
    <child link="RL_foot"/>
  </joint>
</robot>
