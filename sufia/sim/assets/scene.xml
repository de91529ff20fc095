<!-- The dVRK workspace without arms or task objects: options, offscreen rendering settings,
     lights, the endoscope camera, the table and the tissue pad. sufia/sim/scene.py loads it with
     mujoco.MjSpec, sets the parameters it owns (time step, image size, camera pose, pad size,
     palette colours) and attaches the arms (psm.xml) and the task's objects. World frame: z up,
     the table surface at z = 0, metres. -->
<mujoco model="sufia_dvrk_workspace">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual>
    <global offwidth="512" offheight="512"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.3 0.3 0.3" specular="0.1 0.1 0.1"/>
    <map znear="0.01" zfar="20"/>
  </visual>
  <default>
    <geom solref="0.004 1"/>
  </default>
  <worldbody>
    <light name="top" pos="0 0 0.6" dir="0 0 -1" directional="true" castshadow="false" diffuse="0.45 0.45 0.45" specular="0.2 0.2 0.2"/>
    <light name="side" pos="0.3 -0.3 0.5" dir="-0.5 0.5 -0.8" castshadow="false" diffuse="0.15 0.15 0.15"/>
    <camera name="endoscope" pos="0 -0.09 0.21" xyaxes="1 0 0 0 0.21 0.09" fovy="45"/>
    <body name="table">
      <geom name="table_top" type="box" size="0.35 0.3 0.02" pos="0 0 -0.02" contype="1" conaffinity="3"/>
    </body>
    <body name="tissue_pad">
      <geom name="tissue_pad_geom" type="box" size="0.075 0.055 0.002" pos="0 0 0.002" contype="1" conaffinity="1" friction="0.8 0.01 0.001"/>
    </body>
  </worldbody>
</mujoco>
