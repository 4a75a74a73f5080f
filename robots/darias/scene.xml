<!--
  The cutting scene: Darias (darias.xml, the robot alone) plus the task's objects (objects.xml).
  Physics settings follow what held friction grasps in MuJoCo 4 (shared guide): elliptic cones,
  1 ms step with implicitfast, and no autoreset: a blow-up must be reported, never silently reset.
  impratio 10 without noslip: with the knife held below the finger servos' torque limits
  (dmpctl/sim/knife.py) it holds the knife and the eggplant within the tests' bounds, and over the
  whole task MuJoCo's Newton solver needs half the iterations it needed at impratio 100 with the
  saturated grip (2.9 against 5.7 a tick, four placements; bench/profile_physics.py has the
  windows; impratio 100 had replaced impratio 10 with 2 noslip iterations); objects at rest
  sleep (MuJoCo's island sleeping: a resting board or eggplant costs nothing until something
  touches it); the collision midphase is on (the cut's kerf is a body of its own for it, see objects.xml).
-->
<mujoco model="darias_cutting_scene">
  <include file="darias.xml"/>

  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="10">
    <flag autoreset="disable" sleep="enable"/>
  </option>
  <size nuserdata="4"/>
  <statistic center="0.5 0 1.0" extent="1.2"/>
  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>

  <include file="objects.xml"/>
</mujoco>
