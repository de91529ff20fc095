<!-- The dVRK Patient Side Manipulator (PSM) with a large needle driver: one arm, unprefixed names.

     sufia/sim/psm.py loads this file with mujoco.MjSpec, colours the geoms of the classes
     `instrument`, `instrument_joint` and `jaw` from sufia/sim/palette.py and sets the base body's
     pose from the arm's mount; sufia/sim/scene.py attaches one copy per arm with the prefix
     "PSM1_" / "PSM2_" (PSM1_base, PSM1_psm_yaw_joint, PSM1_jaw1_geom, PSM1_tip, ...).
     Kinematics (psm.py's docstring, DESIGN.md): yaw and pitch axes meet at the remote centre of
     motion (the base origin), insertion slides along -z, the wrist-pitch axis sits 0.0156 m
     beyond the RCM at zero insertion, wrist yaw 0.0091 m beyond wrist pitch, the tool tip
     0.0102 m beyond wrist yaw; psm.py reads these offsets, the joint ranges and the jaw size back
     from this file. Only the jaws collide (class `collision`); the rest of the arm is `visual`.
     The main default's geom solref is the scene's (scene.xml). -->
<mujoco model="psm">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <geom solref="0.004 1"/>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
      <default class="instrument"/>
      <default class="instrument_joint"/>
    </default>
    <default class="collision">
      <geom type="box" size="0.0007 0.0016 0.0051" contype="2" conaffinity="0" condim="4" friction="1 0.01 0.001"
            mass="0.002" group="1"/>
      <default class="jaw"/>
    </default>
  </default>
  <worldbody>
    <body name="base" gravcomp="1">
      <site name="rcm" size="0.002" rgba="1 1 0 0.5" group="4"/>
      <geom name="cannula" class="instrument_joint" type="cylinder" size="0.0055 0.012" pos="0 0 0.012" mass="0.05"/>
      <body name="yaw_link" gravcomp="1">
        <joint name="psm_yaw_joint" type="hinge" axis="1 0 0" range="-1.588 1.588" limited="true" armature="0.01"/>
        <geom class="instrument_joint" type="sphere" size="0.003" mass="0.05"/>
        <body name="pitch_link" gravcomp="1">
          <joint name="psm_pitch_end_joint" type="hinge" axis="0 1 0" range="-0.925 0.925" limited="true" armature="0.01"/>
          <geom class="instrument_joint" type="sphere" size="0.003" mass="0.05"/>
          <body name="insertion_link" gravcomp="1">
            <joint name="psm_main_insertion_joint" type="slide" axis="0 0 -1" range="0 0.24" limited="true" armature="0.5"/>
            <geom class="instrument" type="box" size="0.012 0.012 0.025" pos="0 0 0.23" mass="0.1"/>
            <body name="tool_roll_link" pos="0 0 0.0156" gravcomp="1">
              <joint name="psm_tool_roll_joint" type="hinge" axis="0 0 1" range="-4.538 4.538" limited="true" armature="0.001"/>
              <geom name="shaft" class="instrument" type="cylinder" fromto="0 0 0.003 0 0 0.2" size="0.0042" mass="0.05"/>
              <body name="wrist_pitch_link" gravcomp="1">
                <joint name="psm_tool_pitch_joint" type="hinge" axis="1 0 0" range="-1.396 1.396" limited="true" armature="0.001"/>
                <geom class="instrument_joint" type="capsule" fromto="0 0 0 0 0 -0.0091" size="0.0024" mass="0.003"/>
                <geom class="instrument" type="cylinder" fromto="-0.003 0 0 0.003 0 0" size="0.0026" mass="0.001"/>
                <body name="wrist_yaw_link" pos="0 0 -0.0091" gravcomp="1">
                  <joint name="psm_tool_yaw_joint" type="hinge" axis="0 1 0" range="-1.396 1.396" limited="true" armature="0.001"/>
                  <geom class="instrument" type="cylinder" fromto="0 -0.0022 0 0 0.0022 0" size="0.0018" mass="0.001"/>
                  <site name="tip" pos="0 0 -0.0102" quat="0 1 0 0" size="0.0008" rgba="0 1 0 1" group="4"/>
                  <body name="jaw1" gravcomp="1">
                    <joint name="psm_tool_gripper1_joint" type="hinge" axis="0 -1 0" range="-0.349 0.698" limited="true" armature="0.0001"/>
                    <geom name="jaw1_geom" class="jaw" pos="0.0008 0 -0.0051"/>
                  </body>
                  <body name="jaw2" gravcomp="1">
                    <joint name="psm_tool_gripper2_joint" type="hinge" axis="0 1 0" range="-0.349 0.698" limited="true" armature="0.0001"/>
                    <geom name="jaw2_geom" class="jaw" pos="-0.0008 0 -0.0051"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="jaw1" body2="jaw2"/>
  </contact>
  <actuator>
    <position name="psm_yaw_joint_act" joint="psm_yaw_joint" kp="100" kv="2" ctrlrange="-1.588 1.588" ctrllimited="true"/>
    <position name="psm_pitch_end_joint_act" joint="psm_pitch_end_joint" kp="100" kv="2" ctrlrange="-0.925 0.925" ctrllimited="true"/>
    <position name="psm_main_insertion_joint_act" joint="psm_main_insertion_joint" kp="5000" kv="100" ctrlrange="0 0.24" ctrllimited="true"/>
    <position name="psm_tool_roll_joint_act" joint="psm_tool_roll_joint" kp="10" kv="0.2" ctrlrange="-4.538 4.538" ctrllimited="true"/>
    <position name="psm_tool_pitch_joint_act" joint="psm_tool_pitch_joint" kp="10" kv="0.2" ctrlrange="-1.396 1.396" ctrllimited="true"/>
    <position name="psm_tool_yaw_joint_act" joint="psm_tool_yaw_joint" kp="10" kv="0.2" ctrlrange="-1.396 1.396" ctrllimited="true"/>
    <position name="psm_tool_gripper1_joint_act" joint="psm_tool_gripper1_joint" kp="0.05" kv="0.0045" ctrlrange="-0.349 0.698" ctrllimited="true"/>
    <position name="psm_tool_gripper2_joint_act" joint="psm_tool_gripper2_joint" kp="0.05" kv="0.0045" ctrlrange="-0.349 0.698" ctrllimited="true"/>
  </actuator>
</mujoco>
