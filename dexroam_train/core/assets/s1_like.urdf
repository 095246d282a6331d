<?xml version="1.0"?>
<!-- S1-like kinematic model written by dexroam-train from public numbers:
     planar base (x, y, yaw); torso of three pitch joints ([0,1.4], [-2.3,0], [0,2.3]; links 0.38, 0.39)
     and a yaw joint (+-1.5); head yaw +-1.57, pitch +-1.22; two 7-DoF arms (upper arm 0.309, forearm
     0.277, EE offset 0.15). No meshes, no inertias: kinematics only. Frames used by replay:
     base_link, torso_link, head_link, arm_left_ee, arm_right_ee.
     Offsets not in the public numbers are chosen so that the project's embodiment alignment
     (human chest -> torso, wrists -> EEs, identity calibration) lands in reach: torso pitch chain
     starts 0.45 m above the base (upright torso frame at 1.32 m), shoulders 0.1 m above and
     0.2 m beside the torso frame. -->
<robot name="s1_like">
  <link name="world"/>
  <link name="base_x_link"/>
  <link name="base_y_link"/>
  <link name="base_link"/>
  <joint name="base_x_joint" type="prismatic">
    <parent link="world"/>
    <child link="base_x_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1000" upper="1000" effort="100" velocity="3"/>
  </joint>
  <joint name="base_y_joint" type="prismatic">
    <parent link="base_x_link"/>
    <child link="base_y_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1000" upper="1000" effort="100" velocity="3"/>
  </joint>
  <joint name="base_yaw_joint" type="revolute">
    <parent link="base_y_link"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-100" upper="100" effort="100" velocity="3"/>
  </joint>
  <link name="torso_link1"/>
  <link name="torso_link2"/>
  <link name="torso_link3"/>
  <link name="torso_link"/>
  <joint name="torso_joint1" type="revolute">
    <parent link="base_link"/>
    <child link="torso_link1"/>
    <origin xyz="0 0 0.45" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="1.4" effort="100" velocity="3"/>
  </joint>
  <joint name="torso_joint2" type="revolute">
    <parent link="torso_link1"/>
    <child link="torso_link2"/>
    <origin xyz="0 0 0.38" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.3" upper="0" effort="100" velocity="3"/>
  </joint>
  <joint name="torso_joint3" type="revolute">
    <parent link="torso_link2"/>
    <child link="torso_link3"/>
    <origin xyz="0 0 0.39" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="2.3" effort="100" velocity="3"/>
  </joint>
  <joint name="torso_joint4" type="revolute">
    <parent link="torso_link3"/>
    <child link="torso_link"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="100" velocity="3"/>
  </joint>
  <link name="head_yaw_link"/>
  <link name="head_link"/>
  <joint name="head_yaw_joint" type="revolute">
    <parent link="torso_link"/>
    <child link="head_yaw_link"/>
    <origin xyz="0 0 0.35" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.57" upper="1.57" effort="100" velocity="3"/>
  </joint>
  <joint name="head_pitch_joint" type="revolute">
    <parent link="head_yaw_link"/>
    <child link="head_link"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.22" upper="1.22" effort="100" velocity="3"/>
  </joint>
  <link name="arm_left_link1"/>
  <link name="arm_left_link2"/>
  <link name="arm_left_link3"/>
  <link name="arm_left_link4"/>
  <link name="arm_left_link5"/>
  <link name="arm_left_link6"/>
  <link name="arm_left_link7"/>
  <link name="arm_left_ee"/>
  <joint name="arm_left_joint1" type="revolute">
    <parent link="torso_link"/>
    <child link="arm_left_link1"/>
    <origin xyz="0 0.2 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="100" velocity="3"/>
  </joint>
  <joint name="arm_left_joint2" type="revolute">
    <parent link="arm_left_link1"/>
    <child link="arm_left_link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.3" upper="2.8" effort="100" velocity="3"/>
  </joint>
  <joint name="arm_left_joint3" type="revolute">
    <parent link="arm_left_link2"/>
    <child link="arm_left_link3"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="100" velocity="3"/>
  </joint>
  <joint name="arm_left_joint4" type="revolute">
    <parent link="arm_left_link3"/>
    <child link="arm_left_link4"/>
    <origin xyz="0 0 -0.309" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="0" effort="100" velocity="3"/>
  </joint>
  <joint name="arm_left_joint5" type="revolute">
    <parent link="arm_left_link4"/>
    <child link="arm_left_link5"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="100" velocity="3"/>
  </joint>
  <joint name="arm_left_joint6" type="revolute">
    <parent link="arm_left_link5"/>
    <child link="arm_left_link6"/>
    <origin xyz="0 0 -0.277" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="100" velocity="3"/>
  </joint>
  <joint name="arm_left_joint7" type="revolute">
    <parent link="arm_left_link6"/>
    <child link="arm_left_link7"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.9" upper="2.9" effort="100" velocity="3"/>
  </joint>
  <joint name="arm_left_ee_joint" type="fixed">
    <parent link="arm_left_link7"/>
    <child link="arm_left_ee"/>
    <origin xyz="0 0 -0.15" rpy="0 0 0"/>
  </joint>
  <link name="arm_right_link1"/>
  <link name="arm_right_link2"/>
  <link name="arm_right_link3"/>
  <link name="arm_right_link4"/>
  <link name="arm_right_link5"/>
  <link name="arm_right_link6"/>
  <link name="arm_right_link7"/>
  <link name="arm_right_ee"/>
  <joint name="arm_right_joint1" type="revolute">
    <parent link="torso_link"/>
    <child link="arm_right_link1"/>
    <origin xyz="0 -0.2 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="100" velocity="3"/>
  </joint>
  <joint name="arm_right_joint2" type="revolute">
    <parent link="arm_right_link1"/>
    <child link="arm_right_link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.8" upper="0.3" effort="100" velocity="3"/>
  </joint>
  <joint name="arm_right_joint3" type="revolute">
    <parent link="arm_right_link2"/>
    <child link="arm_right_link3"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="100" velocity="3"/>
  </joint>
  <joint name="arm_right_joint4" type="revolute">
    <parent link="arm_right_link3"/>
    <child link="arm_right_link4"/>
    <origin xyz="0 0 -0.309" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="0" effort="100" velocity="3"/>
  </joint>
  <joint name="arm_right_joint5" type="revolute">
    <parent link="arm_right_link4"/>
    <child link="arm_right_link5"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="100" velocity="3"/>
  </joint>
  <joint name="arm_right_joint6" type="revolute">
    <parent link="arm_right_link5"/>
    <child link="arm_right_link6"/>
    <origin xyz="0 0 -0.277" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="100" velocity="3"/>
  </joint>
  <joint name="arm_right_joint7" type="revolute">
    <parent link="arm_right_link6"/>
    <child link="arm_right_link7"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.9" upper="2.9" effort="100" velocity="3"/>
  </joint>
  <joint name="arm_right_ee_joint" type="fixed">
    <parent link="arm_right_link7"/>
    <child link="arm_right_ee"/>
    <origin xyz="0 0 -0.15" rpy="0 0 0"/>
  </joint>
</robot>
