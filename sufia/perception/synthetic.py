"""A small stand-alone MuJoCo scene for exercising perception with known ground truth.

Table, red tissue pad, needles built from capsules along a circular arc, optional coloured
cylinders (vessel, shunt, tube) and an optional dark cover hiding part of the scene, seen by a
512x512 overhead camera. Colours follow the project palette in words (table dark grey-green,
pad red, needle near-white, vessel yellow, shunt blue, tube light green, arms dark grey).
Tests and the benchmark use it where the full workspace is not needed (two needles, hidden
objects); accuracy against the real task scenes is tested separately.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from sufia.records import CameraFrame
from sufia.sim import palette
from sufia.sim.camera import pinhole_intrinsics, world_from_camera

IMAGE_SIZE = 512
# Camera and lights as in the task workspace (sufia/sim/scene.py): an endoscope-like oblique view
# from 12 cm in front of and 27 cm above the pad centre, looking at the pad centre.
CAMERA_POS = (0.0, -0.12, 0.27)
CAMERA_FOVY_DEG = 45.0
PAD_TOP_Z = 0.004

# The task scenes' colours, so colour thresholds tuned on these frames carry over to them.
RGBA = {name: " ".join(f"{v:g}" for v in rgba) for name, rgba in {
    "table": palette.TABLE, "tissue_pad": palette.TISSUE_PAD, "needle": palette.NEEDLE, "vessel": palette.VESSEL,
    "shunt": palette.SHUNT, "tube": palette.LARGE_TUBE, "cover": palette.INSTRUMENT,
}.items()}


@dataclass(frozen=True)
class ArcNeedle:
    """A needle lying flat on the pad: wire along an arc of ``arc_deg`` about ``centre`` (x, y).

    ``ellipse_ratio`` < 1 squashes the arc across its middle direction and ``tail_m`` adds a
    straight piece at one end; either makes an irregular needle (like the paper's N4 and N5)
    that a circle fits only roughly.
    """

    centre: tuple[float, float]
    yaw: float = 0.0  # direction from the circle centre to the middle of the arc, about +z
    radius: float = 0.02
    wire_radius: float = 0.0005
    arc_deg: float = 180.0
    segments: int = 18
    ellipse_ratio: float = 1.0
    tail_m: float = 0.0

    def centreline(self, samples: int) -> np.ndarray:
        half = math.radians(self.arc_deg) / 2
        phi = np.linspace(-half, half, samples)
        local = np.column_stack((self.radius * np.cos(phi), self.ellipse_ratio * self.radius * np.sin(phi)))
        if self.tail_m > 0:
            end, before = local[-1], local[-2]
            direction = (end - before) / np.linalg.norm(end - before)
            tail_samples = max(2, int(samples * self.tail_m / (self.radius * 2 * half)))
            steps = np.linspace(0, self.tail_m, tail_samples + 1)[1:, None]
            local = np.vstack((local, end + steps * direction))
        turn = np.array([[math.cos(self.yaw), -math.sin(self.yaw)], [math.sin(self.yaw), math.cos(self.yaw)]])
        planar = local @ turn.T + np.asarray(self.centre)
        return np.column_stack((planar, np.full(len(planar), PAD_TOP_Z + self.wire_radius)))

    @property
    def circle_centre(self) -> np.ndarray:
        return np.array([self.centre[0], self.centre[1], PAD_TOP_Z + self.wire_radius])


@dataclass(frozen=True)
class Cylinder:
    """A cylinder lying on the pad along ``yaw`` (vessel, shunt or tube)."""

    label: str
    centre: tuple[float, float]
    yaw: float = 0.0
    radius: float = 0.004
    half_length: float = 0.02

    @property
    def axis_centre(self) -> np.ndarray:
        return np.array([self.centre[0], self.centre[1], PAD_TOP_Z + self.radius])


@dataclass(frozen=True)
class Cover:
    """A thin dark plate (instrument-coloured) hiding what lies under it."""

    centre: tuple[float, float]
    half_size: tuple[float, float]
    height: float = 0.03


@dataclass(frozen=True)
class SyntheticScene:
    needles: tuple[ArcNeedle, ...] = ()
    cylinders: tuple[Cylinder, ...] = ()
    covers: tuple[Cover, ...] = ()
    labels: dict[str, str] = field(default_factory=dict)  # body name -> class, filled by to_xml

    def to_xml(self) -> str:
        bodies = []
        for index, needle in enumerate(self.needles):
            points = needle.centreline(needle.segments + 1)
            geoms = "".join(
                f'<geom type="capsule" size="{needle.wire_radius}" rgba="{RGBA["needle"]}" '
                f'fromto="{a[0]} {a[1]} {a[2]} {b[0]} {b[1]} {b[2]}"/>'
                for a, b in itertools.pairwise(points)
            )
            bodies.append(f'<body name="needle_{index}">{geoms}</body>')
        for index, cylinder in enumerate(self.cylinders):
            c = cylinder.axis_centre
            quat = _quat_lying_along(cylinder.yaw)
            bodies.append(
                f'<body name="{cylinder.label}_{index}" pos="{c[0]} {c[1]} {c[2]}" quat="{quat}">'
                f'<geom type="cylinder" size="{cylinder.radius} {cylinder.half_length}" rgba="{RGBA[cylinder.label]}"/></body>'
            )
        for index, cover in enumerate(self.covers):
            bodies.append(
                f'<body name="cover_{index}" pos="{cover.centre[0]} {cover.centre[1]} {cover.height}">'
                f'<geom type="box" size="{cover.half_size[0]} {cover.half_size[1]} 0.001" rgba="{RGBA["cover"]}"/></body>'
            )
        x, y, z = CAMERA_POS
        return f"""
<mujoco model="perception_synthetic">
  <visual>
    <global offwidth="{IMAGE_SIZE}" offheight="{IMAGE_SIZE}"/><quality shadowsize="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.4 0.4 0.4" specular="0.1 0.1 0.1"/>
  </visual>
  <worldbody>
    <light pos="0 0 0.6" dir="0 0 -1" directional="true" castshadow="false" diffuse="0.6 0.6 0.6" specular="0.2 0.2 0.2"/>
    <light pos="0.3 -0.3 0.5" dir="-0.5 0.5 -0.8" castshadow="false" diffuse="0.25 0.25 0.25"/>
    <body name="table_0"><geom type="box" pos="0 0 -0.01" size="0.3 0.3 0.01" rgba="{RGBA["table"]}"/></body>
    <body name="tissue_pad_0"><geom type="box" pos="0 0 {PAD_TOP_Z / 2}" size="0.09 0.09 {PAD_TOP_Z / 2}" rgba="{RGBA["tissue_pad"]}"/></body>
    {"".join(bodies)}
    <camera name="endoscope" pos="{x} {y} {z}" xyaxes="1 0 0 0 {z} {-y}" fovy="{CAMERA_FOVY_DEG}"/>
  </worldbody>
</mujoco>"""


def _quat_lying_along(yaw: float) -> str:
    """Quaternion turning a cylinder's z axis onto the horizontal direction ``yaw``."""
    quat = np.zeros(4)
    # Rotate z onto x (pitch +90 deg about y), then yaw about world z.
    pitch = np.array([math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0])
    turn = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    mujoco.mju_mulQuat(quat, turn, pitch)
    return " ".join(f"{v:.9f}" for v in quat)


def body_class(body_name: str) -> str:
    """'needle_1' -> 'needle', 'tissue_pad_0' -> 'tissue_pad'."""
    return body_name.rsplit("_", 1)[0]


def render_frame(model: mujoco.MjModel, data: mujoco.MjData, renderer: mujoco.Renderer, camera: str = "endoscope") -> CameraFrame:
    """RGB, metric depth and per-body instance segmentation from one MuJoCo camera."""
    mujoco.mj_forward(model, data)
    renderer.update_scene(data, camera=camera)
    rgb = renderer.render().copy()
    renderer.enable_depth_rendering()
    renderer.update_scene(data, camera=camera)
    depth = renderer.render().astype(np.float32)
    renderer.disable_depth_rendering()
    renderer.enable_segmentation_rendering()
    renderer.update_scene(data, camera=camera)
    ids = renderer.render()
    renderer.disable_segmentation_rendering()
    geom_ids, object_types = ids[..., 0], ids[..., 1]
    is_geom = (object_types == mujoco.mjtObj.mjOBJ_GEOM) & (geom_ids >= 0)
    segmentation = np.full(geom_ids.shape, -1, dtype=np.int32)
    segmentation[is_geom] = model.geom_bodyid[geom_ids[is_geom]]
    labels = {b: body_class(model.body(b).name) for b in range(1, model.nbody)}

    camera_id = model.camera(camera).id
    height, width = depth.shape
    return CameraFrame(
        rgb=rgb,
        depth=depth,
        segmentation=segmentation,
        labels=labels,
        intrinsics=pinhole_intrinsics(model, camera_id, width, height),
        world_from_camera=world_from_camera(data, camera_id),
        sim_time_s=float(data.time),
        camera_name=camera,
    )


def render_scene(scene: SyntheticScene) -> CameraFrame:
    model = mujoco.MjModel.from_xml_string(scene.to_xml())
    data = mujoco.MjData(model)
    with mujoco.Renderer(model, IMAGE_SIZE, IMAGE_SIZE) as renderer:
        return render_frame(model, data, renderer)
