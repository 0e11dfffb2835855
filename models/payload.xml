<!--
  The payload (standalone MJCF): one free rigid plank / table top, 1.2 x 1.2 x 0.05 m,
  10 kg, resting on the robots' decks by contact and friction only.

  The floor and light make the file simulate on its own; the scene builder attaches only
  the "plank" body (prefixed "payload_"), and for large teams it grows the plank
  (keeping its mass per area), see models/config.py.
-->
<mujoco model="payload">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="Euler"/>
  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.1" contype="1" conaffinity="0"
          rgba="0.55 0.6 0.5 1"/>
    <body name="plank" pos="0 0 0.5">
      <freejoint name="root"/>
      <!-- contype 2 / conaffinity 3: touches the robots' chassis and decks and the ground -->
      <geom name="plank" type="box" size="0.6 0.6 0.025" mass="10" contype="2"
            conaffinity="3" friction="1.0 0.01 0.001" rgba="0.78 0.56 0.33 0.35"/>
    </body>
  </worldbody>
</mujoco>
