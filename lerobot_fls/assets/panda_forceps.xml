<!--
  One Franka Panda arm holding a Maryland dissector through a hand adapter.

  Kinematics: Franka's published link frames (the same offsets and joint limits as franka_ros and
  MuJoCo Menagerie's franka_emika_panda), written here with primitive geoms: only the forceps is
  seen by the endoscope, so the links are capsules. Masses and centres of mass follow the published
  values; inertias are those of the capsules. All arm bodies are gravity compensated.

  Forceps frame (body "forceps", on the flange): z along the shaft towards the tip, x the jaw closing
  axis. The roll of the forceps about its shaft is fixed to the hand, as in the paper.
  Frames used by the port IK are empty bodies: "tip" (the jaw tips, on the shaft axis).
  The scene attaches this file twice, with the prefixes "left/" and "right/".
-->
<mujoco model="panda_forceps">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="panda">
      <joint armature="0.1" damping="0"/>
      <geom type="capsule" size="0.045" rgba="0.92 0.92 0.95 1" contype="0" conaffinity="0" group="1"/>
      <default class="link_collision">
        <geom contype="2" conaffinity="2"/>
      </default>
    </default>
    <default class="forceps">
      <geom contype="0" conaffinity="0" rgba="0.25 0.25 0.28 1"/>
      <default class="jaw">
        <joint type="slide" axis="1 0 0" armature="0.01" damping="0" range="-0.0012 0.0045"/>
        <geom type="box" size="0.0006 0.0015 0.0075" rgba="0.75 0.75 0.8 1" contype="1" conaffinity="1"
              condim="4" friction="1 0.002 0.0001" solref="0.004 1" solimp="0.99 0.999 0.0002 0.5 2"
              margin="0" mass="0.002"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="link0" childclass="panda" gravcomp="1">
      <inertial pos="-0.041 -0.0001 0.0499" mass="0.63" diaginertia="0.0032 0.0032 0.0032"/>
      <geom class="link_collision" fromto="0 0 0 0 0 0.20" size="0.06"/>
      <body name="link1" pos="0 0 0.333" gravcomp="1">
        <inertial pos="0.0039 0.0021 -0.0476" mass="4.97" diaginertia="0.703 0.706 0.0091"/>
        <joint name="joint1" axis="0 0 1" range="-2.8973 2.8973"/>
        <geom class="link_collision" fromto="0 0 -0.18 0 0 0" size="0.06"/>
        <body name="link2" quat="1 -1 0 0" gravcomp="1">
          <inertial pos="-0.0031 -0.0287 0.0034" mass="0.647" diaginertia="0.0080 0.0028 0.0080"/>
          <joint name="joint2" axis="0 0 1" range="-1.7628 1.7628"/>
          <geom class="link_collision" fromto="0 0 0 0 -0.24 0" size="0.06"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0" gravcomp="1">
            <inertial pos="0.0275 0.0393 -0.0665" mass="3.23" diaginertia="0.037 0.036 0.011"/>
            <joint name="joint3" axis="0 0 1" range="-2.8973 2.8973"/>
            <geom class="link_collision" fromto="0 0 -0.12 0.0825 0 0" size="0.055"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0" gravcomp="1">
              <inertial pos="-0.0532 0.1044 0.0274" mass="3.59" diaginertia="0.026 0.020 0.028"/>
              <joint name="joint4" axis="0 0 1" range="-3.0718 -0.0698"/>
              <geom class="link_collision" fromto="0 0 0 -0.0825 0.25 0" size="0.055"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0" gravcomp="1">
                <inertial pos="-0.0120 0.0410 -0.0380" mass="1.23" diaginertia="0.036 0.029 0.0086"/>
                <joint name="joint5" axis="0 0 1" range="-2.8973 2.8973"/>
                <geom class="link_collision" fromto="0 0.05 -0.22 0 0.05 -0.05" size="0.05"/>
                <body name="link6" quat="1 1 0 0" gravcomp="1">
                  <inertial pos="0.0601 -0.0141 -0.0105" mass="1.67" diaginertia="0.0020 0.0043 0.0054"/>
                  <joint name="joint6" axis="0 0 1" range="-0.0175 3.7525"/>
                  <geom class="link_collision" fromto="0 0 0 0.088 0 0" size="0.05"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0" gravcomp="1">
                    <inertial pos="0.0104 0.0042 0.0611" mass="0.735" diaginertia="0.0125 0.0100 0.0048"/>
                    <joint name="joint7" axis="0 0 1" range="-2.8973 2.8973"/>
                    <geom class="link_collision" fromto="0 0 -0.02 0 0 0.09" size="0.045"/>
                    <!-- flange; the forceps roll matches the Franka hand mounting (-45 deg about z) -->
                    <body name="forceps" childclass="forceps" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834"
                          gravcomp="1">
                      <inertial pos="0 0 0.12" mass="0.30" diaginertia="0.004 0.004 0.0002"/>
                      <geom name="adapter" type="cylinder" fromto="0 0 0 0 0 0.05" size="0.02"/>
                      <geom name="shaft" type="cylinder" fromto="0 0 0.05 0 0 0.38" size="0.0025"/>
                      <body name="jaw_a" pos="0 0 0.3875" gravcomp="1">
                        <joint name="jaw_a" class="jaw"/>
                        <geom name="jaw_a" class="jaw" pos="0.0006 0 0"/>
                      </body>
                      <body name="jaw_b" pos="0 0 0.3875" quat="0 0 0 1" gravcomp="1">
                        <joint name="jaw_b" class="jaw"/>
                        <geom name="jaw_b" class="jaw" pos="0.0006 0 0"/>
                      </body>
                      <body name="tip" pos="0 0 0.395"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
