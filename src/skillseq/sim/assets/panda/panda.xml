<!--
  Franka Emika Panda arm and hand for skillseq.sim.

  Kinematics (Craig DH: d1 0.333, d3 0.316, a4 0.0825, a5 -0.0825, d5 0.384, a7 0.088, flange 0.107,
  hand rotated -45 deg about the flange axis, fingers 0.0584 below the hand, TCP 0.1034 below it) and
  identified link inertias are the published values of franka_ros (Apache-2.0, see NOTICE, LICENSE).
  Visual meshes: the franka_ros meshes, split by colour and simplified (convert_panda_meshes.py).

  Differences from the robot on purpose:
  * the seven joints are torque motors (the controller in skillseq.sim.controller computes the
    torques, including gravity compensation: no body has gravcomp);
  * joint friction is small and joints carry a rotor armature, so that a 1 ms explicit-in-velocity
    step is stable and the impedance controller is not fighting large unmodelled Coulomb friction;
  * collision: the hand and the finger pads are boxes; links 1-7 collide through the convex hulls of
    their visual meshes (class arm_collision: contype 2, conaffinity 1, so they touch the cell and the
    objects but not each other); skillseq.sim.safety fails a skill whose arm touches anything.
  * the gripper is a width servo (tendon = sum of the two finger joints = opening width in metres)
    with a force limit, like the Franka hand's grasp force.
-->
<mujoco model="panda">
  <compiler angle="radian" meshdir="meshes" autolimits="true"/>

  <default>
    <default class="panda">
      <joint armature="0.1" damping="0.5" frictionloss="0.05"/>
      <default class="visual">
        <geom type="mesh" contype="0" conaffinity="0" group="2" density="0"/>
        <default class="white"><geom material="panda_white"/></default>
        <default class="dark"><geom material="panda_dark"/></default>
        <default class="grey"><geom material="panda_grey"/></default>
        <default class="accent"><geom material="panda_dark"/></default>
      </default>
      <default class="collision">
        <geom type="box" group="3" rgba="0.9 0.4 0.2 0.4" density="0"/>
      </default>
      <default class="arm_collision">
        <geom type="mesh" group="3" contype="2" conaffinity="1" density="0" rgba="0.9 0.4 0.2 0.3"/>
      </default>
      <default class="finger_pad">
        <!-- high friction and torsional friction (condim 4) so that a cap held by two pads
             resists the gravity torque about the closing axis during re-orientation -->
        <geom type="box" group="3" rgba="0.9 0.4 0.2 0.4" density="0" condim="4" friction="1.2 0.02 0.0001"
              solref="0.004 1" solimp="0.95 0.99 0.001" priority="1"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="panda_white" rgba="0.95 0.95 0.95 1" specular="0.4" shininess="0.4"/>
    <material name="panda_dark" rgba="0.25 0.25 0.25 1" specular="0.4" shininess="0.4"/>
    <material name="panda_grey" rgba="0.8 0.8 0.8 1" specular="0.4" shininess="0.4"/>
    <mesh file="link0_white.stl"/> <mesh file="link0_dark.stl"/> <mesh file="link0_grey.stl"/>
    <mesh file="link0_accent.stl"/>
    <mesh file="link1_white.stl"/> <mesh file="link1_dark.stl"/> <mesh file="link1_grey.stl"/>
    <mesh file="link2_white.stl"/> <mesh file="link2_dark.stl"/> <mesh file="link2_grey.stl"/>
    <mesh file="link2_accent.stl"/>
    <mesh file="link3_white.stl"/> <mesh file="link3_dark.stl"/>
    <mesh file="link4_white.stl"/> <mesh file="link4_dark.stl"/>
    <mesh file="link5_white.stl"/> <mesh file="link5_dark.stl"/>
    <mesh file="link6_white.stl"/> <mesh file="link6_dark.stl"/> <mesh file="link6_grey.stl"/>
    <mesh file="link7_white.stl"/> <mesh file="link7_dark.stl"/> <mesh file="link7_grey.stl"/>
    <mesh file="hand_white.stl"/> <mesh file="hand_dark.stl"/> <mesh file="hand_grey.stl"/>
    <mesh file="finger_dark.stl"/> <mesh file="finger_grey.stl"/>
  </asset>

  <worldbody>
    <body name="link0" childclass="panda">
      <inertial pos="-0.041 0 0.05" mass="0.63" diaginertia="0.00315 0.00388 0.004285"/>
      <geom class="white" mesh="link0_white"/> <geom class="dark" mesh="link0_dark"/>
      <geom class="grey" mesh="link0_grey"/> <geom class="accent" mesh="link0_accent"/>
      <body name="link1" pos="0 0 0.333">
        <inertial pos="0.003875 0.002081 -0.04762" mass="4.970684"
                  fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <joint name="joint1" axis="0 0 1" range="-2.8973 2.8973"/>
        <geom class="white" mesh="link1_white"/> <geom class="dark" mesh="link1_dark"/>
        <geom class="arm_collision" name="link1_white_hull" mesh="link1_white"/>
        <geom class="arm_collision" name="link1_dark_hull" mesh="link1_dark"/>
        <geom class="grey" mesh="link1_grey"/>
        <geom class="arm_collision" name="link1_grey_hull" mesh="link1_grey"/>
        <body name="link2" quat="1 -1 0 0">
          <inertial pos="-0.003141 -0.02872 0.003495" mass="0.646926"
                    fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <joint name="joint2" axis="0 0 1" range="-1.7628 1.7628"/>
          <geom class="white" mesh="link2_white"/> <geom class="dark" mesh="link2_dark"/>
          <geom class="arm_collision" name="link2_white_hull" mesh="link2_white"/>
          <geom class="arm_collision" name="link2_dark_hull" mesh="link2_dark"/>
          <geom class="grey" mesh="link2_grey"/> <geom class="accent" mesh="link2_accent"/>
          <geom class="arm_collision" name="link2_grey_hull" mesh="link2_grey"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0">
            <inertial pos="0.027518 0.039252 -0.066502" mass="3.228604"
                      fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <joint name="joint3" axis="0 0 1" range="-2.8973 2.8973"/>
            <geom class="white" mesh="link3_white"/> <geom class="dark" mesh="link3_dark"/>
            <geom class="arm_collision" name="link3_white_hull" mesh="link3_white"/>
            <geom class="arm_collision" name="link3_dark_hull" mesh="link3_dark"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0">
              <inertial pos="-0.05317 0.104419 0.027454" mass="3.587895"
                        fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <joint name="joint4" axis="0 0 1" range="-3.0718 -0.0698"/>
              <geom class="white" mesh="link4_white"/> <geom class="dark" mesh="link4_dark"/>
              <geom class="arm_collision" name="link4_white_hull" mesh="link4_white"/>
              <geom class="arm_collision" name="link4_dark_hull" mesh="link4_dark"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                <inertial pos="-0.011953 0.041065 -0.038437" mass="1.225946"
                          fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <joint name="joint5" axis="0 0 1" range="-2.8973 2.8973"/>
                <geom class="white" mesh="link5_white"/> <geom class="dark" mesh="link5_dark"/>
                <geom class="arm_collision" name="link5_white_hull" mesh="link5_white"/>
                <geom class="arm_collision" name="link5_dark_hull" mesh="link5_dark"/>
                <body name="link6" quat="1 1 0 0">
                  <inertial pos="0.060149 -0.014117 -0.010517" mass="1.666555"
                            fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <joint name="joint6" axis="0 0 1" range="-0.0175 3.7525"/>
                  <geom class="white" mesh="link6_white"/> <geom class="dark" mesh="link6_dark"/>
                  <geom class="arm_collision" name="link6_white_hull" mesh="link6_white"/>
                  <geom class="arm_collision" name="link6_dark_hull" mesh="link6_dark"/>
                  <geom class="grey" mesh="link6_grey"/>
                  <geom class="arm_collision" name="link6_grey_hull" mesh="link6_grey"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0">
                    <inertial pos="0.010517 -0.004252 0.061597" mass="0.735522"
                              fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <joint name="joint7" axis="0 0 1" range="-2.8973 2.8973"/>
                    <geom class="white" mesh="link7_white"/> <geom class="dark" mesh="link7_dark"/>
                    <geom class="arm_collision" name="link7_white_hull" mesh="link7_white"/>
                    <geom class="arm_collision" name="link7_dark_hull" mesh="link7_dark"/>
                    <geom class="grey" mesh="link7_grey"/>
                    <geom class="arm_collision" name="link7_grey_hull" mesh="link7_grey"/>
                    <!-- flange 0.107 along the last axis; the hand is mounted rotated by -pi/4 -->
                    <body name="hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834">
                      <inertial pos="-0.01 0 0.03" mass="0.73" diaginertia="0.001 0.0025 0.0017"/>
                      <geom class="white" mesh="hand_white"/> <geom class="dark" mesh="hand_dark"/>
                      <geom class="grey" mesh="hand_grey"/>
                      <geom class="collision" name="hand_collision" pos="0 0 0.03" size="0.025 0.095 0.028"/>
                      <!-- tool centre point: between the finger pads, z out of the hand, y the closing axis -->
                      <site name="tcp" pos="0 0 0.1034" size="0.004" rgba="1 0.2 0.2 1" group="4"/>
                      <body name="left_finger" pos="0 0 0.0584">
                        <inertial pos="0 0 0.03" mass="0.015" diaginertia="2.375e-06 2.375e-06 7.5e-07"/>
                        <joint name="finger_left" type="slide" axis="0 1 0" range="0 0.04" armature="0.01"
                               damping="2" frictionloss="0"/>
                        <geom class="dark" mesh="finger_dark"/> <geom class="grey" mesh="finger_grey"/>
                        <geom class="finger_pad" name="left_pad" pos="0 0.0065 0.045" size="0.0105 0.0065 0.0095"/>
                        <geom class="collision" name="left_finger_body" pos="0 0.012 0.018" size="0.0105 0.008 0.017"/>
                      </body>
                      <body name="right_finger" pos="0 0 0.0584" quat="0 0 0 1">
                        <inertial pos="0 0 0.03" mass="0.015" diaginertia="2.375e-06 2.375e-06 7.5e-07"/>
                        <joint name="finger_right" type="slide" axis="0 1 0" range="0 0.04" armature="0.01"
                               damping="2" frictionloss="0"/>
                        <geom class="dark" mesh="finger_dark"/> <geom class="grey" mesh="finger_grey"/>
                        <geom class="finger_pad" name="right_pad" pos="0 0.0065 0.045" size="0.0105 0.0065 0.0095"/>
                        <geom class="collision" name="right_finger_body" pos="0 0.012 0.018" size="0.0105 0.008 0.017"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="hand" body2="left_finger"/>
    <exclude body1="hand" body2="right_finger"/>
    <exclude body1="left_finger" body2="right_finger"/>
  </contact>

  <equality>
    <!-- the two fingers move together, as the Franka hand's single motor does -->
    <joint joint1="finger_left" joint2="finger_right" solref="0.005 1" solimp="0.95 0.99 0.001"/>
  </equality>

  <tendon>
    <!-- opening width in metres = left + right finger travel -->
    <fixed name="width"><joint joint="finger_left" coef="1"/><joint joint="finger_right" coef="1"/></fixed>
  </tendon>

  <actuator>
    <motor name="joint1" joint="joint1" ctrlrange="-87 87"/>
    <motor name="joint2" joint="joint2" ctrlrange="-87 87"/>
    <motor name="joint3" joint="joint3" ctrlrange="-87 87"/>
    <motor name="joint4" joint="joint4" ctrlrange="-87 87"/>
    <motor name="joint5" joint="joint5" ctrlrange="-12 12"/>
    <motor name="joint6" joint="joint6" ctrlrange="-12 12"/>
    <motor name="joint7" joint="joint7" ctrlrange="-12 12"/>
    <!-- width servo: force = kp (width_ref - width) - kv d(width)/dt, limited to +-40 N (tendon force,
         i.e. each pad pushes with up to 40 N) -->
    <general name="gripper" tendon="width" ctrlrange="0 0.08" forcerange="-40 40"
             gainprm="1500" biasprm="0 -1500 -30" biastype="affine"/>
  </actuator>

</mujoco>
