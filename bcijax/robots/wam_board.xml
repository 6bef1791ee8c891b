<!--
Seed 001's reaching scene (section 3.2, Fig. 5): the WAM in front of a vertical plexiglas board with a
5x5 grid, pointed at with the gimbal pointer. The seed gives no dimensions, so these are estimates
chosen inside the arm's reach: board face at x = 0.80 m from the base, grid centre at height 0.60 m,
0.08 m between cell centres. Cell sites are named cell_R_C, R = row 1..5 from the top, C = column 1..5
from the robot's left (+y); bcijax.robots.grid_cells() reads them in that order. The board distance
follows from Algorithms 1-2's initial configuration [0, 0.69, 0, 1.57, 0, -0.69, 0], "chosen so that the
gimbal points the central location": it puts the pointer tip at x = 0.805 m, height 0.586 m.
-->
<mujoco model="wam_board">
  <include file="wam.xml"/>
  <worldbody>
    <light pos="0.3 0 2.0" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.6 0.6 0.6 1"/>
    <geom name="board" type="box" size="0.005 0.3 0.3" pos="0.805 0 0.6" rgba="0.8 0.9 1.0 0.3"/>
    <site name="cell_1_1" pos="0.8 0.16 0.76" size="0.01"/>
    <site name="cell_1_2" pos="0.8 0.08 0.76" size="0.01"/>
    <site name="cell_1_3" pos="0.8 0 0.76" size="0.01"/>
    <site name="cell_1_4" pos="0.8 -0.08 0.76" size="0.01"/>
    <site name="cell_1_5" pos="0.8 -0.16 0.76" size="0.01"/>
    <site name="cell_2_1" pos="0.8 0.16 0.68" size="0.01"/>
    <site name="cell_2_2" pos="0.8 0.08 0.68" size="0.01"/>
    <site name="cell_2_3" pos="0.8 0 0.68" size="0.01"/>
    <site name="cell_2_4" pos="0.8 -0.08 0.68" size="0.01"/>
    <site name="cell_2_5" pos="0.8 -0.16 0.68" size="0.01"/>
    <site name="cell_3_1" pos="0.8 0.16 0.6" size="0.01"/>
    <site name="cell_3_2" pos="0.8 0.08 0.6" size="0.01"/>
    <site name="cell_3_3" pos="0.8 0 0.6" size="0.01"/>
    <site name="cell_3_4" pos="0.8 -0.08 0.6" size="0.01"/>
    <site name="cell_3_5" pos="0.8 -0.16 0.6" size="0.01"/>
    <site name="cell_4_1" pos="0.8 0.16 0.52" size="0.01"/>
    <site name="cell_4_2" pos="0.8 0.08 0.52" size="0.01"/>
    <site name="cell_4_3" pos="0.8 0 0.52" size="0.01"/>
    <site name="cell_4_4" pos="0.8 -0.08 0.52" size="0.01"/>
    <site name="cell_4_5" pos="0.8 -0.16 0.52" size="0.01"/>
    <site name="cell_5_1" pos="0.8 0.16 0.44" size="0.01"/>
    <site name="cell_5_2" pos="0.8 0.08 0.44" size="0.01"/>
    <site name="cell_5_3" pos="0.8 0 0.44" size="0.01"/>
    <site name="cell_5_4" pos="0.8 -0.08 0.44" size="0.01"/>
    <site name="cell_5_5" pos="0.8 -0.16 0.44" size="0.01"/>
  </worldbody>
</mujoco>
