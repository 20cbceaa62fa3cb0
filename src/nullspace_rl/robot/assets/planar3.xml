<!--
  3-DOF planar reaching arm (paper Fig. 1a; numbers from docs/reference.md, "3-DOF planar reaching").

  Kinematics: three hinges about the world z axis, the arm moves in the x-y plane (z = 0).
  Links 0.5, 0.3, 0.2 m along each link's x axis. Joint zero offsets (yaw) pi/4, -pi/8, -pi/8 are the
  body orientations: at q = 0, link i is turned by that yaw relative to its parent.
  Site "ee" is the tip of the last link.

  Limits (read by nullspace_rl.robot, see robot/model.py):
    - position: joint range +-2 rad (MuJoCo's joint limit, a soft constraint: a velocity actuator held at
      its full command, having no force limit, pushes the joint some tenths of a rad beyond it; the
      safety layer's joint-limit task is what keeps the arm inside);
    - velocity 2.175 rad/s: custom numeric "<joint>:velocity_limit", also the velocity actuators' ctrlrange;
    - acceleration 10 rad/s^2: custom numeric "<joint>:acceleration_limit". The reference gives no
      acceleration limit for this arm; 10 rad/s^2 is our choice (the joint reaches its velocity limit in
      about 0.2 s).
  The "controller" limit set ("<joint>:controller:range|velocity_limit|acceleration_limit") equals the
  hardware set for this arm.

  Actuation: one <velocity> actuator per joint (data.ctrl = commanded joint velocity). kv = 300 N m s/rad
  against ~0.01-0.3 kg m^2 of link inertia plus 0.05 armature tracks a velocity command within a few
  timesteps at dt = 0.002 with the implicitfast integrator (which treats kv implicitly, so it is stable).
  No passive joint damping: it would make the joint settle below the commanded velocity.

  Masses (1.0, 0.6, 0.4 kg, proportional to link length) are our choice; the reference gives none.
  Arm geoms have contype=1, conaffinity=0: they hit obstacles (default contype/conaffinity 1) but not
  each other.
-->
<mujoco model="planar3">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <default class="planar3">
      <joint type="hinge" axis="0 0 1" limited="true" range="-2 2" armature="0.05" damping="0"/>
      <geom type="capsule" size="0.025" contype="1" conaffinity="0" rgba="0.8 0.8 0.85 1"/>
      <velocity kv="300" ctrlrange="-2.175 2.175"/>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0" childclass="planar3">
      <geom name="base" type="cylinder" size="0.06 0.02" pos="0 0 -0.03" mass="1"/>
      <body name="link1" axisangle="0 0 1 0.7853981633974483" gravcomp="1">
        <joint name="joint1"/>
        <geom name="link1" fromto="0 0 0 0.5 0 0" mass="1.0"/>
        <body name="link2" pos="0.5 0 0" axisangle="0 0 1 -0.39269908169872414" gravcomp="1">
          <joint name="joint2"/>
          <geom name="link2" fromto="0 0 0 0.3 0 0" mass="0.6"/>
          <body name="link3" pos="0.3 0 0" axisangle="0 0 1 -0.39269908169872414" gravcomp="1">
            <joint name="joint3"/>
            <geom name="link3" fromto="0 0 0 0.2 0 0" mass="0.4"/>
            <site name="ee" pos="0.2 0 0" size="0.01" rgba="1 0.2 0.2 1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="joint1" joint="joint1" class="planar3"/>
    <velocity name="joint2" joint="joint2" class="planar3"/>
    <velocity name="joint3" joint="joint3" class="planar3"/>
  </actuator>

  <custom>
    <numeric name="joint1:velocity_limit" data="2.175"/>
    <numeric name="joint2:velocity_limit" data="2.175"/>
    <numeric name="joint3:velocity_limit" data="2.175"/>
    <numeric name="joint1:acceleration_limit" data="10"/>
    <numeric name="joint2:acceleration_limit" data="10"/>
    <numeric name="joint3:acceleration_limit" data="10"/>
    <numeric name="joint1:controller:range" data="-2 2"/>
    <numeric name="joint2:controller:range" data="-2 2"/>
    <numeric name="joint3:controller:range" data="-2 2"/>
    <numeric name="joint1:controller:velocity_limit" data="2.175"/>
    <numeric name="joint2:controller:velocity_limit" data="2.175"/>
    <numeric name="joint3:controller:velocity_limit" data="2.175"/>
    <numeric name="joint1:controller:acceleration_limit" data="10"/>
    <numeric name="joint2:controller:acceleration_limit" data="10"/>
    <numeric name="joint3:controller:acceleration_limit" data="10"/>
  </custom>
</mujoco>
