<!--
  amp_humanoid.xml: the project's default humanoid, the standard AMP / DeepMimic "humanoid3d"
  character as a MuJoCo model with serial hinges. Written for this project (not a copy of any
  published file); every number below is a published fact, and where it comes from is said next
  to it (sources are summarised in ../shared/AMP_REFERENCE.md, section 9).

  Conventions
  - Units: SI (metres, kilograms, seconds, newtons, newton-metres), angles in RADIANS.
  - Frame: Z up, X forward, Y to the character's left. Zero pose = standing straight, ARMS
    HANGING DOWN along the body (the Isaac Gym / ProtoMotions arms-down variant, not MimicKit's
    T-pose), so every body frame is aligned with the world frame at q = 0.
  - Skeleton: 15 bodies, listed here in depth-first order (MuJoCo body ids 1..15):
      pelvis, torso, head,
      right_upper_arm, right_lower_arm, right_hand,
      left_upper_arm, left_lower_arm, left_hand,
      right_thigh, right_shin, right_foot,
      left_thigh, left_shin, left_foot.
  - Degrees of freedom: the pelvis is the root with a free joint (nq 7, nv 6); abdomen, neck,
    shoulders, hips and ankles are DeepMimic's spherical joints written as three serial hinges
    about the body's x, y, z axes, in that order (R = Rx(a) Ry(b) Rz(c), intrinsic XYZ Euler);
    elbows and knees are single hinges about y; hands have no joint.
    Hinges: 8 x 3 + 4 x 1 = 28, so nq = 35, nv = 34, nu = 28.
  - Body offsets: DeepMimic humanoid3d attach offsets (data/characters/humanoid3d.txt, Y up)
    mapped to Z up with C = Rx(+90 deg), i.e. (x, y, z)_dm -> (x, -z, y); DeepMimic's right side
    is +z, so here it is -y.
  - Masses: DeepMimic humanoid3d body masses (kg): root 6, chest 14, neck 2, thigh 4.5, shin 3,
    foot 1, upper arm 1.5, forearm 1, hand 0.5; total 45 kg. Each geom has an explicit `mass`,
    and the geom masses of a body add up to exactly its published mass (all values are exact
    binary fractions). Inertias follow from the geoms (MuJoCo's inertia-from-geom, uniform
    density per geom).
  - Geometry (spheres, capsules, box feet): the shapes and sizes of the published AMP MJCF
    humanoid (MimicKit data/assets/humanoid/humanoid.xml), with the arm geoms turned to hang
    along -z.
  - Joint ranges: MimicKit humanoid.xml (AMP_REFERENCE section 9 table) for abdomen, neck, hips,
    knees and ankles. Shoulders and elbows: the table's values are written for MimicKit's T-pose
    arm frames, which a hinge triple cannot carry over to an arms-down frame (the axes change
    roles: the T-pose y is the arm's twist axis, here it is z). So the shoulders use the ranges
    published for the same skeleton with arms down (Isaac Gym / ProtoMotions amp_humanoid.xml:
    right x [-180, 45] deg, y [-180, 60] deg, z [-90, 90] deg; left x mirrored), and the elbows
    the table's 160 deg of flexion about y, [-2.7925, 0] (negative = forearm forward).
  - Armature (kg m^2, rotor inertia added to the joint's diagonal of the mass matrix):
    0.02 at abdomen, shoulders, hips, knees; 0.01 at neck, elbows, ankles (MimicKit).
  - Actuation: DeepMimic's PD controllers (humanoid3d_ctrl.txt) as MuJoCo `position`
    actuators, one per hinge, in joint order:
      force = kp (ctrl - q) - kv qdot, clamped to forcerange; ctrl = PD target angle (rad),
      clamped to ctrlrange = the joint's range.
    kp/kv (N m/rad, N m s/rad): abdomen 1000/100, neck 100/10, shoulder 400/40, elbow 300/30,
    hip 500/50, knee 500/50, ankle 400/40.
    Torque limits (N m, DeepMimic humanoid3d.txt): abdomen 200, neck 50, shoulder 100,
    elbow 60 (MimicKit uses 70), hip 200, knee 150, ankle 90.
    The joints themselves have no stiffness and no damping: all of PD lives in the actuators.
  - Contact: friction 1.0 (sliding; MuJoCo's default torsional/rolling coefficients),
    condim 3, on every geom and on the ground plane.
  - Time step: 1/120 s (the AMP simulation rate, 120 Hz; 4 substeps per 30 Hz control step),
    integrated with MuJoCo's implicitfast integrator (see the <option> element).
  - Initial height: the pelvis is placed at z = 0.881416 m so that, at the zero pose, the
    bottoms of the foot boxes are exactly at z = 0:
      0.421546 (hip to knee) + 0.40987 (knee to ankle) + 0.0225 (box centre below ankle)
      + 0.0275 (box half-height) = 0.881416.
-->
<mujoco model="amp_humanoid">
  <!-- Angles in this file (joint ranges, ctrlrange) are radians. -->
  <compiler angle="radian"/>

  <!--
    120 Hz simulation; gravity is MuJoCo's default (0, 0, -9.81) m/s^2.
    integrator="implicitfast": the PD damping kv is integrated implicitly, as PhysX integrates
    its drives in the published AMP setups. With MuJoCo's explicit default (Euler) these gains
    are unstable at 120 Hz: a foot in the air has about 0.015 kg m^2 of inertia about its ankle
    (armature included), and kv dt / I = 40 * (1/120) / 0.015 = 22 >> 2, so the standing
    humanoid diverges within seconds (checked with MuJoCo 4.0.1). qacc of mj_forward does not
    depend on the integrator.
  -->
  <option timestep="0.00833333333" integrator="implicitfast"/>

  <default>
    <!-- Every joint below is a limited hinge unless it says otherwise. -->
    <joint type="hinge" limited="true"/>
    <!-- Contact properties shared by all geoms: 3-D friction cone, sliding friction 1.0. -->
    <geom condim="3" friction="1.0 0.005 0.0001"/>
    <!-- PD actuators: the target and the torque are both clamped. -->
    <position ctrllimited="true" forcelimited="true"/>
  </default>

  <worldbody>
    <!-- Ground: the infinite plane z = 0 (size gives only its drawn extent, m). -->
    <geom name="floor" type="plane" size="50 50 0.1"/>

    <!-- Pelvis (DeepMimic "root", 6 kg): the root of the tree, 6-DoF free joint. -->
    <body name="pelvis" pos="0 0 0.881416">
      <freejoint name="root"/>
      <geom name="pelvis" type="sphere" pos="0 0 0.07" size="0.09" mass="4"/>
      <geom name="upper_waist" type="sphere" pos="0 0 0.205" size="0.07" mass="2"/>

      <!-- Torso (DeepMimic "chest", 14 kg), spherical abdomen joint 0.236151 m above the root. -->
      <body name="torso" pos="0 0 0.236151">
        <joint name="abdomen_x" axis="1 0 0" range="-1.0472 1.0472" armature="0.02"/>
        <joint name="abdomen_y" axis="0 1 0" range="-1.0472 1.5708" armature="0.02"/>
        <joint name="abdomen_z" axis="0 0 1" range="-1.2217 1.2217" armature="0.02"/>
        <geom name="torso" type="sphere" pos="0 0 0.12" size="0.11" mass="10.5"/>
        <geom name="right_clavicle" type="capsule" size="0.045" mass="1.75"
              fromto="-0.0060125 -0.0457775 0.2287955 -0.016835 -0.128177 0.2376182"/>
        <geom name="left_clavicle" type="capsule" size="0.045" mass="1.75"
              fromto="-0.0060125 0.0457775 0.2287955 -0.016835 0.128177 0.2376182"/>

        <!-- Head (DeepMimic "neck", 2 kg), spherical neck joint 0.223894 m above the torso. -->
        <body name="head" pos="0 0 0.223894">
          <joint name="neck_x" axis="1 0 0" range="-0.8727 0.8727" armature="0.01"/>
          <joint name="neck_y" axis="0 1 0" range="-0.6981 1.0472" armature="0.01"/>
          <joint name="neck_z" axis="0 0 1" range="-0.7854 0.7854" armature="0.01"/>
          <geom name="head" type="sphere" pos="0 0 0.175" size="0.095" mass="2"/>
        </body>

        <!-- Right arm. Upper arm 1.5 kg, spherical shoulder at (-0.02405, -0.18311, 0.2435). -->
        <body name="right_upper_arm" pos="-0.02405 -0.18311 0.2435">
          <joint name="right_shoulder_x" axis="1 0 0" range="-3.1416 0.7854" armature="0.02"/>
          <joint name="right_shoulder_y" axis="0 1 0" range="-3.1416 1.0472" armature="0.02"/>
          <joint name="right_shoulder_z" axis="0 0 1" range="-1.5708 1.5708" armature="0.02"/>
          <geom name="right_upper_arm" type="capsule" fromto="0 0 -0.03 0 0 -0.23" size="0.045"
                mass="1.5"/>

          <!-- Forearm 1 kg, elbow hinge about y, 0.274788 m below the shoulder. -->
          <body name="right_lower_arm" pos="0 0 -0.274788">
            <joint name="right_elbow" axis="0 1 0" range="-2.7925 0" armature="0.01"/>
            <geom name="right_lower_arm" type="capsule" fromto="0 0 -0.035 0 0 -0.1875"
                  size="0.04" mass="1"/>

            <!-- Hand 0.5 kg, rigidly attached (DeepMimic "wrist" is fixed), 0.258947 m below. -->
            <body name="right_hand" pos="0 0 -0.258947">
              <geom name="right_hand" type="sphere" size="0.04" mass="0.5"/>
            </body>
          </body>
        </body>

        <!-- Left arm: the right arm mirrored in y (x and z shoulder ranges mirrored). -->
        <body name="left_upper_arm" pos="-0.02405 0.18311 0.2435">
          <joint name="left_shoulder_x" axis="1 0 0" range="-0.7854 3.1416" armature="0.02"/>
          <joint name="left_shoulder_y" axis="0 1 0" range="-3.1416 1.0472" armature="0.02"/>
          <joint name="left_shoulder_z" axis="0 0 1" range="-1.5708 1.5708" armature="0.02"/>
          <geom name="left_upper_arm" type="capsule" fromto="0 0 -0.03 0 0 -0.23" size="0.045"
                mass="1.5"/>

          <body name="left_lower_arm" pos="0 0 -0.274788">
            <joint name="left_elbow" axis="0 1 0" range="-2.7925 0" armature="0.01"/>
            <geom name="left_lower_arm" type="capsule" fromto="0 0 -0.035 0 0 -0.1875"
                  size="0.04" mass="1"/>

            <body name="left_hand" pos="0 0 -0.258947">
              <geom name="left_hand" type="sphere" size="0.04" mass="0.5"/>
            </body>
          </body>
        </body>
      </body>

      <!-- Right leg. Thigh 4.5 kg, spherical hip 0.084887 m to the right of the root. -->
      <body name="right_thigh" pos="0 -0.084887 0">
        <joint name="right_hip_x" axis="1 0 0" range="-1.0472 0.5236" armature="0.02"/>
        <joint name="right_hip_y" axis="0 1 0" range="-2.4435 1.0472" armature="0.02"/>
        <joint name="right_hip_z" axis="0 0 1" range="-1.0472 1.0472" armature="0.02"/>
        <geom name="right_thigh" type="capsule" fromto="0 0 -0.04 0 0 -0.36" size="0.055"
              mass="4.5"/>

        <!-- Shin 3 kg, knee hinge about y 0.421546 m below the hip (positive = flexion). -->
        <body name="right_shin" pos="0 0 -0.421546">
          <joint name="right_knee" axis="0 1 0" range="0 2.7925" armature="0.02"/>
          <geom name="right_shin" type="capsule" fromto="0 0 -0.03 0 0 -0.355" size="0.05"
                mass="3"/>

          <!-- Foot 1 kg, spherical ankle 0.40987 m below the knee; box 0.177 x 0.09 x 0.055 m. -->
          <body name="right_foot" pos="0 0 -0.40987">
            <joint name="right_ankle_x" axis="1 0 0" range="-0.5236 0.5236" armature="0.01"/>
            <joint name="right_ankle_y" axis="0 1 0" range="-0.9599 0.9599" armature="0.01"/>
            <joint name="right_ankle_z" axis="0 0 1" range="-0.6981 0.6981" armature="0.01"/>
            <geom name="right_foot" type="box" pos="0.045 0 -0.0225" size="0.0885 0.045 0.0275"
                  mass="1"/>
          </body>
        </body>
      </body>

      <!-- Left leg: the right leg mirrored in y (hip x range mirrored). -->
      <body name="left_thigh" pos="0 0.084887 0">
        <joint name="left_hip_x" axis="1 0 0" range="-0.5236 1.0472" armature="0.02"/>
        <joint name="left_hip_y" axis="0 1 0" range="-2.4435 1.0472" armature="0.02"/>
        <joint name="left_hip_z" axis="0 0 1" range="-1.0472 1.0472" armature="0.02"/>
        <geom name="left_thigh" type="capsule" fromto="0 0 -0.04 0 0 -0.36" size="0.055"
              mass="4.5"/>

        <body name="left_shin" pos="0 0 -0.421546">
          <joint name="left_knee" axis="0 1 0" range="0 2.7925" armature="0.02"/>
          <geom name="left_shin" type="capsule" fromto="0 0 -0.03 0 0 -0.355" size="0.05"
                mass="3"/>

          <body name="left_foot" pos="0 0 -0.40987">
            <joint name="left_ankle_x" axis="1 0 0" range="-0.5236 0.5236" armature="0.01"/>
            <joint name="left_ankle_y" axis="0 1 0" range="-0.9599 0.9599" armature="0.01"/>
            <joint name="left_ankle_z" axis="0 0 1" range="-0.6981 0.6981" armature="0.01"/>
            <geom name="left_foot" type="box" pos="0.045 0 -0.0225" size="0.0885 0.045 0.0275"
                  mass="1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!--
    PD actuators, one per hinge, in the joints' order (actuator i drives hinge dof 6 + i).
    kp, kv: DeepMimic humanoid3d_ctrl.txt gains. forcerange: DeepMimic torque limits (N m).
    ctrlrange: the joint's range (rad), so a target can never lie outside the joint's limits.
  -->
  <actuator>
    <position name="abdomen_x" joint="abdomen_x" kp="1000" kv="100" forcerange="-200 200"
              ctrlrange="-1.0472 1.0472"/>
    <position name="abdomen_y" joint="abdomen_y" kp="1000" kv="100" forcerange="-200 200"
              ctrlrange="-1.0472 1.5708"/>
    <position name="abdomen_z" joint="abdomen_z" kp="1000" kv="100" forcerange="-200 200"
              ctrlrange="-1.2217 1.2217"/>

    <position name="neck_x" joint="neck_x" kp="100" kv="10" forcerange="-50 50"
              ctrlrange="-0.8727 0.8727"/>
    <position name="neck_y" joint="neck_y" kp="100" kv="10" forcerange="-50 50"
              ctrlrange="-0.6981 1.0472"/>
    <position name="neck_z" joint="neck_z" kp="100" kv="10" forcerange="-50 50"
              ctrlrange="-0.7854 0.7854"/>

    <position name="right_shoulder_x" joint="right_shoulder_x" kp="400" kv="40"
              forcerange="-100 100" ctrlrange="-3.1416 0.7854"/>
    <position name="right_shoulder_y" joint="right_shoulder_y" kp="400" kv="40"
              forcerange="-100 100" ctrlrange="-3.1416 1.0472"/>
    <position name="right_shoulder_z" joint="right_shoulder_z" kp="400" kv="40"
              forcerange="-100 100" ctrlrange="-1.5708 1.5708"/>
    <position name="right_elbow" joint="right_elbow" kp="300" kv="30" forcerange="-60 60"
              ctrlrange="-2.7925 0"/>

    <position name="left_shoulder_x" joint="left_shoulder_x" kp="400" kv="40"
              forcerange="-100 100" ctrlrange="-0.7854 3.1416"/>
    <position name="left_shoulder_y" joint="left_shoulder_y" kp="400" kv="40"
              forcerange="-100 100" ctrlrange="-3.1416 1.0472"/>
    <position name="left_shoulder_z" joint="left_shoulder_z" kp="400" kv="40"
              forcerange="-100 100" ctrlrange="-1.5708 1.5708"/>
    <position name="left_elbow" joint="left_elbow" kp="300" kv="30" forcerange="-60 60"
              ctrlrange="-2.7925 0"/>

    <position name="right_hip_x" joint="right_hip_x" kp="500" kv="50" forcerange="-200 200"
              ctrlrange="-1.0472 0.5236"/>
    <position name="right_hip_y" joint="right_hip_y" kp="500" kv="50" forcerange="-200 200"
              ctrlrange="-2.4435 1.0472"/>
    <position name="right_hip_z" joint="right_hip_z" kp="500" kv="50" forcerange="-200 200"
              ctrlrange="-1.0472 1.0472"/>
    <position name="right_knee" joint="right_knee" kp="500" kv="50" forcerange="-150 150"
              ctrlrange="0 2.7925"/>
    <position name="right_ankle_x" joint="right_ankle_x" kp="400" kv="40" forcerange="-90 90"
              ctrlrange="-0.5236 0.5236"/>
    <position name="right_ankle_y" joint="right_ankle_y" kp="400" kv="40" forcerange="-90 90"
              ctrlrange="-0.9599 0.9599"/>
    <position name="right_ankle_z" joint="right_ankle_z" kp="400" kv="40" forcerange="-90 90"
              ctrlrange="-0.6981 0.6981"/>

    <position name="left_hip_x" joint="left_hip_x" kp="500" kv="50" forcerange="-200 200"
              ctrlrange="-0.5236 1.0472"/>
    <position name="left_hip_y" joint="left_hip_y" kp="500" kv="50" forcerange="-200 200"
              ctrlrange="-2.4435 1.0472"/>
    <position name="left_hip_z" joint="left_hip_z" kp="500" kv="50" forcerange="-200 200"
              ctrlrange="-1.0472 1.0472"/>
    <position name="left_knee" joint="left_knee" kp="500" kv="50" forcerange="-150 150"
              ctrlrange="0 2.7925"/>
    <position name="left_ankle_x" joint="left_ankle_x" kp="400" kv="40" forcerange="-90 90"
              ctrlrange="-0.5236 0.5236"/>
    <position name="left_ankle_y" joint="left_ankle_y" kp="400" kv="40" forcerange="-90 90"
              ctrlrange="-0.9599 0.9599"/>
    <position name="left_ankle_z" joint="left_ankle_z" kp="400" kv="40" forcerange="-90 90"
              ctrlrange="-0.6981 0.6981"/>
  </actuator>
</mujoco>
