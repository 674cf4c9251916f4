<!--
  Digits scene: the Panda at the near edge of a table, an A4 sheet in front of it.
  World frame: z = 0 is the table top; link0 stands at the origin facing +x.
  Numbers mirrored in Rust: mimic_sim::scene::{SHEET_*, TABLE_*}.

  Drawing uses a virtual pen whose tip is the `tcp` site: the drawn path is the TCP path while
  the TCP is within 1 mm of the sheet surface (z = 0.0002). The pen itself is not modelled:
  its tip is the TCP at the fingertips. A person draws with the pen tilted (the learned digits
  lean about 30 degrees), which with the tip at the fingertips would put the fingers and the
  20 cm wide hand into the paper where a real pen's length keeps them above it; so the sheet and
  the table collide with the arm links only (contype 8 / conaffinity 2, see panda_robot.xml).
  The workspace floor (mimic_sim::scene::DIGITS_WORKSPACE), checked before and during every
  motion, lets the pen press at most 2 mm (mimic_sim::panda::TCP_BEYOND_PADS) into the sheet.
-->
<mujoco model="mimic_scene_digits">
  <include file="panda_robot.xml"/>

  <visual>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <global azimuth="150" elevation="-25"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.28 0.3" rgb2="0.2 0.22 0.25" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.05"/>
    <material name="wood" rgba="0.62 0.47 0.33 1"/>
    <material name="paper" rgba="0.97 0.97 0.95 1"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.5 -0.5 2.0" dir="0 0.25 -1" directional="false" diffuse="0.7 0.7 0.7"/>
    <light name="fill" pos="-0.5 0.8 1.5" dir="0.4 -0.4 -1" diffuse="0.3 0.3 0.3"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" material="floor" contype="8" conaffinity="2"/>

    <!-- Table: top at z = 0, from x = -0.2 (near edge, behind the robot base) to x = 1.0. -->
    <geom name="table" type="box" pos="0.4 0 -0.025" size="0.6 0.8 0.025" material="wood"
          contype="8" conaffinity="2"/>
    <geom name="table_leg0" type="box" pos="-0.15 -0.75 -0.4" size="0.03 0.03 0.35" material="wood" contype="0" conaffinity="0"/>
    <geom name="table_leg1" type="box" pos="-0.15 0.75 -0.4" size="0.03 0.03 0.35" material="wood" contype="0" conaffinity="0"/>
    <geom name="table_leg2" type="box" pos="0.95 -0.75 -0.4" size="0.03 0.03 0.35" material="wood" contype="0" conaffinity="0"/>
    <geom name="table_leg3" type="box" pos="0.95 0.75 -0.4" size="0.03 0.03 0.35" material="wood" contype="0" conaffinity="0"/>

    <!-- A4 sheet (0.297 x 0.210 m), long side along y, centred at (0.5, 0); top surface z = 0.0002. -->
    <geom name="sheet" type="box" pos="0.5 0 0.0001" size="0.105 0.1485 0.0001" material="paper"
          contype="8" conaffinity="2"/>
  </worldbody>

  <keyframe>
    <!-- home: q = (0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4), fingers open. -->
    <key name="home"
         qpos="0 -0.7853981633974483 0 -2.356194490192345 0 1.5707963267948966 0.7853981633974483 0.04 0.04"
         ctrl="0 -0.7853981633974483 0 -2.356194490192345 0 1.5707963267948966 0.7853981633974483 0.04"/>
  </keyframe>
</mujoco>
