"""The endoscope: RGB, metric depth and instance segmentation from one reused MuJoCo Renderer.

Instance ids are the indices of the scene's objects (``Scene.objects``); ``labels`` maps them to
the semantic class. Pixels that show no object (or a hidden one) are -1 in the segmentation.
``world_from_camera`` follows the OpenCV convention (x right, y down, z forward).
"""

from __future__ import annotations

import math
from collections.abc import Set as AbstractSet

import mujoco
import numpy as np

from sufia.records import CameraFrame, CameraIntrinsics, opencv_camera_pose
from sufia.sim import renderers
from sufia.sim.preview import PreviewPass
from sufia.sim.scene import CAMERA_NAME, Scene, SceneObject

# Geom group the hidden objects are moved to; the render option shows groups 0-2 only.
HIDDEN_GROUP = 5


def pinhole_intrinsics(model: mujoco.MjModel, camera_id: int, width: int, height: int) -> CameraIntrinsics:
    """Intrinsics of a MuJoCo camera in the OpenCV model: f = 0.5 H / tan(fovy / 2); pixel c spans
    [c, c+1), so the optical axis passes through index (W-1)/2 (W/2 biased back-projection by 0.2 mm)."""
    f = 0.5 * height / math.tan(math.radians(float(model.cam_fovy[camera_id])) / 2)
    return CameraIntrinsics(width, height, f, f, (width - 1) / 2, (height - 1) / 2)


def world_from_camera(data: mujoco.MjData, camera_id: int) -> np.ndarray:
    """4x4 pose of a MuJoCo camera (looks along -z, y up) in the OpenCV convention (+z, y down)."""
    return opencv_camera_pose(data.cam_xmat[camera_id], data.cam_xpos[camera_id])


def _subtree_bodies(model: mujoco.MjModel, root: int) -> set[int]:
    bodies = {root}
    for body in range(model.nbody):
        parent = body
        while parent != 0:
            if parent == root:
                bodies.add(body)
                break
            parent = int(model.body_parentid[parent])
    return bodies


class Endoscope:
    def __init__(self, model: mujoco.MjModel, scene: Scene, hidden: AbstractSet[str] = frozenset(), camera: str = CAMERA_NAME):
        self.model = model
        self.camera = camera
        self.camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self.camera_id < 0:
            raise ValueError(f"scene has no camera {camera!r}")
        self.width, self.height = int(model.vis.global_.offwidth), int(model.vis.global_.offheight)
        self.intrinsics = pinhole_intrinsics(model, self.camera_id, self.width, self.height)
        self.labels = {index: obj.label for index, obj in enumerate(scene.objects)}
        # Lookup tables from MuJoCo (object type, id) to instance id; -1 where no object owns it.
        self._geom_instance = np.full(model.ngeom + 1, -1, dtype=np.int32)
        self._flex_instance = np.full(max(model.nflex, 0) + 1, -1, dtype=np.int32)
        for index, obj in enumerate(scene.objects):
            self._assign(index, obj, hidden)
        self._renderer: mujoco.Renderer | None = None
        self._option = mujoco.MjvOption()
        self._preview: PreviewPass | None = None

    def _assign(self, index: int, obj: SceneObject, hidden: AbstractSet[str]) -> None:
        model = self.model
        if obj.body is not None:
            root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, obj.body)
            if root < 0:
                raise ValueError(f"scene object {obj.name!r} names a missing body {obj.body!r}")
            bodies = _subtree_bodies(model, root)
            for gid in range(model.ngeom):
                if int(model.geom_bodyid[gid]) in bodies:
                    self._geom_instance[gid] = index
                    if obj.name in hidden:
                        model.geom_group[gid] = HIDDEN_GROUP
        for flex in obj.flexes:
            fid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_FLEX, flex)
            if fid < 0:
                raise ValueError(f"scene object {obj.name!r} names a missing flex {flex!r}")
            self._flex_instance[fid] = index
            if obj.name in hidden:
                model.flex_group[fid] = HIDDEN_GROUP

    @property
    def renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            self._renderer = renderers.acquire(self.model, self.height, self.width)  # a warm GL context if one is idle
        return self._renderer

    def world_from_camera(self, data: mujoco.MjData) -> np.ndarray:
        return world_from_camera(data, self.camera_id)

    def render(self, data: mujoco.MjData, sim_time: float) -> CameraFrame:
        self.update(data)
        rgb = self.rgb()
        depth, segment_ids, segid_table = self._depth_and_segment_ids()
        # Per pixel, the instance of its segment id and whether an object was drawn: looked up in
        # tables of the few segment ids (the same per-pixel functions, applied to the table's rows).
        segmentation = self._instances(segid_table[None])[0][segment_ids]
        depth[(segid_table[:, 0] < 0)[segment_ids]] = 0.0  # nothing drawn: no depth (the buffer holds the far plane)
        return CameraFrame(
            rgb=rgb,
            depth=depth,
            segmentation=segmentation,
            labels=dict(self.labels),
            intrinsics=self.intrinsics,
            world_from_camera=self.world_from_camera(data),
            sim_time_s=sim_time,
            camera_name=self.camera,
        )

    # The three passes, also timed one by one by bench/sim.py. Call update() first.
    def update(self, data: mujoco.MjData) -> None:
        self.renderer.update_scene(data, camera=self.camera_id, scene_option=self._option)

    def rgb(self) -> np.ndarray:
        return self.renderer.render().copy()

    def depth(self) -> np.ndarray:
        renderer = self.renderer
        renderer.enable_depth_rendering()
        try:
            return renderer.render().astype(np.float32, copy=True)
        finally:
            renderer.disable_depth_rendering()

    def segmentation(self) -> np.ndarray:
        return self._instances(self._raw_segmentation())

    def _raw_segmentation(self) -> np.ndarray:
        renderer = self.renderer
        renderer.enable_segmentation_rendering()
        try:
            return renderer.render()
        finally:
            renderer.disable_segmentation_rendering()

    def _depth_and_segment_ids(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """depth() and _raw_segmentation() from one pass: mujoco.Renderer draws both with the same
        segment/id-colour flags, so one mjr_render read back into both buffers gives the same pixels
        for half the (CPU GL) cost. The conversions are mujoco.Renderer.render's, step for step;
        tests/test_sim_render.py checks the result against the two separate passes bit for bit.

        Returns metric depth, each pixel's segment id (0: background, else the scene geom's segid + 1)
        and the table from segment id to (object id, object type) that mujoco.Renderer indexes with it:
        table[ids] is its raw segmentation (a gather of 2 int32 per pixel, left to whoever needs it)."""
        renderer = self.renderer
        scene, rect, context = renderer.scene, renderer._rect, renderer._mjr_context
        flags = scene.flags.copy()
        try:
            scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
            scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
            if renderer._gl_context:
                renderer._gl_context.make_current()
            ids = np.empty((renderer.height, renderer.width, 3), dtype=np.uint8)
            z = np.empty((renderer.height, renderer.width), dtype=np.float32)
            mujoco.mjr_render(rect, scene, context)
            mujoco.mjr_readPixels(ids, z, rect, context)
            extent = self.model.stat.extent
            zfar, znear = np.float32(self.model.vis.map.zfar * extent), np.float32(self.model.vis.map.znear * extent)
            z64 = z.astype(np.float64)
            if scene.camera[0].orthographic:
                z64 = zfar - z64 * (zfar - znear)
            else:
                c_coef = -(zfar + znear) / (zfar - znear)
                d_coef = -(np.float32(2) * zfar * znear) / (zfar - znear)
                c_coef = np.float32(-0.5) * c_coef - np.float32(0.5)
                d_coef = np.float32(-0.5) * d_coef
                z64 = d_coef / (z64 + c_coef)
            z[:] = z64.astype(np.float32)
            image3 = ids.astype(np.uint32)
            segimage = image3[:, :, 0] + image3[:, :, 1] * (2**8) + image3[:, :, 2] * (2**16)
            ngeoms = scene.ngeom
            segid2output = np.full((ngeoms + 1, 2), fill_value=-1, dtype=np.int32)
            visible = [g for g in scene.geoms[:ngeoms] if g.segid != -1]
            segid2output[np.array([g.segid + 1 for g in visible], np.int32), 0] = np.array([g.objid for g in visible], np.int32)
            segid2output[np.array([g.segid + 1 for g in visible], np.int32), 1] = np.array([g.objtype for g in visible], np.int32)
            if renderer._gl_context:  # EGL / OSMesa / GLFW images come out upside down (as in Renderer.render)
                z[:] = np.flipud(z)
                segimage = np.flipud(segimage)
            return z.copy(), segimage, segid2output
        finally:
            np.copyto(scene.flags, flags)

    def _instances(self, raw: np.ndarray) -> np.ndarray:
        ids, types = raw[..., 0], raw[..., 1]
        out = np.full(ids.shape, -1, dtype=np.int32)
        geom = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0)
        out[geom] = self._geom_instance[ids[geom]]
        flex = (types == int(mujoco.mjtObj.mjOBJ_FLEX)) & (ids >= 0)
        if flex.any():
            out[flex] = self._flex_instance[np.clip(ids[flex], 0, len(self._flex_instance) - 1)]
        return out

    def preview_rgb(self, data: mujoco.MjData, size: int) -> np.ndarray:
        """A small colour image (size x size, same camera and visibility), e.g. for a video stream:
        its own framebuffer in the perception renderer's GL context (sufia/sim/preview.py), so the
        full-size passes perception uses are untouched and no second GL context is made."""
        if self._preview is None or self._preview.size != size:
            if self._preview is not None:
                self._preview.close()
            self._preview = PreviewPass(self.renderer, size)
        return self._preview.render(data, self.camera_id, self._option)

    def close(self) -> None:
        if self._preview is not None:
            self._preview.close()
            self._preview = None
        if self._renderer is not None:
            renderers.release(self._renderer)
            self._renderer = None
