<!--
  arm9: a planar two-joint, nine-muscle arm for the bgcb_jax reaching task (design.md §1).

  Geometry and inertia follow OpenSim's arm26: shoulder at x = -0.0175 m, humerus 0.29 m,
  forearm to wrist 0.2486 m (chosen so the wrist at shoulder -10 deg, elbow 90 deg is
  P0 = (0.177, 0.461) m), masses 1.8646 kg and 1.5343 kg with arm26's centres of mass and
  inertias. Both segments hang along -y at zero angle; positive angles (about +z) are flexion.

  Muscles: arm26's six (TRIlong, TRIlat, TRImed, BIClong, BICshort, BRA) with OpenSim's
  maximal isometric forces, plus anterior deltoid DELT1, posterior deltoid DELT3 and
  brachioradialis BRD with Holzbaur et al. (2005) forces. Paths are simplified to the
  plane: origin / via / insertion sites and external cylinder wrapping (with side sites) at
  the humeral head and the distal humerus, so moment-arm signs hold over the joint range.
  Explicit lengthranges (computed by experiments/make_lengthrange.py over the joint range)
  keep compilation deterministic and let MJX load the model unchanged.
-->
<mujoco model="arm9">
  <compiler angle="degree" inertiafromgeom="false">
    <lengthrange mode="none"/>
  </compiler>
  <option timestep="0.001" gravity="0 -9.81 0" iterations="1" ls_iterations="4">
    <flag contact="disable"/>
  </option>

  <default>
    <joint type="hinge" axis="0 0 1" limited="true" damping="0.1" armature="0.001"/>
    <muscle ctrllimited="true" ctrlrange="0 1"/>
    <site size="0.006" rgba="0.9 0.6 0.2 1"/>
    <tendon width="0.004" rgba="0.8 0.15 0.15 1"/>
    <geom contype="0" conaffinity="0"/>
  </default>

  <worldbody>
    <light directional="true" pos="0 1 3" dir="0 0 -1"/>
    <!-- scapula / clavicle: fixed origins, coordinates relative to the shoulder joint -->
    <body name="torso" pos="-0.0175 0.789769 0">
      <geom name="torso" type="box" size="0.03 0.05 0.02" pos="-0.03 0.05 0" rgba="0.7 0.7 0.7 0.4"/>
      <site name="DELT1_o" pos="0.035 0.025 0"/>
      <site name="DELT3_o" pos="-0.045 0.025 0"/>
      <site name="TRIlong_o" pos="-0.025 -0.025 0"/>
      <site name="BIClong_o" pos="0.005 0.03 0"/>
      <site name="BICshort_o" pos="0.035 -0.005 0"/>

      <body name="humerus" pos="0 0 0">
        <joint name="shoulder" range="-90 150"/>
        <inertial pos="0 -0.180496 0" mass="1.864572" diaginertia="0.01481 0.004551 0.013193"/>
        <geom name="humerus" type="capsule" fromto="0 0 0 0 -0.29 0" size="0.018" rgba="0.85 0.8 0.7 1"/>
        <!-- humeral head: wrapping surface for the muscles crossing the shoulder -->
        <geom name="head_wrap" type="cylinder" pos="0 0 0" size="0.02 0.02" rgba="0.4 0.4 0.8 0.3" group="1"/>
        <site name="shoulder_ant" pos="0.04 0 0" size="0.003" group="4"/>
        <site name="shoulder_post" pos="-0.04 0 0" size="0.003" group="4"/>
        <site name="DELT1_i" pos="0.012 -0.11 0"/>
        <site name="DELT3_i" pos="-0.012 -0.11 0"/>
        <site name="BIC_via" pos="0.022 -0.16 0"/>
        <site name="TRIlong_via" pos="-0.022 -0.16 0"/>
        <site name="TRIlat_o" pos="-0.014 -0.09 0"/>
        <site name="TRImed_o" pos="-0.014 -0.15 0"/>
        <site name="BRA_o" pos="0.014 -0.17 0"/>
        <site name="BRD_o" pos="0.016 -0.22 0"/>
        <!-- distal humerus / trochlea: wrapping surface for the elbow extensors -->
        <site name="elbow_post" pos="-0.04 -0.29 0" size="0.003" group="4"/>

        <body name="forearm" pos="0 -0.29 0">
          <joint name="elbow" range="0 150"/>
          <inertial pos="0 -0.181479 0" mass="1.534315" diaginertia="0.019281 0.001571 0.020062"/>
          <geom name="forearm" type="capsule" fromto="0 0 0 0 -0.2486 0" size="0.015" rgba="0.85 0.8 0.7 1"/>
          <geom name="elbow_wrap" type="cylinder" pos="0 0 0" size="0.018 0.02" rgba="0.4 0.4 0.8 0.3" group="1"/>
          <site name="TRI_i" pos="-0.022 0.012 0"/>
          <site name="BIC_i" pos="0.018 -0.045 0"/>
          <site name="BRA_i" pos="0.014 -0.03 0"/>
          <site name="BRD_i" pos="0.012 -0.22 0"/>
          <site name="wrist" pos="0 -0.248635 0" size="0.01" rgba="0.1 0.6 0.1 1"/>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <spatial name="TRIlong">
      <site site="TRIlong_o"/>
      <geom geom="head_wrap" sidesite="shoulder_post"/>
      <site site="TRIlong_via"/>
      <geom geom="elbow_wrap" sidesite="elbow_post"/>
      <site site="TRI_i"/>
    </spatial>
    <spatial name="TRIlat">
      <site site="TRIlat_o"/>
      <geom geom="elbow_wrap" sidesite="elbow_post"/>
      <site site="TRI_i"/>
    </spatial>
    <spatial name="TRImed">
      <site site="TRImed_o"/>
      <geom geom="elbow_wrap" sidesite="elbow_post"/>
      <site site="TRI_i"/>
    </spatial>
    <spatial name="BIClong">
      <site site="BIClong_o"/>
      <geom geom="head_wrap" sidesite="shoulder_ant"/>
      <site site="BIC_via"/>
      <site site="BIC_i"/>
    </spatial>
    <spatial name="BICshort">
      <site site="BICshort_o"/>
      <geom geom="head_wrap" sidesite="shoulder_ant"/>
      <site site="BIC_via"/>
      <site site="BIC_i"/>
    </spatial>
    <spatial name="BRA">
      <site site="BRA_o"/>
      <site site="BRA_i"/>
    </spatial>
    <spatial name="DELT1">
      <site site="DELT1_o"/>
      <geom geom="head_wrap" sidesite="shoulder_ant"/>
      <site site="DELT1_i"/>
    </spatial>
    <spatial name="DELT3">
      <site site="DELT3_o"/>
      <geom geom="head_wrap" sidesite="shoulder_post"/>
      <site site="DELT3_i"/>
    </spatial>
    <spatial name="BRD">
      <site site="BRD_o"/>
      <site site="BRD_i"/>
    </spatial>
  </tendon>

  <actuator>
    <muscle name="TRIlong" tendon="TRIlong" force="798.52" lengthrange="0.24415 0.43546"/>
    <muscle name="TRIlat" tendon="TRIlat" force="624.3" lengthrange="0.18817 0.24176"/>
    <muscle name="TRImed" tendon="TRImed" force="624.3" lengthrange="0.12825 0.18178"/>
    <muscle name="BIClong" tendon="BIClong" force="624.3" lengthrange="0.21540 0.40044"/>
    <muscle name="BICshort" tendon="BICshort" force="435.56" lengthrange="0.20955 0.43902"/>
    <muscle name="BRA" tendon="BRA" force="987.26" lengthrange="0.08771 0.15000"/>
    <muscle name="DELT1" tendon="DELT1" force="1142.6" lengthrange="0.06766 0.22071"/>
    <muscle name="DELT3" tendon="DELT3" force="259.88" lengthrange="0.06629 0.19679"/>
    <muscle name="BRD" tendon="BRD" force="261.33" lengthrange="0.15165 0.29003"/>
  </actuator>
</mujoco>
