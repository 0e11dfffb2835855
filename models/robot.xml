<!--
  One differential-drive carrier robot (standalone MJCF; floor and light only so that it
  simulates on its own: the scene builder attaches just the "chassis" body).

  Chassis frame (x forward, y left, z up): the origin is the centre of the chassis box and
  the controlled point p of the feedback-linearised drive, straight under the deck centre.
  The wheel axle is l = 0.20 m behind p (rear-wheel drive). A passive caster bogie (a roll
  hinge carrying two frictionless spheres) holds up the front, so all four supports stay
  on uneven ground. The load deck sits on a column 4 cm above the wheel tops, on a sprung
  lift and a free turntable, and carries the payload on a high-friction mat (geom "deck",
  which the video flashes together with the chassis).

  Heights above flat ground: axle and chassis origin 0.08 m, deck top 0.202 m unloaded,
  radio antenna (site "antenna", on a visual mast) 0.45 m.
  Mass 8.0 kg: chassis 6.4, deck 1.0, wheels 2 x 0.25, bogie with casters 0.1.
  Joints: free (chassis), 2 wheel hinges, bogie roll, deck lift (slide) and deck yaw.
  Wheel servos: velocity actuators, |speed| <= 15 rad/s (1.2 m/s at the rim),
  |torque| <= 6 N m, kv = 4 N m s/rad (time constant ~10 ms under load). The wheel
  hinges carry 0.01 kg m^2 of armature (the motor rotor seen through its gearbox), which
  also keeps the servo stable under the scene's explicit Euler step.

  Collision: each wheel collides as a sphere of the wheel radius (hidden, group 3: sphere
  vs heightfield is ~30 % cheaper per step than a cylinder and as good for rolling contact);
  the tyre cylinder is visual. Bit 1 = "ground", bit 2 = "bodies":
    wheels, casters  contype 0, conaffinity 1: touch only the ground (never another robot);
    chassis, deck    contype 2, conaffinity 3: touch the ground, robots and the payload.
  The scene's terrain has contype 1, conaffinity 0. Contact priority: terrain 0 < wheels 1
  < casters 2, so the wheel's friction (rewritten each control step from the friction map)
  and the casters' condim 1 (frictionless) govern their ground contacts.
-->
<mujoco model="diffdrive_carrier">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="Euler"/>

  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.1" contype="1" conaffinity="0"
          rgba="0.55 0.6 0.5 1"/>

    <body name="chassis" pos="0 0 0.08">
      <freejoint name="root"/>
      <site name="p" size="0.012" rgba="1 0.2 0.2 1" group="4"/>
      <!-- Radio antenna on a short mast at the chassis' rear edge, through and 0.2 m above
           the payload (its top 0.45 m above flat ground): the site "antenna" is where the
           radio's line-of-sight rays start and end (robots.radio_link). Visual only. -->
      <geom name="mast" type="cylinder" size="0.008 0.16" pos="-0.185 0 0.21" contype="0"
            conaffinity="0" group="1" mass="0" rgba="0.7 0.7 0.72 1"/>
      <site name="antenna" pos="-0.185 0 0.37" size="0.02" rgba="0.95 0.2 0.15 1"
            group="1"/>
      <geom name="chassis" type="box" size="0.2 0.15 0.05" mass="6.4" contype="2"
            conaffinity="3" rgba="0.16 0.18 0.22 1"/>
      <geom name="stripe" type="box" size="0.201 0.06 0.0505" contype="0" conaffinity="0"
            group="1" mass="0" rgba="0.95 0.55 0.1 1"/>
      <geom name="column" type="box" size="0.05 0.05 0.031" pos="0 0 0.081" contype="0"
            conaffinity="0" group="1" mass="0" rgba="0.6 0.6 0.62 1"/>

      <!-- Load deck on a sprung lift (slide, 2000 N/m: ~5 mm sag unloaded, ~2 cm under a
           3 kg share of payload, so the load is shared on uneven ground) and a free
           turntable (yaw hinge), so a robot can turn under the payload without twisting
           it, as on real carrier robots. -->
      <body name="deck" pos="0 0 0.116">
        <joint name="deck_lift" type="slide" axis="0 0 1" range="-0.035 0.005"
               stiffness="2000" damping="80"/>
        <joint name="deck_yaw" type="hinge" axis="0 0 1" damping="0.2" armature="0.01"/>
        <geom name="deck" type="box" size="0.18 0.13 0.006" mass="1.0" contype="2"
              conaffinity="3" friction="1.5 0.01 0.001" rgba="0.2 0.75 0.35 1"/>
      </body>

      <body name="wheel_left" pos="-0.2 0.18 0">
        <joint name="wheel_left" type="hinge" axis="0 1 0" armature="0.01" damping="0.01"/>
        <geom name="wheel_left" type="sphere" size="0.08" mass="0.25" group="3"
              contype="0" conaffinity="1" priority="1" friction="1.0 0.01 0.001"/>
        <geom name="tyre_left" type="cylinder" size="0.08 0.02" zaxis="0 1 0" contype="0"
              conaffinity="0" group="1" mass="0" rgba="0.08 0.08 0.08 1"/>
        <geom name="hub_left" type="box" size="0.05 0.021 0.012" contype="0"
              conaffinity="0" group="1" mass="0" rgba="0.85 0.85 0.85 1"/>
      </body>
      <body name="wheel_right" pos="-0.2 -0.18 0">
        <joint name="wheel_right" type="hinge" axis="0 1 0" armature="0.01" damping="0.01"/>
        <geom name="wheel_right" type="sphere" size="0.08" mass="0.25" group="3"
              contype="0" conaffinity="1" priority="1" friction="1.0 0.01 0.001"/>
        <geom name="tyre_right" type="cylinder" size="0.08 0.02" zaxis="0 1 0" contype="0"
              conaffinity="0" group="1" mass="0" rgba="0.08 0.08 0.08 1"/>
        <geom name="hub_right" type="box" size="0.05 0.021 0.012" contype="0"
              conaffinity="0" group="1" mass="0" rgba="0.85 0.85 0.85 1"/>
      </body>

      <body name="bogie" pos="0.15 0 -0.05">
        <joint name="bogie_roll" type="hinge" axis="1 0 0" range="-0.3 0.3" damping="0.2"
               armature="0.001"/>
        <geom name="bogie_bar" type="box" size="0.015 0.11 0.008" contype="0"
              conaffinity="0" group="1" mass="0" rgba="0.6 0.6 0.62 1"/>
        <geom name="caster_left" type="sphere" size="0.025" pos="0 0.10 -0.005" mass="0.05"
              contype="0" conaffinity="1" priority="2" condim="1" rgba="0.7 0.7 0.72 1"/>
        <geom name="caster_right" type="sphere" size="0.025" pos="0 -0.10 -0.005"
              mass="0.05" contype="0" conaffinity="1" priority="2" condim="1"
              rgba="0.7 0.7 0.72 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="wheel_left" joint="wheel_left" kv="4" ctrlrange="-15 15"
              forcerange="-6 6"/>
    <velocity name="wheel_right" joint="wheel_right" kv="4" ctrlrange="-15 15"
              forcerange="-6 6"/>
  </actuator>
</mujoco>
