"""The dVRK workspace scene: sufia/sim/assets/scene.xml (table, tissue pad, lights, the endoscope
camera), one or two PSMs attached from sufia/sim/assets/psm.xml, and the task's objects, composed
with ``mujoco.MjSpec``.

World frame: z up, the table surface at z = 0, metres. The tissue pad is centred on the origin
with its top at ``PAD_TOP``. PSM1 is the right arm (+x, on the right of the endoscope image),
PSM2 the left one (-x). Their RCMs sit ``RCM_HEIGHT`` above the table, ``RCM_OFFSET_X`` to the
side, so every point within about +/-50 mm of the pad centre is reachable with the gripper
pointing down.

Task objects are added by ``builders``: functions that add elements to the scene's spec through
the MjSpec API (the needles, the vessel, the shunt and the large tube), or attach an asset file
of their own. The model a workspace runs is compiled from the spec. ``Scene.mjcf`` is the spec
written out as one self-contained MJCF text; MuJoCo's writer keeps 6 significant digits, so the
exact model travels with a trial as ``model_bytes`` (MuJoCo's binary model) too.

Collision groups (contype / conaffinity bits): bit 1 = scene and objects, bit 2 = jaws. Objects
use conaffinity 3 so both the scene and the jaws touch them; the table too (jaws stop on it); the
tissue pad only touches objects (it is a soft phantom, jaw tips may sink into it by a millimetre).
Task objects should use ``contype=1, conaffinity=3`` (``OBJECT_CONTYPE``, ``OBJECT_CONAFFINITY``).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from sufia.sim.palette import rgba_values
from sufia.sim.psm import ArmMount, psm_spec, tool_body

SCENE_XML = Path(__file__).parent / "assets" / "scene.xml"
TIMESTEP = 0.001
PAD_TOP = 0.004
PAD_HALF_SIZE = (0.075, 0.055)
RCM_HEIGHT = 0.15
RCM_OFFSET_X = 0.10
CAMERA_NAME = "endoscope"
IMAGE_SIZE = 512
CAMERA_FOVY = 45.0
CAMERA_POS = (0.0, -0.09, 0.21)
OBJECT_CONTYPE, OBJECT_CONAFFINITY = 1, 3
GEOM_SOLREF = (0.004, 1.0)  # every geom's (the scene's main default); welds use it too

SpecBuilder = Callable[[mujoco.MjSpec], None]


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
    spec: mujoco.MjSpec = field(repr=False)
    arms: tuple[str, ...]
    objects: tuple[SceneObject, ...]
    mjcf: str = field(repr=False)  # the spec as MJCF text, attached to trial files

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.mjcf.encode()).hexdigest()

    def compile(self) -> mujoco.MjModel:
        return self.spec.compile()


def model_bytes(model: mujoco.MjModel) -> bytes:
    """MuJoCo's binary form of a compiled model (what ``mj_saveModel`` writes): equal bytes, equal model."""
    buffer = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buffer)
    return buffer.tobytes()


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
    builders: Sequence[SpecBuilder] = (),
    mounts: Sequence[ArmMount] | None = None,
) -> Scene:
    """Compose the scene, in this order (the compiled model's element order): the base asset, the
    arms, a weld per (graspable object, arm), then what each of ``builders`` adds to the spec."""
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

    spec = base_spec()
    for mount in mounts:
        spec.worldbody.add_frame().attach_body(psm_spec(mount).body("base"), f"{mount.arm}_", "")
    for o in objects:
        if o.graspable:
            if o.body is None:
                raise ValueError(f"graspable object {o.name!r} names no body to weld")
            for arm in arms:
                add_weld(spec, weld_name(arm, o.name), o.body, tool_body(arm))
    for build in builders:
        build(spec)
    return Scene(spec=spec, arms=arms, objects=all_objects, mjcf=spec.to_xml())


def base_spec() -> mujoco.MjSpec:
    """scene.xml with this module's parameters: step, image size, camera, pad, colours."""
    spec = mujoco.MjSpec.from_file(str(SCENE_XML))
    spec.option.timestep = TIMESTEP
    spec.visual.global_.offwidth = spec.visual.global_.offheight = IMAGE_SIZE
    camera = spec.camera(CAMERA_NAME)
    cam_x, cam_y, cam_z = CAMERA_POS
    camera.pos = [cam_x, cam_y, cam_z]
    camera.alt.xyaxes = [1.0, 0.0, 0.0, 0.0, cam_z, -cam_y]
    camera.fovy = CAMERA_FOVY
    pad = spec.geom("tissue_pad_geom")
    pad.size = [PAD_HALF_SIZE[0], PAD_HALF_SIZE[1], PAD_TOP / 2]
    pad.pos = [0.0, 0.0, PAD_TOP / 2]
    pad.rgba = rgba_values("tissue_pad")
    spec.geom("table_top").rgba = rgba_values("table")
    return spec


def add_weld(spec: mujoco.MjSpec, name: str, body: str, tool: str) -> None:
    """A deactivated weld of ``body`` to an arm's tool body; the grasp logic sets its relative pose."""
    weld = spec.add_equality(name=name, type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                             name1=body, name2=tool, active=False, solref=list(GEOM_SOLREF))
    # As MJCF's <weld> without anchor or relpose: all zero, torque scale 1.
    weld.data = [0.0] * 10 + [1.0, 0.0]
