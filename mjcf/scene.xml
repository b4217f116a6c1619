<!-- Scene of the BWS device: floor, treadmill, lights and named cameras around mjcf/bws.xml. -->
<mujoco model="bws_scene">
  <include file="bws.xml"/>

  <statistic center="0.55 0 1.6" extent="1.8"/>
  <visual>
    <headlight diffuse="0.5 0.5 0.5" ambient="0.25 0.25 0.25" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <quality shadowsize="4096"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.45 0.60 0.80" rgb2="0.05 0.08 0.12" width="512" height="512"/>
    <texture name="floor_checker" type="2d" builtin="checker" rgb1="0.30 0.33 0.36" rgb2="0.22 0.24 0.27" width="512" height="512" mark="edge" markrgb="0.5 0.5 0.5"/>
    <material name="floor_mat" texture="floor_checker" texrepeat="6 6" reflectance="0.1"/>
    <material name="treadmill_belt" rgba="0.08 0.08 0.08 1"/>
    <material name="treadmill_frame" rgba="0.6 0.6 0.62 1"/>
  </asset>

  <worldbody>
    <light name="key_light" pos="1.5 -2.0 4.0" dir="-0.3 0.5 -1" directional="true" diffuse="0.7 0.7 0.7" castshadow="true"/>
    <light name="fill_light" pos="-1.5 2.0 3.5" dir="0.3 -0.5 -1" directional="true" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="floor" type="plane" size="4 4 0.05" material="floor_mat" contype="0" conaffinity="0"/>
    <geom name="treadmill" type="box" pos="-0.04 0 0.06" size="0.75 0.30 0.06" material="treadmill_frame" contype="0" conaffinity="0"/>
    <geom name="treadmill_belt" type="box" pos="-0.04 0 0.125" size="0.70 0.25 0.005" material="treadmill_belt" contype="0" conaffinity="0"/>
    <!-- Side view along -y: rails, trolleys, springs and the rope path in one picture. -->
    <camera name="side" pos="0.55 -3.3 1.3" xyaxes="1 0 0 0 0.052 0.999"/>
    <!-- Front view along +x: rope going down to the harness, trolleys behind. -->
    <camera name="front" pos="-2.8 0 1.8" xyaxes="0 -1 0 0.15 0 1"/>
    <!-- Close-up of the drive: rotor, screw, trolley 1, springs, trolley 2. -->
    <camera name="drive" pos="0.85 -0.9 2.45" xyaxes="1 0 0 0 0.3 1"/>
    <!-- Overview from a corner. -->
    <camera name="overview" pos="-1.6 -2.6 2.5" xyaxes="0.771 -0.637 0 0.181 0.219 0.959"/>
  </worldbody>
</mujoco>
