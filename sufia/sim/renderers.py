"""Offscreen renderers reused across the workspaces of one process.

A fresh ``mujoco.Renderer`` makes a new GL context, and on a CPU GL (llvmpipe) the first frame of a
new context costs two to three ordinary ones (~0.3-0.4 s here) before the context is warm. A batch
of trials builds one workspace per trial, so a closed workspace hands its renderer back here and
the next workspace of the same image size takes it, bound to its own model: a new MjvScene and
MjrContext (the model's meshes and textures) unless the old ones serve (_rebind), the warm GL context
kept. Side contexts drawn in the same GL context (the video previews: sufia/sim/preview.py) are kept
with it the same way (side_context). The pixels are the same as a fresh renderer's
(tests/test_sim_render.py). This touches mujoco.Renderer's private fields; when
they are not there (another mujoco), every workspace simply gets a fresh renderer.
"""

from __future__ import annotations

import atexit
import threading

import mujoco
import numpy as np

MAX_IDLE = 2  # idle renderers kept per process (a batch needs one; tests hold a few workspaces open)
_FONT_SCALE = mujoco.mjtFontScale.mjFONTSCALE_150.value
_MAX_GEOM = 10000  # mujoco.Renderer's default
_OFFSCREEN = mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value
_idle: list[tuple[int, mujoco.Renderer]] = []  # (owning thread, renderer): GL contexts are per thread
_lock = threading.Lock()


class PooledRenderer(mujoco.Renderer):
    """A mujoco.Renderer that also owns the side MjrContexts made in its GL context (side_context) and
    frees them, in that context, before its own: an MjrContext freed after its GL context is gone
    (at garbage collection) would run GL calls with no context current."""

    def close(self) -> None:
        side = self.__dict__.pop("_sufia_side_contexts", None)
        gl_context = getattr(self, "_gl_context", None)
        if side and gl_context:
            with gl_context.as_current():  # as mujoco.Renderer.close frees its own (a no-op once EGL is shut down at exit)
                for _key, context in side.values():
                    context.free()
        super().close()


def side_context(renderer: mujoco.Renderer, model: mujoco.MjModel, slot: str) -> tuple[mujoco.MjrContext, bool]:
    """An MjrContext of ``model`` (as its visual settings are now) in ``renderer``'s GL context, e.g. a
    smaller framebuffer beside the renderer's own; ``slot`` names its use. Returns (context, owned_by_renderer).

    On a PooledRenderer the context stays with the renderer when the workspace lets go of it, and the
    next caller of the same slot gets it back when its model gives the same context (_context_key,
    as _rebind keeps the renderer's own): making one costs ~1 ms of CPU (~1.5 with freeing it) on a CPU GL,
    per trial. Else (a plain mujoco.Renderer) the caller owns the new context and frees it itself."""
    key = _context_key(model)
    side = renderer.__dict__.setdefault("_sufia_side_contexts", {}) if isinstance(renderer, PooledRenderer) else None
    held = side.pop(slot, None) if side is not None else None
    renderer._gl_context.make_current()
    if held is not None:
        held_key, context = held
        if key is not None and key == held_key:
            side[slot] = held  # type: ignore[index]
            return context, True
        context.free()
    try:
        context = mujoco.MjrContext(model, _FONT_SCALE)
    finally:
        mujoco.mjr_setBuffer(_OFFSCREEN, renderer._mjr_context)  # making a context binds its framebuffer
    if side is None:
        return context, False
    side[slot] = (key, context)
    return context, True


def acquire(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A renderer of ``height`` x ``width`` for ``model``: an idle one rebound to it, else a new one."""
    thread = threading.get_ident()
    with _lock:
        for index in range(len(_idle) - 1, -1, -1):  # the most recently released first
            owner, renderer = _idle[index]
            if owner == thread and (renderer.height, renderer.width) == (height, width):
                del _idle[index]
                break
        else:
            renderer = None
    if renderer is not None:
        try:
            _rebind(renderer, model)
            return renderer
        except Exception:  # noqa: BLE001 - a renderer that cannot be rebound is replaced, never reused
            renderer.close()
    renderer = PooledRenderer(model, height, width)
    renderer._sufia_context_key = _context_key(model)  # what its MjrContext was made from (see _rebind)
    return renderer


def release(renderer: mujoco.Renderer) -> None:
    """Give a renderer back for the next workspace (closed instead when enough are idle or it cannot be reused)."""
    if not _reusable(renderer):
        renderer.close()
        return
    with _lock:
        if len(_idle) < MAX_IDLE:
            _idle.append((threading.get_ident(), renderer))
            return
    renderer.close()


def _reusable(renderer: mujoco.Renderer) -> bool:
    return all(getattr(renderer, name, None) is not None for name in ("_gl_context", "_mjr_context", "_scene", "_model"))


def _rebind(renderer: mujoco.Renderer, model: mujoco.MjModel) -> None:
    """What mujoco.Renderer.__init__ does after making its GL context, for another model.

    The MjvScene is kept when neither model has skins or flexes: mjv_makeScene then allocates only
    the geom buffers (model independent, refilled by every update_scene), and a new one costs
    ~50 ms (10,000 geoms) on this machine, as much as a frame. The MjrContext is kept when both
    models give the same one (_context_key): ~4 ms of CPU a trial here."""
    renderer._gl_context.make_current()
    previous, renderer._model = renderer._model, model
    if not (_scene_free_of_model_buffers(previous) and _scene_free_of_model_buffers(model)):
        renderer._scene = mujoco.MjvScene(model=model, maxgeom=_MAX_GEOM)
    key, previous_key = _context_key(model), getattr(renderer, "_sufia_context_key", None)
    if key is None or key != previous_key:
        renderer._mjr_context.free()
        renderer._mjr_context = mujoco.MjrContext(model, _FONT_SCALE)
    renderer._sufia_context_key = key
    mujoco.mjr_setBuffer(_OFFSCREEN, renderer._mjr_context)
    renderer._mjr_context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR


def _scene_free_of_model_buffers(model: mujoco.MjModel) -> bool:
    return model.nskin == 0 and model.nflex == 0


_VISUAL_PARTS = ("global_", "quality", "headlight", "map", "scale", "rgba")
_visual_fields: dict[str, list[str]] = {}  # each part's setting names, listed once


def _context_key(model: mujoco.MjModel) -> tuple | None:
    """What mjr_makeContext makes of a model without textures, meshes, height fields, skins or planes
    (the sufia scenes: primitive geoms only): its framebuffers, shadow map, fog and built-in shapes
    come from the model's visual settings and extent alone, so two such models with the same key get
    the same context. None for any other model: its context holds that model's own assets."""
    if model.ntex or model.nmesh or model.nhfield or model.nskin or (model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE).any():
        return None
    values: list = [model.stat.extent]
    for part in _VISUAL_PARTS:
        settings = getattr(model.vis, part)
        if part not in _visual_fields:
            _visual_fields[part] = sorted(a for a in dir(settings) if not a.startswith("_"))
        for name in _visual_fields[part]:
            value = getattr(settings, name)
            values.append(tuple(value.tolist()) if isinstance(value, np.ndarray) else value)
    return tuple(values)


@atexit.register
def _close_idle() -> None:
    with _lock:
        idle, _idle[:] = list(_idle), []
    for _owner, renderer in idle:
        renderer.close()
