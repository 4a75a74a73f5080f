<!--
  The cutting scene: Darias (darias.xml, the robot alone) plus the task's objects (objects.xml).
  Physics settings follow what held friction grasps in MuJoCo 4 (shared guide): elliptic cones,
  impratio 10, noslip iterations against creep, 1 ms step with implicitfast, and no autoreset:
  a blow-up must be reported, never silently reset.
-->
<mujoco model="darias_cutting_scene">
  <include file="darias.xml"/>

  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="10"
          noslip_iterations="2">
    <flag autoreset="disable" midphase="disable"/>
  </option>
  <size nuserdata="4"/>
  <statistic center="0.5 0 1.0" extent="1.2"/>
  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>

  <include file="objects.xml"/>
</mujoco>
