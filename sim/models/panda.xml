<!--
  Franka Emika Panda alone (no table), with the `home` keyframe. The robot itself is defined in
  panda_robot.xml (see there for kinematics, inertia, actuation and collision conventions).
  link0 stands at the world origin, facing +x.
-->
<mujoco model="mimic_panda">
  <include file="panda_robot.xml"/>
  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>
  <keyframe>
    <!-- home: q = (0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4), fingers open. -->
    <key name="home"
         qpos="0 -0.7853981633974483 0 -2.356194490192345 0 1.5707963267948966 0.7853981633974483 0.04 0.04"
         ctrl="0 -0.7853981633974483 0 -2.356194490192345 0 1.5707963267948966 0.7853981633974483 0.04"/>
  </keyframe>
</mujoco>
