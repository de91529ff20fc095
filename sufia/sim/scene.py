"""The dVRK workspace scene as one self-contained MJCF string: table, tissue pad, lights, the
endoscope camera, one or two PSMs, and the task's objects.

World frame: z up, the table surface at z = 0, metres. The tissue pad is centred on the origin
with its top at ``PAD_TOP``. PSM1 is the right arm (+x, on the right of the endoscope image),
PSM2 the left one (-x). Their RCMs sit ``RCM_HEIGHT`` above the table, ``RCM_OFFSET_X`` to the
side, so every point within about +/-50 mm of the pad centre is reachable with the gripper
pointing down.

Collision groups (contype / conaffinity bits): bit 1 = scene and objects, bit 2 = jaws. Objects
use conaffinity 3 so both the scene and the jaws touch them; the table too (jaws stop on it); the
tissue pad only touches objects (it is a soft phantom, jaw tips may sink into it by a millimetre).
Task objects should use ``contype="1" conaffinity="3"`` (``OBJECT_COLLISION``).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from sufia.sim.palette import rgba
from sufia.sim.psm import ArmMount, psm_actuator_xml, psm_body_xml, psm_contact_xml

TIMESTEP = 0.001
PAD_TOP = 0.004
PAD_HALF_SIZE = (0.075, 0.055)
RCM_HEIGHT = 0.15
RCM_OFFSET_X = 0.10
CAMERA_NAME = "endoscope"
IMAGE_SIZE = 512
CAMERA_FOVY = 45.0
CAMERA_POS = (0.0, -0.09, 0.21)
OBJECT_COLLISION = 'contype="1" conaffinity="3"'

SECTIONS = ("default", "asset", "worldbody", "contact", "equality", "tendon", "actuator", "sensor")


@dataclass(frozen=True)
class SceneObject:
    """A thing in the scene with its own segmentation instance.

    ``body`` is the top body of the object; every geom in its subtree belongs to the object.
    ``flexes`` names flex objects (deformables) that belong to it too. ``graspable`` objects get
    a (deactivated) weld to each arm's tool body, engaged by the grasp logic.
    """

    name: str
    label: str
    body: str | None = None
    flexes: tuple[str, ...] = ()
    graspable: bool = False


@dataclass(frozen=True)
class Scene:
    mjcf: str
    arms: tuple[str, ...]
    objects: tuple[SceneObject, ...]

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.mjcf.encode()).hexdigest()


def default_mounts(arms: Sequence[str]) -> tuple[ArmMount, ...]:
    """PSM1 on the right (+x), PSM2 on the left (-x), both aimed at the pad centre."""
    sides = {"PSM1": 1.0, "PSM2": -1.0}
    mounts = []
    for arm in arms:
        if arm not in sides:
            raise ValueError(f"unknown arm {arm!r}; valid: PSM1, PSM2")
        side = sides[arm]
        mounts.append(ArmMount(arm, (side * RCM_OFFSET_X, 0.0, RCM_HEIGHT), (0.0, 0.0, PAD_TOP)))
    return tuple(mounts)


def weld_name(arm: str, obj: str) -> str:
    return f"grasp_{arm}_{obj}"


def build_scene(
    arms: Sequence[str],
    objects: Sequence[SceneObject] = (),
    sections: Mapping[str, str] | None = None,
    mounts: Sequence[ArmMount] | None = None,
) -> Scene:
    """Compose the scene. ``sections`` holds the task objects' MJCF children per top-level
    section ("worldbody", "asset", "equality", ...), e.g. ``MjcfPiece.sections``."""
    sections = dict(sections or {})
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        raise ValueError(f"unknown MJCF section(s) {sorted(unknown)}; valid: {', '.join(SECTIONS)}")
    mounts = tuple(mounts) if mounts is not None else default_mounts(arms)
    arms = tuple(m.arm for m in mounts)
    base_objects = (
        SceneObject("table", "table", body="table"),
        SceneObject("tissue_pad", "tissue_pad", body="tissue_pad"),
    )
    arm_objects = tuple(SceneObject(arm, arm, body=f"{arm}_base") for arm in arms)
    all_objects = base_objects + arm_objects + tuple(objects)
    names = [o.name for o in all_objects]
    if len(set(names)) != len(names):
        raise ValueError(f"scene object names must be unique: {names}")

    for o in objects:
        if o.graspable and o.body is None:
            raise ValueError(f"graspable scene object {o.name!r} needs a body to weld to")
    welds = "\n".join(
        f'<weld name="{weld_name(arm, o.name)}" body1="{o.body}" body2="{arm}_wrist_yaw_link" active="false" solref="0.004 1"/>'
        for o in objects
        if o.graspable
        for arm in arms
    )
    cam_x, cam_y, cam_z = CAMERA_POS
    mjcf = f"""<mujoco model="sufia_dvrk_workspace">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual>
    <global offwidth="{IMAGE_SIZE}" offheight="{IMAGE_SIZE}"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.3 0.3 0.3" specular="0.1 0.1 0.1"/>
    <map znear="0.01" zfar="20"/>
  </visual>
  <default>
    <geom solref="0.004 1"/>
    {sections.get("default", "")}
  </default>
  <asset>
    {sections.get("asset", "")}
  </asset>
  <worldbody>
    <light name="top" pos="0 0 0.6" dir="0 0 -1" directional="true" castshadow="false" diffuse="0.45 0.45 0.45" specular="0.2 0.2 0.2"/>
    <light name="side" pos="0.3 -0.3 0.5" dir="-0.5 0.5 -0.8" castshadow="false" diffuse="0.15 0.15 0.15"/>
    <camera name="{CAMERA_NAME}" pos="{cam_x:g} {cam_y:g} {cam_z:g}" xyaxes="1 0 0 0 {cam_z:g} {-cam_y:g}" fovy="{CAMERA_FOVY:g}"/>
    <body name="table">
      <geom name="table_top" type="box" size="0.35 0.3 0.02" pos="0 0 -0.02" rgba="{rgba("table")}" contype="1" conaffinity="3"/>
    </body>
    <body name="tissue_pad">
      <geom name="tissue_pad_geom" type="box" size="{PAD_HALF_SIZE[0]:g} {PAD_HALF_SIZE[1]:g} {PAD_TOP / 2:g}" pos="0 0 {PAD_TOP / 2:g}"
            rgba="{rgba("tissue_pad")}" contype="1" conaffinity="1" friction="0.8 0.01 0.001"/>
    </body>
    {"".join(psm_body_xml(m) for m in mounts)}
    {sections.get("worldbody", "")}
  </worldbody>
  <contact>
    {"".join(psm_contact_xml(a) for a in arms)}
    {sections.get("contact", "")}
  </contact>
  <equality>
    {welds}
    {sections.get("equality", "")}
  </equality>
  <tendon>
    {sections.get("tendon", "")}
  </tendon>
  <actuator>
    {"".join(psm_actuator_xml(a) for a in arms)}
    {sections.get("actuator", "")}
  </actuator>
  <sensor>
    {sections.get("sensor", "")}
  </sensor>
</mujoco>
"""
    return Scene(mjcf=mjcf, arms=arms, objects=all_objects)
