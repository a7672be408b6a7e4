<!--
  cartpole-mj plant: cart on a rail, point-mass pendulum, MuJoCo velocity actuator.

  Geometry and sign conventions follow EQUATIONS.md section 1: the hinge axis is +y and the
  pole points along +z at qpos = 0, so theta = 0 is upright, theta = pi hangs down, and the tip
  sits at (x_c + l sin(theta), l cos(theta)) relative to the rail.

  The numbers below are placeholders. cartpole_mj.plant.model.build_model() sets every physical
  parameter (masses, l, hinge damping m_p*r1, rail damping r2, kv, limits, timestep) through
  MjSpec at load time; do not tune the plant by editing this file.
-->
<mujoco model="cartpole-mj">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>

  <worldbody>
    <light name="sun" pos="0 -2 3" dir="0 1 -1"/>
    <geom name="rail" type="box" size="1.0 0.01 0.01" pos="0 0 0" rgba="0.5 0.5 0.5 1"/>
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" range="-1.0 1.0" damping="0"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.01 0.01 0.01"/>
      <geom name="cart" type="box" size="0.08 0.05 0.04" rgba="0.2 0.4 0.8 1"/>
      <body name="pole" pos="0 -0.07 0">
        <joint name="hinge" type="hinge" axis="0 1 0" damping="0"/>
        <!-- point mass at the tip: inertia about the tip is negligible next to m_p l^2 -->
        <inertial pos="0 0 0.484" mass="0.2" diaginertia="1e-9 1e-9 1e-9"/>
        <geom name="rod" type="capsule" fromto="0 0 0 0 0 0.484" size="0.006" rgba="0.8 0.8 0.8 1"/>
        <site name="tip" pos="0 0 0.484" size="0.02" rgba="0.9 0.2 0.2 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="cart_velocity" joint="slider" kv="325" ctrlrange="-3 3" forcerange="-60 60"/>
  </actuator>

  <sensor>
    <jointpos name="theta" joint="hinge"/>
    <jointpos name="x_c" joint="slider"/>
    <jointvel name="theta_dot" joint="hinge"/>
    <jointvel name="x_c_dot" joint="slider"/>
    <actuatorfrc name="force" actuator="cart_velocity"/>
  </sensor>
</mujoco>
