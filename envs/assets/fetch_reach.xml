<!-- 2D FetchReach: a kinematic (mocap) gripper over a table; the goal is a visual-only marker.
     World frame: table top at z = 0, the gripper starts above (0, 0). Units: metres. -->
<mujoco model="fetch_reach">
  <option timestep="0.005"/>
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
    <camera name="top" pos="0.05 -0.12 0.75" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <geom name="table" type="plane" size="0.4 0.4 0.01" pos="0.05 -0.15 0" material="table"
          contype="1" conaffinity="1"/>
    <body name="gripper" mocap="true" pos="0 0 0.02">
      <!-- the fingertip; contype 2 / conaffinity 2 touches only the block (never the table) -->
      <geom name="gripper" type="sphere" size="0.02" rgba="0.2 0.2 0.8 1" contype="2" conaffinity="2"/>
      <geom name="wrist" type="capsule" fromto="0 0 0.02 0 0 0.12" size="0.01" rgba="0.3 0.3 0.3 1"
            contype="0" conaffinity="0"/>
    </body>
    <body name="goal" mocap="true" pos="0.15 -0.15 0.001">
      <geom name="goal" type="cylinder" size="0.02 0.001" rgba="0.9 0.1 0.1 0.7" contype="0"
            conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>
