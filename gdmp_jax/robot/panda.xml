<!-- Franka Emika Panda, written from the published modified-DH kinematics (Craig convention),
     joint limits, link masses, joint damping, armature and position-actuator gains
     (facts.md §3). No meshes: collisions are irrelevant to co-manipulation in free space.
     Body i sits at Dx(a) Rx(alpha) Dz(d) from body i-1; its hinge turns about its own z.
     Gravity is off and the actuators are position servos: the position arm (PandaRobot,
     "panda-position"), whose controller compensates gravity, behaves like a gravity-free one.
     The torque arm (panda_torque.PandaTorqueRobot, "panda") loads this same file and turns
     gravity on and the actuators into motors limited to tau_max (its compensation is its own).
     Link centres of mass and inertias are approximations (slender links). -->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 0"/>
  <default>
    <joint damping="40" armature="0.1"/>
    <geom type="capsule" size="0.04" contype="0" conaffinity="0" rgba="0.9 0.9 0.9 1"/>
  </default>
  <worldbody>
    <body name="link1" pos="0 0 0.333">
      <joint name="joint1" axis="0 0 1" range="-2.8973 2.8973"/>
      <inertial pos="0 -0.04 -0.05" mass="4.970684" diaginertia="0.0703 0.0706 0.0091"/>
      <geom fromto="0 0 -0.2 0 0 0"/>
      <body name="link2" quat="0.7071067811865476 -0.7071067811865476 0 0">
        <joint name="joint2" axis="0 0 1" range="-1.7628 1.7628"/>
        <inertial pos="0 -0.07 0.03" mass="0.646926" diaginertia="0.0080 0.0028 0.0080"/>
        <geom fromto="0 0 0 0 -0.2 0"/>
        <body name="link3" pos="0 -0.316 0" quat="0.7071067811865476 0.7071067811865476 0 0">
          <joint name="joint3" axis="0 0 1" range="-2.8973 2.8973"/>
          <inertial pos="0.04 0.02 -0.07" mass="3.228604" diaginertia="0.0372 0.0361 0.0108"/>
          <geom fromto="0 0 -0.15 0.0825 0 0"/>
          <body name="link4" pos="0.0825 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
            <joint name="joint4" axis="0 0 1" range="-3.0718 -0.0698"/>
            <inertial pos="-0.05 0.1 0.03" mass="3.587895" diaginertia="0.0259 0.0196 0.0283"/>
            <geom fromto="0 0 0 -0.0825 0.2 0"/>
            <body name="link5" pos="-0.0825 0.384 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
              <joint name="joint5" axis="0 0 1" range="-2.8973 2.8973" damping="2"/>
              <inertial pos="0 0.04 -0.11" mass="1.225946" diaginertia="0.0355 0.0294 0.0086"/>
              <geom fromto="0 0 -0.25 0 0 0"/>
              <body name="link6" quat="0.7071067811865476 0.7071067811865476 0 0">
                <joint name="joint6" axis="0 0 1" range="-0.0175 3.7525" damping="2"/>
                <inertial pos="0.06 -0.01 0.01" mass="1.666555" diaginertia="0.0020 0.0043 0.0054"/>
                <geom fromto="0 0 0 0.088 0 0"/>
                <body name="link7" pos="0.088 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
                  <joint name="joint7" axis="0 0 1" range="-2.8973 2.8973" damping="2"/>
                  <inertial pos="0.01 0.01 0.08" mass="0.735522" diaginertia="0.0125 0.0100 0.0048"/>
                  <geom fromto="0 0 0 0 0 0.107"/>
                  <body name="hand" pos="0 0 0.107" quat="0.9238795325112867 0 0 -0.3826834323650898">
                    <inertial pos="0 0 0.04" mass="0.73" diaginertia="0.0025 0.0024 0.0017"/>
                    <geom fromto="0 0 0 0 0 0.1034" size="0.03"/>
                    <site name="tcp" pos="0 0 0.1034" size="0.01"/>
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
    <position name="act1" joint="joint1" kp="1000" kv="20"/>
    <position name="act2" joint="joint2" kp="1000" kv="20"/>
    <position name="act3" joint="joint3" kp="750" kv="4"/>
    <position name="act4" joint="joint4" kp="750" kv="4"/>
    <position name="act5" joint="joint5" kp="300" kv="2"/>
    <position name="act6" joint="joint6" kp="300" kv="2"/>
    <position name="act7" joint="joint7" kp="300" kv="2"/>
  </actuator>
</mujoco>
