"""The endoscope frame: metric depth, instance segmentation, intrinsics and pose agree with the scene."""

import itertools

import numpy as np
import pytest

from sufia.sim.scene import PAD_TOP
from sufia.tasks.base import get_task
from sufia.tasks.needle_scene import NEEDLE, needle_world_points
from sufia.tasks.needles import needle_spec


@pytest.fixture(scope="module")
def frame_and_workspace():
    task = get_task("needle_handover")
    with task.build(task.sample_scenario(3)) as ws:
        yield ws.render(), ws


def _back_project(frame, mask):
    v, u = np.nonzero(mask)
    z = frame.depth[v, u]
    k = frame.intrinsics
    # OpenCV convention: pixel centres at integer indices, principal point at (W-1)/2.
    camera = np.column_stack([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z])
    return camera @ frame.world_from_camera[:3, :3].T + frame.world_from_camera[:3, 3]


def _rendered_by_a_fresh_renderer(ws):
    """``ws.render()`` through a renderer made for its model alone (not the pooled one it holds)."""
    import mujoco

    fresh = mujoco.Renderer(ws.model, ws.camera.height, ws.camera.width)
    try:
        ws.camera._renderer, pooled = fresh, ws.camera._renderer
        return ws.render()
    finally:
        ws.camera._renderer = pooled
        fresh.close()


def test_frame_shapes_intrinsics_and_labels(frame_and_workspace):
    frame, _ws = frame_and_workspace
    assert frame.rgb.shape == (512, 512, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (512, 512) and frame.depth.dtype == np.float32
    assert frame.segmentation.shape == (512, 512) and frame.segmentation.dtype == np.int32
    assert frame.intrinsics.fx == pytest.approx(0.5 * 512 / np.tan(np.radians(45) / 2))
    assert (frame.intrinsics.cx, frame.intrinsics.cy) == (255.5, 255.5)
    rotation = frame.world_from_camera[:3, :3]
    assert np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-9)
    assert sorted(frame.labels.values()) == sorted(["table", "tissue_pad", "PSM1", "PSM2", "needle"])
    visible = set(np.unique(frame.segmentation).tolist())
    assert visible >= set(frame.labels)  # every object is in view at the start


def test_depth_back_projects_onto_the_scene(frame_and_workspace):
    frame, ws = frame_and_workspace
    ids = {label: i for i, label in frame.labels.items()}
    pad = _back_project(frame, frame.segmentation == ids["tissue_pad"])
    # Most pad pixels are its top face; the rest its sides, between the table and the top.
    assert np.mean(np.abs(pad[:, 2] - PAD_TOP) < 1e-4) > 0.95
    assert pad[:, 2].min() > -1e-4 and pad[:, 2].max() < PAD_TOP + 1e-4
    needle = _back_project(frame, frame.segmentation == ids["needle"])
    assert needle[:, 2].min() > PAD_TOP - 1e-3 and needle[:, 2].max() < PAD_TOP + 0.003
    # Every needle pixel lies on the true wire (within its radius plus half a millimetre).
    spec = needle_spec("N1")
    wire = needle_world_points(ws, spec)
    dense = np.concatenate([a + np.linspace(0, 1, 20)[:, None] * (b - a) for a, b in itertools.pairwise(wire)])
    nearest = np.min(np.linalg.norm(needle[:, None, :] - dense[None, :, :], axis=2), axis=1)
    assert nearest.max() < spec.wire_radius + 5e-4


def test_needle_is_near_white_and_the_pad_red(frame_and_workspace):
    frame, _ = frame_and_workspace
    ids = {label: i for i, label in frame.labels.items()}
    needle_rgb = frame.rgb[frame.segmentation == ids["needle"]].astype(float).mean(axis=0)
    pad_rgb = frame.rgb[frame.segmentation == ids["tissue_pad"]].astype(float).mean(axis=0)
    arm_rgb = frame.rgb[frame.segmentation == ids["PSM1"]].astype(float).mean(axis=0)
    assert needle_rgb.min() > 180
    assert pad_rgb[0] > pad_rgb[1] + 60
    assert arm_rgb.max() < 80


def test_hidden_needle_is_absent_from_every_image_but_still_physical():
    task = get_task("needle_lift")
    scenario = task.sample_scenario(5)
    with task.build(scenario) as shown, task.build(
        task.sample_scenario(5, perturbations=({"kind": "hide_object", "object": "needle"},))
    ) as hidden:
        seen, unseen = shown.render(), hidden.render()
        needle_id = next(i for i, label in seen.labels.items() if label == "needle")
        mask = seen.segmentation == needle_id
        assert mask.sum() > 50
        assert not (unseen.segmentation == needle_id).any()
        assert np.all(unseen.segmentation[mask] == next(i for i, label in unseen.labels.items() if label == "tissue_pad"))
        assert np.all(unseen.depth[mask] > seen.depth[mask])
        assert np.abs(unseen.rgb[mask].astype(int) - seen.rgb[mask].astype(int)).mean() > 40
        hidden.step(200)
        assert hidden.object_pose(NEEDLE).position[2] == pytest.approx(shown.object_pose(NEEDLE).position[2], abs=1e-4)


def test_one_segmentation_colouring_tells_every_instance_apart():
    from sufia.sim.images import instance_colours, segmentation_image

    ids = np.arange(-1, 200).reshape(1, -1)
    rgb = segmentation_image(ids)[0]
    assert rgb[0].tolist() == [0, 0, 0]  # background
    assert len({tuple(c) for c in rgb[1:]}) == 200 and all(c.any() for c in rgb[1:])
    legend = instance_colours({12: "needle", 3: "PSM1"})
    assert legend == {"3:PSM1": rgb[4].tolist(), "12:needle": rgb[13].tolist()}


def test_one_pass_depth_and_segmentation_equal_mujocos_separate_passes(frame_and_workspace):
    """Endoscope.render reads depth and segmentation from one draw; the pixels must be exactly those of
    mujoco.Renderer's own depth and segmentation passes (recorded frames are compared on replay)."""
    frame, ws = frame_and_workspace
    camera = ws.camera
    camera.update(ws.data)
    assert np.array_equal(camera.depth()[frame.segmentation >= 0], frame.depth[frame.segmentation >= 0])
    separate = camera._instances(camera._raw_segmentation())
    assert np.array_equal(separate, frame.segmentation)
    depth, segment_ids, segid_table = camera._depth_and_segment_ids()
    raw = segid_table[segment_ids]
    assert depth.tobytes() == camera.depth().tobytes() and raw.tobytes() == camera._raw_segmentation().tobytes()


def test_a_renderer_handed_on_to_another_scene_draws_what_a_fresh_one_draws():
    """Closed workspaces hand their warm GL context to the next one (sufia.sim.renderers); the frames of
    the next scene must be those of a renderer made for it alone."""

    task = get_task("needle_lift")
    with task.build(task.sample_scenario(1)) as first:
        first.render()
        handed_on = first.camera._renderer
        abstract_scene = handed_on.scene
    with task.build(task.sample_scenario(2)) as ws:
        reused = ws.render()
        assert ws.camera._renderer is handed_on  # the same GL context, bound to this scene's model
        assert ws.camera._renderer.scene is abstract_scene  # no skins or flexes: the MjvScene is kept too
        alone = _rendered_by_a_fresh_renderer(ws)
    for part in ("rgb", "depth", "segmentation"):
        assert getattr(reused, part).tobytes() == getattr(alone, part).tobytes(), part


def test_video_previews_share_the_gl_context_and_leave_perception_frames_unchanged():
    """A preview (the video stream's frame) is drawn in the perception renderer's GL context
    (sufia/sim/preview.py): its pixels must be those of a renderer of its own without multisampling,
    and a perception frame drawn after previews must be the frame drawn without them, bit for bit."""
    import mujoco

    from sufia.sim.preview import PREVIEW_SLICES, PREVIEW_STACKS

    task = get_task("needle_lift")
    with task.build(task.sample_scenario(4)) as ws:
        before = ws.render()
        preview = ws.render_preview(128)
        after = ws.render()
        assert ws.model.vis.quality.numslices == 28  # the preview's settings do not stay on the model
        assert ws.camera._preview._own is None  # drawn in the shared context, not a second one
        quality = ws.model.vis.quality
        saved = quality.offsamples, quality.numslices, quality.numstacks
        quality.offsamples, quality.numslices, quality.numstacks = 0, PREVIEW_SLICES, PREVIEW_STACKS
        try:
            alone = mujoco.Renderer(ws.model, 128, 128)
        finally:
            quality.offsamples, quality.numslices, quality.numstacks = saved
        try:
            alone.update_scene(ws.data, camera=ws.camera.camera_id, scene_option=ws.camera._option)
            expected = alone.render()
        finally:
            alone.close()
        resized = ws.render_preview(96)  # a new size replaces the preview framebuffer
    assert preview.shape == (128, 128, 3) and resized.shape == (96, 96, 3)
    assert preview.tobytes() == expected.tobytes()
    assert len(np.unique(preview.reshape(-1, 3), axis=0)) > 10  # a picture, not a cleared buffer
    for part in ("rgb", "depth", "segmentation"):
        assert getattr(before, part).tobytes() == getattr(after, part).tobytes(), part


def test_a_context_kept_for_another_scene_draws_what_a_fresh_renderer_draws():
    """A handed-on renderer keeps its MjrContext when the next model gives the same one (primitive
    geoms only, the same visual settings: sufia.sim.renderers._context_key), here from a needle scene
    to a vessel scene; a model with other visual settings gets a context of its own. Either way the
    frames are those of a renderer made for the scene alone."""

    from sufia.sim import renderers

    with get_task("needle_lift").build(get_task("needle_lift").sample_scenario(3)) as first:
        first.render()
        handed_on = first.camera._renderer
        context = handed_on._mjr_context
    vessel = get_task("vessel_dilation")
    frames = []
    for samples in (None, 2):  # the scene as built, then with other multisampling: a new context
        with vessel.build(vessel.sample_scenario(0)) as ws:
            if samples is not None:
                ws.model.vis.quality.offsamples = samples
            reused = ws.render()
            assert ws.camera._renderer is handed_on
            assert (ws.camera._renderer._mjr_context is context) == (samples is None)
            assert renderers._context_key(ws.model) is not None
            alone = _rendered_by_a_fresh_renderer(ws)
            frames.append((reused, alone))
    for reused, alone in frames:
        for part in ("rgb", "depth", "segmentation"):
            assert getattr(reused, part).tobytes() == getattr(alone, part).tobytes(), part


def test_a_preview_framebuffer_kept_for_another_scene_draws_what_a_fresh_renderer_draws():
    """The video preview's framebuffer stays with the pooled renderer (sufia.sim.renderers.side_context):
    a needle-lift workspace's, then a shunt-insertion one's, then another needle-lift one's previews
    are drawn with the one kept framebuffer, and are the pixels of a renderer made for that scene
    alone (the perception frames between them too)."""
    import mujoco

    from sufia.sim.preview import PREVIEW_SLICES, PREVIEW_STACKS
    from sufia.store.video import VIDEO_SIZE

    def preview_alone(ws):
        quality = ws.model.vis.quality
        saved = quality.offsamples, quality.numslices, quality.numstacks
        quality.offsamples, quality.numslices, quality.numstacks = 0, PREVIEW_SLICES, PREVIEW_STACKS
        try:
            renderer = mujoco.Renderer(ws.model, VIDEO_SIZE, VIDEO_SIZE)
        finally:
            quality.offsamples, quality.numslices, quality.numstacks = saved
        try:
            renderer.update_scene(ws.data, camera=ws.camera.camera_id, scene_option=ws.camera._option)
            return renderer.render().copy()
        finally:
            renderer.close()

    contexts, previews = [], []
    for name, seed in (("needle_lift", 1), ("shunt_insertion", 0), ("needle_lift", 2)):
        task = get_task(name)
        with task.build(task.sample_scenario(seed)) as ws:
            first = ws.render_preview(VIDEO_SIZE)  # a trial's first frame comes before its first perception frame
            frame = ws.render()
            second = ws.render_preview(VIDEO_SIZE)
            contexts.append(ws.camera._preview._context)
            expected = preview_alone(ws)
            assert first.tobytes() == expected.tobytes() and second.tobytes() == expected.tobytes(), name
            frame_alone = _rendered_by_a_fresh_renderer(ws)
            for part in ("rgb", "depth", "segmentation"):
                assert getattr(frame, part).tobytes() == getattr(frame_alone, part).tobytes(), (name, part)
            previews.append(first.tobytes())
    assert contexts[1] is contexts[0] and contexts[2] is contexts[0]  # kept, not made again
    assert len(set(previews)) == 3  # three different pictures
