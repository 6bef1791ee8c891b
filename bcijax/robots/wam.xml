<!--
Barrett WAM 7-DOF (wrist version), written for bcijax.

Kinematics: Barrett's standard DH table (WAM Arm User's Manual D1001, Table 5; the same numbers as
libbarrett config/wam7w.conf, which has d7 = 0.0609 where the manual has 0.06):
  a     = (0, 0, 0.045, -0.045, 0, 0, 0) m
  alpha = (-pi/2, pi/2, -pi/2, pi/2, -pi/2, pi/2, 0)
  d     = (0, 0, 0.55, 0, 0.30, 0, 0.06) m;  theta_i = q_i, no offsets.
  T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i).  Frame 0 is at the shoulder (the J1/J2 axes), 0.346 m
  above the base (WAM manual); it is libbarrett's base frame (wam7w.conf world_to_base = identity), so
  p_world = p_libbarrett + (0, 0, 0.346) m, same axes (bcijax.robots.WAM_LIBBARRETT_BASE_IN_WORLD), and
  the joint angles are libbarrett's one to one.
Each body below is the DH frame {i-1} turned by joint i about its z axis; its pos/euler are the static
part Tz(d) Tx(a) Rx(alpha) of the previous row.

Joint ranges: the manufacturer's (WAM Arm User's Manual, Table 6): J1 +/-2.6, J2 +/-2.0, J3 +/-2.8,
  J4 -0.9..3.1, J5 -4.76..1.24, J6 +/-1.6, J7 +/-3.0 rad. Seed 001's experiment limits (its Table 1) are
  applied on top by bcijax.robots.wam_experiment_limits(), never widening these.
Torque limits (each joint's actuatorfrcrange, the bound on the total actuator torque at the joint, read by
  bcijax.robots.arm_limits as torque_nm): 25, 20, 15, 15, 5, 5, 5 N m, libbarrett config/wam7w.conf
  joint_position_control and joint_velocity_control control_signal_limit (the torque caps of its joint
  controllers).
Velocity limits: Barrett publishes none that we found; 2.0 rad/s for every joint, as in the
  jhu-lcsr/barrett_model URDF (estimate).
Inertia: libbarrett config/wam7w.conf "inertial specifications Sept 2008": mass, centre of mass and
  inertia of link i in DH frame {i}, re-expressed here in body i by the static transform
  Tz(d_i) Tx(a_i) Rx(alpha_i): pos = (a_i, 0, d_i) + Rx(alpha_i) com_i, I = Rx I_i Rx^T (values rounded to
  8 significant digits; tests/test_robots.py recomputes them from the published numbers).
Collision capsules and the gimbal pointer (0.10 m beyond the flange): estimates.
-->
<mujoco model="wam">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="wam">
      <!-- joint damping (N m s/rad) and armature (kg m^2): estimates for a stable MuJoCo simulation -->
      <joint damping="0.5" armature="0.05"/>
      <geom type="capsule" rgba="0.8 0.8 0.82 1" contype="1" conaffinity="1" mass="0"/>
    </default>
  </default>
  <worldbody>
    <body name="wam_base" childclass="wam">
      <geom name="base" type="cylinder" size="0.12 0.14" pos="0 0 0.14"/>
      <!-- DH frame 0: the shoulder, 0.346 m above the base (WAM manual) -->
      <body name="link1" pos="0 0 0.346">
        <joint name="joint1" axis="0 0 1" actuatorfrclimited="true" actuatorfrcrange="-25 25" range="-2.6 2.6"/>
        <!-- wam7w.conf link 1: m 10.7677, com (-4.43, 121.89, -0.66) mm, I in frame 1; row 1 static: alpha1 = -pi/2 -->
        <inertial pos="-0.00443 -0.00066 -0.12189" mass="10.7677"
                  fullinertia="0.13488033 0.0904633 0.11328369 -0.00012485 0.00213041 -0.00068555"/>
        <geom name="link1" fromto="0 0 -0.2 0 0 0" size="0.1"/>
        <!-- row 1: a1 = 0, d1 = 0, alpha1 = -pi/2 -->
        <body name="link2" euler="-1.5707963267948966 0 0">
          <joint name="joint2" axis="0 0 1" actuatorfrclimited="true" actuatorfrcrange="-20 20" range="-2.0 2.0"/>
          <!-- wam7w.conf link 2: m 3.8749, com (-2.37, 31.06, 15.42) mm; row 2 static: alpha2 = pi/2 -->
          <inertial pos="-0.00237 -0.01542 0.03106" mass="3.8749"
                    fullinertia="0.02140958 0.01558906 0.01377875 -2.461e-05 0.00027172 0.0018192"/>
          <geom name="link2" fromto="0 0 -0.08 0 0 0.08" size="0.08"/>
          <!-- row 2: a2 = 0, d2 = 0, alpha2 = pi/2 -->
          <body name="link3" euler="1.5707963267948966 0 0">
            <joint name="joint3" axis="0 0 1" actuatorfrclimited="true" actuatorfrcrange="-15 15" range="-2.8 2.8"/>
            <!-- wam7w.conf link 3: m 1.8023, com (-38.26, 207.51, 0.03) mm; row 3 static: a3 0.045, d3 0.55, alpha3 -pi/2 -->
            <inertial pos="0.00674 3e-05 0.34249" mass="1.8023"
                      fullinertia="0.05911077 0.05927043 0.0032455 7.38e-06 0.00249612 1.767e-05"/>
            <!-- upper arm, shoulder to elbow -->
            <geom name="link3" fromto="0 0 0.08 0.045 0 0.55" size="0.05"/>
            <!-- row 3: a3 = 0.045, d3 = 0.55, alpha3 = -pi/2 -->
            <body name="link4" pos="0.045 0 0.55" euler="-1.5707963267948966 0 0">
              <joint name="joint4" axis="0 0 1" actuatorfrclimited="true" actuatorfrcrange="-15 15" range="-0.9 3.1"/>
              <!-- wam7w.conf link 4: m 2.17266212, com (5.53, 0.07, 119.28) mm; row 4 static: a4 -0.045, alpha4 pi/2 -->
              <inertial pos="-0.03946592 -0.11927695 6.822e-05" mass="2.17266212"
                        fullinertia="0.01067491 0.00282036 0.01058659 0.00135557 4.503e-05 0.00011002"/>
              <geom name="elbow" fromto="0 0 0 -0.045 0 0" size="0.055"/>
              <!-- row 4: a4 = -0.045, d4 = 0, alpha4 = pi/2 -->
              <body name="link5" pos="-0.045 0 0" euler="1.5707963267948966 0 0">
                <joint name="joint5" axis="0 0 1" actuatorfrclimited="true" actuatorfrcrange="-5 5" range="-4.76 1.24"/>
                <!-- wam7w.conf link 5: m 0.35655692, com (0.05, 28.86, 1.48) mm; row 5 static: d5 0.30, alpha5 -pi/2 -->
                <inertial pos="5.483e-05 0.00148493 0.27113714" mass="0.35655692"
                          fullinertia="0.00037112 0.00038209 0.00019434 -3e-08 8e-08 1.613e-05"/>
                <!-- forearm, elbow to wrist -->
                <geom name="link5" fromto="0 0 0.06 0 0 0.25" size="0.045"/>
                <!-- row 5: a5 = 0, d5 = 0.30, alpha5 = -pi/2 -->
                <body name="link6" pos="0 0 0.3" euler="-1.5707963267948966 0 0">
                  <joint name="joint6" axis="0 0 1" actuatorfrclimited="true" actuatorfrcrange="-5 5" range="-1.6 1.6"/>
                  <!-- wam7w.conf link 6: m 0.40915886, com (-0.06, -16.86, 24.19) mm; row 6 static: alpha6 pi/2 -->
                  <inertial pos="-5.923e-05 -0.02419052 -0.01686123" mass="0.40915886"
                            fullinertia="0.00054889 0.00045133 0.00023846 1e-07 1.9e-07 4.43e-05"/>
                  <geom name="wrist" type="sphere" size="0.05"/>
                  <!-- row 6: a6 = 0, d6 = 0, alpha6 = pi/2 -->
                  <body name="link7" euler="1.5707963267948966 0 0">
                    <joint name="joint7" axis="0 0 1" actuatorfrclimited="true" actuatorfrcrange="-5 5" range="-3.0 3.0"/>
                    <!-- wam7w.conf link 7: m 0.0754827, com (0.15, 0.07, -3.35) mm; row 7 static: d7 0.06, alpha7 0 -->
                    <inertial pos="0.00014836 7.252e-05 0.05664815" mass="0.0754827"
                              fullinertia="3.911e-05 3.877e-05 7.614e-05 1.9e-07 0 0"/>
                    <geom name="flange" fromto="0 0 0 0 0 0.06" size="0.04"/>
                    <!-- the gimbal pointer of seed 001 Fig. 4: a 0.10 m rod on the flange (estimate) -->
                    <geom name="pointer" fromto="0 0 0.06 0 0 0.16" size="0.008"/>
                    <!-- row 7: d7 = 0.06: the tool plate -->
                    <site name="flange" pos="0 0 0.06" size="0.01"/>
                    <site name="pointer" pos="0 0 0.16" size="0.01"/>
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
  parent is welded to the world (wam_base), so link1-base has to be listed. Each pair below overlaps by
  construction of the estimated collision geoms (depths: mj_geomDistance over 5,000 random configurations
  within the ranges; fractions in docs/robots.md, "Self-collision exclusions and gravity"). Every other
  pair of arm geoms keeps colliding: the ones that can meet within the ranges (the hand and pointer
  folding back onto the upper arm or the base, the wrist onto the upper arm near J4's 3.1 stop) are
  genuine fold-over contacts. The geoms themselves are unchanged (bcijax.sim.arm_check, the IK clearance).
  -->
  <contact>
    <!-- link1's capsule (the shoulder housing, r 0.10) sits inside the base cylinder on the J1 axis, and J1
         only turns it about that axis: 214 mm deep at every configuration. -->
    <exclude body1="wam_base" body2="link1"/>
    <!-- link2's capsule (r 0.08) lies along the J2 axis 0.346 m up, so its underside dips 14 mm into the
         base cylinder's top (0.28 m) whatever J1 and J2: overlapping by construction. -->
    <exclude body1="wam_base" body2="link2"/>
    <!-- the upper arm's capsule starts 0.08 m from the shoulder point, inside the round end of link1's
         capsule (r 0.10) around the J2 axis: 70-77 mm deep at every configuration. -->
    <exclude body1="link1" body2="link3"/>
    <!-- at the elbow: the upper arm's capsule ends on the J4 axis (r 0.05) and the forearm's starts
         0.075 m from that point (r 0.045): 20-42 mm deep at every configuration. -->
    <exclude body1="link3" body2="link5"/>
    <!-- at the wrist: the forearm's capsule ends 0.05 m before the wrist centre (r 0.045) and the flange
         starts there (r 0.04): 35 mm deep at every configuration. The exclusion also covers the pointer
         (on link7), which stays at least 24 mm from the forearm within the ranges. -->
    <exclude body1="link5" body2="link7"/>
    <!-- an artefact of the estimated base cylinder (r 0.12, top at 0.28 m, 0.066 m below the J2 axis):
         the upper arm's root, 0.14 m from the shoulder point, dips up to 44 mm into its rim once |J2|
         exceeds about 1.7 rad (14% of configurations). The real arm reaches its J2 stops (+/-2.0 rad)
         without touching its base: libbarrett's home rests at J2 = -2.0. Beyond the root, the upper arm
         cannot reach the base within the ranges. -->
    <exclude body1="wam_base" body2="link3"/>
  </contact>
  <actuator>
    <!-- velocity servos; ctrlrange = the joint velocity limits (rad/s), read by bcijax.robots -->
    <velocity name="joint1" joint="joint1" kv="60" ctrlrange="-2 2"/>
    <velocity name="joint2" joint="joint2" kv="60" ctrlrange="-2 2"/>
    <velocity name="joint3" joint="joint3" kv="30" ctrlrange="-2 2"/>
    <velocity name="joint4" joint="joint4" kv="30" ctrlrange="-2 2"/>
    <velocity name="joint5" joint="joint5" kv="5" ctrlrange="-2 2"/>
    <velocity name="joint6" joint="joint6" kv="5" ctrlrange="-2 2"/>
    <velocity name="joint7" joint="joint7" kv="2" ctrlrange="-2 2"/>
  </actuator>
</mujoco>
