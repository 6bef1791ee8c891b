<!--
Seed 000's pick-and-place scene (section III.C, Figs. 6-7): the Jaco2 on a table, one bottle and two
release object areas (ROAs). The seed gives no dimensions (its figures are not in the text), so every
position here is an estimate chosen to lie well inside the arm's reach (about 0.9 m from the shoulder).
The workspace lies on the base frame's -x side: the seed's predefined orientations (section III.C,
Kinova base frame) point the gripper along -x to grasp and along +y to release, i.e. away from the
base only if the objects are at -x (see docs/pick-place.md).
  table top at z = 0 (the robot base is mounted on it), 1.0 x 1.2 m;
  bottle: 0.07 m diameter, 0.20 m tall, standing at (-0.50, -0.25) m; grasp site at half height;
  ROA 1 at (-0.45, 0.30) m and ROA 2 at (-0.25, 0.50) m, 0.06 m radius discs on the table.
-->
<mujoco model="jaco2_table">
  <include file="jaco2.xml"/>
  <worldbody>
    <light pos="-0.4 0 2.0" dir="0 0 -1"/>
    <geom name="table" type="box" size="0.5 0.6 0.02" pos="-0.4 0 -0.02" rgba="0.75 0.6 0.45 1"/>
    <body name="bottle" pos="-0.5 -0.25 0.1">
      <geom name="bottle" type="cylinder" size="0.035 0.1" rgba="0.2 0.5 0.9 0.8" mass="0.3"/>
      <site name="bottle_grasp" size="0.01"/>
    </body>
    <site name="roa1" type="cylinder" size="0.06 0.001" pos="-0.45 0.30 0.001" rgba="0.9 0.1 0.1 0.6"/>
    <site name="roa2" type="cylinder" size="0.06 0.001" pos="-0.25 0.50 0.001" rgba="0.95 0.95 0.95 0.6"/>
  </worldbody>
</mujoco>
