<?xml version="1.0"?>
<!--
  KUKA LWR IV+ (LWR 4+) for dcreact_ros, written from ../shared/reference/lwr4plus_facts.md:
  - kinematics: fact sheet 2.1 (joint origins are pure z translations, axes z,-y,z,+y,z,-y,z);
  - inertials: Table L-B (Gaz/Flacco/De Luca 2016 feasible set mapped into URDF link frames),
    tensors regularised as in 3.2 (masses and centres of mass unchanged);
  - limits: 2.6 (position +-170/120 deg, velocity 110,110,128,128,204,184,184 deg/s,
    effort 176,176,100,100,100,38,38 Nm);
  - collision: cylinders and spheres of about 0.12 m diameter along each segment.
  Link i frame sits at joint i; lwr_link_7 frame is the flange, and lwr_flange is a fixed frame on it.
  Joint damping and friction are zero: friction is modelled, when wanted, by the simulator.
-->
<robot name="lwr4plus">
  <material name="lwr_orange"><color rgba="1.0 0.45 0.0 1.0"/></material>
  <material name="lwr_grey"><color rgba="0.6 0.6 0.6 1.0"/></material>
  <link name="lwr_link_0">
    <inertial>
      <origin xyz="0.0 0.0 0.055" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.00229" ixy="0.0" ixz="0.0" iyy="0.00216" iyz="0.0" izz="0.00229"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.11"/></geometry>
      <material name="lwr_grey"/>
    </visual>
    <collision>
      <origin xyz="0.0 0.0 0.055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.11"/></geometry>
    </collision>
  </link>
  <joint name="lwr_joint_1" type="revolute">
    <parent link="lwr_link_0"/>
    <child link="lwr_link_1"/>
    <origin xyz="0 0 0.11" rpy="0 0 0"/>
    <axis xyz="0.0 0.0 1.0"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.9198621771937625" effort="176.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="lwr_link_1">
    <inertial>
      <origin xyz="-0.0216387515 0.0376881829 0.2105" rpy="0 0 0"/>
      <mass value="4.1948152162"/>
      <inertia ixx="0.019212" ixy="-0.0053329" ixz="0.0041268" iyy="0.019212" iyz="-0.0041268" izz="0.017073"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.10025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2005"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0.0 0.0 0.10025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2005"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0 0.0 0.2005" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0.0 0.0 0.2005" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
    </collision>
  </link>
  <joint name="lwr_joint_2" type="revolute">
    <parent link="lwr_link_1"/>
    <child link="lwr_link_2"/>
    <origin xyz="0 0 0.2005" rpy="0 0 0"/>
    <axis xyz="0.0 -1.0 0.0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="1.9198621771937625" effort="176.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="lwr_link_2">
    <inertial>
      <origin xyz="0.0003284751 -0.0041132249 0.0823647642" rpy="0 0 0"/>
      <mass value="4.2996847737"/>
      <inertia ixx="0.047932" ixy="-4.53e-06" ixz="0.00011661" iyy="0.05" iyz="-0.00090432" izz="0.0021226"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0.0 0.0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
    </collision>
  </link>
  <joint name="lwr_joint_3" type="revolute">
    <parent link="lwr_link_2"/>
    <child link="lwr_link_3"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0.0 0.0 1.0"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="2.234021442552742" effort="100.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="lwr_link_3">
    <inertial>
      <origin xyz="0.0002593328 -0.000100257 0.0862568155" rpy="0 0 0"/>
      <mass value="3.658530333"/>
      <inertia ixx="0.048075" ixy="-1.15e-06" ixz="0.00027142" iyy="0.05" iyz="0.00056403" izz="0.0019583"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0.0 0.0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0 0.0 0.2" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0.0 0.0 0.2" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
    </collision>
  </link>
  <joint name="lwr_joint_4" type="revolute">
    <parent link="lwr_link_3"/>
    <child link="lwr_link_4"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0.0 1.0 0.0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="2.234021442552742" effort="100.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="lwr_link_4">
    <inertial>
      <origin xyz="-0.0014648843 -4.61e-05 0.148580959" rpy="0 0 0"/>
      <mass value="2.3846673548"/>
      <inertia ixx="0.0124233226" ixy="2.25e-07" ixz="-0.0005187982" iyy="0.0072708907" iyz="-0.0005484476" izz="0.0099884782"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0.0 0.0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
    </collision>
  </link>
  <joint name="lwr_joint_5" type="revolute">
    <parent link="lwr_link_4"/>
    <child link="lwr_link_5"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0.0 0.0 1.0"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="3.5604716740684323" effort="100.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="lwr_link_5">
    <inertial>
      <origin xyz="-0.0003791484 0.0101255137 0.1346473869" rpy="0 0 0"/>
      <mass value="1.7035567183"/>
      <inertia ixx="0.0081375" ixy="2.35e-05" ixz="-0.00015461" iyy="0.0079425" iyz="0.0034972" izz="0.0038296"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.095" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.19"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0.0 0.0 0.095" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.19"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0 0.0 0.19" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0.0 0.0 0.19" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </collision>
  </link>
  <joint name="lwr_joint_6" type="revolute">
    <parent link="lwr_link_5"/>
    <child link="lwr_link_6"/>
    <origin xyz="0 0 0.19" rpy="0 0 0"/>
    <axis xyz="0.0 -1.0 0.0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="3.2114058236695664" effort="38.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="lwr_link_6">
    <inertial>
      <origin xyz="0.0020739022 0.0586184696 -0.044799983" rpy="0 0 0"/>
      <mass value="0.4000713156"/>
      <inertia ixx="0.0021626" ixy="2.86e-05" ixz="-1.74e-05" iyy="0.0018012" iyz="-0.00055615" izz="0.0036316"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.049" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.058"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0.0 0.0 0.049" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.058"/></geometry>
    </collision>
  </link>
  <joint name="lwr_joint_7" type="revolute">
    <parent link="lwr_link_6"/>
    <child link="lwr_link_7"/>
    <origin xyz="0 0 0.078" rpy="0 0 0"/>
    <axis xyz="0.0 0.0 1.0"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="3.2114058236695664" effort="38.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="lwr_link_7">
    <inertial>
      <origin xyz="-0.0004601303 0.0014789221 -0.0064391718" rpy="0 0 0"/>
      <mass value="0.6501439811"/>
      <inertia ixx="5.82e-05" ixy="-3.98e-07" ixz="0.0" iyy="8.05e-05" iyz="0.0" izz="0.00011875"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 -0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.02"/></geometry>
      <material name="lwr_grey"/>
    </visual>
    <collision>
      <origin xyz="0.0 0.0 -0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.02"/></geometry>
    </collision>
  </link>
  <!-- The flange frame: massless in reality; a tiny explicit inertial keeps PyBullet from giving it 1 kg. -->
  <link name="lwr_flange">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1e-06"/>
      <inertia ixx="1e-12" ixy="0" ixz="0" iyy="1e-12" iyz="0" izz="1e-12"/>
    </inertial>
  </link>
  <joint name="lwr_flange_joint" type="fixed">
    <parent link="lwr_link_7"/>
    <child link="lwr_flange"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
