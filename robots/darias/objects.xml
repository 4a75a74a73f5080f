<!--
  The cutting task's objects: table, tracked cutting board, cuttable eggplant, knife (README.md).
  Collision bits (contype / conaffinity): 1 solids (robot, table, board, eggplant, knife handle);
  8 the floor (meets only the loose objects); 2 the blade (meets only the table, the board and
  bit 4, the eggplant's kerf: the uncut flesh it presses on). Inertias are explicit (<inertial>).
-->
<mujoco model="cutting_objects">
  <default>
    <default class="object">
      <geom condim="3" friction="1 0.005 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001"
            contype="1" conaffinity="9"/>
    </default>
    <default class="blade">
      <geom contype="2" conaffinity="6" condim="3" friction="0.03 0.005 0.0001" solref="0.004 1"
            solimp="0.95 0.99 0.001"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.82 0.82 0.80" rgb2="0.74 0.74 0.72"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
    <material name="table" rgba="0.55 0.42 0.30 1"/>
    <material name="board" rgba="0.86 0.72 0.50 1"/>
    <material name="eggplant" rgba="0.30 0.10 0.35 1"/>
    <material name="flesh" rgba="0.92 0.90 0.70 1"/>
    <material name="steel" rgba="0.80 0.82 0.85 1"/>
    <material name="handle" rgba="0.15 0.12 0.10 1"/>
  </asset>

  <worldbody>
    <light name="top" pos="0.5 0 2.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="3 3 0.1" material="floor" contype="8" conaffinity="8"/>
    <camera name="overview" pos="1.9 0 1.8" xyaxes="0 1 0 -0.55 0 0.84"/>

    <body name="table" pos="0.6 0 0">
      <geom name="table_top" class="object" type="box" pos="0 0 0.375" size="0.4 0.7 0.375"
            material="table" contype="3" conaffinity="3"/>
    </body>

    <body name="cutting_board" pos="0.55 -0.05 0.76">
      <freejoint name="cutting_board"/>
      <inertial pos="0 0 0" mass="0.9" diaginertia="0.00472 0.00922 0.01388"/>
      <geom name="cutting_board" class="object" type="box" size="0.175 0.125 0.01" mass="0.9" condim="6" friction="1 0.005 0.002"
            material="board" contype="3" conaffinity="3"/>
      <site name="cutting_board_top" pos="0 0 0.01" size="0.005" rgba="1 0 0 1"/>
    </body>

    <!-- The eggplant along its local x: two welded halves, one colliding capsule each, cut plane x = 0.05 -->
    <body name="eggplant" pos="0.50 0.20 0.772" quat="0.70710678 0 0 -0.70710678">
      <freejoint name="eggplant"/>
      <inertial pos="-0.03 0 0" mass="0.235" diaginertia="0.000057 0.00046 0.00046"/>
      <geom name="eggplant_body" class="object" type="capsule" fromto="-0.078 0 0 0.05 0 0"
            size="0.022" mass="0.235" material="eggplant"/>
      <geom name="eggplant_neck" type="capsule" fromto="0 0 0 0.05 0 0" size="0.022" mass="0"
            contype="0" conaffinity="0" group="3" rgba="0.30 0.10 0.35 0.3"/>
      <!-- The kerf: a body of its own, moved by dmpctl.sim.cutting; its block only shrinks -->
      <body name="eggplant_kerf" pos="0.05 0 0">
        <geom name="eggplant_kerf" type="box" size="0.035 0.026 0.022" mass="0"
              contype="4" conaffinity="0" condim="3" friction="0.03 0.005 0.0001"
              solref="0.004 1" solimp="0.95 0.99 0.001" group="3" rgba="1 0.5 0 0.5"/>
      </body>
      <site name="eggplant_cut_plane" pos="0.05 0 0" size="0.004" rgba="1 0.5 0 1"/>
    </body>
    <body name="eggplant_end" pos="0.50 0.20 0.772" quat="0.70710678 0 0 -0.70710678">
      <freejoint name="eggplant_end"/>
      <inertial pos="0.07 0 0" mass="0.065" diaginertia="0.000016 0.000015 0.000015"/>
      <geom name="eggplant_end_neck" class="object" type="capsule" fromto="0.05 0 0 0.08 0 0"
            size="0.022" mass="0.065" material="flesh"/>
      <geom name="eggplant_end_cap" type="sphere" pos="0.08 0 0" size="0.0221" mass="0"
            contype="0" conaffinity="0" material="eggplant"/>
    </body>

    <!-- Knife frame: handle centre, blade along +x, edge down (-z); lies flat here, starts in the hand -->
    <body name="knife" pos="0.40 -0.40 0.767" quat="0.70710678 0.70710678 0 0">
      <freejoint name="knife"/>
      <inertial pos="0.0723 0 -0.0117" mass="0.15" diaginertia="0.000035 0.0012 0.0012"/>
      <geom name="knife_handle" class="object" type="box" size="0.055 0.016 0.015" mass="0.08"
            material="handle"/>
      <geom name="knife_blade" class="blade" type="box" pos="0.155 0 -0.025"
            size="0.1 0.001 0.025" mass="0.07" material="steel"/>
      <site name="knife_edge" pos="0.155 0 -0.05" size="0.003"/>
      <site name="knife_tip" pos="0.255 0 -0.025" size="0.003"/>
    </body>
  </worldbody>

  <contact>
    <exclude body1="eggplant" body2="eggplant_end"/>
  </contact>

  <equality>
    <weld name="eggplant_cut" body1="eggplant" body2="eggplant_end" solref="0.004 1"/>
  </equality>

  <sensor>
    <contact name="blade_on_kerf" geom1="knife_blade" geom2="eggplant_kerf" data="found force"
             reduce="netforce"/>
  </sensor>
</mujoco>
