"""Small colour previews (the video stream's frames) drawn in the endoscope renderer's GL context.

A second mujoco.Renderer would make a second GL context, and on a CPU GL (llvmpipe) a fresh
context's first frame costs ~45 ms at 256 pixels (~190 ms for the perception renderer's first), more
than all of a trial's video frames together. So the preview is its own MjrContext (a size x size
framebuffer without multisampling: on a CPU GL the samples are most of a small frame's cost) inside
the GL context the perception renderer already holds, drawn from that renderer's MjvScene, with
coarser spheres, capsules and cylinders (the framebuffer's own meshes: at 256 pixels 8 slices look
the same as 28, and a frame's cost is mjr_render's per-geom work far more than its pixels:
mjr_render's CPU is 0.63 ms at 12 x 6 and 0.48 ms at 8 x 4). After each preview the renderer's own
framebuffer is bound again, so its frames are the same pixels as without previews
(tests/test_sim_render.py). The framebuffer stays with the pooled renderer for the next workspace
(sufia.sim.renderers.side_context), so a trial's first frame costs what the later ones do. This touches mujoco.Renderer's private fields as renderers.py does;
where they are missing (another mujoco), the preview falls back to a renderer of its own.
"""

from __future__ import annotations

import mujoco
import numpy as np

from sufia.sim import renderers

_OFFSCREEN = mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value
PREVIEW_SLICES, PREVIEW_STACKS = 8, 4  # tessellation of the preview's built-in shapes (model default 28 x 16)


def _shares_context(renderer: mujoco.Renderer) -> bool:
    return all(getattr(renderer, name, None) is not None for name in ("_gl_context", "_mjr_context"))


class PreviewPass:
    """RGB images of ``size`` x ``size`` from ``renderer``'s camera and scene options."""

    def __init__(self, renderer: mujoco.Renderer, size: int):
        self.renderer, self.size = renderer, size
        model = renderer.model
        self._context: mujoco.MjrContext | None = None
        self._owns_context = False  # False: the renderer keeps it (renderers.side_context)
        self._own: mujoco.Renderer | None = None
        quality = model.vis.quality
        saved = (model.vis.global_.offwidth, model.vis.global_.offheight, quality.offsamples, quality.numslices,
                 quality.numstacks)
        model.vis.global_.offwidth = model.vis.global_.offheight = size
        quality.offsamples, quality.numslices, quality.numstacks = 0, PREVIEW_SLICES, PREVIEW_STACKS
        try:
            if _shares_context(renderer):
                self._context, kept = renderers.side_context(renderer, model, "preview")
                self._owns_context = not kept
            else:
                self._own = mujoco.Renderer(model, size, size)
        finally:
            (model.vis.global_.offwidth, model.vis.global_.offheight, quality.offsamples, quality.numslices,
             quality.numstacks) = saved
        self._rect = mujoco.MjrRect(0, 0, size, size)

    def render(self, data: mujoco.MjData, camera_id: int, option: mujoco.MjvOption) -> np.ndarray:
        if self._own is not None:
            self._own.update_scene(data, camera=camera_id, scene_option=option)
            return self._own.render().copy()
        if self._context is None:
            raise RuntimeError("preview pass used after close")
        renderer = self.renderer
        renderer.update_scene(data, camera=camera_id, scene_option=option)
        renderer._gl_context.make_current()
        pixels = np.empty((self.size, self.size, 3), dtype=np.uint8)
        mujoco.mjr_setBuffer(_OFFSCREEN, self._context)
        try:
            mujoco.mjr_render(self._rect, renderer.scene, self._context)
            mujoco.mjr_readPixels(pixels, None, self._rect, self._context)
        finally:
            mujoco.mjr_setBuffer(_OFFSCREEN, renderer._mjr_context)
        return np.flipud(pixels).copy()  # GL rows run bottom-up (as in mujoco.Renderer.render)

    def close(self) -> None:
        """Let go of the framebuffer (freed, unless the renderer keeps it); call it before the renderer
        is closed or handed to another workspace."""
        if self._context is not None and self._owns_context:
            self.renderer._gl_context.make_current()
            self._context.free()
        self._context = None
        if self._own is not None:
            self._own.close()
            self._own = None
