<!--
  Unitree Go2: MJCF written by hand for go2-workbench from the published physical facts
  (/work/shared/notes/go2-facts.md). No meshes: every visual and collision shape is a primitive.

  Physics (bodies, masses, CoMs, principal inertias, joints, motor limits, the 23 collision
  primitives) follows the facts exactly. Contacts are the description's: elliptic friction cone, impratio 100, foot
  spheres condim 6 (the env sets them from SimCfg.contacts, which names cheaper settings too; `go2-workbench bench sim`
  measures each). Deliberate deviations, for simulation speed:
    * timestep 0.005 s, implicitfast;
    * collision filtering: robot geoms are contype 2 / conaffinity 1, so robot parts never collide
      with each other; terrain uses contype 1 / conaffinity 2.
  Actuators are position servos (kp 25, kv 0.5) clipped to the motor torque limits, so ctrl is the
  joint-angle target and the PD law runs in C (also inside mujoco.batch / rollout threads).

  Frames: x forward, y left, z up. Joint / actuator order (qpos[7:], ctrl) is Unitree order:
  FR, FL, RR, RL x (hip, thigh, calf).
-->
<mujoco model="go2">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.005" integrator="implicitfast" cone="elliptic" impratio="100"/>

  <statistic center="0 0 0.3" extent="1"/>

  <visual>
    <global offwidth="1280" offheight="960"/>
    <quality shadowsize="2048"/>
  </visual>

  <default>
    <default class="go2">
      <joint type="hinge" damping="2" armature="0.01" frictionloss="0.2"/>
      <position kp="25" kv="0.5" ctrllimited="true" forcelimited="true"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-1.0472 1.0472"/>
        <position ctrlrange="-1.0472 1.0472" forcerange="-23.7 23.7"/>
      </default>
      <default class="front_hip">
        <joint axis="0 1 0" range="-1.5708 3.4907"/>
        <position ctrlrange="-1.5708 3.4907" forcerange="-23.7 23.7"/>
      </default>
      <default class="back_hip">
        <joint axis="0 1 0" range="-0.5236 4.5379"/>
        <position ctrlrange="-0.5236 4.5379" forcerange="-23.7 23.7"/>
      </default>
      <default class="knee">
        <joint axis="0 1 0" range="-2.7227 -0.83776"/>
        <position ctrlrange="-2.7227 -0.83776" forcerange="-45.43 45.43"/>
      </default>

      <!-- Visual-only geoms: never collide, carry no mass (bodies use explicit <inertial>). -->
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0" material="go2_shell"/>
      </default>

      <!-- Collision primitives: group 3 (hidden by default), frictionless condim 1 except feet. -->
      <default class="collision">
        <geom group="3" contype="2" conaffinity="1" condim="1" friction="0.6 0.005 0.0001"
              density="0" rgba="0.8 0.3 0.3 0.5"/>
        <default class="foot">
          <!-- As the description: condim 6 (torsional + rolling friction), soft "rubber" solimp, priority 1. -->
          <geom type="sphere" size="0.022" pos="-0.002 0 -0.213" condim="6" priority="1"
                friction="0.8 0.02 0.01" solimp="0.015 1 0.022 0.5 2"/>
        </default>
      </default>
    </default>
  </default>

  <asset>
    <material name="go2_shell" rgba="0.85 0.86 0.88 1" specular="0.6" shininess="0.6" reflectance="0.05"/>
    <material name="go2_shell_dim" rgba="0.70 0.71 0.73 1" specular="0.5" shininess="0.5"/>
    <material name="go2_thigh" rgba="0.62 0.63 0.66 1" specular="0.5" shininess="0.5"/>
    <material name="go2_dark" rgba="0.12 0.12 0.13 1" specular="0.3" shininess="0.4"/>
    <material name="go2_joint" rgba="0.25 0.25 0.27 1" specular="0.5" shininess="0.6"/>
    <material name="go2_foot" rgba="0.05 0.05 0.05 1" specular="0.1" shininess="0.1"/>
    <material name="go2_visor" rgba="0.02 0.02 0.03 1" specular="1" shininess="1" reflectance="0.3"/>
    <material name="go2_lens" rgba="0.10 0.18 0.30 1" specular="1" shininess="1"/>
    <material name="lidar" rgba="0.16 0.16 0.17 1" specular="0.4" shininess="0.5"/>
    <material name="lidar_window" rgba="0.03 0.03 0.04 1" specular="1" shininess="1" reflectance="0.2"/>
  </asset>

  <worldbody>
    <body name="base" pos="0 0 0.445" childclass="go2">
      <freejoint name="root"/>
      <inertial pos="0.021112 0 -0.005366" quat="-0.000543471 0.713435 -0.00173769 0.700719" mass="6.921"
                diaginertia="0.107027 0.0980771 0.0244531"/>

      <!-- Trunk shell: a core box with rounded long edges (capsules), a dark belly and a dark back panel. -->
      <geom class="visual" type="box" size="0.178 0.040 0.052" pos="0 0 0"/>
      <geom class="visual" type="box" size="0.178 0.052 0.038" pos="0 0 0"/>
      <geom class="visual" type="capsule" size="0.014" fromto="-0.178 0.038 0.038 0.178 0.038 0.038"/>
      <geom class="visual" type="capsule" size="0.014" fromto="-0.178 -0.038 0.038 0.178 -0.038 0.038"/>
      <geom class="visual" type="capsule" size="0.014" fromto="-0.178 0.038 -0.038 0.178 0.038 -0.038"
            material="go2_shell_dim"/>
      <geom class="visual" type="capsule" size="0.014" fromto="-0.178 -0.038 -0.038 0.178 -0.038 -0.038"
            material="go2_shell_dim"/>
      <geom class="visual" type="box" size="0.150 0.044 0.010" pos="0 0 -0.050" material="go2_dark"/>
      <geom class="visual" type="box" size="0.090 0.028 0.004" pos="-0.040 0 0.052" material="go2_dark"/>
      <geom class="visual" type="box" size="0.012 0.046 0.044" pos="-0.180 0 0" material="go2_dark"/>
      <!-- side vents -->
      <geom class="visual" type="box" size="0.060 0.002 0.014" pos="0 0.053 0.000" material="go2_dark"/>
      <geom class="visual" type="box" size="0.060 0.002 0.014" pos="0 -0.053 0.000" material="go2_dark"/>

      <!-- Head: white cowl over a dark face with a glossy visor, chin and camera lenses. -->
      <geom class="visual" type="ellipsoid" size="0.080 0.052 0.050" pos="0.250 0 0.010"/>
      <geom class="visual" type="ellipsoid" size="0.058 0.048 0.048" pos="0.288 0 -0.020" material="go2_dark"/>
      <geom class="visual" type="sphere" size="0.044" pos="0.293 0 -0.060" material="go2_dark"/>
      <geom class="visual" type="ellipsoid" size="0.014 0.040 0.024" pos="0.334 0 0.000" material="go2_visor"/>
      <geom class="visual" type="cylinder" size="0.008 0.004" pos="0.345 0.022 -0.004" quat="0.707107 0 0.707107 0"
            material="go2_lens"/>
      <geom class="visual" type="cylinder" size="0.008 0.004" pos="0.345 -0.022 -0.004" quat="0.707107 0 0.707107 0"
            material="go2_lens"/>

      <!-- LiDAR mount post and the Mid-360 puck (its axis is the lidar site's z-axis). -->
      <geom class="visual" type="box" size="0.040 0.030 0.006" pos="0.250 0 0.058" material="go2_dark"/>
      <geom class="visual" type="box" size="0.016 0.022 0.045" pos="0.268 0 0.100" quat="0.984808 0 0.173648 0"
            material="go2_dark"/>
      <geom class="visual" type="cylinder" size="0.033 0.026" pos="0.29515 -0.00003 0.16297"
            quat="0.866025 0 0.5 0" material="lidar"/>
      <geom class="visual" type="cylinder" size="0.0335 0.008" pos="0.29915 -0.00003 0.16528"
            quat="0.866025 0 0.5 0" material="lidar_window"/>

      <!-- Collision (facts table, base rows). -->
      <geom name="base_collision" class="collision" type="box" size="0.1881 0.04675 0.057"/>
      <geom name="head_collision" class="collision" type="cylinder" size="0.05 0.045" pos="0.285 0 0.01"/>
      <geom name="head_sphere_collision" class="collision" type="sphere" size="0.047" pos="0.293 0 -0.06"/>

      <site name="imu" pos="-0.02557 0 0.04232" size="0.01" rgba="1 0.6 0 1" group="4"/>
      <!-- Sensor frame of the Livox Mid-360: x forward, pitched 60 deg nose-down (rotation +60 deg about +y). -->
      <site name="lidar" pos="0.29515 -0.00003 0.16297" quat="0.866025 0 0.5 0" size="0.01" rgba="0 1 0 1"
            group="4"/>

      <!-- ============================ FR ============================ -->
      <body name="FR_hip" pos="0.1934 -0.0465 0">
        <inertial pos="-0.0054 -0.00194 -0.000105" quat="0.498237 0.505462 0.499245 0.497014" mass="0.678"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="FR_hip_joint" class="abduction"/>
        <geom class="visual" type="cylinder" size="0.044 0.036" pos="0 0 0" quat="0.707107 0 0.707107 0"
              material="go2_dark"/>
        <geom class="visual" type="box" size="0.030 0.030 0.030" pos="0 -0.040 0" material="go2_dark"/>
        <geom class="visual" type="cylinder" size="0.047 0.024" pos="0 -0.080 0" quat="0.707107 0.707107 0 0"
              material="go2_joint"/>
        <geom class="visual" type="cylinder" size="0.030 0.0245" pos="0 -0.080 0" quat="0.707107 0.707107 0 0"
              material="go2_shell_dim"/>
        <geom name="FR_hip_collision" class="collision" type="cylinder" size="0.046 0.02" pos="0 -0.08 0"
              quat="0.707107 0.707107 0 0"/>
        <body name="FR_thigh" pos="0 -0.0955 0">
          <inertial pos="-0.00374 0.0223 -0.0327" quat="0.551623 -0.0200632 0.0847635 0.829533" mass="1.152"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="FR_thigh_joint" class="front_hip"/>
          <geom class="visual" type="capsule" size="0.022" fromto="-0.004 0 -0.020 0 0 -0.190" material="go2_thigh"/>
          <geom class="visual" type="ellipsoid" size="0.036 0.019 0.085" pos="-0.008 0 -0.085" material="go2_thigh"/>
          <geom class="visual" type="cylinder" size="0.024 0.018" pos="0 0 -0.213" quat="0.707107 0.707107 0 0"
                material="go2_joint"/>
          <geom name="FR_thigh_collision" class="collision" type="box" size="0.1065 0.01225 0.017"
                pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 0.000622121 -0.141417" quat="0.703508 -0.00450087 0.00154099 0.710672"
                      mass="0.241352" diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="FR_calf_joint" class="knee"/>
            <geom class="visual" type="capsule" size="0.016" fromto="0 0 -0.006 0.016 0 -0.110" material="go2_dark"/>
            <geom class="visual" type="capsule" size="0.012" fromto="0.016 0 -0.110 0.002 0 -0.196"
                  material="go2_dark"/>
            <geom class="visual" type="sphere" size="0.0225" pos="-0.002 0 -0.213" material="go2_foot"/>
            <geom name="FR_calf_upper_collision" class="collision" type="cylinder" size="0.013 0.06"
                  pos="0.01 0 -0.06" quat="0.995004 0 -0.0998334 0"/>
            <geom name="FR_calf_lower_collision" class="collision" type="cylinder" size="0.011 0.0325"
                  pos="0.02 0 -0.148" quat="0.999688 0 0.0249974 0"/>
            <geom name="FR_foot" class="foot"/>
            <site name="FR_foot_site" pos="-0.002 0 -0.213" size="0.005" group="4"/>
          </body>
        </body>
      </body>

      <!-- ============================ FL ============================ -->
      <body name="FL_hip" pos="0.1934 0.0465 0">
        <inertial pos="-0.0054 0.00194 -0.000105" quat="0.497014 0.499245 0.505462 0.498237" mass="0.678"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="FL_hip_joint" class="abduction"/>
        <geom class="visual" type="cylinder" size="0.044 0.036" pos="0 0 0" quat="0.707107 0 0.707107 0"
              material="go2_dark"/>
        <geom class="visual" type="box" size="0.030 0.030 0.030" pos="0 0.040 0" material="go2_dark"/>
        <geom class="visual" type="cylinder" size="0.047 0.024" pos="0 0.080 0" quat="0.707107 0.707107 0 0"
              material="go2_joint"/>
        <geom class="visual" type="cylinder" size="0.030 0.0245" pos="0 0.080 0" quat="0.707107 0.707107 0 0"
              material="go2_shell_dim"/>
        <geom name="FL_hip_collision" class="collision" type="cylinder" size="0.046 0.02" pos="0 0.08 0"
              quat="0.707107 0.707107 0 0"/>
        <body name="FL_thigh" pos="0 0.0955 0">
          <inertial pos="-0.00374 -0.0223 -0.0327" quat="0.829533 0.0847635 -0.0200632 0.551623" mass="1.152"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="FL_thigh_joint" class="front_hip"/>
          <geom class="visual" type="capsule" size="0.022" fromto="-0.004 0 -0.020 0 0 -0.190" material="go2_thigh"/>
          <geom class="visual" type="ellipsoid" size="0.036 0.019 0.085" pos="-0.008 0 -0.085" material="go2_thigh"/>
          <geom class="visual" type="cylinder" size="0.024 0.018" pos="0 0 -0.213" quat="0.707107 0.707107 0 0"
                material="go2_joint"/>
          <geom name="FL_thigh_collision" class="collision" type="box" size="0.1065 0.01225 0.017"
                pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 -0.000622121 -0.141417" quat="0.710672 0.00154099 -0.00450087 0.703508"
                      mass="0.241352" diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="FL_calf_joint" class="knee"/>
            <geom class="visual" type="capsule" size="0.016" fromto="0 0 -0.006 0.016 0 -0.110" material="go2_dark"/>
            <geom class="visual" type="capsule" size="0.012" fromto="0.016 0 -0.110 0.002 0 -0.196"
                  material="go2_dark"/>
            <geom class="visual" type="sphere" size="0.0225" pos="-0.002 0 -0.213" material="go2_foot"/>
            <geom name="FL_calf_upper_collision" class="collision" type="cylinder" size="0.012 0.06"
                  pos="0.008 0 -0.06" quat="0.994493 0 -0.104807 0"/>
            <geom name="FL_calf_lower_collision" class="collision" type="cylinder" size="0.011 0.0325"
                  pos="0.02 0 -0.148" quat="0.999688 0 0.0249974 0"/>
            <geom name="FL_foot" class="foot"/>
            <site name="FL_foot_site" pos="-0.002 0 -0.213" size="0.005" group="4"/>
          </body>
        </body>
      </body>

      <!-- ============================ RR ============================ -->
      <body name="RR_hip" pos="-0.1934 -0.0465 0">
        <inertial pos="0.0054 -0.00194 -0.000105" quat="0.499245 0.497014 0.498237 0.505462" mass="0.678"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="RR_hip_joint" class="abduction"/>
        <geom class="visual" type="cylinder" size="0.044 0.036" pos="0 0 0" quat="0.707107 0 0.707107 0"
              material="go2_dark"/>
        <geom class="visual" type="box" size="0.030 0.030 0.030" pos="0 -0.040 0" material="go2_dark"/>
        <geom class="visual" type="cylinder" size="0.047 0.024" pos="0 -0.080 0" quat="0.707107 0.707107 0 0"
              material="go2_joint"/>
        <geom class="visual" type="cylinder" size="0.030 0.0245" pos="0 -0.080 0" quat="0.707107 0.707107 0 0"
              material="go2_shell_dim"/>
        <geom name="RR_hip_collision" class="collision" type="cylinder" size="0.046 0.02" pos="0 -0.08 0"
              quat="0.707107 0.707107 0 0"/>
        <body name="RR_thigh" pos="0 -0.0955 0">
          <inertial pos="-0.00374 0.0223 -0.0327" quat="0.551623 -0.0200632 0.0847635 0.829533" mass="1.152"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="RR_thigh_joint" class="back_hip"/>
          <geom class="visual" type="capsule" size="0.022" fromto="-0.004 0 -0.020 0 0 -0.190" material="go2_thigh"/>
          <geom class="visual" type="ellipsoid" size="0.036 0.019 0.085" pos="-0.008 0 -0.085" material="go2_thigh"/>
          <geom class="visual" type="cylinder" size="0.024 0.018" pos="0 0 -0.213" quat="0.707107 0.707107 0 0"
                material="go2_joint"/>
          <geom name="RR_thigh_collision" class="collision" type="box" size="0.1065 0.01225 0.017"
                pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 0.000622121 -0.141417" quat="0.703508 -0.00450087 0.00154099 0.710672"
                      mass="0.241352" diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="RR_calf_joint" class="knee"/>
            <geom class="visual" type="capsule" size="0.016" fromto="0 0 -0.006 0.016 0 -0.110" material="go2_dark"/>
            <geom class="visual" type="capsule" size="0.012" fromto="0.016 0 -0.110 0.002 0 -0.196"
                  material="go2_dark"/>
            <geom class="visual" type="sphere" size="0.0225" pos="-0.002 0 -0.213" material="go2_foot"/>
            <geom name="RR_calf_upper_collision" class="collision" type="cylinder" size="0.013 0.06"
                  pos="0.01 0 -0.06" quat="0.995004 0 -0.0998334 0"/>
            <geom name="RR_calf_lower_collision" class="collision" type="cylinder" size="0.011 0.0325"
                  pos="0.02 0 -0.148" quat="0.999688 0 0.0249974 0"/>
            <geom name="RR_foot" class="foot"/>
            <site name="RR_foot_site" pos="-0.002 0 -0.213" size="0.005" group="4"/>
          </body>
        </body>
      </body>

      <!-- ============================ RL ============================ -->
      <body name="RL_hip" pos="-0.1934 0.0465 0">
        <inertial pos="0.0054 0.00194 -0.000105" quat="0.505462 0.498237 0.497014 0.499245" mass="0.678"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="RL_hip_joint" class="abduction"/>
        <geom class="visual" type="cylinder" size="0.044 0.036" pos="0 0 0" quat="0.707107 0 0.707107 0"
              material="go2_dark"/>
        <geom class="visual" type="box" size="0.030 0.030 0.030" pos="0 0.040 0" material="go2_dark"/>
        <geom class="visual" type="cylinder" size="0.047 0.024" pos="0 0.080 0" quat="0.707107 0.707107 0 0"
              material="go2_joint"/>
        <geom class="visual" type="cylinder" size="0.030 0.0245" pos="0 0.080 0" quat="0.707107 0.707107 0 0"
              material="go2_shell_dim"/>
        <geom name="RL_hip_collision" class="collision" type="cylinder" size="0.046 0.02" pos="0 0.08 0"
              quat="0.707107 0.707107 0 0"/>
        <body name="RL_thigh" pos="0 0.0955 0">
          <inertial pos="-0.00374 -0.0223 -0.0327" quat="0.829533 0.0847635 -0.0200632 0.551623" mass="1.152"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="RL_thigh_joint" class="back_hip"/>
          <geom class="visual" type="capsule" size="0.022" fromto="-0.004 0 -0.020 0 0 -0.190" material="go2_thigh"/>
          <geom class="visual" type="ellipsoid" size="0.036 0.019 0.085" pos="-0.008 0 -0.085" material="go2_thigh"/>
          <geom class="visual" type="cylinder" size="0.024 0.018" pos="0 0 -0.213" quat="0.707107 0.707107 0 0"
                material="go2_joint"/>
          <geom name="RL_thigh_collision" class="collision" type="box" size="0.1065 0.01225 0.017"
                pos="0 0 -0.1065" quat="0.707107 0 0.707107 0"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 -0.000622121 -0.141417" quat="0.710672 0.00154099 -0.00450087 0.703508"
                      mass="0.241352" diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="RL_calf_joint" class="knee"/>
            <geom class="visual" type="capsule" size="0.016" fromto="0 0 -0.006 0.016 0 -0.110" material="go2_dark"/>
            <geom class="visual" type="capsule" size="0.012" fromto="0.016 0 -0.110 0.002 0 -0.196"
                  material="go2_dark"/>
            <geom class="visual" type="sphere" size="0.0225" pos="-0.002 0 -0.213" material="go2_foot"/>
            <geom name="RL_calf_upper_collision" class="collision" type="cylinder" size="0.013 0.06"
                  pos="0.01 0 -0.06" quat="0.995004 0 -0.0998334 0"/>
            <geom name="RL_calf_lower_collision" class="collision" type="cylinder" size="0.011 0.0325"
                  pos="0.02 0 -0.148" quat="0.999688 0 0.0249974 0"/>
            <geom name="RL_foot" class="foot"/>
            <site name="RL_foot_site" pos="-0.002 0 -0.213" size="0.005" group="4"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="FR_hip" joint="FR_hip_joint" class="abduction"/>
    <position name="FR_thigh" joint="FR_thigh_joint" class="front_hip"/>
    <position name="FR_calf" joint="FR_calf_joint" class="knee"/>
    <position name="FL_hip" joint="FL_hip_joint" class="abduction"/>
    <position name="FL_thigh" joint="FL_thigh_joint" class="front_hip"/>
    <position name="FL_calf" joint="FL_calf_joint" class="knee"/>
    <position name="RR_hip" joint="RR_hip_joint" class="abduction"/>
    <position name="RR_thigh" joint="RR_thigh_joint" class="back_hip"/>
    <position name="RR_calf" joint="RR_calf_joint" class="knee"/>
    <position name="RL_hip" joint="RL_hip_joint" class="abduction"/>
    <position name="RL_thigh" joint="RL_thigh_joint" class="back_hip"/>
    <position name="RL_calf" joint="RL_calf_joint" class="knee"/>
  </actuator>

  <keyframe>
    <!-- Isaac Lab / legged_gym Go2 default pose (hip, thigh, calf per leg, Unitree order). -->
    <key name="home"
         qpos="0 0 0.32 1 0 0 0
               -0.1 0.8 -1.5  0.1 0.8 -1.5  -0.1 1.0 -1.5  0.1 1.0 -1.5"
         ctrl="-0.1 0.8 -1.5  0.1 0.8 -1.5  -0.1 1.0 -1.5  0.1 1.0 -1.5"/>
  </keyframe>
</mujoco>
