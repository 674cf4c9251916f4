<!--
  Franka Emika Panda for mimic (MuJoCo 2.2.2 MJCF), written from Franka's published parameters.
  This file is the robot only (no keyframe) so that scenes with extra free bodies can include it:
  MuJoCo 2.2 requires a keyframe's qpos to cover the whole model. `panda.xml` is the robot alone
  plus its `home` keyframe; each scene defines its own `home` (same arm pose).

  Kinematics: Franka's modified (Craig) Denavit-Hartenberg table. Each link body is the DH frame
  of that link, so its pose in the parent is  Rot_x(alpha_{i-1}) * Trans_x(a_{i-1}) * Trans_z(d_i):
      i   a_{i-1}   d_i     alpha_{i-1}
      1   0         0.333   0
      2   0         0       -pi/2
      3   0         0.316    pi/2
      4   0.0825    0        pi/2
      5  -0.0825    0.384   -pi/2
      6   0         0        pi/2
      7   0.088     0        pi/2
      flange        0.107
  i.e. body pos = (a, -sin(alpha) d, cos(alpha) d), body axisangle = (1 0 0 alpha).
  The hand sits on the flange rotated -45 deg about z; the `tcp` site is 0.1034 m past the flange
  along the hand's z, between the fingertips: the finger pads end 2 mm short of it
  (mimic_sim::panda::TCP_BEYOND_PADS). So a TCP pointing down touches nothing until it is 2 mm
  below a surface, where the pads meet it: the workspace floor of each scene sits there
  (mimic_sim::scene), and a pen tip at the TCP may press up to 2 mm into the drawing sheet.

  Inertia: link masses, centres of mass and inertia tensors (about the centre of mass, in the DH
  frame) are the identified values of C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano,
  A. De Luca, "Dynamic Identification of the Franka Emika Panda Robot With Retrieval of Feasible
  Parameters Using Penalty-Based Optimization", IEEE RA-L 4(4), 2019. Hand and fingers: Franka's
  published hand mass (0.73 kg) and fingers (0.015 kg each) with box-like inertia.

  Joint limits: Franka's datasheet (also in Rust: mimic_sim::panda::{Q_MIN, Q_MAX}).

  Actuation -- what the model expects from a controller:
  * actuator1..7 are position servos: force = kp (ctrl - q) - kv qdot, with kp/kv in
    mimic_sim::panda::{KP, KV}, clamped to Franka's torque limits (87 / 12 N m).
    ctrl is the joint position target in rad.
  * Gravity is NOT compensated by the model. A controller that wants the arm to hold a pose to
    better than ~1e-2 rad writes the gravity/bias torque of the arm joints into qfrc_applied each
    tick (e.g. qfrc_applied[0..7] = qfrc_bias[0..7] from the previous step), like Franka's own
    controller does. With that, the servos only correct small errors.
  * gripper drives the tendon `split` = mean of the two finger openings; ctrl is the target
    opening of each finger in m (0 closed .. 0.04 open). An equality keeps both fingers equal.
    Closing on a 4 cm object with ctrl = 0 squeezes with ~20 N per finger.

  Collision (bit masks; a pair collides if contype(A) & conaffinity(B) or contype(B) & conaffinity(A)):
  * arm links:       contype 2, conaffinity 1  -> touch world/objects, never each other
  * hand:            contype 4, conaffinity 1  -> touch world/objects, never the arm
  * fingers:         contype 8, conaffinity 1  -> touch world/objects, never the arm or hand
  * scenes give objects and surfaces (tables) contype 1: they touch everything, so the
    simulator reports the hand or a finger meeting the table. A surface the hand may pass
    through (the drawing sheet and table, where the hand holds a pen that is not modelled)
    takes contype 8 and conaffinity 2: it touches the arm links only.
-->
<mujoco model="mimic_panda_robot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicit"/>

  <default>
    <default class="panda">
      <joint type="hinge" axis="0 0 1" armature="0.1" damping="1"/>
      <general dyntype="none" biastype="affine" gaintype="fixed"/>
      <geom type="capsule" contype="2" conaffinity="1" rgba="0.95 0.95 0.95 1"/>
      <default class="hand">
        <geom type="box" contype="4" conaffinity="1" rgba="0.2 0.2 0.2 1"/>
      </default>
      <default class="finger">
        <joint type="slide" axis="0 1 0" range="0 0.04" armature="0.01" damping="5"/>
        <geom type="box" contype="8" conaffinity="1" rgba="0.25 0.25 0.25 1" condim="4"
              friction="1.5 0.02 0.0001" solref="0.005 1" solimp="0.95 0.99 0.001"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="link0" childclass="panda">
      <inertial mass="0.629769" pos="-0.041018 -0.00014 0.049974"
                fullinertia="0.00315 0.00388 0.004285 8.2904e-7 0.00015 8.2299e-6"/>
      <geom name="link0_base" type="cylinder" pos="0 0 0.07" size="0.08 0.07"/>
      <geom name="link0_rear" type="box" pos="-0.09 0 0.05" size="0.06 0.07 0.05"/>

      <body name="link1" pos="0 0 0.333">
        <joint name="joint1" range="-2.8973 2.8973"/>
        <inertial mass="4.970684" pos="0.003875 0.002081 -0.04762"
                  fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <geom name="link1_column" fromto="0 0 -0.19 0 0 -0.03" size="0.06"/>

        <body name="link2" axisangle="1 0 0 -1.5707963267948966">
          <joint name="joint2" range="-1.7628 1.7628"/>
          <inertial mass="0.646926" pos="-0.003141 -0.02872 0.003495"
                    fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <geom name="link2_shoulder" fromto="0 0 -0.06 0 0 0.06" size="0.06"/>
          <geom name="link2_upper" fromto="0 0 0 0 -0.15 0" size="0.06"/>

          <body name="link3" pos="0 -0.316 0" axisangle="1 0 0 1.5707963267948966">
            <joint name="joint3" range="-2.8973 2.8973"/>
            <inertial mass="3.228604" pos="0.027518 0.039252 -0.066502"
                      fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <geom name="link3_upper" fromto="0 0 -0.15 0 0 -0.02" size="0.06"/>
            <geom name="link3_elbow" fromto="0 0 0 0.0825 0 0" size="0.055"/>

            <body name="link4" pos="0.0825 0 0" axisangle="1 0 0 1.5707963267948966">
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <inertial mass="3.587895" pos="-0.05317 0.104419 0.027454"
                        fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <geom name="link4_elbow" fromto="0 0 -0.05 0 0 0.05" size="0.055"/>
              <geom name="link4_fore" fromto="0 0 0 -0.0825 0.12 0" size="0.055"/>

              <body name="link5" pos="-0.0825 0.384 0" axisangle="1 0 0 -1.5707963267948966">
                <joint name="joint5" range="-2.8973 2.8973"/>
                <inertial mass="1.225946" pos="-0.011953 0.041065 -0.038437"
                          fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <geom name="link5_fore" fromto="0 0 -0.26 0 0 -0.05" size="0.05"/>
                <geom name="link5_front" fromto="0 0.08 -0.25 0 0.05 -0.1" size="0.03"/>

                <body name="link6" axisangle="1 0 0 1.5707963267948966">
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <inertial mass="1.666555" pos="0.060149 -0.014117 -0.010517"
                            fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <geom name="link6_wrist" fromto="0 0 -0.04 0 0 0.01" size="0.055"/>
                  <geom name="link6_arm" fromto="0 0 0 0.088 0 0" size="0.045"/>

                  <body name="link7" pos="0.088 0 0" axisangle="1 0 0 1.5707963267948966">
                    <joint name="joint7" range="-2.8973 2.8973"/>
                    <inertial mass="0.735522" pos="0.010517 -0.004252 0.061597"
                              fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <geom name="link7_flange" fromto="0 0 -0.03 0 0 0.09" size="0.045"/>

                    <body name="hand" pos="0 0 0.107" axisangle="0 0 1 -0.7853981633974483">
                      <inertial mass="0.73" pos="-0.01 0 0.03" diaginertia="0.001 0.0025 0.0017"/>
                      <geom name="hand_body" class="hand" pos="0 0 0.03" size="0.03 0.1 0.026"/>
                      <site name="tcp" pos="0 0 0.1034" size="0.004" rgba="1 0 0 1" group="2"/>

                      <body name="left_finger" pos="0 0 0.0584">
                        <inertial mass="0.015" pos="0 0.01 0.025" diaginertia="2.4e-6 2.4e-6 7.5e-7"/>
                        <joint name="finger_joint1" class="finger"/>
                        <geom name="left_knuckle" class="finger" pos="0 0.016 0.009" size="0.01 0.01 0.009"/>
                        <geom name="left_pad" class="finger" pos="0 0.006 0.03075" size="0.01 0.006 0.01225"/>
                      </body>
                      <!-- Mirror image: rotated 180 deg about z, so its +y opening is the hand's -y. -->
                      <body name="right_finger" pos="0 0 0.0584" axisangle="0 0 1 3.141592653589793">
                        <inertial mass="0.015" pos="0 0.01 0.025" diaginertia="2.4e-6 2.4e-6 7.5e-7"/>
                        <joint name="finger_joint2" class="finger"/>
                        <geom name="right_knuckle" class="finger" pos="0 0.016 0.009" size="0.01 0.01 0.009"/>
                        <geom name="right_pad" class="finger" pos="0 0.006 0.03075" size="0.01 0.006 0.01225"/>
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
    <exclude body1="left_finger" body2="right_finger"/>
  </contact>

  <tendon>
    <fixed name="split">
      <joint joint="finger_joint1" coef="0.5"/>
      <joint joint="finger_joint2" coef="0.5"/>
    </fixed>
  </tendon>

  <equality>
    <joint name="finger_coupling" joint1="finger_joint1" joint2="finger_joint2"
           solref="0.005 1" solimp="0.95 0.99 0.001"/>
  </equality>

  <actuator>
    <general class="panda" name="actuator1" joint="joint1" gainprm="4500" biasprm="0 -4500 -450"
             ctrlrange="-2.8973 2.8973" forcerange="-87 87"/>
    <general class="panda" name="actuator2" joint="joint2" gainprm="4500" biasprm="0 -4500 -450"
             ctrlrange="-1.7628 1.7628" forcerange="-87 87"/>
    <general class="panda" name="actuator3" joint="joint3" gainprm="3500" biasprm="0 -3500 -350"
             ctrlrange="-2.8973 2.8973" forcerange="-87 87"/>
    <general class="panda" name="actuator4" joint="joint4" gainprm="3500" biasprm="0 -3500 -350"
             ctrlrange="-3.0718 -0.0698" forcerange="-87 87"/>
    <general class="panda" name="actuator5" joint="joint5" gainprm="2000" biasprm="0 -2000 -200"
             ctrlrange="-2.8973 2.8973" forcerange="-12 12"/>
    <general class="panda" name="actuator6" joint="joint6" gainprm="2000" biasprm="0 -2000 -200"
             ctrlrange="-0.0175 3.7525" forcerange="-12 12"/>
    <general class="panda" name="actuator7" joint="joint7" gainprm="2000" biasprm="0 -2000 -200"
             ctrlrange="-2.8973 2.8973" forcerange="-12 12"/>
    <general class="panda" name="gripper" tendon="split" gainprm="2000" biasprm="0 -2000 -100"
             ctrlrange="0 0.04" forcerange="-140 140"/>
  </actuator>

</mujoco>
