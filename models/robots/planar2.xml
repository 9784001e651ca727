<!-- Two-link planar arm: 1 m links along x, hinges about z at x = 0 and x = 1.
     The TCP body "tip" sits at x = 2 when q = (0, 0). Read by MuJoCo and by
     pinocchio.buildModelFromMJCF; the explicit inertials keep both identical. -->
<mujoco model="planar2">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="link1">
      <joint name="joint1" type="hinge" axis="0 0 1" range="-3.141592653589793 3.141592653589793"/>
      <inertial pos="0.5 0 0" mass="1" diaginertia="0.0005 0.0835 0.0835"/>
      <geom name="link1" type="capsule" fromto="0 0 0 1 0 0" size="0.04" rgba="0.2 0.4 0.8 1"/>
      <body name="link2" pos="1 0 0">
        <joint name="joint2" type="hinge" axis="0 0 1" range="-2.9 2.9"/>
        <inertial pos="0.5 0 0" mass="1" diaginertia="0.0005 0.0835 0.0835"/>
        <geom name="link2" type="capsule" fromto="0 0 0 1 0 0" size="0.04" rgba="0.8 0.4 0.2 1"/>
        <body name="tip" pos="1 0 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
