<!--
  jet-mj arena: floor, four walls around a 12 m x 12 m free floor centred at
  the origin, lights and an overhead camera. It is the root model of every
  jet-mj world: jet_mj.world resizes the walls from ArenaConfig, adds the box
  obstacles of the scenario and attaches the robots and the OIs to it.

  Contact bit masks shared by all jet-mj models (see README.md):
    bit 0 (1): floor and everything that stands on it;
    bit 1 (2): the Objects of Interest, which must never touch the floor.
  Floor: contype=1 conaffinity=1. Walls and obstacles: contype=1 conaffinity=3.
-->
<mujoco model="arena">
  <compiler angle="radian" autolimits="true"/>

  <!-- implicitfast integrates the velocity actuators' damping implicitly;
       elliptic cones with impratio 10 keep wheel friction from creeping
       (models/diff_drive/README.md, "Contact") -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <statistic center="0 0 0" extent="8"/>

  <visual>
    <headlight diffuse="0.5 0.5 0.5" ambient="0.35 0.35 0.35" specular="0 0 0"/>
    <global azimuth="90" elevation="-60" offwidth="1280" offheight="720"/>
    <quality shadowsize="0"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.35 0.5 0.7" rgb2="0 0 0"
             width="32" height="192"/>
    <!-- a checker square is 1 m: texrepeat 0.5 per metre, two squares per repeat -->
    <texture name="floor" type="2d" builtin="checker" mark="edge" rgb1="0.30 0.33 0.36"
             rgb2="0.24 0.27 0.30" markrgb="0.55 0.55 0.55" width="128" height="128"/>
    <material name="floor" texture="floor" texuniform="true" texrepeat="0.5 0.5"/>
    <material name="wall" rgba="0.72 0.72 0.70 1"/>
    <material name="obstacle" rgba="0.55 0.42 0.30 1"/>
  </asset>

  <default>
    <default class="arena">
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2"/>
      </default>
      <default class="collision">
        <geom group="3" contype="1" conaffinity="3" condim="3" friction="0.5 0.005 0.0001"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 12" dir="0 0 -1" directional="true" castshadow="false"
           diffuse="0.6 0.6 0.6"/>
    <!-- the floor is one geom, visible (group 0) and colliding: size 0 0 is an
         infinite plane for collisions; rendering draws half-sizes set by jet_mj.world.
         The third size is the rendered grid spacing: 1 m, one checker square (a
         finer grid costs llvmpipe time and, under a directional light, no pixel) -->
    <geom name="floor" type="plane" size="7 7 1" material="floor" contype="1"
          conaffinity="1" condim="3" friction="1 0.005 0.0001"/>

    <!-- walls: inner faces at x, y = +-6 m; 0.5 m high, 0.1 m thick; the x walls span
         the corners. jet_mj.world rewrites pos and size from ArenaConfig. -->
    <geom name="wall_px" class="collision" type="box" pos="6.05 0 0.25" size="0.05 6.1 0.25"/>
    <geom name="wall_nx" class="collision" type="box" pos="-6.05 0 0.25" size="0.05 6.1 0.25"/>
    <geom name="wall_py" class="collision" type="box" pos="0 6.05 0.25" size="6 0.05 0.25"/>
    <geom name="wall_ny" class="collision" type="box" pos="0 -6.05 0.25" size="6 0.05 0.25"/>
    <geom name="wall_px_visual" class="visual" type="box" pos="6.05 0 0.25" size="0.05 6.1 0.25"
          material="wall"/>
    <geom name="wall_nx_visual" class="visual" type="box" pos="-6.05 0 0.25" size="0.05 6.1 0.25"
          material="wall"/>
    <geom name="wall_py_visual" class="visual" type="box" pos="0 6.05 0.25" size="6 0.05 0.25"
          material="wall"/>
    <geom name="wall_ny_visual" class="visual" type="box" pos="0 -6.05 0.25" size="6 0.05 0.25"
          material="wall"/>

    <!-- looks straight down (-z), image x along world x, image up along world y;
         fovy 60 deg from 11 m sees +-6.35 m vertically, walls included -->
    <camera name="overhead" pos="0 0 11" xyaxes="1 0 0 0 1 0" fovy="60"/>
  </worldbody>
</mujoco>
