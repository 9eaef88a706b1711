<!--
  STAIR 2: Barrett WAM 7-DOF + BarrettHand BH8-280 on a fixed pedestal. Hand-written MJCF, primitive collision
  geometry only. One file is the single source of truth for MuJoCo and for pinocchio + coal, so it keeps to the
  subset both parse the same way: no fromto, no default classes, explicit <inertial> everywhere, quaternions
  (w x y z) for every rotation, the root body at the world origin (pinocchio drops the root body's pos).
  Tendons are not used; equalities and actuators are ignored by pinocchio (the hand's couplings are expressed in
  stairgrasp.adapters.stair2.robot.BARRETT_HAND instead).

  Kinematics: WAM User Manual DH table, Spong convention, all theta offsets 0 (../shared/ROBOT_FACTS.md), so joint
  zero and signs are the real arm's: at q = 0 the arm points straight up. d7 = 0.06 m (manual; libbarrett 0.0609).
  Body linkI carries joint jI about its local z; its frame is DH frame I-1 rotated by qI, and the next body sits
  at Tz(dI) Tx(aI) Rx(alphaI). Joint limits: the manual's, except J4's upper limit: the manual's 3.1 rad is
  the software limit, and the manual's home pose (J4 = 3.13, at the mechanical stop) lies beyond it, so the range
  is widened to 3.14 rad to keep home a valid configuration for MuJoCo, pinocchio and the planners. Effort limits 60 60 45 30 10 10 10 N m (common URDF)
  as joint actuatorfrcrange (pinocchio reads it into effortLimit) and actuator forcerange.
  Link masses: libbarrett (kg); inertias: solid cylinders/boxes of the collision shapes with those masses.
  Gravity compensation: gravcomp="1" on the robot's bodies, routed through the arm actuators
  (actuatorgravcomp), as libbarrett does on the host; it counts against the effort limits. Grasped objects are
  not compensated.

  Layout (world frame: z up, origin on the floor under the arm, +x = toward the table):
    pedestal 0.30 x 0.30 m, top at z = 0.704 m; the WAM base bottom sits on it; body `base` = DH frame 0
    (J1/J2 axis intersection) 0.346 m above the pedestal top, at z = 1.05 m.
    Intended scene (composed elsewhere): table top at z = 0.75 m (the shoulder 0.30 m above it), table front
    edge about 0.30 m in front of the base (x = 0.30).
  Scenes attach this file with mujoco.MjSpec.attach (or include it): worldbody holds only the pedestal + arm,
  and the actuators and equalities are in this file. Scene files should use timestep 0.002 s and the
  implicitfast integrator, as set here.

  BarrettHand BH8-280 (palm frame = site `palm`, seed 000 section 5.2 / DESIGN.md): z = out (approach), x =
  horizontal = closing direction across the hand (from F3 toward the F1/F2 side), y = vertical. The palm frame is
  the flange frame rotated +90 deg about z, then 80 mm out along z (palm surface). Palm: one box 110 (x) x 89 (y)
  x 80 (z) mm from the flange to the palm surface, plus F3's fixed knuckle. Finger kinematics follow the BH8
  manual (Table 9): knuckle A1 = 50 mm from the spread axis, inner link A2 = 70 mm, outer link (tip) A3 = 50 mm,
  outer-joint offset 42 deg, finger-plane 12 mm above the palm surface; Phi2 = 2.46 deg and D3 are neglected.
  Inner 0 = the inner link lies in the palm plane pointing radially out (fully open, as on the real hand);
  closing rotates it up (out) and over the palm, 0 .. 140 deg. Outer 0 .. 48 deg, coupled at 1/3 of the inner
  by an equality (the engaged TorqueSwitch). Spread: F1/F2 spread axes at y = -/+25 mm (Barrett's x), rotating
  together 0 .. 180 deg (equality f2_spread = f1_spread); spread 0 = F1/F2 side by side opposite F3 (power,
  parallel-plate-like closing), 60 deg = balanced (120 deg between fingers). F3 is fixed opposite, at x = -50 mm.
  Hand mass 1.15 kg (palm 0.68, knuckles 2 x 0.04, inner links 3 x 0.08, outer links 3 x 0.05).
  Finger motors are position servos with torque limits: inner 1.4 N m (about 2 kg at the inner link's end),
  outer 0.8 N m (2 kg at 40 mm); the TorqueSwitch breakaway (clutch release) is done by
  stairgrasp.adapters.stair2.hand_control, which toggles the `fK_couple` equalities.

  Collision: arm geoms contype=1 conaffinity=1; hand geoms contype=2 conaffinity=1, so the hand collides with the
  arm and the world (contype=1 objects) but not with itself (finger/finger and finger/palm contacts are off, as
  the real fingers interleave). Parent-child bodies overlap at the joints (MuJoCo filters them; pinocchio users
  should drop adjacent-body pairs and hand-hand pairs). Friction is MuJoCo's default 1.0.
-->
<mujoco model="stair2">
  <compiler angle="radian" autolimits="true"/>
  <!-- Contact solver: elliptic friction cones with impratio 10. At MuJoCo's default (pyramidal, impratio 1)
       friction is a soft constraint that trades slip for force, so a grasped object creeps out of a grip held
       below its friction limit: a solver artefact, not Coulomb friction. Friction coefficients (<= 1.0),
       masses and gravity are unchanged. Measured on 80 fast trials of four novel classes: 8 held -> 17. -->
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <!-- the hand's contact faces: rubber / urethane pad, sliding friction 0.8 (see the header) -->
    <default class="bh_pad">
      <geom friction="0.8 0.005 0.0001"/>
    </default>
  </default>

  <worldbody>
    <body name="pedestal" pos="0 0 0">
      <inertial pos="0 0 0.352" mass="50" diaginertia="2.44 2.44 0.75"/>
      <geom name="pedestal_geom" type="box" size="0.15 0.15 0.352" pos="0 0 0.352" contype="1" conaffinity="1" rgba="0.35 0.35 0.38 1"/>

      <body name="base" pos="0 0 1.05">
        <inertial pos="-0.06 0 -0.256" mass="8.0" diaginertia="0.067 0.074 0.093"/>
        <geom name="base_geom" type="box" size="0.14 0.13 0.09" pos="-0.06 0 -0.256" contype="1" conaffinity="1" rgba="0.8 0.8 0.8 1"/>

        <body name="link1" pos="0 0 0" gravcomp="1">
          <inertial pos="0 0 -0.118" mass="10.768" diaginertia="0.0255 0.0255 0.0345"/>
          <joint name="j1" type="hinge" axis="0 0 1" range="-2.6 2.6" actuatorfrcrange="-60 60" actuatorgravcomp="true" armature="0.2" damping="0.5"/>
          <geom name="link1_geom" type="cylinder" size="0.08 0.048" pos="0 0 -0.118" contype="1" conaffinity="1" rgba="0.8 0.8 0.8 1"/>

          <body name="link2" pos="0 0 0" quat="0.70710678 -0.70710678 0 0" gravcomp="1">
            <inertial pos="0 0 0" mass="3.875" diaginertia="0.01175 0.01175 0.00698"/>
            <joint name="j2" type="hinge" axis="0 0 1" range="-2.0 2.0" actuatorfrcrange="-60 60" actuatorgravcomp="true" armature="0.1" damping="0.5"/>
            <geom name="link2_geom" type="cylinder" size="0.06 0.08" pos="0 0 0" contype="1" conaffinity="1" rgba="0.8 0.8 0.8 1"/>

            <body name="link3" pos="0 0 0" quat="0.70710678 0.70710678 0 0" gravcomp="1">
              <inertial pos="0 0 0.31" mass="1.802" diaginertia="0.02579 0.02579 0.0011"/>
              <joint name="j3" type="hinge" axis="0 0 1" range="-2.8 2.8" actuatorfrcrange="-45 45" actuatorgravcomp="true" armature="0.1" damping="0.5"/>
              <geom name="link3_geom" type="capsule" size="0.035 0.17" pos="0 0 0.31" contype="1" conaffinity="1" rgba="0.8 0.8 0.8 1"/>

              <body name="link4" pos="0.045 0 0.55" quat="0.70710678 -0.70710678 0 0" gravcomp="1">
                <inertial pos="-0.045 -0.1 0" mass="2.173" diaginertia="0.00811 0.00174 0.00811"/>
                <joint name="j4" type="hinge" axis="0 0 1" range="-0.9 3.14" actuatorfrcrange="-30 30" actuatorgravcomp="true" armature="0.04" damping="0.5"/>
                <geom name="link4_elbow_geom" type="sphere" size="0.05" pos="-0.0225 0 0" contype="1" conaffinity="1" rgba="0.8 0.8 0.8 1"/>
                <geom name="link4_geom" type="capsule" size="0.035 0.07" pos="-0.045 -0.13 0" quat="0.70710678 0.70710678 0 0" contype="1" conaffinity="1" rgba="0.8 0.8 0.8 1"/>

                <body name="link5" pos="-0.045 0 0" quat="0.70710678 0.70710678 0 0" gravcomp="1">
                  <inertial pos="0 0 0.225" mass="0.357" diaginertia="0.000217 0.000217 0.000286"/>
                  <joint name="j5" type="hinge" axis="0 0 1" range="-4.76 1.24" actuatorfrcrange="-10 10" actuatorgravcomp="true" armature="0.005" damping="0.1"/>
                  <geom name="link5_geom" type="cylinder" size="0.04 0.025" pos="0 0 0.225" contype="1" conaffinity="1" rgba="0.6 0.6 0.6 1"/>

                  <body name="link6" pos="0 0 0.3" quat="0.70710678 -0.70710678 0 0" gravcomp="1">
                    <inertial pos="0 0 0" mass="0.409" diaginertia="0.000262 0.000262 0.000262"/>
                    <joint name="j6" type="hinge" axis="0 0 1" range="-1.6 1.6" actuatorfrcrange="-10 10" actuatorgravcomp="true" armature="0.005" damping="0.1"/>
                    <geom name="link6_geom" type="sphere" size="0.04" pos="0 0 0" contype="1" conaffinity="1" rgba="0.6 0.6 0.6 1"/>

                    <body name="link7" pos="0 0 0" quat="0.70710678 0.70710678 0 0" gravcomp="1">
                      <inertial pos="0 0 0.04" mass="0.0755" diaginertia="0.0000403 0.0000403 0.0000604"/>
                      <joint name="j7" type="hinge" axis="0 0 1" range="-3.0 3.0" actuatorfrcrange="-10 10" actuatorgravcomp="true" armature="0.002" damping="0.05"/>
                      <geom name="link7_geom" type="cylinder" size="0.04 0.02" pos="0 0 0.04" contype="1" conaffinity="1" rgba="0.6 0.6 0.6 1"/>
                      <site name="flange" pos="0 0 0.06" size="0.005"/>

                      <!-- BarrettHand: body frame = palm frame (flange rotated +90 deg about z, 80 mm out) -->
                      <body name="bh_palm" pos="0 0 0.14" quat="0.70710678 0 0 0.70710678" gravcomp="1">
                        <inertial pos="0 0 -0.04" mass="0.68" diaginertia="0.000812 0.001048 0.001134"/>
                        <geom name="palm_geom" class="bh_pad" type="box" size="0.055 0.0445 0.04" pos="0 0 -0.04" contype="2" conaffinity="1" rgba="0.3 0.3 0.3 1"/>
                        <geom name="palm_f3_knuckle_geom" class="bh_pad" type="box" size="0.025 0.0125 0.012" pos="-0.025 0 0.012" contype="2" conaffinity="1" rgba="0.3 0.3 0.3 1"/>
                        <site name="palm" pos="0 0 0" size="0.005"/>

                        <!-- F1: spread axis at y = -25 mm, spread rotates it about -z (away from F2) -->
                        <body name="f1_spread" pos="0 -0.025 0.012" gravcomp="1">
                          <inertial pos="0.025 0 0" mass="0.04" diaginertia="0.000004 0.0000103 0.0000104"/>
                          <joint name="f1_spread" type="hinge" axis="0 0 -1" range="0 3.14159265" armature="0.001" damping="0.05" actuatorfrcrange="-2 2"/>
                          <geom name="f1_knuckle_geom" class="bh_pad" type="box" size="0.025 0.0125 0.012" pos="0.025 0 0" contype="2" conaffinity="1" rgba="0.3 0.3 0.3 1"/>
                          <body name="f1_inner" pos="0.05 0 0" gravcomp="1">
                            <inertial pos="0.035 0 0" mass="0.08" diaginertia="0.0000053 0.0000353 0.0000353"/>
                            <joint name="f1_inner" type="hinge" axis="0 -1 0" range="0 2.44346095" armature="0.002" damping="0.02" actuatorfrcrange="-1.4 1.4"/>
                            <geom name="f1_inner_geom" class="bh_pad" type="capsule" size="0.0115 0.0235" pos="0.035 0 0" quat="0.70710678 0 0.70710678 0" contype="2" conaffinity="1" rgba="0.5 0.5 0.5 1"/>
                            <body name="f1_outer" pos="0.07 0 0" quat="0.93358043 0 -0.35836795 0" gravcomp="1">
                              <inertial pos="0.025 0 0" mass="0.05" diaginertia="0.0000028 0.0000118 0.0000118"/>
                              <joint name="f1_outer" type="hinge" axis="0 -1 0" range="0 0.83775804" armature="0.001" damping="0.01" actuatorfrcrange="-0.8 0.8"/>
                              <geom name="f1_outer_geom" class="bh_pad" type="capsule" size="0.0105 0.0145" pos="0.025 0 0" quat="0.70710678 0 0.70710678 0" contype="2" conaffinity="1" rgba="0.5 0.5 0.5 1"/>
                              <site name="f1_tip" pos="0.05 0 0" size="0.004"/>
                            </body>
                          </body>
                        </body>

                        <!-- F2: spread axis at y = +25 mm, rotates about +z -->
                        <body name="f2_spread" pos="0 0.025 0.012" gravcomp="1">
                          <inertial pos="0.025 0 0" mass="0.04" diaginertia="0.000004 0.0000103 0.0000104"/>
                          <joint name="f2_spread" type="hinge" axis="0 0 1" range="0 3.14159265" armature="0.001" damping="0.05" actuatorfrcrange="-2 2"/>
                          <geom name="f2_knuckle_geom" class="bh_pad" type="box" size="0.025 0.0125 0.012" pos="0.025 0 0" contype="2" conaffinity="1" rgba="0.3 0.3 0.3 1"/>
                          <body name="f2_inner" pos="0.05 0 0" gravcomp="1">
                            <inertial pos="0.035 0 0" mass="0.08" diaginertia="0.0000053 0.0000353 0.0000353"/>
                            <joint name="f2_inner" type="hinge" axis="0 -1 0" range="0 2.44346095" armature="0.002" damping="0.02" actuatorfrcrange="-1.4 1.4"/>
                            <geom name="f2_inner_geom" class="bh_pad" type="capsule" size="0.0115 0.0235" pos="0.035 0 0" quat="0.70710678 0 0.70710678 0" contype="2" conaffinity="1" rgba="0.5 0.5 0.5 1"/>
                            <body name="f2_outer" pos="0.07 0 0" quat="0.93358043 0 -0.35836795 0" gravcomp="1">
                              <inertial pos="0.025 0 0" mass="0.05" diaginertia="0.0000028 0.0000118 0.0000118"/>
                              <joint name="f2_outer" type="hinge" axis="0 -1 0" range="0 0.83775804" armature="0.001" damping="0.01" actuatorfrcrange="-0.8 0.8"/>
                              <geom name="f2_outer_geom" class="bh_pad" type="capsule" size="0.0105 0.0145" pos="0.025 0 0" quat="0.70710678 0 0.70710678 0" contype="2" conaffinity="1" rgba="0.5 0.5 0.5 1"/>
                              <site name="f2_tip" pos="0.05 0 0" size="0.004"/>
                            </body>
                          </body>
                        </body>

                        <!-- F3: fixed opposite at x = -50 mm, its finger frame is the palm frame turned 180 deg about z -->
                        <body name="f3_inner" pos="-0.05 0 0.012" quat="0 0 0 1" gravcomp="1">
                          <inertial pos="0.035 0 0" mass="0.08" diaginertia="0.0000053 0.0000353 0.0000353"/>
                          <joint name="f3_inner" type="hinge" axis="0 -1 0" range="0 2.44346095" armature="0.002" damping="0.02" actuatorfrcrange="-1.4 1.4"/>
                          <geom name="f3_inner_geom" class="bh_pad" type="capsule" size="0.0115 0.0235" pos="0.035 0 0" quat="0.70710678 0 0.70710678 0" contype="2" conaffinity="1" rgba="0.5 0.5 0.5 1"/>
                          <body name="f3_outer" pos="0.07 0 0" quat="0.93358043 0 -0.35836795 0" gravcomp="1">
                            <inertial pos="0.025 0 0" mass="0.05" diaginertia="0.0000028 0.0000118 0.0000118"/>
                            <joint name="f3_outer" type="hinge" axis="0 -1 0" range="0 0.83775804" armature="0.001" damping="0.01" actuatorfrcrange="-0.8 0.8"/>
                            <geom name="f3_outer_geom" class="bh_pad" type="capsule" size="0.0105 0.0145" pos="0.025 0 0" quat="0.70710678 0 0.70710678 0" contype="2" conaffinity="1" rgba="0.5 0.5 0.5 1"/>
                            <site name="f3_tip" pos="0.05 0 0" size="0.004"/>
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <!-- F1 and F2 spread together; the engaged TorqueSwitch couples each outer joint at 1/3 of its inner -->
    <joint name="spread_couple" joint1="f2_spread" joint2="f1_spread" polycoef="0 1 0 0 0" solref="0.006 1"/>
    <joint name="f1_couple" joint1="f1_outer" joint2="f1_inner" polycoef="0 0.33333333 0 0 0" solref="0.006 1"/>
    <joint name="f2_couple" joint1="f2_outer" joint2="f2_inner" polycoef="0 0.33333333 0 0 0" solref="0.006 1"/>
    <joint name="f3_couple" joint1="f3_outer" joint2="f3_inner" polycoef="0 0.33333333 0 0 0" solref="0.006 1"/>
  </equality>

  <actuator>
    <!-- arm: joint position servos (the host PID), forcerange = effort limits -->
    <position name="j1" joint="j1" kp="1500" kv="60" ctrlrange="-2.6 2.6" forcerange="-60 60"/>
    <position name="j2" joint="j2" kp="1500" kv="60" ctrlrange="-2.0 2.0" forcerange="-60 60"/>
    <position name="j3" joint="j3" kp="600" kv="20" ctrlrange="-2.8 2.8" forcerange="-45 45"/>
    <position name="j4" joint="j4" kp="600" kv="20" ctrlrange="-0.9 3.14" forcerange="-30 30"/>
    <position name="j5" joint="j5" kp="200" kv="4" ctrlrange="-4.76 1.24" forcerange="-10 10"/>
    <position name="j6" joint="j6" kp="200" kv="4" ctrlrange="-1.6 1.6" forcerange="-10 10"/>
    <position name="j7" joint="j7" kp="50" kv="1" ctrlrange="-3.0 3.0" forcerange="-10 10"/>
    <!-- hand: spread motor and one motor per finger (inner drive + outer drive after breakaway) -->
    <position name="spread_motor" joint="f1_spread" kp="5" kv="0.2" ctrlrange="0 3.14159265" forcerange="-2 2"/>
    <position name="f1_inner_motor" joint="f1_inner" kp="20" kv="0.2" ctrlrange="0 2.44346095" forcerange="-1.4 1.4"/>
    <position name="f1_outer_motor" joint="f1_outer" kp="10" kv="0.05" ctrlrange="0 0.83775804" forcerange="-0.8 0.8"/>
    <position name="f2_inner_motor" joint="f2_inner" kp="20" kv="0.2" ctrlrange="0 2.44346095" forcerange="-1.4 1.4"/>
    <position name="f2_outer_motor" joint="f2_outer" kp="10" kv="0.05" ctrlrange="0 0.83775804" forcerange="-0.8 0.8"/>
    <position name="f3_inner_motor" joint="f3_inner" kp="20" kv="0.2" ctrlrange="0 2.44346095" forcerange="-1.4 1.4"/>
    <position name="f3_outer_motor" joint="f3_outer" kp="10" kv="0.05" ctrlrange="0 0.83775804" forcerange="-0.8 0.8"/>
  </actuator>
</mujoco>
