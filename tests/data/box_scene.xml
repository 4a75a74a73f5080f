<!-- A scene that is the Darias plus a table and two boxes, nothing of the shipped cutting task:
     dmpctl must load it, record, learn and run a task in it (tests/test_any_scene.py). -->
<mujoco model="darias_box_scene">
  <include file="../../robots/darias/darias.xml"/>  <!-- its options: 1 kHz, no autoreset -->

  <worldbody>
    <light name="top" pos="0.5 0 2.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.8 0.8 0.8 1"/>
    <body name="table" pos="0.6 0 0">
      <geom name="table_top" type="box" pos="0 0 0.375" size="0.4 0.7 0.375" rgba="0.55 0.42 0.30 1"/>
    </body>
    <!-- a 5 cm cube on the table, in front of the left hand -->
    <body name="box" pos="0.55 0.20 0.775">
      <freejoint name="box"/>
      <geom name="box" type="box" size="0.025 0.025 0.025" mass="0.2" friction="1 0.005 0.0001" rgba="0.2 0.4 0.8 1"/>
    </body>
    <!-- a bar of handle size (110 x 32 x 30 mm) lying on the table's far corner: a hand may hold it from the start -->
    <body name="bar" pos="0.75 -0.50 0.765">
      <freejoint name="bar"/>
      <geom name="bar" type="box" size="0.055 0.016 0.015" mass="0.12" condim="3" friction="1 0.005 0.0001"
            solref="0.004 1" solimp="0.95 0.99 0.001" rgba="0.8 0.3 0.2 1"/>
    </body>
  </worldbody>
</mujoco>
