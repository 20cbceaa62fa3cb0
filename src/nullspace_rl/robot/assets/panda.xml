<!--
  Franka Emika Panda, written from Franka's published kinematics (no meshes, capsule/box geometry).

  Kinematics: Craig's modified DH parameters (a, d, alpha) of joint i, from Franka's documentation (see
  docs/reference.md, "Franka Panda reaching"): the transform from frame i-1 to frame i is
  RotX(alpha_i) TransX(a_i) RotZ(theta_i) TransZ(d_i), i.e. body i sits at pos = (a, -d sin(alpha), d cos(alpha))
  with orientation RotX(alpha) in its parent, and its hinge turns about its own z axis:
      J1 (0, 0.333, 0)   J2 (0, 0, -pi/2)   J3 (0, 0.316, pi/2)   J4 (0.0825, 0, pi/2)
      J5 (-0.0825, 0.384, -pi/2)   J6 (0, 0, pi/2)   J7 (0.088, 0, pi/2)   flange (0, 0.107, 0).
  Body "hand" is at the flange, turned by -pi/4 about the flange z axis as on the real robot (this only
  turns the hand geometry; the flange z axis is unchanged). Site "flange" is the flange origin;
  site "ee" is 0.1 m beyond the flange along its z axis (the end-effector point of the reference).

  Mount: body "base" (Franka's link0) is at the origin here; an environment moves the robot by changing
  that body's pos/quat (MJCF attribute or model.body_pos/body_quat before building a Robot).

  Limits (read by nullspace_rl.robot, see robot/model.py):
    - "hardware" set: joint range = Franka's published q_min/q_max (MuJoCo's joint limit, a soft
      constraint: a velocity actuator held at its full command, having no force limit, pushes the
      joint some tenths of a rad beyond it; the safety layer's joint-limit task keeps the arm inside);
      "<joint>:velocity_limit" = Franka's q_dot_max (also the velocity actuators' ctrlrange);
      "<joint>:acceleration_limit" = Franka's q_ddot_max.
    - "controller" set (the reference's "joint limits used by the controller"):
      "<joint>:controller:range", "<joint>:controller:velocity_limit" (2 rad/s),
      "<joint>:controller:acceleration_limit" (1 rad/s^2).

  Actuation: one <velocity> actuator per joint (data.ctrl = commanded joint velocity), kv = 1000 N m s/rad,
  armature 0.1 kg m^2, integrator implicitfast (stable for large kv). Torque limits are not modelled.
  gravcomp="1" on the moving bodies: gravity is compensated, so a velocity command is not dragged down.
  No passive joint damping: it would make the joint settle below the commanded velocity.

  Masses: Franka's published link masses (franka_description inertial parameters), spread over each
  body's geoms by their volume; inertias follow from the geometry (approximate).
  Arm geoms have contype=1, conaffinity=0: they collide with the scene (default contype/conaffinity 1)
  but not with each other.
-->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <default class="panda">
      <joint type="hinge" axis="0 0 1" limited="true" armature="0.1" damping="0"/>
      <geom type="capsule" contype="1" conaffinity="0" rgba="0.95 0.95 0.95 1"/>
      <velocity kv="1000"/>
      <default class="panda_dark">
        <geom rgba="0.25 0.25 0.25 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0" childclass="panda">
      <geom name="base_foot" mass="0.27996" type="box" size="0.11 0.09 0.025" pos="-0.04 0 0.025" class="panda_dark"/>
      <geom name="base" mass="0.349809" type="cylinder" size="0.075 0.07" pos="0 0 0.12"/>
      <body name="link1" pos="0 0 0.333" gravcomp="1">
        <joint name="joint1" range="-2.8973 2.8973"/>
        <geom name="link1" mass="4.970684" fromto="0 0 -0.14 0 0 -0.02" size="0.065"/>
        <body name="link2" axisangle="1 0 0 -1.5707963267948966" gravcomp="1">
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom name="link2_joint" mass="0.300279" fromto="0 0 -0.06 0 0 0.06" size="0.065"/>
          <geom name="link2" mass="0.346647" fromto="0 0 0 0 -0.2 0" size="0.06"/>
          <body name="link3" pos="0 -0.316 0" axisangle="1 0 0 1.5707963267948966" gravcomp="1">
            <joint name="joint3" range="-2.8973 2.8973"/>
            <geom name="link3" mass="1.868986" fromto="0 0 -0.12 0 0 -0.02" size="0.06"/>
            <geom name="link3_elbow" mass="1.359618" fromto="0 0 0 0.0825 0 0" size="0.055"/>
            <body name="link4" pos="0.0825 0 0" axisangle="1 0 0 1.5707963267948966" gravcomp="1">
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <geom name="link4_joint" mass="1.770202" fromto="0 0 -0.055 0 0 0.055" size="0.055" class="panda_dark"/>
              <geom name="link4" mass="1.817693" fromto="0 0 0 -0.0825 0.08 0" size="0.055"/>
              <body name="link5" pos="-0.0825 0.384 0" axisangle="1 0 0 -1.5707963267948966" gravcomp="1">
                <joint name="joint5" range="-2.8973 2.8973"/>
                <geom name="link5" mass="1.225946" fromto="0 0 -0.30 0 0 -0.03" size="0.05"/>
                <body name="link6" axisangle="1 0 0 1.5707963267948966" gravcomp="1">
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <geom name="link6_joint" mass="0.969333" fromto="0 0 -0.05 0 0 0.05" size="0.05" class="panda_dark"/>
                  <geom name="link6" mass="0.697222" fromto="0 0 0 0.088 0 0" size="0.045"/>
                  <body name="link7" pos="0.088 0 0" axisangle="1 0 0 1.5707963267948966" gravcomp="1">
                    <joint name="joint7" range="-2.8973 2.8973"/>
                    <geom name="link7" mass="0.735522" fromto="0 0 -0.03 0 0 0.085" size="0.045" class="panda_dark"/>
                    <body name="hand" pos="0 0 0.107" axisangle="0 0 1 -0.7853981633974483" gravcomp="1">
                      <geom name="hand" mass="0.693038" type="box" size="0.025 0.1 0.03" pos="0 0 0.03"/>
                      <geom name="finger_left" mass="0.018481" type="box" size="0.008 0.01 0.025" pos="0 0.02 0.085" class="panda_dark"/>
                      <geom name="finger_right" mass="0.018481" type="box" size="0.008 0.01 0.025" pos="0 -0.02 0.085" class="panda_dark"/>
                      <site name="flange" pos="0 0 0" size="0.01" rgba="0.2 0.2 1 1"/>
                      <site name="ee" pos="0 0 0.1" size="0.01" rgba="1 0.2 0.2 1"/>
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

  <actuator>
    <velocity name="joint1" joint="joint1" class="panda" ctrlrange="-2.175 2.175"/>
    <velocity name="joint2" joint="joint2" class="panda" ctrlrange="-2.175 2.175"/>
    <velocity name="joint3" joint="joint3" class="panda" ctrlrange="-2.175 2.175"/>
    <velocity name="joint4" joint="joint4" class="panda" ctrlrange="-2.175 2.175"/>
    <velocity name="joint5" joint="joint5" class="panda" ctrlrange="-2.61 2.61"/>
    <velocity name="joint6" joint="joint6" class="panda" ctrlrange="-2.61 2.61"/>
    <velocity name="joint7" joint="joint7" class="panda" ctrlrange="-2.61 2.61"/>
  </actuator>

  <custom>
    <!-- hardware set: Franka's published limits (the ranges are the joints' range attributes) -->
    <numeric name="joint1:velocity_limit" data="2.175"/>
    <numeric name="joint2:velocity_limit" data="2.175"/>
    <numeric name="joint3:velocity_limit" data="2.175"/>
    <numeric name="joint4:velocity_limit" data="2.175"/>
    <numeric name="joint5:velocity_limit" data="2.61"/>
    <numeric name="joint6:velocity_limit" data="2.61"/>
    <numeric name="joint7:velocity_limit" data="2.61"/>
    <numeric name="joint1:acceleration_limit" data="15"/>
    <numeric name="joint2:acceleration_limit" data="7.5"/>
    <numeric name="joint3:acceleration_limit" data="10"/>
    <numeric name="joint4:acceleration_limit" data="12.5"/>
    <numeric name="joint5:acceleration_limit" data="15"/>
    <numeric name="joint6:acceleration_limit" data="20"/>
    <numeric name="joint7:acceleration_limit" data="20"/>
    <!-- controller set: the reference's "joint limits used by the controller" -->
    <numeric name="joint1:controller:range" data="-1.5 1.5"/>
    <numeric name="joint2:controller:range" data="-1.6 1.6"/>
    <numeric name="joint3:controller:range" data="-2.8 2.8"/>
    <numeric name="joint4:controller:range" data="-3.0 -0.15"/>
    <numeric name="joint5:controller:range" data="-2.8 2.8"/>
    <numeric name="joint6:controller:range" data="0.1 3.6"/>
    <numeric name="joint7:controller:range" data="-2.8 2.8"/>
    <numeric name="joint1:controller:velocity_limit" data="2"/>
    <numeric name="joint2:controller:velocity_limit" data="2"/>
    <numeric name="joint3:controller:velocity_limit" data="2"/>
    <numeric name="joint4:controller:velocity_limit" data="2"/>
    <numeric name="joint5:controller:velocity_limit" data="2"/>
    <numeric name="joint6:controller:velocity_limit" data="2"/>
    <numeric name="joint7:controller:velocity_limit" data="2"/>
    <numeric name="joint1:controller:acceleration_limit" data="1"/>
    <numeric name="joint2:controller:acceleration_limit" data="1"/>
    <numeric name="joint3:controller:acceleration_limit" data="1"/>
    <numeric name="joint4:controller:acceleration_limit" data="1"/>
    <numeric name="joint5:controller:acceleration_limit" data="1"/>
    <numeric name="joint6:controller:acceleration_limit" data="1"/>
    <numeric name="joint7:controller:acceleration_limit" data="1"/>
  </custom>
</mujoco>
