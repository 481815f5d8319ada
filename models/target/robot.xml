<!--
  jet-mj Object of Interest (OI): a bright upright cylinder that moves in the
  plane under physics (MuJoCo Menagerie style).

  Two world-aligned slide joints (x, y) carry the body, each driven by a
  velocity actuator, so the OI follows a commanded planar velocity while walls,
  obstacles and robots stop or push it. There is no rotation and no vertical
  motion: the body floats 0.05 m above the floor, and its collision geom also
  lacks the floor's contact bit, so it never feels floor friction.

  Joint positions are displacements from the body's position, which sits at the
  origin in x and y: qpos of the slide joints is the OI's planar position.

  Contact bit masks shared by all jet-mj models (see README.md):
    bit 0 (1): floor and everything that stands on it;
    bit 1 (2): the Objects of Interest.
  OI collision geoms: contype=2 conaffinity=2, so they touch each other, walls
  and obstacles (conaffinity 3) and robots (conaffinity 3), never the floor
  (contype 1, conaffinity 1).
-->
<mujoco model="target">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="target">
      <joint type="slide" damping="0" armature="0" frictionloss="0"/>
      <!-- kv: 2 kg / 100 N s/m = 20 ms velocity time constant, so a command held for
           one 0.1 s planner step is reached to within e^-5 = 0.7 %; forcerange caps
           the acceleration at 10 m/s^2, so a reflection (0.5 m/s to -0.5 m/s) is done
           within one planner step; ctrlrange is overwritten by jet_mj.world from
           TargetsConfig.max_speed_m_s -->
      <velocity kv="100" forcerange="-20 20" ctrlrange="-0.5 0.5"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2"/>
      </default>
      <default class="collision">
        <!-- priority 1: the OI's own friction (0.3, a hard shell sliding along a
             wall) sets its contacts, not the max with the other geom's -->
        <geom group="3" contype="2" conaffinity="2" condim="3" friction="0.3 0.005 0.0001"
              priority="1"/>
      </default>
    </default>
  </default>

  <asset>
    <!-- red, as the recordings and figures mark true OIs (their tracks are yellow) -->
    <material name="oi_body" rgba="0.80 0.12 0.08 1" emission="0.3"/>
    <material name="oi_cap" rgba="1.0 0.35 0.25 1" emission="0.4"/>
  </asset>

  <worldbody>
    <!-- centre 0.25 m above the floor: spans 0.05 m to 0.45 m, so it meets walls
         (0.5 m), obstacles and the robots' chassis (0.03 m to 0.15 m) -->
    <body name="body" pos="0 0 0.25" childclass="target">
      <!-- 2 kg solid cylinder r 0.15 m, h 0.4 m (a light shell on a small drive) -->
      <inertial pos="0 0 0" mass="2" diaginertia="0.0379 0.0379 0.0225"/>
      <joint name="x" axis="1 0 0"/>
      <joint name="y" axis="0 1 0"/>
      <geom name="collision" class="collision" type="cylinder" size="0.15 0.2"/>
      <geom name="visual" class="visual" type="cylinder" size="0.15 0.2" material="oi_body"/>
      <geom name="cap_visual" class="visual" type="cylinder" size="0.1 0.005" pos="0 0 0.2"
            material="oi_cap"/>
    </body>
  </worldbody>

  <actuator>
    <velocity name="vx" joint="x" class="target"/>
    <velocity name="vy" joint="y" class="target"/>
  </actuator>
</mujoco>
