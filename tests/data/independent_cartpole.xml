<!--
  An independent cart-pole for the identification tests (issue 11, judged case): hand-written, NOT
  produced by cartpole_mj.plant.model. Its own geometry and numbers; the equivalent PlantParams are
  derived in tests/sysid_cases.py (INDEPENDENT_TRUTH) and docs/notes/sysid.md:
    m_c = carriage box mass; m_p = bob sphere mass; m_rod = rod cylinder mass; l = pivot to bob centre;
    r1 = pivot damping / m_p; r2 = rail damping; hinge_friction / rail_friction = frictionloss;
    kv = drive kv; actuation delay: a command buffer in the simulating script (tests/sysid_cases.py).
  Conventions as the project's: pivot axis +y, pole along +z at q = 0 (theta = 0 upright).
-->
<mujoco model="independent-cartpole">
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <option timestep="0.0005" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="carriage">
      <joint name="rail" type="slide" axis="1 0 0" range="-1 1" damping="0.9" frictionloss="0.35"/>
      <geom name="carriage" type="box" size="0.1 0.06 0.05" mass="1.0"/>
      <body name="arm" pos="0 -0.08 0.02">
        <joint name="pivot" type="hinge" axis="0 1 0" damping="0.0084" frictionloss="0.006"/>
        <geom name="rod" type="cylinder" fromto="0 0 0 0 0 0.484" size="0.004" mass="0.07"/>
        <geom name="bob" type="sphere" pos="0 0 0.484" size="0.012" mass="0.22"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <velocity name="drive" joint="rail" kv="380" ctrlrange="-3 3" forcerange="-60 60"/>
  </actuator>
</mujoco>
