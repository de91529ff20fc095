"""The dVRK Patient Side Manipulator (PSM) with a large needle driver, as an MJCF fragment.

Kinematic structure (dVRK PSM.json / SurRoL psm.urdf, see DESIGN.md):

- outer yaw and pitch revolute joints whose axes both pass through the remote centre of motion
  (RCM); this is kinematically exact for the dVRK's parallelogram, which only exists to keep the
  instrument pivoting about the RCM;
- insertion, prismatic along the shaft, 0 .. 0.24 m; the wrist-pitch axis sits
  ``insertion - 0.0156`` m beyond the RCM (DH: insertion offset -0.4318, roll d = 0.4162);
- tool roll about the shaft; wrist pitch; wrist yaw 0.0091 m beyond wrist pitch; two jaws rotating
  about the wrist-yaw axis; the tool tip is 0.0102 m beyond the wrist-yaw axis.

Frames: the base frame sits at the RCM with its -z axis pointing from the RCM towards the
workspace centre, so the zero pose aims the shaft at the workspace and the yaw/pitch limits are
used symmetrically. In every tool body the shaft points along local -z and the jaws close along
local x. The tool-tip site ``<arm>_tip`` has z along the approach direction (out of the jaws) and
x along the jaw closing direction, so "pointing down with yaw psi" is the site frame
x = (cos psi, sin psi, 0), z = (0, 0, -1) (the grasp-yaw convention of sufia.perception).

Joints are driven by position actuators; every body has ``gravcomp="1"`` (gravity compensated,
as the dVRK's controller does). Only the jaws collide (with objects and the table); the rest of
the arm is visual, as in SurRoL, so the instruments never snag on each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sufia.sim.palette import rgba

# SurRoL / ORBIT-Surgical joint names, prefixed per arm ("PSM1_psm_yaw_joint", ...).
ARM_JOINTS = (
    "psm_yaw_joint",
    "psm_pitch_end_joint",
    "psm_main_insertion_joint",
    "psm_tool_roll_joint",
    "psm_tool_pitch_joint",
    "psm_tool_yaw_joint",
)
JAW_JOINTS = ("psm_tool_gripper1_joint", "psm_tool_gripper2_joint")

# dVRK joint limits (radians, metres), in ARM_JOINTS order.
ARM_LIMITS = np.array(
    [
        [-1.588, 1.588],
        [-0.925, 0.925],
        [0.0, 0.24],
        [-4.538, 4.538],
        [-1.396, 1.396],
        [-1.396, 1.396],
    ]
)
# Jaw opening angle (the dVRK's jaw/measured_js): each jaw turns by half of it.
JAW_LIMITS = (-0.698, 1.396)
JAW_OPEN = 0.8  # commanded opening for open_jaw(), radians
JAW_CLOSED = -0.3  # commanded angle for close_jaw(): squeezes whatever is between the jaws

WRIST_PITCH_FROM_RCM = -0.0156  # wrist-pitch axis beyond the RCM at zero insertion (m)
WRIST_PITCH_TO_YAW = 0.0091
WRIST_YAW_TO_TIP = 0.0102

# Large needle driver, sized from the real instrument: 8 mm shaft, ~10 mm jaws.
SHAFT_RADIUS = 0.0042
SHAFT_LENGTH = 0.20  # visible length behind the wrist (the rest is in the cannula and carriage)
JAW_HALF_THICKNESS = 0.0007
JAW_HALF_WIDTH = 0.0016
JAW_HALF_LENGTH = WRIST_YAW_TO_TIP / 2

# Position-actuator gains (kp, kv) and joint armature, in ARM_JOINTS order then jaw. Armature
# keeps the light wrist links stable at a 1 ms step; kv is about critical damping.
_GAINS = {
    "psm_yaw_joint": (100.0, 2.0, 0.01),
    "psm_pitch_end_joint": (100.0, 2.0, 0.01),
    "psm_main_insertion_joint": (5000.0, 100.0, 0.5),
    "psm_tool_roll_joint": (10.0, 0.2, 0.001),
    "psm_tool_pitch_joint": (10.0, 0.2, 0.001),
    "psm_tool_yaw_joint": (10.0, 0.2, 0.001),
    "jaw": (0.05, 0.0045, 0.0001),
}


@dataclass(frozen=True)
class ArmMount:
    """Where an arm's RCM is and which point its zero pose aims the shaft at (world frame)."""

    arm: str
    rcm: tuple[float, float, float]
    aim: tuple[float, float, float]

    def base_quaternion(self) -> np.ndarray:
        rcm, aim = np.asarray(self.rcm, float), np.asarray(self.aim, float)
        z_axis = rcm - aim
        z_axis /= np.linalg.norm(z_axis)
        x_axis = np.cross([0.0, 0.0, 1.0], z_axis)
        if np.linalg.norm(x_axis) < 1e-9:  # aiming straight down
            x_axis = np.array([1.0, 0.0, 0.0])
        x_axis /= np.linalg.norm(x_axis)
        y_axis = np.cross(z_axis, x_axis)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.column_stack([x_axis, y_axis, z_axis]).ravel())
        return quat


def _f(*values: float) -> str:
    # Rounded so the XML text (and so the scene hash) is stable across platforms.
    return " ".join(f"{float(v):.7g}" for v in values)


def joint_names(arm: str) -> tuple[str, ...]:
    return tuple(f"{arm}_{name}" for name in ARM_JOINTS)


def jaw_joint_names(arm: str) -> tuple[str, ...]:
    return tuple(f"{arm}_{name}" for name in JAW_JOINTS)


def tool_body(arm: str) -> str:
    """The body the jaws hang from; grasp welds attach objects to it."""
    return f"{arm}_wrist_yaw_link"


def jaw_bodies(arm: str) -> tuple[str, str]:
    return (f"{arm}_jaw1", f"{arm}_jaw2")


def tip_site(arm: str) -> str:
    return f"{arm}_tip"


def psm_body_xml(mount: ArmMount) -> str:
    """The arm's kinematic tree, to be placed in <worldbody>."""
    a = mount.arm
    limits = dict(zip(ARM_JOINTS, ARM_LIMITS))
    jaw_half = (JAW_LIMITS[0] / 2, JAW_LIMITS[1] / 2)
    inst, joint = rgba("instrument"), rgba("instrument_joint")
    visual = 'contype="0" conaffinity="0" group="1"'
    jaw_geom = (
        f'type="box" size="{_f(JAW_HALF_THICKNESS, JAW_HALF_WIDTH, JAW_HALF_LENGTH)}" '
        f'contype="2" conaffinity="0" condim="4" friction="1 0.01 0.001" mass="0.002" rgba="{joint}" group="1"'
    )

    def j(name: str, kind: str, axis: str) -> str:
        lo, hi = limits[name]
        return f'<joint name="{a}_{name}" type="{kind}" axis="{axis}" range="{_f(lo, hi)}" limited="true" armature="{_GAINS[name][2]:g}"/>'

    jaw_arm = _GAINS["jaw"][2]
    return f"""
<body name="{a}_base" pos="{_f(*mount.rcm)}" quat="{_f(*mount.base_quaternion())}" gravcomp="1">
  <site name="{a}_rcm" size="0.002" rgba="1 1 0 0.5" group="4"/>
  <geom name="{a}_cannula" type="cylinder" size="0.0055 0.012" pos="0 0 0.012" rgba="{joint}" {visual} mass="0.05"/>
  <body name="{a}_yaw_link" gravcomp="1">
    {j("psm_yaw_joint", "hinge", "1 0 0")}
    <geom type="sphere" size="0.003" rgba="{joint}" {visual} mass="0.05"/>
    <body name="{a}_pitch_link" gravcomp="1">
      {j("psm_pitch_end_joint", "hinge", "0 1 0")}
      <geom type="sphere" size="0.003" rgba="{joint}" {visual} mass="0.05"/>
      <body name="{a}_insertion_link" gravcomp="1">
        {j("psm_main_insertion_joint", "slide", "0 0 -1")}
        <geom type="box" size="0.012 0.012 0.025" pos="0 0 {_f(SHAFT_LENGTH + 0.03)}" rgba="{inst}" {visual} mass="0.1"/>
        <body name="{a}_tool_roll_link" pos="0 0 {_f(-WRIST_PITCH_FROM_RCM)}" gravcomp="1">
          {j("psm_tool_roll_joint", "hinge", "0 0 1")}
          <geom name="{a}_shaft" type="cylinder" fromto="0 0 0.003 0 0 {_f(SHAFT_LENGTH)}" size="{SHAFT_RADIUS}" rgba="{inst}" {visual} mass="0.05"/>
          <body name="{a}_wrist_pitch_link" gravcomp="1">
            {j("psm_tool_pitch_joint", "hinge", "1 0 0")}
            <geom type="capsule" fromto="0 0 0 0 0 {_f(-WRIST_PITCH_TO_YAW)}" size="0.0024" rgba="{joint}" {visual} mass="0.003"/>
            <geom type="cylinder" fromto="-0.003 0 0 0.003 0 0" size="0.0026" rgba="{inst}" {visual} mass="0.001"/>
            <body name="{a}_wrist_yaw_link" pos="0 0 {_f(-WRIST_PITCH_TO_YAW)}" gravcomp="1">
              {j("psm_tool_yaw_joint", "hinge", "0 1 0")}
              <geom type="cylinder" fromto="0 -0.0022 0 0 0.0022 0" size="0.0018" rgba="{inst}" {visual} mass="0.001"/>
              <site name="{a}_tip" pos="0 0 {_f(-WRIST_YAW_TO_TIP)}" quat="0 1 0 0" size="0.0008" rgba="0 1 0 1" group="4"/>
              <body name="{a}_jaw1" gravcomp="1">
                <joint name="{a}_{JAW_JOINTS[0]}" type="hinge" axis="0 -1 0" range="{_f(*jaw_half)}" limited="true" armature="{jaw_arm:g}"/>
                <geom name="{a}_jaw1_geom" pos="{_f(JAW_HALF_THICKNESS + 0.0001, 0, -JAW_HALF_LENGTH)}" {jaw_geom}/>
              </body>
              <body name="{a}_jaw2" gravcomp="1">
                <joint name="{a}_{JAW_JOINTS[1]}" type="hinge" axis="0 1 0" range="{_f(*jaw_half)}" limited="true" armature="{jaw_arm:g}"/>
                <geom name="{a}_jaw2_geom" pos="{_f(-JAW_HALF_THICKNESS - 0.0001, 0, -JAW_HALF_LENGTH)}" {jaw_geom}/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </body>
</body>"""


def psm_actuator_xml(arm: str) -> str:
    """Position actuators, one per joint, named like the joints with an ``_act`` suffix."""
    lines = []
    for name in ARM_JOINTS:
        kp, kv, _ = _GAINS[name]
        lo, hi = ARM_LIMITS[ARM_JOINTS.index(name)]
        lines.append(
            f'<position name="{arm}_{name}_act" joint="{arm}_{name}" kp="{kp:g}" kv="{kv:g}" ctrlrange="{_f(lo, hi)}" ctrllimited="true"/>'
        )
    kp, kv, _ = _GAINS["jaw"]
    for name in JAW_JOINTS:
        lines.append(
            f'<position name="{arm}_{name}_act" joint="{arm}_{name}" kp="{kp:g}" kv="{kv:g}" '
            f'ctrlrange="{_f(JAW_LIMITS[0] / 2, JAW_LIMITS[1] / 2)}" ctrllimited="true"/>'
        )
    return "\n".join(lines)


def psm_contact_xml(arm: str) -> str:
    jaw1, jaw2 = jaw_bodies(arm)
    return f'<exclude body1="{jaw1}" body2="{jaw2}"/>'
