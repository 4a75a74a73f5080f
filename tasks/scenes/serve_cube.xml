<!-- The serving scene (tasks/serve_cube.yaml, docs/serve_cube.md): the Darias, a table like the
     shipped scene's, a tray with a knife-sized handle that the left hand holds from the start, and
     a cube on the table that the right hand serves onto the tray. Nothing is welded: the hands
     hold by friction only. Collision bits (contype / conaffinity) as robots/darias/objects.xml:
     1 solids (robot, table, tray, cube), 8 the floor (meets only the loose objects). -->
<mujoco model="serve_cube_scene">
  <include file="../../robots/darias/darias.xml"/>

  <!-- robots/darias/scene.xml's options: 1 kHz implicitfast, elliptic cones, impratio 10, no
       noslip; never autoreset; resting objects sleep -->
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="10">
    <flag autoreset="disable" sleep="enable"/>
  </option>
  <statistic center="0.5 0 1.0" extent="1.2"/>
  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>

  <default>
    <default class="object">
      <geom condim="3" friction="1 0.005 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001"
            contype="1" conaffinity="9"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.82 0.82 0.80" rgb2="0.74 0.74 0.72"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
    <material name="table" rgba="0.55 0.42 0.30 1"/>
    <material name="tray" rgba="0.86 0.72 0.50 1"/>
    <material name="handle" rgba="0.15 0.12 0.10 1"/>
    <material name="cube" rgba="0.85 0.25 0.20 1"/>
  </asset>

  <worldbody>
    <light name="top" pos="0.5 0 2.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="3 3 0.1" material="floor" contype="8" conaffinity="8"/>
    <camera name="overview" pos="1.9 0 1.8" xyaxes="0 1 0 -0.55 0 0.84"/>

    <body name="table" pos="0.6 0 0">
      <geom name="table_top" class="object" type="box" pos="0 0 0.375" size="0.4 0.7 0.375"
            material="table" contype="3" conaffinity="3"/>
    </body>

    <!-- The tray: a plate 180 x 150 x 8 mm and a handle the size of the shipped knife's
         (110 x 32 x 30 mm), joined by a neck; the handle's centre is 155 mm behind the plate's
         centre and 58 mm above it, so that the fingers around the handle clear the table when
         the plate lies on it. 130 g. Frame: the plate's centre, 4 mm below its top. Lies on the
         table's far left corner here; the task starts with it in the left hand. -->
    <body name="tray" pos="0.85 0.50 0.754">
      <freejoint name="tray"/>
      <geom name="tray_plate" class="object" type="box" size="0.09 0.075 0.004" mass="0.07" material="tray"/>
      <geom name="tray_neck" class="object" type="box" pos="-0.092 0 0.031" size="0.008 0.016 0.027" mass="0.01" material="tray"/>
      <geom name="tray_handle" class="object" type="box" pos="-0.155 0 0.058" size="0.055 0.016 0.015" mass="0.05" material="handle"/>
      <site name="tray_top" pos="0 0 0.004" size="0.005" rgba="1 0 0 1"/>
    </body>

    <!-- A 50 mm cube of light wood (50 g) in front of the right hand -->
    <body name="cube" pos="0.55 -0.20 0.775">
      <freejoint name="cube"/>
      <geom name="cube" class="object" type="box" size="0.025 0.025 0.025" mass="0.05" material="cube"/>
    </body>
  </worldbody>
</mujoco>
