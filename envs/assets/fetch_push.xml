<!-- 2D FetchPush: a kinematic (mocap) gripper pushes a free 5 cm block over a table to a visual-only
     goal marker. World frame: table top at z = 0, the gripper starts above (0, 0). Units: metres.
     Contacts (all supported by MJX): gripper sphere - block box, block box - table plane; the
     gripper never touches the table (contype / conaffinity bits 2 vs 1). Friction 0.5: a block
     sliding at the gripper's top speed (0.8 m/s) stops within ~6.5 cm, so the push expert
     brakes gently (envs/fetch.py, PUSH_GAIN). -->
<mujoco model="fetch_push">
  <!-- 8 substeps of 5 ms per env step (set in envs/fetch.py); few solver iterations keep a step cheap -->
  <option timestep="0.005" iterations="4" ls_iterations="6"/>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.55 0.45 0.35" rgb2="0.5 0.4 0.3"
             width="256" height="256"/>
    <material name="table" texture="grid" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light pos="0 -0.15 1.5" dir="0 0 -1" directional="true"/>
    <camera name="top" pos="0.0 -0.17 0.75" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <geom name="table" type="plane" size="0.4 0.4 0.01" pos="0 -0.15 0" material="table"
          friction="0.5 0.005 0.0001" contype="1" conaffinity="1"/>
    <!-- The gripper is kinematic: envs/fetch.py overwrites its slide joints' qpos and qvel every
         substep. Not a mocap body: MuJoCo gives mocap bodies zero velocity, so contact damping
         would read a pushed block as separating at the gripper's speed and let it sink ~3 cm in. -->
    <body name="gripper" pos="0 0 0.02">
      <joint name="gripper_x" type="slide" axis="1 0 0"/>
      <joint name="gripper_y" type="slide" axis="0 1 0"/>
      <geom mass="10" name="gripper" type="sphere" size="0.02" rgba="0.2 0.2 0.8 1" friction="0.2 0.005 0.0001"
            contype="2" conaffinity="2"/>
      <geom name="wrist" type="capsule" fromto="0 0 0.02 0 0 0.12" size="0.01" rgba="0.3 0.3 0.3 1"
            contype="0" conaffinity="0"/>
    </body>
    <body name="block" pos="0 -0.1 0.025">
      <!-- the block's free joint comes after the gripper's joints: block qpos[2:9], qvel[2:8] -->
      <freejoint name="block"/>
      <geom name="block" type="box" size="0.025 0.025 0.025" mass="0.2" rgba="0.9 0.7 0.1 1"
            friction="0.5 0.005 0.0001" contype="3" conaffinity="3"/>
    </body>
    <body name="goal" mocap="true" pos="0 -0.3 0.001">
      <geom name="goal" type="cylinder" size="0.025 0.001" rgba="0.9 0.1 0.1 0.7" contype="0"
            conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>
