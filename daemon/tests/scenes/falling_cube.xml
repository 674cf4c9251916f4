<!--
  Falling-cube scene of the daemon's tests: the project's Panda at home on the table of the place
  scene, and one 4 cm cube (cube0, like scene_place's) released 0.3 m above the table, clear of
  the arm. Telemetry follows cube0 (mimic_sim::scene::CUBE_NAMES[0]).
-->
<mujoco model="mimic_test_falling_cube">
  <include file="../../../sim/models/panda_robot.xml"/>

  <option cone="elliptic" impratio="10"/>

  <worldbody>
    <!-- Table: top at z = 0, as in scene_place. -->
    <geom name="table" type="box" pos="0.4 0 -0.025" size="0.6 0.8 0.025"
          contype="1" conaffinity="7" friction="0.8 0.02 0.0001"/>

    <body name="cube0" pos="0.5 0.25 0.3">
      <freejoint name="cube0_joint"/>
      <geom name="cube0" type="box" size="0.02 0.02 0.02" mass="0.05" contype="1" conaffinity="7"
            condim="4" friction="1 0.02 0.0001"/>
    </body>
  </worldbody>

  <keyframe>
    <!-- home: the arm's home pose, fingers open, the cube at rest 0.3 m up. -->
    <key name="home"
         qpos="0 -0.7853981633974483 0 -2.356194490192345 0 1.5707963267948966 0.7853981633974483 0.04 0.04
               0.5 0.25 0.3 1 0 0 0"
         ctrl="0 -0.7853981633974483 0 -2.356194490192345 0 1.5707963267948966 0.7853981633974483 0.04"/>
  </keyframe>
</mujoco>
