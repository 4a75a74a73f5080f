<!-- The pick-and-place scene (tasks/box_in_tray.yaml, docs/box_in_tray.md): the Darias, the
     shipped scene's table, a 5 cm cube and an open tray (a floor and four walls), both free bodies.
     Physics options as robots/darias/scene.xml: 1 kHz implicitfast, elliptic cones with impratio 10
     (friction grasps), no noslip, never autoreset, resting objects sleep. -->
<mujoco model="darias_box_in_tray">
  <include file="../../robots/darias/darias.xml"/>

  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="10">
    <flag autoreset="disable" sleep="enable"/>
  </option>
  <statistic center="0.5 0 1.0" extent="1.2"/>
  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>

  <default>
    <!-- as the shipped objects (robots/darias/objects.xml): friction 1, stiff contacts, condim 3;
         contype 1 meets the robot, the table and each other, conaffinity bit 8 the floor -->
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
    <material name="box" rgba="0.85 0.25 0.15 1"/>
    <material name="tray" rgba="0.25 0.45 0.70 1"/>
  </asset>

  <worldbody>
    <light name="top" pos="0.5 0 2.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="3 3 0.1" material="floor" contype="8" conaffinity="8"/>
    <camera name="overview" pos="1.9 0 1.8" xyaxes="0 1 0 -0.55 0 0.84"/>

    <!-- the shipped scene's table: 0.8 x 1.4 m, top at z 0.75 -->
    <body name="table" pos="0.6 0 0">
      <geom name="table_top" class="object" type="box" pos="0 0 0.375" size="0.4 0.7 0.375"
            material="table" contype="3" conaffinity="3"/>
    </body>

    <!-- the box: a 50 mm cube of 0.2 kg (1.6 g/cm3), frame at its centre -->
    <body name="box" pos="0.52 0.0 0.775">
      <freejoint name="box"/>
      <inertial pos="0 0 0" mass="0.2" diaginertia="8.33e-5 8.33e-5 8.33e-5"/>
      <geom name="box" class="object" type="box" size="0.025 0.025 0.025" material="box"/>
    </body>

    <!-- the tray: an open box of 0.5 kg, 176 x 216 mm outside (its long side along y), 160 x 200 mm
         inside, walls 8 mm thick and 60 mm high (52 mm above the 8 mm floor); frame at the centre
         of its bottom; inertia from the geoms' masses -->
    <body name="tray" pos="0.56 -0.23 0.75">
      <freejoint name="tray"/>
      <geom name="tray_floor" class="object" type="box" pos="0 0 0.004" size="0.088 0.108 0.004" mass="0.25" material="tray"/>
      <geom name="tray_wall_front" class="object" type="box" pos="0.084 0 0.034" size="0.004 0.1 0.026" mass="0.0625" material="tray"/>
      <geom name="tray_wall_back" class="object" type="box" pos="-0.084 0 0.034" size="0.004 0.1 0.026" mass="0.0625" material="tray"/>
      <geom name="tray_wall_left" class="object" type="box" pos="0 0.104 0.034" size="0.088 0.004 0.026" mass="0.0625" material="tray"/>
      <geom name="tray_wall_right" class="object" type="box" pos="0 -0.104 0.034" size="0.088 0.004 0.026" mass="0.0625" material="tray"/>
    </body>
  </worldbody>
</mujoco>
