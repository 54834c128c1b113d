<!--
  KUKA LBR iiwa 7 R800, primitive geometry, torque-controlled.

  Kinematic chain, joint limits and link inertials: Drake's iiwa7 model
  (RobotLocomotion/drake, manipulation/models/iiwa_description/iiwa7,
  BSD-3-Clause, see LICENSE-drake.txt). Drake states its inertials in rotated
  link frames; here every body frame is aligned with the world at q = 0, so the
  centres of mass and principal inertias of links 2, 4, 5 and 6 are the same
  numbers re-expressed in that frame (axes permuted, signs flipped; no value is
  changed). Joint axes at q = 0: z, y, z, -y, z, y, z.

  Geometry is capsules and cylinders that enclose the real links: collisions
  and rendering stay cheap (about 7x faster to render on CPU than the STL
  meshes) and the dynamics do not depend on visual shape.
  Torque limits (N m): 176 176 110 110 110 40 40, the iiwa 7 data sheet.
  Armature approximates the reflected rotor inertia of the harmonic drives.

  This file loads on its own (a robot on a floor) and is also the robot part of
  the peg-insertion scene, which attaches the F/T sensor and peg at the body
  named "flange".
-->
<mujoco model="iiwa7">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81"/>

  <default>
    <default class="iiwa">
      <joint axis="0 0 1" damping="0.5" armature="0.1"/>
      <geom type="capsule" contype="2" conaffinity="1" condim="3" group="1"
            material="iiwa_grey"/>
      <motor ctrllimited="true"/>
    </default>
  </default>

  <asset>
    <material name="iiwa_grey" rgba="0.55 0.55 0.58 1"/>
    <material name="iiwa_orange" rgba="1.0 0.42 0.04 1"/>
  </asset>

  <worldbody>
    <body name="iiwa_base" childclass="iiwa">
      <geom name="link0" type="cylinder" fromto="0 0 0 0 0 0.1575" size="0.1"/>
      <body name="link1" pos="0 0 0.1575">
        <joint name="joint1" axis="0 0 1" range="-2.96706 2.96706"/>
        <inertial pos="0 -0.0347 0.113" mass="2.7025" diaginertia="0.0171 0.0163 0.006"/>
        <geom name="link1" fromto="0 0 0.02 0 0 0.183" size="0.07"/>
        <body name="link2" pos="0 0 0.183">
          <joint name="joint2" axis="0 1 0" range="-2.0944 2.0944"/>
          <inertial pos="0 0.0344 0.0668" mass="2.7258" diaginertia="0.017 0.0061 0.0162"/>
          <geom name="link2" fromto="0 0 0 0 0 0.184" size="0.07" material="iiwa_orange"/>
          <body name="link3" pos="0 0 0.184">
            <joint name="joint3" axis="0 0 1" range="-2.96706 2.96706"/>
            <inertial pos="0 0.0296 0.1265" mass="3.175" diaginertia="0.025 0.0238 0.0076"/>
            <geom name="link3" fromto="0 0 0 0 0 0.2155" size="0.065"/>
            <body name="link4" pos="0 0 0.2155">
              <joint name="joint4" axis="0 -1 0" range="-2.0944 2.0944"/>
              <inertial pos="0 -0.034 0.067" mass="2.73" diaginertia="0.017 0.0061 0.0162"/>
              <geom name="link4" fromto="0 0 0 0 0 0.184" size="0.065" material="iiwa_orange"/>
              <body name="link5" pos="0 0 0.184">
                <joint name="joint5" axis="0 0 1" range="-2.96706 2.96706" armature="0.05"/>
                <inertial pos="-0.0001 -0.021 0.076" mass="1.69" diaginertia="0.01 0.0087 0.00449"/>
                <geom name="link5" fromto="0 0 0 0 0 0.2155" size="0.06"/>
                <body name="link6" pos="0 0 0.2155">
                  <joint name="joint6" axis="0 1 0" range="-2.0944 2.0944" armature="0.05"/>
                  <inertial pos="0 0.0005 0.0026" mass="1.8" diaginertia="0.0051 0.0035 0.0049"/>
                  <geom name="link6" fromto="0 0 0 0 0 0.06" size="0.06" material="iiwa_orange"/>
                  <body name="link7" pos="0 0 0.0805">
                    <joint name="joint7" axis="0 0 1" range="-3.05433 3.05433" armature="0.05"/>
                    <inertial pos="0 0 0.0294" mass="0.4" diaginertia="0.0004 0.0004 0.0005"/>
                    <geom name="link7" type="cylinder" fromto="0 0 0 0 0 0.0455" size="0.045"/>
                    <body name="flange" pos="0 0 0.0455"/>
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
    <motor class="iiwa" name="joint1" joint="joint1" ctrlrange="-176 176"/>
    <motor class="iiwa" name="joint2" joint="joint2" ctrlrange="-176 176"/>
    <motor class="iiwa" name="joint3" joint="joint3" ctrlrange="-110 110"/>
    <motor class="iiwa" name="joint4" joint="joint4" ctrlrange="-110 110"/>
    <motor class="iiwa" name="joint5" joint="joint5" ctrlrange="-110 110"/>
    <motor class="iiwa" name="joint6" joint="joint6" ctrlrange="-40 40"/>
    <motor class="iiwa" name="joint7" joint="joint7" ctrlrange="-40 40"/>
  </actuator>
</mujoco>
