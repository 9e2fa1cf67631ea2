<!--
  FLS box trainer for peg transfer. World frame = board frame: origin at the centre of the peg
  board's top surface, x to the robots' right, y away from the robots (into the box), z up.
  This file holds what does not depend on the layout; lerobot_fls.physics adds the pegs, the rubber
  object, the ports, the cameras and the two arms (panda_forceps.xml) from a BoardLayout.
-->
<mujoco model="fls_peg_transfer">
  <compiler angle="radian" autolimits="true"/>
  <!-- contact settings for friction-only grasping of a ~1 g object: elliptic cone, high impratio -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="100"/>
  <visual>
    <quality shadowsize="0" offsamples="0" numslices="12" numstacks="8"/>
    <global offwidth="320" offheight="240"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>

  <default>
    <!-- object, jaws, pegs and board share one class: MuJoCo averages contact settings per pair -->
    <default class="contact">
      <geom condim="4" friction="1 0.002 0.0001" solref="0.004 1" solimp="0.99 0.999 0.0002 0.5 2"
            margin="0" contype="1" conaffinity="1"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="64" height="64" rgb1="0.2 0.2 0.22"
             rgb2="0.25 0.25 0.27"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
    <material name="board" rgba="0.93 0.93 0.90 1"/>
    <material name="peg" rgba="0.95 0.75 0.2 1"/>
    <material name="rubber" rgba="0.85 0.15 0.15 1"/>
    <material name="box" rgba="0.1 0.1 0.1 0.35"/>
  </asset>

  <worldbody>
    <light name="box_light" pos="0 -0.02 0.11" dir="0 0.2 -1" diffuse="0.7 0.7 0.7" castshadow="false"/>
    <geom name="floor" class="visual" type="plane" pos="0 0 -0.45" size="1.5 1.5 0.25" material="floor"/>
    <geom name="table" class="visual" type="box" pos="0 0 -0.23" size="0.22 0.16 0.22" rgba="0.35 0.3 0.25 1"/>
    <geom name="board" class="contact" type="box" pos="0 0 -0.005" size="0.09 0.07 0.005" material="board"/>
    <!-- box trainer walls (visual): the endoscope sees the back and side walls -->
    <geom name="wall_back" class="visual" type="box" pos="0 0.13 0.06" size="0.2 0.003 0.07" rgba="0.12 0.12 0.13 1"/>
    <geom name="wall_left" class="visual" type="box" pos="-0.2 0 0.06" size="0.003 0.13 0.07" rgba="0.12 0.12 0.13 1"/>
    <geom name="wall_right" class="visual" type="box" pos="0.2 0 0.06" size="0.003 0.13 0.07" rgba="0.12 0.12 0.13 1"/>
    <geom name="cover" class="visual" type="box" pos="0 -0.02 0.13" size="0.2 0.15 0.002" material="box" group="2"/>
  </worldbody>
</mujoco>
