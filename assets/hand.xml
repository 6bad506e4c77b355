<!-- blindgrasp: the triple soft-fingered hand and the cuboid of Tahara, Arimoto & Yoshida (ICRA 2010).
     Numbers from the paper's Table I; bases, axes and the contact realisation are the project's
     reconstruction (assets/README.md says which is which). Units: m, kg, s, rad. -->
<mujoco model="blindgrasp_hand">
  <compiler angle="radian" autolimits="true"/>
  <!-- Euler takes the joint damping implicitly (eulerdamp), as implicitfast would, for less;
       PGS solves the three contacts as Newton does, for less; no island discovery: the grasp
       is one island, and PGS does not use them (the same numbers, bit for bit; docs/derivations.md) -->
  <option timestep="0.001" gravity="0 0 0" integrator="Euler" solver="PGS" cone="elliptic"
          noslip_iterations="10">
    <flag island="disable"/>
  </option>

  <default>
    <joint type="hinge" damping="0" armature="0" limited="false"/>
    <geom contype="0" conaffinity="0" rgba="0.75 0.75 0.8 1"/>
    <motor ctrllimited="false" gear="1"/>
    <default class="link">
      <geom type="capsule" size="0.006" rgba="0.55 0.6 0.7 1"/>
    </default>
    <default class="tip">
      <geom type="sphere" size="0.010" rgba="0.95 0.6 0.45 0.9"/>
    </default>
  </default>

  <worldbody>
    <geom name="palm" type="plane" size="0.08 0.08 0.001" pos="0.01 0.02 0" rgba="0.3 0.32 0.36 1"/>
    <!-- The whole hand under one root body: Pinocchio's MJCF parser reads this body only. -->
    <body name="hand" pos="0 0 0">
      <!-- index: base (0, 0.025, 0), along +X; roll about +X, flexion about +Y (negative lifts) -->
      <body name="index_base" pos="0 0.025 0">
        <!-- base joints carry no link (Table I): a negligible body mass keeps both tools happy -->
        <joint name="index_j1" axis="1 0 0"/>
        <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
        <body name="index_link1">
          <joint name="index_j2" axis="0 1 0"/>
          <inertial pos="0.025 0 0" mass="0.050" diaginertia="0.06e-5 1.04e-5 1.04e-5"/>
          <geom class="link" fromto="0 0 0 0.050 0 0"/>
          <body name="index_link2" pos="0.050 0 0">
            <joint name="index_j3" axis="0 1 0"/>
            <inertial pos="0.015 0 0" mass="0.030" diaginertia="0.38e-6 2.25e-6 2.25e-6"/>
            <geom class="link" fromto="0 0 0 0.030 0 0" size="0.005"/>
            <body name="index_link3" pos="0.030 0 0">
              <joint name="index_j4" axis="0 1 0"/>
              <inertial pos="0.010 0 0" mass="0.020" diaginertia="0.25e-6 0.67e-6 0.67e-6"/>
              <geom class="link" fromto="0 0 0 0.020 0 0" size="0.0045"/>
              <geom name="tip_index_geom" class="tip" pos="0.020 0 0"/>
              <site name="tip_index" pos="0.020 0 0" size="0.002"/>
            </body>
          </body>
        </body>
      </body>
      <!-- middle: base (0, 0.035, 0), along +Y; roll about +Y, flexion about +X (positive lifts) -->
      <body name="middle_base" pos="0 0.035 0">
        <joint name="middle_j1" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
        <body name="middle_link1">
          <joint name="middle_j2" axis="1 0 0"/>
          <inertial pos="0 0.025 0" mass="0.050" diaginertia="1.04e-5 0.06e-5 1.04e-5"/>
          <geom class="link" fromto="0 0 0 0 0.050 0"/>
          <body name="middle_link2" pos="0 0.050 0">
            <joint name="middle_j3" axis="1 0 0"/>
            <inertial pos="0 0.015 0" mass="0.030" diaginertia="2.25e-6 0.38e-6 2.25e-6"/>
            <geom class="link" fromto="0 0 0 0 0.030 0" size="0.005"/>
            <body name="middle_link3" pos="0 0.030 0">
              <joint name="middle_j4" axis="1 0 0"/>
              <inertial pos="0 0.010 0" mass="0.020" diaginertia="0.67e-6 0.25e-6 0.67e-6"/>
              <geom class="link" fromto="0 0 0 0 0.020 0" size="0.0045"/>
              <geom name="tip_middle_geom" class="tip" pos="0 0.020 0"/>
              <site name="tip_middle" pos="0 0.020 0" size="0.002"/>
            </body>
          </body>
        </body>
      </body>
      <!-- thumb: base (0, 0, 0), along +Y; +Z, then roll about +Y, then flexion about +X -->
      <body name="thumb_base" pos="0 0 0">
        <joint name="thumb_j1" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
        <body name="thumb_roll">
          <joint name="thumb_j2" axis="0 1 0"/>
          <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
          <body name="thumb_link1">
            <joint name="thumb_j3" axis="1 0 0"/>
            <inertial pos="0 0.025 0" mass="0.050" diaginertia="1.04e-5 0.06e-5 1.04e-5"/>
            <geom class="link" fromto="0 0 0 0 0.050 0"/>
            <body name="thumb_link2" pos="0 0.050 0">
              <joint name="thumb_j4" axis="1 0 0"/>
              <inertial pos="0 0.015 0" mass="0.030" diaginertia="2.25e-6 0.38e-6 2.25e-6"/>
              <geom class="link" fromto="0 0 0 0 0.030 0" size="0.005"/>
              <body name="thumb_link3" pos="0 0.030 0">
                <joint name="thumb_j5" axis="1 0 0"/>
                <inertial pos="0 0.010 0" mass="0.020" diaginertia="0.67e-6 0.25e-6 0.67e-6"/>
                <geom class="link" fromto="0 0 0 0 0.020 0" size="0.0045"/>
                <geom name="tip_thumb_geom" class="tip" pos="0 0.020 0"/>
                <site name="tip_thumb" pos="0 0.020 0" size="0.002"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- The cuboid: 0.035 (X) x 0.020 (Y) x 0.035 (Z) m, 0.05 kg (Table I). -->
    <body name="object" pos="0.005 0.025 0.085">
      <freejoint name="object_free"/>
      <inertial pos="0 0 0" mass="0.05" diaginertia="0.68e-5 1.02e-5 0.68e-5"/>
      <geom name="object_geom" type="box" size="0.0175 0.010 0.0175" rgba="0.35 0.65 0.95 0.55"/>
    </body>
  </worldbody>

  <contact>
    <pair name="contact_index" geom1="tip_index_geom" geom2="object_geom" condim="3" friction="1.5 1.5"/>
    <pair name="contact_middle" geom1="tip_middle_geom" geom2="object_geom" condim="3" friction="1.5 1.5"/>
    <pair name="contact_thumb" geom1="tip_thumb_geom" geom2="object_geom" condim="3" friction="1.5 1.5"/>
  </contact>

  <actuator>
    <motor name="index_j1" joint="index_j1"/>
    <motor name="index_j2" joint="index_j2"/>
    <motor name="index_j3" joint="index_j3"/>
    <motor name="index_j4" joint="index_j4"/>
    <motor name="middle_j1" joint="middle_j1"/>
    <motor name="middle_j2" joint="middle_j2"/>
    <motor name="middle_j3" joint="middle_j3"/>
    <motor name="middle_j4" joint="middle_j4"/>
    <motor name="thumb_j1" joint="thumb_j1"/>
    <motor name="thumb_j2" joint="thumb_j2"/>
    <motor name="thumb_j3" joint="thumb_j3"/>
    <motor name="thumb_j4" joint="thumb_j4"/>
    <motor name="thumb_j5" joint="thumb_j5"/>
  </actuator>

  <keyframe>
    <!-- Table I initial joint angles; object at x(0) = (0.005, 0.025, 0.085), R(0) = I -->
    <key name="paper"
         qpos="0.0 -0.91 -0.83 0.25  0.0 1.09 0.95 -0.35  0.0 0.0 2.05 -0.95 -0.35
               0.005 0.025 0.085 1 0 0 0"/>
  </keyframe>
</mujoco>
