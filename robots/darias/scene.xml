<!-- The cutting scene: darias.xml plus the task's objects (objects.xml); see README.md and CHANGELOG.md -->
<mujoco model="darias_cutting_scene">
  <include file="darias.xml"/>

  <!-- 1 kHz implicitfast, elliptic cones, no noslip; never autoreset; resting objects sleep -->
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="10">
    <flag autoreset="disable" sleep="enable"/>
  </option>
  <size nuserdata="4"/>  <!-- userdata[0:2]: the cut's depth and direction (dmpctl.sim.cutting) -->
  <statistic center="0.5 0 1.0" extent="1.2"/>
  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>

  <include file="objects.xml"/>
</mujoco>
