<!--
  Place scene: the Panda at the near edge of a table, three 4 cm cubes near the table centre and
  a marked target area on the robot's right. Everything collides: the fingers grasp a cube by
  contact and friction. World frame: z = 0 is the table top; link0 at the origin facing +x.
  Numbers mirrored in Rust: mimic_sim::scene::{CUBE_*, TARGET_*, TABLE_*}.
-->
<mujoco model="mimic_scene_place">
  <include file="panda_robot.xml"/>

  <!-- Elliptic friction cones and a high impratio keep grasped objects from slipping. -->
  <option cone="elliptic" impratio="10"/>

  <visual>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <global azimuth="150" elevation="-25"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.28 0.3" rgb2="0.2 0.22 0.25" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.05"/>
    <material name="wood" rgba="0.62 0.47 0.33 1"/>
    <material name="target" rgba="0.1 0.8 0.2 0.45"/>
  </asset>

  <default>
    <default class="cube">
      <geom type="box" size="0.02 0.02 0.02" mass="0.05" contype="1" conaffinity="7" condim="4"
            friction="1 0.02 0.0001"/>
    </default>
  </default>

  <worldbody>
    <light name="key" pos="0.5 -0.5 2.0" dir="0 0.25 -1" directional="false" diffuse="0.7 0.7 0.7"/>
    <light name="fill" pos="-0.5 0.8 1.5" dir="0.4 -0.4 -1" diffuse="0.3 0.3 0.3"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" material="floor" contype="1" conaffinity="7"/>

    <!-- Table: top at z = 0, from x = -0.2 (near edge, behind the robot base) to x = 1.0. -->
    <geom name="table" type="box" pos="0.4 0 -0.025" size="0.6 0.8 0.025" material="wood"
          contype="1" conaffinity="7" friction="0.8 0.02 0.0001"/>
    <geom name="table_leg0" type="box" pos="-0.15 -0.75 -0.4" size="0.03 0.03 0.35" material="wood" contype="0" conaffinity="0"/>
    <geom name="table_leg1" type="box" pos="-0.15 0.75 -0.4" size="0.03 0.03 0.35" material="wood" contype="0" conaffinity="0"/>
    <geom name="table_leg2" type="box" pos="0.95 -0.75 -0.4" size="0.03 0.03 0.35" material="wood" contype="0" conaffinity="0"/>
    <geom name="table_leg3" type="box" pos="0.95 0.75 -0.4" size="0.03 0.03 0.35" material="wood" contype="0" conaffinity="0"/>

    <!-- Target area 0.2 x 0.2 m centred at (0.5, -0.3): visual only, nothing collides with it. -->
    <geom name="target_area" type="box" pos="0.5 -0.3 0.0005" size="0.1 0.1 0.0005" material="target"
          contype="0" conaffinity="0"/>

    <!-- 4 cm cubes resting on the table (centres at z = 0.02). -->
    <body name="cube0" pos="0.5 0 0.02">
      <freejoint name="cube0_joint"/>
      <geom name="cube0" class="cube" rgba="0.85 0.2 0.2 1"/>
    </body>
    <body name="cube1" pos="0.45 0.1 0.02">
      <freejoint name="cube1_joint"/>
      <geom name="cube1" class="cube" rgba="0.2 0.35 0.85 1"/>
    </body>
    <body name="cube2" pos="0.55 -0.08 0.02">
      <freejoint name="cube2_joint"/>
      <geom name="cube2" class="cube" rgba="0.9 0.75 0.15 1"/>
    </body>
  </worldbody>

  <keyframe>
    <!-- home: arm q = (0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4), fingers open, cubes at rest. -->
    <key name="home"
         qpos="0 -0.7853981633974483 0 -2.356194490192345 0 1.5707963267948966 0.7853981633974483 0.04 0.04
               0.5 0 0.02 1 0 0 0
               0.45 0.1 0.02 1 0 0 0
               0.55 -0.08 0.02 1 0 0 0"
         ctrl="0 -0.7853981633974483 0 -2.356194490192345 0 1.5707963267948966 0.7853981633974483 0.04"/>
  </keyframe>
</mujoco>
