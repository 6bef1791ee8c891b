<!--
Kinova Jaco2 7-DOF, spherical wrist, 3-finger hand (j2s7s300), written for bcijax.

Kinematics: Kinova's classic DH table for the j2s7s300, as stored in the arm's DSP and reproduced in
Kinovarobotics/kinova-ros kinova_driver/src/kinova_arm_kinematics.cpp ("j2s7" branch):
  lengths D1 0.2755, D2 0.2050, D3 0.2050, D4 0.2073, D5 0.1038, D6 0.1038, D7 0.1600, e2 0.0098 m
  a_i = 0;  d = (-D1, 0, -(D2+D3), -e2, -(D4+D5), 0, -(D6+D7));  alpha = (pi/2 x 6, pi);
  theta_1 = -q1, theta_i = q_i (i > 1), no offsets;  frame 0 = base frame rotated by pi about x.
  T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i).  q is the angle the Kinova API reports (deg -> rad).
Each body below is the DH frame {i-1} turned by joint i about its z axis; its pos/euler are the static
part Tz(d) Tx(a) Rx(alpha) of the previous row. Convention chosen deliberately (see docs/robots.md): the
DH table rather than the kinova-ros URDF, whose shoulder has a 1.6 mm lateral offset (and 11.4 mm at the
elbow where the DH table has e2 = 9.8 mm) and whose joint 1 turns the other way.

Joint ranges: kinova-ros kinova_description/urdf/j2s7s300.xacro: joints 1, 3, 5, 7 continuous;
  joint 2 47..313 deg, joint 4 30..330 deg, joint 6 65..295 deg.
Velocity limits (velocity actuators' ctrlrange): Kinova Gen2 actuator speeds 36 deg/s (0.628 rad/s,
  joints 1-4, KA-75+) and 48 deg/s (0.838 rad/s, joints 5-7, KA-58).
Masses: kinova-ros kinova_description/urdf/kinova_inertial.xacro (which itself models every link as a
  uniform cylinder); here each mass sits on its collision capsule and MuJoCo derives the inertia from
  the capsule (estimate). The three fingers (0.01 kg each in the same file) are not modelled.
Collision capsules: estimates from the link dimensions (radii 30-50 mm), along the DH segments.
Torque limits (each joint's actuatorfrcrange, the bound on the total actuator torque at the joint, read by
  bcijax.robots.arm_limits as torque_nm): 40, 80, 40, 40, 20, 20, 20 N m, the effort limits of
  kinova-ros kinova_description/urdf/j2s7s300.xacro.
Velocity gains kv: estimates (a stiff velocity servo, as in the arm's velocity mode).
-->
<mujoco model="jaco2">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="jaco2">
      <!-- joint damping (N m s/rad) and armature (kg m^2): estimates for a stable MuJoCo simulation -->
      <joint damping="0.1" armature="0.01"/>
      <geom type="capsule" rgba="0.25 0.25 0.28 1" contype="1" conaffinity="1"/>
    </default>
  </default>
  <worldbody>
    <body name="jaco2_base" childclass="jaco2">
      <!-- base: mass 0.46784 kg (kinova_inertial.xacro); fixed cylinder up to the first actuator (estimate) -->
      <geom name="base" type="cylinder" size="0.045 0.075" pos="0 0 0.075" mass="0.46784"/>
      <!-- DH frame 0: the base frame rotated by pi about x (DHParam2Transform(0, 0, 0, M_PI)) -->
      <body name="link1" euler="3.141592653589793 0 0">
        <!-- theta1 = -q1 (DH_theta_sign[0] = -1), so +q1 turns about +z of the base; continuous. Kinova's
             URDF turns it the other way: the API -> model map and its sign are in bcijax.robots.jaco2_api -->
        <joint name="joint1" axis="0 0 -1" actuatorfrclimited="true" actuatorfrcrange="-40 40"/>
        <!-- shoulder: mass 0.7477 kg (kinova_inertial.xacro) -->
        <geom name="link1" fromto="0 0 -0.12 0 0 -0.2755" size="0.045" mass="0.7477"/>
        <!-- row 1: d1 = -D1 = -0.2755, alpha1 = pi/2 -->
        <body name="link2" pos="0 0 -0.2755" euler="1.5707963267948966 0 0">
          <!-- 47..313 deg (j2s7s300.xacro) -->
          <joint name="joint2" axis="0 0 1" actuatorfrclimited="true" actuatorfrcrange="-80 80" range="0.8203047484373349 5.462880558742251"/>
          <!-- upper arm, first half (D2 = 0.205 along the next row's z): mass 0.8447 kg -->
          <geom name="link2" fromto="0 0 0 0 0.205 0" size="0.04" mass="0.8447"/>
          <!-- row 2: d2 = 0, alpha2 = pi/2 -->
          <body name="link3" euler="1.5707963267948966 0 0">
            <joint name="joint3" axis="0 0 1" actuatorfrclimited="true" actuatorfrcrange="-40 40"/>
            <!-- upper arm, second half (D3 = 0.205): mass 0.8447 kg -->
            <geom name="link3" fromto="0 0 -0.205 0 0 -0.41" size="0.04" mass="0.8447"/>
            <!-- row 3: d3 = -(D2 + D3) = -0.41, alpha3 = pi/2 -->
            <body name="link4" pos="0 0 -0.41" euler="1.5707963267948966 0 0">
              <!-- 30..330 deg (j2s7s300.xacro) -->
              <joint name="joint4" axis="0 0 1" actuatorfrclimited="true" actuatorfrcrange="-40 40" range="0.5235987755982988 5.759586531581287"/>
              <!-- forearm up to the wrist actuator (D4 = 0.2073, offset e2): mass 0.6763 kg -->
              <geom name="link4" fromto="0 0 -0.0098 0 0.2073 -0.0098" size="0.035" mass="0.6763"/>
              <!-- row 4: d4 = -e2 = -0.0098, alpha4 = pi/2 -->
              <body name="link5" pos="0 0 -0.0098" euler="1.5707963267948966 0 0">
                <joint name="joint5" axis="0 0 1" actuatorfrclimited="true" actuatorfrcrange="-20 20"/>
                <!-- first wrist link (D5 = 0.1038): mass 0.463 kg -->
                <geom name="link5" fromto="0 0 -0.2073 0 0 -0.3111" size="0.03" mass="0.463"/>
                <!-- row 5: d5 = -(D4 + D5) = -0.3111, alpha5 = pi/2 -->
                <body name="link6" pos="0 0 -0.3111" euler="1.5707963267948966 0 0">
                  <!-- 65..295 deg (j2s7s300.xacro) -->
                  <joint name="joint6" axis="0 0 1" actuatorfrclimited="true" actuatorfrcrange="-20 20" range="1.1344640137963142 5.148721293383272"/>
                  <!-- second wrist link (D6 = 0.1038 along the next row's z): mass 0.463 kg -->
                  <geom name="link6" fromto="0 0 0 0 0.1038 0" size="0.03" mass="0.463"/>
                  <!-- row 6: d6 = 0, alpha6 = pi/2 -->
                  <body name="link7" euler="1.5707963267948966 0 0">
                    <joint name="joint7" axis="0 0 1" actuatorfrclimited="true" actuatorfrcrange="-20 20"/>
                    <!-- 3-finger hand (D7 = 0.16): mass 0.99 kg (kinova_inertial.xacro, hand_3finger: mass
                         value="0.99"; its 0.727 is only the mass inside that file's inertia formula) -->
                    <geom name="hand" fromto="0 0 -0.1038 0 0 -0.2438" size="0.05" mass="0.99"/>
                    <!-- row 7: d7 = -(D6 + D7) = -0.2638, alpha7 = pi: Kinova's end-effector frame,
                         the centre of the closed hand, used as the grasp point -->
                    <site name="grasp" pos="0 0 -0.2638" euler="3.141592653589793 0 0" size="0.01"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <!--
  Self-collision exclusions. MuJoCo already drops contacts between a body and its parent, except where the
  parent is welded to the world (jaco2_base), so link1-base has to be listed. Every other pair of arm geoms
  keeps colliding: within the ranges (joints 1, 3, 5, 7 continuous) the hand and the wrist links can fold
  back onto the base, the shoulder and the upper arm, and those are genuine self-collisions (fractions in
  docs/robots.md, "Self-collision exclusions and gravity"). The geoms are unchanged.
  -->
  <contact>
    <!-- link1's capsule (z 0.12..0.2755 m, r 0.045, so from 0.075 m up) sits inside the base cylinder
         (r 0.045, up to 0.15 m) on the J1 axis, and J1 only turns it about that axis: overlapping by
         construction, 75 mm deep at every configuration. -->
    <exclude body1="jaco2_base" body2="link1"/>
  </contact>
  <actuator>
    <!-- velocity servos; ctrlrange = the joint velocity limits (rad/s), read by bcijax.robots -->
    <velocity name="joint1" joint="joint1" kv="20" ctrlrange="-0.6283185307179586 0.6283185307179586"/>
    <velocity name="joint2" joint="joint2" kv="20" ctrlrange="-0.6283185307179586 0.6283185307179586"/>
    <velocity name="joint3" joint="joint3" kv="20" ctrlrange="-0.6283185307179586 0.6283185307179586"/>
    <velocity name="joint4" joint="joint4" kv="20" ctrlrange="-0.6283185307179586 0.6283185307179586"/>
    <velocity name="joint5" joint="joint5" kv="5" ctrlrange="-0.8377580409572781 0.8377580409572781"/>
    <velocity name="joint6" joint="joint6" kv="5" ctrlrange="-0.8377580409572781 0.8377580409572781"/>
    <velocity name="joint7" joint="joint7" kv="5" ctrlrange="-0.8377580409572781 0.8377580409572781"/>
  </actuator>
  <keyframe>
    <!-- candle: every joint at pi, the arm straight up (kinova_moveit j2s7s300.srdf "candle_pose") -->
    <key name="candle" qpos="3.141592653589793 3.141592653589793 3.141592653589793 3.141592653589793 3.141592653589793 3.141592653589793 3.141592653589793"/>
  </keyframe>
</mujoco>
