<?xml version="1.0"?>
<!--
  humanoid.urdf: the 18-part, 34-revolute-joint body of Knossow, Ronfard, Horaud and Devernay,
  "Tracking with the kinematics of extremal contours" (ACCV 2006). With the free-flyer that
  tracker.body adds at the pelvis: nq = 41, nv = 40.

  THIS FILE IS THE SOURCE OF TRUTH of the body: kinematics, joint limits, cone shapes, keypoints.
  The <visual> meshes are generated from the <tracker:cone> elements by model/make_meshes.py;
  tests/test_model.py checks that they agree. Edit this file, then run make_meshes.py.

  Conventions: metres, radians. Neutral pose (all joint angles 0): standing upright, arms hanging
  along the body, palms facing the thighs; world Z up, x forward, y to the subject's left.

  Proportions: an adult of stature H = 1.75 m, segment lengths and joint heights as fractions of H
  from D. A. Winter, "Biomechanics and Motor Control of Human Movement", 4th ed. (2009), Fig. 4.1
  (ankle 0.039H, knee 0.285H, hip 0.530H, shoulder 0.818H, upper arm 0.186H, forearm 0.146H,
  hand 0.108H, foot length 0.152H, foot width 0.055H). Joint centre widths: hip joint centres
  0.100H apart and shoulder joint centres 0.220H apart (inside Winter's outer hip and shoulder
  breadths, 0.191H and 0.259H). Trunk split: lumbar joint at 0.600H (navel), thoracic joint at
  0.720H (chest), neck base at 0.845H. Cone radii from typical adult male circumferences
  (approximately the ANSUR II means, Gordon et al. 2014): they are rough, like the paper's.
  Placement of the flesh about the joints (where the silhouettes put the joints): the pelvis cone
  25 mm ahead of the hip joint centres, the shank cones tilted so that their ankle ends are 30 mm
  behind the knee-ankle line (the calf), and the big toe keypoints on the medial side of the
  foot's tip: measured as the tracked joints' mean
  offsets on five skinned training bodies (bench/bench_placement.py, docs/results.md).

  Joint limits: American Academy of Orthopaedic Surgeons normal ranges of motion (Greene and
  Heckman, "The Clinical Measurement of Joint Motion", AAOS 1994), in radians. Spine: the AAOS
  thoracolumbar ranges (flexion 80, extension 25, lateral bending 35, rotation 45 deg) split
  evenly between the lumbar (abdomen) and thoracic (torso) joints. Neck (head): AAOS cervical
  flexion 45 / extension 45, lateral bending 45. Joints AAOS does not tabulate: sternoclavicular
  (elevation 45 / depression 10, protraction and retraction 25, axial rotation 30 deg; approximate,
  after Ludewig et al., J Bone Joint Surg Am 2009) and knee axial rotation (30 deg each way,
  the tibial rotation range at 90 deg of flexion).

  <tracker:cone a b k z1 z2 xyz rpy/> (see docs/conventions.md): one truncated elliptical cone per
  body part, X(theta, z) = (a(1+kz)cos(theta), b(1+kz)sin(theta), z), z in [z1, z2], in a cone
  frame placed in the link frame by xyz / rpy (URDF convention, rpy = fixed-axis roll, pitch, yaw).
-->
<robot name="humanoid" xmlns:tracker="https://github.com/tracker-mocap/tracker/urdf">
  <material name="pelvis"><color rgba="0.55 0.35 0.75 1"/></material>
  <material name="abdomen"><color rgba="0.45 0.45 0.8 1"/></material>
  <material name="torso"><color rgba="0.3 0.5 0.85 1"/></material>
  <material name="head"><color rgba="0.95 0.75 0.55 1"/></material>
  <material name="clavicle"><color rgba="0.6 0.6 0.6 1"/></material>
  <material name="upper_arm"><color rgba="0.9 0.4 0.3 1"/></material>
  <material name="forearm"><color rgba="0.95 0.6 0.2 1"/></material>
  <material name="hand"><color rgba="0.95 0.85 0.3 1"/></material>
  <material name="thigh"><color rgba="0.25 0.7 0.45 1"/></material>
  <material name="shank"><color rgba="0.2 0.6 0.7 1"/></material>
  <material name="foot"><color rgba="0.4 0.4 0.4 1"/></material>
  <!-- ===== trunk and head ===== -->
  <!-- pelvis: origin at the midpoint of the hip joint centres (keypoint Hip), 0.530H above the floor -->
  <link name="pelvis">
    <tracker:cone a="0.11" b="0.16" k="-0.6" z1="-0.08" z2="0.1225" xyz="0.025 0 0" rpy="0 0 0"/>
    <visual>
      <origin xyz="0.025 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/pelvis.stl"/></geometry>
      <material name="pelvis"/>
    </visual>
  </link>
  <link name="Hip"/>
  <joint name="Hip_keypoint" type="fixed">
    <parent link="pelvis"/>
    <child link="Hip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="abdomen_link1"/>
  <joint name="abdomen_flexion" type="revolute">
    <parent link="pelvis"/>
    <child link="abdomen_link1"/>
    <origin xyz="0 0 0.1225" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.218166" upper="0.698132" effort="100" velocity="10"/>  <!-- [-12.5, 40] deg -->
  </joint>
  <link name="abdomen_link2"/>
  <joint name="abdomen_lateral" type="revolute">
    <parent link="abdomen_link1"/>
    <child link="abdomen_link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.305433" upper="0.305433" effort="100" velocity="10"/>  <!-- [-17.5, 17.5] deg -->
  </joint>
  <joint name="abdomen_rotation" type="revolute">
    <parent link="abdomen_link2"/>
    <child link="abdomen"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.392699" upper="0.392699" effort="100" velocity="10"/>  <!-- [-22.5, 22.5] deg -->
  </joint>
  <!-- abdomen: lumbar joint at 0.600H -->
  <link name="abdomen">
    <tracker:cone a="0.105" b="0.14" k="0.4" z1="0" z2="0.21" xyz="0 0 0" rpy="0 0 0"/>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/abdomen.stl"/></geometry>
      <material name="abdomen"/>
    </visual>
  </link>
  <link name="torso_link1"/>
  <joint name="torso_flexion" type="revolute">
    <parent link="abdomen"/>
    <child link="torso_link1"/>
    <origin xyz="0 0 0.21" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.218166" upper="0.698132" effort="100" velocity="10"/>  <!-- [-12.5, 40] deg -->
  </joint>
  <link name="torso_link2"/>
  <joint name="torso_lateral" type="revolute">
    <parent link="torso_link1"/>
    <child link="torso_link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.305433" upper="0.305433" effort="100" velocity="10"/>  <!-- [-17.5, 17.5] deg -->
  </joint>
  <joint name="torso_rotation" type="revolute">
    <parent link="torso_link2"/>
    <child link="torso"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.392699" upper="0.392699" effort="100" velocity="10"/>  <!-- [-22.5, 22.5] deg -->
  </joint>
  <!-- torso (chest): thoracic joint at 0.720H -->
  <link name="torso">
    <tracker:cone a="0.115" b="0.16" k="-0.5" z1="0" z2="0.2188" xyz="0 0 0" rpy="0 0 0"/>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/torso.stl"/></geometry>
      <material name="torso"/>
    </visual>
  </link>
  <link name="head_link1"/>
  <joint name="head_flexion" type="revolute">
    <parent link="torso"/>
    <child link="head_link1"/>
    <origin xyz="0 0 0.2188" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.785398" upper="0.785398" effort="100" velocity="10"/>  <!-- [-45, 45] deg -->
  </joint>
  <joint name="head_lateral" type="revolute">
    <parent link="head_link1"/>
    <child link="head"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.785398" upper="0.785398" effort="100" velocity="10"/>  <!-- [-45, 45] deg -->
  </joint>
  <!-- head: neck-base joint at 0.845H (keypoint Neck), vertex at H -->
  <link name="head">
    <tracker:cone a="0.1" b="0.085" k="-0.2" z1="0.045" z2="0.2712" xyz="0 0 0" rpy="0 0 0"/>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/head.stl"/></geometry>
      <material name="head"/>
    </visual>
  </link>
  <link name="Neck"/>
  <joint name="Neck_keypoint" type="fixed">
    <parent link="head"/>
    <child link="Neck"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="Head"/>
  <joint name="Head_keypoint" type="fixed">
    <parent link="head"/>
    <child link="Head"/>
    <origin xyz="0 0 0.1592" rpy="0 0 0"/>
  </joint>
  <!-- ===== right arm ===== -->
  <link name="clavicle_r_link1"/>
  <joint name="clavicle_r_elevation" type="revolute">
    <parent link="torso"/>
    <child link="clavicle_r_link1"/>
    <origin xyz="0.03 -0.02 0.1665" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-0.174533" upper="0.785398" effort="100" velocity="10"/>  <!-- [-10, 45] deg -->
  </joint>
  <link name="clavicle_r_link2"/>
  <joint name="clavicle_r_protraction" type="revolute">
    <parent link="clavicle_r_link1"/>
    <child link="clavicle_r_link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.436332" upper="0.436332" effort="100" velocity="10"/>  <!-- [-25, 25] deg -->
  </joint>
  <joint name="clavicle_r_rotation" type="revolute">
    <parent link="clavicle_r_link2"/>
    <child link="clavicle_r"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.523599" upper="0.523599" effort="100" velocity="10"/>  <!-- [-30, 30] deg -->
  </joint>
  <!-- right clavicle: sternoclavicular joint on the torso, lateral end at the shoulder joint centre -->
  <link name="clavicle_r">
    <tracker:cone a="0.035" b="0.035" k="0" z1="0" z2="0.175161" xyz="0 0 0" rpy="1.54225 -0.00496232 -0.172049"/>
    <visual>
      <origin xyz="0 0 0" rpy="1.54225 -0.00496232 -0.172049"/>
      <geometry><mesh filename="meshes/clavicle_r.stl"/></geometry>
      <material name="clavicle"/>
    </visual>
  </link>
  <link name="shoulder_r_link1"/>
  <joint name="shoulder_r_flexion" type="revolute">
    <parent link="clavicle_r"/>
    <child link="shoulder_r_link1"/>
    <origin xyz="-0.03 -0.1725 0.005" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.047198" upper="3.141593" effort="100" velocity="10"/>  <!-- [-60, 180] deg -->
  </joint>
  <link name="shoulder_r_link2"/>
  <joint name="shoulder_r_abduction" type="revolute">
    <parent link="shoulder_r_link1"/>
    <child link="shoulder_r_link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-0.523599" upper="3.141593" effort="100" velocity="10"/>  <!-- [-30, 180] deg -->
  </joint>
  <joint name="shoulder_r_rotation" type="revolute">
    <parent link="shoulder_r_link2"/>
    <child link="upper_arm_r"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.570796" upper="1.221730" effort="100" velocity="10"/>  <!-- [-90, 70] deg -->
  </joint>
  <!-- right upper arm: 0.186H -->
  <link name="upper_arm_r">
    <tracker:cone a="0.05" b="0.05" k="-0.6" z1="0" z2="0.3255" xyz="0 0 0" rpy="3.14159 0 0"/>
    <visual>
      <origin xyz="0 0 0" rpy="3.14159 0 0"/>
      <geometry><mesh filename="meshes/upper_arm_r.stl"/></geometry>
      <material name="upper_arm"/>
    </visual>
  </link>
  <link name="RShoulder"/>
  <joint name="RShoulder_keypoint" type="fixed">
    <parent link="upper_arm_r"/>
    <child link="RShoulder"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="elbow_r_link1"/>
  <joint name="elbow_r_flexion" type="revolute">
    <parent link="upper_arm_r"/>
    <child link="elbow_r_link1"/>
    <origin xyz="0 0 -0.3255" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.000000" upper="2.617994" effort="100" velocity="10"/>  <!-- [0, 150] deg -->
  </joint>
  <joint name="elbow_r_pronation" type="revolute">
    <parent link="elbow_r_link1"/>
    <child link="forearm_r"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.396263" upper="1.396263" effort="100" velocity="10"/>  <!-- [-80, 80] deg -->
  </joint>
  <!-- right forearm: 0.146H -->
  <link name="forearm_r">
    <tracker:cone a="0.042" b="0.042" k="-1.3" z1="0" z2="0.2555" xyz="0 0 0" rpy="3.14159 0 0"/>
    <visual>
      <origin xyz="0 0 0" rpy="3.14159 0 0"/>
      <geometry><mesh filename="meshes/forearm_r.stl"/></geometry>
      <material name="forearm"/>
    </visual>
  </link>
  <link name="RElbow"/>
  <joint name="RElbow_keypoint" type="fixed">
    <parent link="forearm_r"/>
    <child link="RElbow"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <!-- right hand: 0.108H, rigid on the forearm -->
  <link name="hand_r">
    <tracker:cone a="0.045" b="0.018" k="-1.5" z1="0" z2="0.1701" xyz="0 0 0" rpy="3.14159 0 0"/>
    <visual>
      <origin xyz="0 0 0" rpy="3.14159 0 0"/>
      <geometry><mesh filename="meshes/hand_r.stl"/></geometry>
      <material name="hand"/>
    </visual>
  </link>
  <joint name="wrist_r" type="fixed">
    <parent link="forearm_r"/>
    <child link="hand_r"/>
    <origin xyz="0 0 -0.2555" rpy="0 0 0"/>
  </joint>
  <link name="RWrist"/>
  <joint name="RWrist_keypoint" type="fixed">
    <parent link="hand_r"/>
    <child link="RWrist"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <!-- ===== left arm ===== -->
  <link name="clavicle_l_link1"/>
  <joint name="clavicle_l_elevation" type="revolute">
    <parent link="torso"/>
    <child link="clavicle_l_link1"/>
    <origin xyz="0.03 0.02 0.1665" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.174533" upper="0.785398" effort="100" velocity="10"/>  <!-- [-10, 45] deg -->
  </joint>
  <link name="clavicle_l_link2"/>
  <joint name="clavicle_l_protraction" type="revolute">
    <parent link="clavicle_l_link1"/>
    <child link="clavicle_l_link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.436332" upper="0.436332" effort="100" velocity="10"/>  <!-- [-25, 25] deg -->
  </joint>
  <joint name="clavicle_l_rotation" type="revolute">
    <parent link="clavicle_l_link2"/>
    <child link="clavicle_l"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.523599" upper="0.523599" effort="100" velocity="10"/>  <!-- [-30, 30] deg -->
  </joint>
  <!-- left clavicle: sternoclavicular joint on the torso, lateral end at the shoulder joint centre -->
  <link name="clavicle_l">
    <tracker:cone a="0.035" b="0.035" k="0" z1="0" z2="0.175161" xyz="0 0 0" rpy="-1.54225 -0.00496232 0.172049"/>
    <visual>
      <origin xyz="0 0 0" rpy="-1.54225 -0.00496232 0.172049"/>
      <geometry><mesh filename="meshes/clavicle_l.stl"/></geometry>
      <material name="clavicle"/>
    </visual>
  </link>
  <link name="shoulder_l_link1"/>
  <joint name="shoulder_l_flexion" type="revolute">
    <parent link="clavicle_l"/>
    <child link="shoulder_l_link1"/>
    <origin xyz="-0.03 0.1725 0.005" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.047198" upper="3.141593" effort="100" velocity="10"/>  <!-- [-60, 180] deg -->
  </joint>
  <link name="shoulder_l_link2"/>
  <joint name="shoulder_l_abduction" type="revolute">
    <parent link="shoulder_l_link1"/>
    <child link="shoulder_l_link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.523599" upper="3.141593" effort="100" velocity="10"/>  <!-- [-30, 180] deg -->
  </joint>
  <joint name="shoulder_l_rotation" type="revolute">
    <parent link="shoulder_l_link2"/>
    <child link="upper_arm_l"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-1.570796" upper="1.221730" effort="100" velocity="10"/>  <!-- [-90, 70] deg -->
  </joint>
  <!-- left upper arm: 0.186H -->
  <link name="upper_arm_l">
    <tracker:cone a="0.05" b="0.05" k="-0.6" z1="0" z2="0.3255" xyz="0 0 0" rpy="3.14159 0 0"/>
    <visual>
      <origin xyz="0 0 0" rpy="3.14159 0 0"/>
      <geometry><mesh filename="meshes/upper_arm_l.stl"/></geometry>
      <material name="upper_arm"/>
    </visual>
  </link>
  <link name="LShoulder"/>
  <joint name="LShoulder_keypoint" type="fixed">
    <parent link="upper_arm_l"/>
    <child link="LShoulder"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="elbow_l_link1"/>
  <joint name="elbow_l_flexion" type="revolute">
    <parent link="upper_arm_l"/>
    <child link="elbow_l_link1"/>
    <origin xyz="0 0 -0.3255" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.000000" upper="2.617994" effort="100" velocity="10"/>  <!-- [0, 150] deg -->
  </joint>
  <joint name="elbow_l_pronation" type="revolute">
    <parent link="elbow_l_link1"/>
    <child link="forearm_l"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-1.396263" upper="1.396263" effort="100" velocity="10"/>  <!-- [-80, 80] deg -->
  </joint>
  <!-- left forearm: 0.146H -->
  <link name="forearm_l">
    <tracker:cone a="0.042" b="0.042" k="-1.3" z1="0" z2="0.2555" xyz="0 0 0" rpy="3.14159 0 0"/>
    <visual>
      <origin xyz="0 0 0" rpy="3.14159 0 0"/>
      <geometry><mesh filename="meshes/forearm_l.stl"/></geometry>
      <material name="forearm"/>
    </visual>
  </link>
  <link name="LElbow"/>
  <joint name="LElbow_keypoint" type="fixed">
    <parent link="forearm_l"/>
    <child link="LElbow"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <!-- left hand: 0.108H, rigid on the forearm -->
  <link name="hand_l">
    <tracker:cone a="0.045" b="0.018" k="-1.5" z1="0" z2="0.1701" xyz="0 0 0" rpy="3.14159 0 0"/>
    <visual>
      <origin xyz="0 0 0" rpy="3.14159 0 0"/>
      <geometry><mesh filename="meshes/hand_l.stl"/></geometry>
      <material name="hand"/>
    </visual>
  </link>
  <joint name="wrist_l" type="fixed">
    <parent link="forearm_l"/>
    <child link="hand_l"/>
    <origin xyz="0 0 -0.2555" rpy="0 0 0"/>
  </joint>
  <link name="LWrist"/>
  <joint name="LWrist_keypoint" type="fixed">
    <parent link="hand_l"/>
    <child link="LWrist"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <!-- ===== right leg ===== -->
  <link name="hip_r_link1"/>
  <joint name="hip_r_flexion" type="revolute">
    <parent link="pelvis"/>
    <child link="hip_r_link1"/>
    <origin xyz="0 -0.0875 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.523599" upper="2.094395" effort="100" velocity="10"/>  <!-- [-30, 120] deg -->
  </joint>
  <link name="hip_r_link2"/>
  <joint name="hip_r_abduction" type="revolute">
    <parent link="hip_r_link1"/>
    <child link="hip_r_link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-0.523599" upper="0.785398" effort="100" velocity="10"/>  <!-- [-30, 45] deg -->
  </joint>
  <joint name="hip_r_rotation" type="revolute">
    <parent link="hip_r_link2"/>
    <child link="thigh_r"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.785398" upper="0.785398" effort="100" velocity="10"/>  <!-- [-45, 45] deg -->
  </joint>
  <!-- right thigh: hip 0.530H to knee 0.285H -->
  <link name="thigh_r">
    <tracker:cone a="0.085" b="0.08" k="-0.82" z1="0" z2="0.4288" xyz="0 0 0" rpy="3.14159 0 0"/>
    <visual>
      <origin xyz="0 0 0" rpy="3.14159 0 0"/>
      <geometry><mesh filename="meshes/thigh_r.stl"/></geometry>
      <material name="thigh"/>
    </visual>
  </link>
  <link name="RHip"/>
  <joint name="RHip_keypoint" type="fixed">
    <parent link="thigh_r"/>
    <child link="RHip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="knee_r_link1"/>
  <joint name="knee_r_flexion" type="revolute">
    <parent link="thigh_r"/>
    <child link="knee_r_link1"/>
    <origin xyz="0 0 -0.4288" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.000000" upper="2.356194" effort="100" velocity="10"/>  <!-- [0, 135] deg -->
  </joint>
  <joint name="knee_r_rotation" type="revolute">
    <parent link="knee_r_link1"/>
    <child link="shank_r"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.523599" upper="0.523599" effort="100" velocity="10"/>  <!-- [-30, 30] deg -->
  </joint>
  <!-- right shank: knee 0.285H to ankle 0.039H -->
  <link name="shank_r">
    <tracker:cone a="0.055" b="0.05" k="-0.845" z1="0" z2="0.4304" xyz="0 0 0" rpy="3.14159 0.0698 0"/>
    <visual>
      <origin xyz="0 0 0" rpy="3.14159 0.0698 0"/>
      <geometry><mesh filename="meshes/shank_r.stl"/></geometry>
      <material name="shank"/>
    </visual>
  </link>
  <link name="RKnee"/>
  <joint name="RKnee_keypoint" type="fixed">
    <parent link="shank_r"/>
    <child link="RKnee"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <!-- right foot: 0.152H long, rigid on the shank -->
  <link name="foot_r">
    <tracker:cone a="0.035" b="0.045" k="0.3" z1="-0.06" z2="0.206" xyz="0 0 -0.03" rpy="0 1.5708 0"/>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 1.5708 0"/>
      <geometry><mesh filename="meshes/foot_r.stl"/></geometry>
      <material name="foot"/>
    </visual>
  </link>
  <joint name="ankle_r" type="fixed">
    <parent link="shank_r"/>
    <child link="foot_r"/>
    <origin xyz="0 0 -0.4304" rpy="0 0 0"/>
  </joint>
  <link name="RAnkle"/>
  <joint name="RAnkle_keypoint" type="fixed">
    <parent link="foot_r"/>
    <child link="RAnkle"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="RBigToe"/>
  <joint name="RBigToe_keypoint" type="fixed">
    <parent link="foot_r"/>
    <child link="RBigToe"/>
    <origin xyz="0.186 0.01 -0.0333" rpy="0 0 0"/>
  </joint>
  <!-- ===== left leg ===== -->
  <link name="hip_l_link1"/>
  <joint name="hip_l_flexion" type="revolute">
    <parent link="pelvis"/>
    <child link="hip_l_link1"/>
    <origin xyz="0 0.0875 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.523599" upper="2.094395" effort="100" velocity="10"/>  <!-- [-30, 120] deg -->
  </joint>
  <link name="hip_l_link2"/>
  <joint name="hip_l_abduction" type="revolute">
    <parent link="hip_l_link1"/>
    <child link="hip_l_link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.523599" upper="0.785398" effort="100" velocity="10"/>  <!-- [-30, 45] deg -->
  </joint>
  <joint name="hip_l_rotation" type="revolute">
    <parent link="hip_l_link2"/>
    <child link="thigh_l"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.785398" upper="0.785398" effort="100" velocity="10"/>  <!-- [-45, 45] deg -->
  </joint>
  <!-- left thigh: hip 0.530H to knee 0.285H -->
  <link name="thigh_l">
    <tracker:cone a="0.085" b="0.08" k="-0.82" z1="0" z2="0.4288" xyz="0 0 0" rpy="3.14159 0 0"/>
    <visual>
      <origin xyz="0 0 0" rpy="3.14159 0 0"/>
      <geometry><mesh filename="meshes/thigh_l.stl"/></geometry>
      <material name="thigh"/>
    </visual>
  </link>
  <link name="LHip"/>
  <joint name="LHip_keypoint" type="fixed">
    <parent link="thigh_l"/>
    <child link="LHip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="knee_l_link1"/>
  <joint name="knee_l_flexion" type="revolute">
    <parent link="thigh_l"/>
    <child link="knee_l_link1"/>
    <origin xyz="0 0 -0.4288" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.000000" upper="2.356194" effort="100" velocity="10"/>  <!-- [0, 135] deg -->
  </joint>
  <joint name="knee_l_rotation" type="revolute">
    <parent link="knee_l_link1"/>
    <child link="shank_l"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.523599" upper="0.523599" effort="100" velocity="10"/>  <!-- [-30, 30] deg -->
  </joint>
  <!-- left shank: knee 0.285H to ankle 0.039H -->
  <link name="shank_l">
    <tracker:cone a="0.055" b="0.05" k="-0.845" z1="0" z2="0.4304" xyz="0 0 0" rpy="3.14159 0.0698 0"/>
    <visual>
      <origin xyz="0 0 0" rpy="3.14159 0.0698 0"/>
      <geometry><mesh filename="meshes/shank_l.stl"/></geometry>
      <material name="shank"/>
    </visual>
  </link>
  <link name="LKnee"/>
  <joint name="LKnee_keypoint" type="fixed">
    <parent link="shank_l"/>
    <child link="LKnee"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <!-- left foot: 0.152H long, rigid on the shank -->
  <link name="foot_l">
    <tracker:cone a="0.035" b="0.045" k="0.3" z1="-0.06" z2="0.206" xyz="0 0 -0.03" rpy="0 1.5708 0"/>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 1.5708 0"/>
      <geometry><mesh filename="meshes/foot_l.stl"/></geometry>
      <material name="foot"/>
    </visual>
  </link>
  <joint name="ankle_l" type="fixed">
    <parent link="shank_l"/>
    <child link="foot_l"/>
    <origin xyz="0 0 -0.4304" rpy="0 0 0"/>
  </joint>
  <link name="LAnkle"/>
  <joint name="LAnkle_keypoint" type="fixed">
    <parent link="foot_l"/>
    <child link="LAnkle"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="LBigToe"/>
  <joint name="LBigToe_keypoint" type="fixed">
    <parent link="foot_l"/>
    <child link="LBigToe"/>
    <origin xyz="0.186 -0.01 -0.0333" rpy="0 0 0"/>
  </joint>
</robot>
