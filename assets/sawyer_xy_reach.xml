<!--
  Sawyer-like 7-joint arm for the XY reaching task (course model, written for this repository).

  * Kinematics follow the public Sawyer URDF chain: body offsets and orientations of l0..l6 and the
    hand, every joint a hinge about its local z axis with the URDF joint ranges.
  * The real robot's meshes are replaced by capsules along each link plus a short cylinder around
    each joint axis, which renders well and is cheap to simulate.
  * The hand is driven by a mocap body welded to it (position and orientation), so moving the mocap
    body moves the hand while the weld keeps the gripper pointing down. The weld's relative pose is
    given with `relpose`, so no code ever writes raw eq_data rows (their length changed in MuJoCo 4).
  * Contacts are switched off: the task only moves the hand in a horizontal plane above the table,
    and skipping collision detection makes each physics step cheaper.
  * Links use gravity compensation (like the real arm's controller) so the hand does not sag below
    the mocap target.
  * Every light has shadows off: shadow mapping makes CPU (Mesa/llvmpipe) rendering 10-30x slower.
-->
<mujoco model="sawyer_xy_reach">
  <compiler angle="radian" autolimits="true"/>

  <!-- 2 ms steps with the Euler integrator and up to 50 solver iterations, as in the original
       multiworld environment. Newton converges in a few iterations here, so the cap costs nothing
       (measured: 3 or 50 iterations give identical trajectories). -->
  <option timestep="0.002" integrator="Euler" solver="Newton" iterations="50" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <visual>
    <global offwidth="1024" offheight="1024"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.1 0.1 0.1"/>
    <map znear="0.01"/>
  </visual>

  <asset>
    <texture name="floor_tex" type="2d" builtin="checker" rgb1="0.24 0.26 0.30"
             rgb2="0.30 0.32 0.36" width="256" height="256"/>
    <material name="floor" texture="floor_tex" texrepeat="6 6"/>
    <material name="table" rgba="0.62 0.50 0.36 1"/>
    <material name="table_leg" rgba="0.35 0.28 0.20 1"/>
    <material name="pedestal" rgba="0.20 0.20 0.22 1"/>
    <material name="link" rgba="0.70 0.10 0.10 1"/>
    <material name="joint" rgba="0.22 0.22 0.24 1"/>
    <material name="hand" rgba="0.15 0.15 0.16 1"/>
    <material name="finger" rgba="0.75 0.75 0.78 1"/>
  </asset>

  <default>
    <!-- No geom takes part in collisions (contacts are also disabled globally above). -->
    <geom contype="0" conaffinity="0" density="800"/>
    <!-- Damping and armature keep the redundant 7-joint arm calm while the weld pulls the hand. -->
    <joint type="hinge" axis="0 0 1" limited="true" damping="2" armature="0.05"/>
    <default class="link">
      <geom type="capsule" material="link"/>
    </default>
    <default class="housing">
      <geom type="cylinder" material="joint"/>
    </default>
  </default>

  <worldbody>
    <light name="key" pos="0.6 -0.4 1.8" dir="-0.3 0.45 -1" directional="false"
           diffuse="0.55 0.55 0.55" specular="0.2 0.2 0.2" castshadow="false"/>
    <light name="fill" pos="-0.8 1.4 1.5" dir="0.4 -0.5 -1" directional="true"
           diffuse="0.25 0.25 0.25" specular="0 0 0" castshadow="false"/>

    <!-- Top camera looks straight down at the hand box (image up = +y, image right = +x). -->
    <camera name="top" pos="0 0.65 1.25" quat="1 0 0 0" fovy="30"/>
    <!-- Perspective camera in front of the table, looking back at the robot and the hand box. -->
    <camera name="perspective" pos="0.95 1.45 0.75" xyaxes="-0.707 0.707 0 -0.308 -0.308 0.900"
            fovy="45"/>

    <geom name="floor" type="plane" pos="0 0 -0.9" size="3 3 0.1" material="floor"/>

    <!-- Table: top surface at z = 0, the hand box (z = 0.055) sits just above it. -->
    <geom name="table_top" type="box" pos="0 0.65 -0.02" size="0.6 0.42 0.02" material="table"/>
    <geom name="table_leg0" type="box" pos="0.55 0.28 -0.46" size="0.03 0.03 0.42"
          material="table_leg"/>
    <geom name="table_leg1" type="box" pos="-0.55 0.28 -0.46" size="0.03 0.03 0.42"
          material="table_leg"/>
    <geom name="table_leg2" type="box" pos="0.55 1.02 -0.46" size="0.03 0.03 0.42"
          material="table_leg"/>
    <geom name="table_leg3" type="box" pos="-0.55 1.02 -0.46" size="0.03 0.03 0.42"
          material="table_leg"/>

    <!-- Pedestal under the arm base (the base is at the world origin, level with the table). -->
    <geom name="pedestal" type="cylinder" fromto="0 0 -0.9 0 0 0" size="0.12" material="pedestal"/>

    <!-- Goal marker: a site, so it never collides and has no mass. The env moves it by writing
         model.site_pos. Semi-transparent so the hand stays visible when it reaches the goal. -->
    <site name="goal" type="cylinder" pos="0 0.65 0.002" size="0.03 0.002" rgba="0.1 0.8 0.2 0.6"/>
    <site name="goal_ball" type="sphere" pos="0 0.65 0.055" size="0.012" rgba="0.1 0.9 0.2 0.9"/>

    <!-- Arm base, turned 90 degrees about z so that the arm's forward direction is world +y. -->
    <body name="base" pos="0 0 0" quat="0.7071068 0 0 0.7071068">
      <geom class="housing" fromto="0 0 0 0 0 0.08" size="0.09"/>
      <body name="l0" pos="0 0 0.08" gravcomp="1">
        <joint name="j0" range="-3.0503 3.0503"/>
        <geom class="housing" fromto="0 0 0 0 0 0.16" size="0.08"/>
        <geom class="link" fromto="0 0 0.12 0.081 0.05 0.237" size="0.07"/>
        <body name="l1" pos="0.081 0.05 0.237" quat="0.5 -0.5 0.5 0.5" gravcomp="1">
          <joint name="j1" range="-3.8095 2.2736"/>
          <geom class="housing" fromto="0 0 -0.07 0 0 0.07" size="0.075"/>
          <geom class="link" fromto="0 0 0 0 -0.14 0.1425" size="0.065"/>
          <body name="l2" pos="0 -0.14 0.1425" quat="0.7071068 0.7071068 0 0" gravcomp="1">
            <joint name="j2" range="-3.0426 3.0426"/>
            <geom class="housing" fromto="0 0 -0.06 0 0 0.06" size="0.073"/>
            <geom class="link" fromto="0 0 0 0 -0.042 0.26" size="0.06"/>
            <body name="l3" pos="0 -0.042 0.26" quat="0.7071068 -0.7071068 0 0" gravcomp="1">
              <joint name="j3" range="-3.0439 3.0439"/>
              <geom class="housing" fromto="0 0 -0.06 0 0 0.06" size="0.068"/>
              <geom class="link" fromto="0 0 0 0 -0.125 -0.1265" size="0.055"/>
              <body name="l4" pos="0 -0.125 -0.1265" quat="0.7071068 0.7071068 0 0" gravcomp="1">
                <joint name="j4" range="-2.9761 2.9761"/>
                <geom class="housing" fromto="0 0 -0.05 0 0 0.05" size="0.063"/>
                <geom class="link" fromto="0 0 0 0 0.031 0.275" size="0.05"/>
                <body name="l5" pos="0 0.031 0.275" quat="0.7071068 -0.7071068 0 0" gravcomp="1">
                  <joint name="j5" range="-2.9761 2.9761"/>
                  <geom class="housing" fromto="0 0 -0.05 0 0 0.05" size="0.058"/>
                  <geom class="link" fromto="0 0 0 0 -0.11 0.1053" size="0.045"/>
                  <body name="l6" pos="0 -0.11 0.1053" quat="0.0616 0.0616 -0.7044 0.7044"
                        gravcomp="1">
                    <joint name="j6" range="-4.7124 4.7124"/>
                    <geom class="housing" fromto="0 0 -0.03 0 0 0.0245" size="0.053"/>
                    <!-- The hand frame's +z axis points out of the flange, along the gripper. -->
                    <body name="hand" pos="0 0 0.0245" quat="0.7071068 0 0 0.7071068" gravcomp="1">
                      <geom name="hand_palm" type="box" pos="0 0 0.012" size="0.045 0.02 0.012"
                            material="hand"/>
                      <geom name="finger_left" type="box" pos="0.032 0 0.036" size="0.007 0.012 0.014"
                            material="finger"/>
                      <geom name="finger_right" type="box" pos="-0.032 0 0.036"
                            size="0.007 0.012 0.014" material="finger"/>
                      <site name="hand" pos="0 0 0" size="0.01" rgba="1 1 0 1" group="4"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- Mocap target the env moves; weld below ties the hand to it. quat (0 1 0 0) turns the hand
         so its +z axis (the gripper) points straight down. -->
    <body name="mocap" mocap="true" pos="0 0.55 0.055" quat="0 1 0 0">
      <site name="mocap" size="0.01" rgba="0 0.5 1 0.5" group="4"/>
    </body>
  </worldbody>

  <equality>
    <!-- relpose = identity: the hand frame should coincide with the mocap frame.
         solref: 10 ms time constant, critically damped. After a 2 cm mocap jump the hand is within
         1 mm of the target after 25 substeps (0.05 s), as close as the original setting
         (20 ms time constant, 50 substeps) gets, at half the simulation cost. -->
    <weld name="hand_to_mocap" body1="mocap" body2="hand" relpose="0 0 0 1 0 0 0"
          solref="0.01 1"/>
  </equality>

  <!-- Reset pose: joint angles solved (damped least squares, offline) so that the hand sits at
       (0, 0.55, 0.055) pointing straight down, elbow up. The env resets to this keyframe. -->
  <keyframe>
    <key name="home" qpos="-0.327099 -0.682554 0.045454 1.89204 -0.099342 0.363455 -0.031068"
         mpos="0 0.55 0.055" mquat="0 1 0 0"/>
  </keyframe>
</mujoco>
