<!-- The tutorial's scene (docs/writing-a-task.md): the Darias, a table, a 5 cm box and a flat pad. -->
<mujoco model="tutorial_scene">
  <include file="../../robots/darias/darias.xml"/>  <!-- the robot, its options (1 kHz, implicitfast, elliptic cones), keyframe home -->

  <worldbody>
    <light name="top" pos="0.5 0 2.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.8 0.8 0.8 1"/>
    <!-- the table: 0.8 x 1.4 m, top at z = 0.75 (the task's scene.table_height) -->
    <body name="table" pos="0.6 0 0">
      <geom name="table_top" type="box" pos="0 0 0.375" size="0.4 0.7 0.375" rgba="0.55 0.42 0.30 1"/>
    </body>
    <!-- the object: a 5 cm cube, 0.2 kg, its frame at its centre (z = 0.75 + 0.025) -->
    <body name="box" pos="0.55 0.20 0.775">
      <freejoint name="box"/>
      <geom name="box" type="box" size="0.025 0.025 0.025" mass="0.2" condim="3"
            friction="1 0.005 0.0001" solref="0.004 1" rgba="0.2 0.4 0.8 1"/>
    </body>
    <!-- the target: a flat pad, 14 x 14 x 1 cm, 0.5 kg, its frame at its centre (top at z = 0.76) -->
    <body name="pad" pos="0.55 0.0 0.755">
      <freejoint name="pad"/>
      <geom name="pad" type="box" size="0.07 0.07 0.005" mass="0.5" condim="3"
            friction="1 0.005 0.0001" solref="0.004 1" rgba="0.3 0.7 0.3 1"/>
    </body>
  </worldbody>
</mujoco>
