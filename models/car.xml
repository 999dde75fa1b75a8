<!--
  smo-tune ground-truth car: a ~1200 kg front-wheel-drive passenger car on 185/70R14 tires.

  Layout (x forward, y left, z up; the chassis frame origin is the sprung mass's CoM):
    front axle x = +1.0 m, rear axle x = -1.5 m (wheelbase 2.5 m), track 1.48 m,
    CoM height 0.52 m, hub height 0.29 m at static equilibrium (suspension slide q = 0).

  Per corner (prefix fl_, fr_, rl_, rr_):
    body  <c>_corner   slide joint <c>_susp (z, spring + damper + bump stops)
    body  <c>_knuckle  front: hinge <c>_steer (z) driven by position actuator <c>_steer_servo
                       rear: welded to the corner
          site <c>_hub at the wheel centre (non-spinning frame: x = wheel heading, y = axle)
    body  <c>_wheel    hinge <c>_spin (y): spin inertia 0.9 kg m^2 about the hinge axis
          geom <c>_tire sphere, condim 1 (frictionless): carries only the normal load
          site <c>_touch encloses the contact for the touch sensor <c>_fz
    motor <c>_torque on <c>_spin: the net wheel torque Cm - T (drive minus brake)

  All tangential tire force comes from models/tire.py and is applied by models/simulate.py
  through xfrc_applied at the nominal contact point (hub - r * z_world).
  springref of the suspension joints is set by models/car.py from the static corner loads
  so that the static equilibrium sits at q = 0 for any mass.
-->
<mujoco model="smo-tune-car">
  <compiler angle="radian" autolimits="true"/>
  <!-- eulerdamp off: the dampers are mild enough for explicit Euler up to dt = 5 ms
       (c dt / m_unsprung < 0.5), and it saves the extra factorisation per step -->
  <option timestep="0.001" integrator="Euler" cone="pyramidal">
    <flag eulerdamp="disable"/>
  </option>
  <size memory="256K"/>

  <default>
    <default class="susp_front">
      <joint type="slide" axis="0 0 1" stiffness="35000" damping="3000" range="-0.12 0.10"
             limited="true" armature="0"/>
    </default>
    <default class="susp_rear">
      <joint type="slide" axis="0 0 1" stiffness="28000" damping="2500" range="-0.12 0.10"
             limited="true" armature="0"/>
    </default>
    <default class="spin">
      <joint type="hinge" axis="0 1 0" damping="0" armature="0" frictionloss="0"/>
    </default>
    <default class="steer">
      <joint type="hinge" axis="0 0 1" range="-0.6 0.6" limited="true" damping="0"/>
    </default>
    <default class="tire">
      <!-- contype 2 / conaffinity 1: tires collide with the ground only -->
      <geom type="sphere" size="0.2905" condim="1" contype="2" conaffinity="1"
            solref="0.01 1" solimp="0.95 0.99 0.001" rgba="0.1 0.1 0.1 1"/>
    </default>
    <default class="tire_visual">
      <geom type="cylinder" size="0.29 0.0925" zaxis="0 1 0" contype="0" conaffinity="0"
            group="1" rgba="0.15 0.15 0.15 1"/>
    </default>
    <default class="corner">
      <geom type="box" size="0.05 0.05 0.05" contype="0" conaffinity="0" group="2"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 0 10" dir="0 0 -1"/>
    <geom name="road" type="plane" size="0 0 1" condim="1" contype="1" conaffinity="2"
          rgba="0.4 0.4 0.4 1"/>

    <body name="chassis" pos="0 0 0.52">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="1060" diaginertia="450 1750 1950"/>
      <geom name="body_shell" type="box" size="2.0 0.8 0.35" pos="-0.25 0 0.2" contype="0"
            conaffinity="0" rgba="0.7 0.1 0.1 0.5"/>
      <site name="imu" pos="0 0 0" size="0.02"/>
      <site name="rear_axle" pos="-1.5 0 -0.23" size="0.02"/>

      <!-- front left -->
      <body name="fl_corner" pos="1.0 0.74 -0.23">
        <joint name="fl_susp" class="susp_front"/>
        <inertial pos="0 0 0" mass="12" diaginertia="0.3 0.3 0.3"/>
        <geom class="corner"/>
        <body name="fl_knuckle">
          <joint name="fl_steer" class="steer"/>
          <inertial pos="0 0 0" mass="8" diaginertia="0.05 0.05 0.05"/>
          <site name="fl_hub" size="0.03"/>
          <body name="fl_wheel">
            <joint name="fl_spin" class="spin"/>
            <inertial pos="0 0 0" mass="15" diaginertia="0.55 0.9 0.55"/>
            <geom name="fl_tire" class="tire"/>
            <geom name="fl_tire_visual" class="tire_visual"/>
            <site name="fl_touch" type="sphere" size="0.35" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>

      <!-- front right -->
      <body name="fr_corner" pos="1.0 -0.74 -0.23">
        <joint name="fr_susp" class="susp_front"/>
        <inertial pos="0 0 0" mass="12" diaginertia="0.3 0.3 0.3"/>
        <geom class="corner"/>
        <body name="fr_knuckle">
          <joint name="fr_steer" class="steer"/>
          <inertial pos="0 0 0" mass="8" diaginertia="0.05 0.05 0.05"/>
          <site name="fr_hub" size="0.03"/>
          <body name="fr_wheel">
            <joint name="fr_spin" class="spin"/>
            <inertial pos="0 0 0" mass="15" diaginertia="0.55 0.9 0.55"/>
            <geom name="fr_tire" class="tire"/>
            <geom name="fr_tire_visual" class="tire_visual"/>
            <site name="fr_touch" type="sphere" size="0.35" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>

      <!-- rear left -->
      <body name="rl_corner" pos="-1.5 0.74 -0.23">
        <joint name="rl_susp" class="susp_rear"/>
        <inertial pos="0 0 0" mass="12" diaginertia="0.3 0.3 0.3"/>
        <geom class="corner"/>
        <body name="rl_knuckle">
          <inertial pos="0 0 0" mass="8" diaginertia="0.05 0.05 0.05"/>
          <site name="rl_hub" size="0.03"/>
          <body name="rl_wheel">
            <joint name="rl_spin" class="spin"/>
            <inertial pos="0 0 0" mass="15" diaginertia="0.55 0.9 0.55"/>
            <geom name="rl_tire" class="tire"/>
            <geom name="rl_tire_visual" class="tire_visual"/>
            <site name="rl_touch" type="sphere" size="0.35" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>

      <!-- rear right -->
      <body name="rr_corner" pos="-1.5 -0.74 -0.23">
        <joint name="rr_susp" class="susp_rear"/>
        <inertial pos="0 0 0" mass="12" diaginertia="0.3 0.3 0.3"/>
        <geom class="corner"/>
        <body name="rr_knuckle">
          <inertial pos="0 0 0" mass="8" diaginertia="0.05 0.05 0.05"/>
          <site name="rr_hub" size="0.03"/>
          <body name="rr_wheel">
            <joint name="rr_spin" class="spin"/>
            <inertial pos="0 0 0" mass="15" diaginertia="0.55 0.9 0.55"/>
            <geom name="rr_tire" class="tire"/>
            <geom name="rr_tire_visual" class="tire_visual"/>
            <site name="rr_touch" type="sphere" size="0.35" rgba="0 0 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="fl_steer_servo" joint="fl_steer" kp="3000" kv="60" ctrlrange="-0.6 0.6"/>
    <position name="fr_steer_servo" joint="fr_steer" kp="3000" kv="60" ctrlrange="-0.6 0.6"/>
    <motor name="fl_torque" joint="fl_spin" gear="1"/>
    <motor name="fr_torque" joint="fr_spin" gear="1"/>
    <motor name="rl_torque" joint="rl_spin" gear="1"/>
    <motor name="rr_torque" joint="rr_spin" gear="1"/>
  </actuator>

  <!-- Sensors are grouped by kind, four wheels in the order FL, FR, RL, RR, so that each
       group is one contiguous block of sensordata (models/car.py checks this by name). -->
  <sensor>
    <jointpos name="fl_phi" joint="fl_spin"/>
    <jointpos name="fr_phi" joint="fr_spin"/>
    <jointpos name="rl_phi" joint="rl_spin"/>
    <jointpos name="rr_phi" joint="rr_spin"/>
    <jointvel name="fl_omega" joint="fl_spin"/>
    <jointvel name="fr_omega" joint="fr_spin"/>
    <jointvel name="rl_omega" joint="rl_spin"/>
    <jointvel name="rr_omega" joint="rr_spin"/>
    <framexaxis name="fl_heading" objtype="site" objname="fl_hub"/>
    <framexaxis name="fr_heading" objtype="site" objname="fr_hub"/>
    <framexaxis name="rl_heading" objtype="site" objname="rl_hub"/>
    <framexaxis name="rr_heading" objtype="site" objname="rr_hub"/>
    <framelinvel name="fl_hub_vel" objtype="site" objname="fl_hub"/>
    <framelinvel name="fr_hub_vel" objtype="site" objname="fr_hub"/>
    <framelinvel name="rl_hub_vel" objtype="site" objname="rl_hub"/>
    <framelinvel name="rr_hub_vel" objtype="site" objname="rr_hub"/>
    <framepos name="fl_hub_pos" objtype="site" objname="fl_hub"/>
    <framepos name="fr_hub_pos" objtype="site" objname="fr_hub"/>
    <framepos name="rl_hub_pos" objtype="site" objname="rl_hub"/>
    <framepos name="rr_hub_pos" objtype="site" objname="rr_hub"/>
    <jointpos name="fl_delta" joint="fl_steer"/>
    <jointpos name="fr_delta" joint="fr_steer"/>
    <framepos name="chassis_pos" objtype="site" objname="imu"/>
    <framepos name="rear_axle_pos" objtype="site" objname="rear_axle"/>
    <framexaxis name="chassis_heading" objtype="site" objname="imu"/>
    <framelinvel name="chassis_vel" objtype="site" objname="imu"/>
    <framequat name="chassis_quat" objtype="site" objname="imu"/>
    <gyro name="chassis_gyro" site="imu"/>
    <touch name="fl_fz" site="fl_touch"/>
    <touch name="fr_fz" site="fr_touch"/>
    <touch name="rl_fz" site="rl_touch"/>
    <touch name="rr_fz" site="rr_touch"/>
    <accelerometer name="chassis_acc" site="imu"/>
  </sensor>
</mujoco>
