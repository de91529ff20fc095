"""The dVRK Patient Side Manipulator (PSM) with a large needle driver: sufia/sim/assets/psm.xml.

The asset describes one arm with unprefixed names. :func:`psm_spec` loads it with
``mujoco.MjSpec``, colours it from the palette and sets the base pose of a mount; the scene
attaches one copy per arm with the arm's name as prefix (``PSM1_base``, ``PSM1_psm_yaw_joint``,
``PSM1_jaw1_geom``...). The joint ranges, link offsets and jaw size below are read back from the
asset, which is their one source.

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
as the dVRK's controller does). Only the jaws collide (class ``collision``, with objects and the
table); the rest of the arm is ``visual``, as in SurRoL, so the instruments never snag on each other.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from sufia.sim.palette import rgba_values
from sufia.sim.spec_values import stable

PSM_XML = Path(__file__).parent / "assets" / "psm.xml"
_ASSET = mujoco.MjSpec.from_file(str(PSM_XML))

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
ARM_LIMITS = np.array([_ASSET.joint(name).range for name in ARM_JOINTS], dtype=float)
# Jaw opening angle (the dVRK's jaw/measured_js): each jaw turns by half of it.
JAW_LIMITS = tuple(float(2 * v) for v in _ASSET.joint(JAW_JOINTS[0]).range)
JAW_OPEN = 0.8  # commanded opening for open_jaw(), radians
JAW_CLOSED = -0.3  # commanded angle for close_jaw(): squeezes whatever is between the jaws

WRIST_PITCH_FROM_RCM = -float(_ASSET.body("tool_roll_link").pos[2])  # wrist-pitch axis beyond the RCM at zero insertion
WRIST_PITCH_TO_YAW = -float(_ASSET.body("wrist_yaw_link").pos[2])
WRIST_YAW_TO_TIP = -float(_ASSET.site("tip").pos[2])

# Each jaw of the large needle driver (class "collision"): half thickness, half width, half length.
JAW_HALF_THICKNESS, JAW_HALF_WIDTH, JAW_HALF_LENGTH = (float(v) for v in _ASSET.find_default("collision").geom.size)

# Geom class -> palette colour.
_CLASS_COLOURS = {"instrument": "instrument", "instrument_joint": "instrument_joint", "jaw": "instrument_joint"}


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


def psm_spec(mount: ArmMount) -> mujoco.MjSpec:
    """The asset for one arm: coloured from the palette, its base at the mount's RCM, aimed at its aim point."""
    spec = mujoco.MjSpec.from_file(str(PSM_XML))
    for geom in spec.geoms:
        colour = _CLASS_COLOURS.get(geom.classname.name)
        if colour is not None:
            geom.rgba = rgba_values(colour)
    base = spec.body("base")
    base.pos = stable(mount.rcm)
    base.quat = stable(mount.base_quaternion())
    return spec


@functools.cache  # every arm-state record names its joints (50 Hz per arm)
def joint_names(arm: str) -> tuple[str, ...]:
    return tuple(f"{arm}_{name}" for name in ARM_JOINTS)


@functools.cache
def jaw_joint_names(arm: str) -> tuple[str, ...]:
    return tuple(f"{arm}_{name}" for name in JAW_JOINTS)


def tool_body(arm: str) -> str:
    """The body the jaws hang from; grasp welds attach objects to it."""
    return f"{arm}_wrist_yaw_link"


def jaw_bodies(arm: str) -> tuple[str, str]:
    return (f"{arm}_jaw1", f"{arm}_jaw2")


def tip_site(arm: str) -> str:
    return f"{arm}_tip"
