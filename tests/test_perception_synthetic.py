"""Both perception modules on frames rendered by MuJoCo from a small scene with known geometry."""

import math

import numpy as np
import pytest

from sufia.errors import UnknownName
from sufia.perception.base import get_perception, perception_names
from sufia.perception.geometry import oriented_box
from sufia.perception.needle import wrap_yaw
from sufia.perception.synthetic import PAD_TOP_Z, ArcNeedle, Cover, Cylinder, SyntheticScene, render_scene
from sufia.records import CameraFrame

MODULES = ("sim-segmentation", "color")
# Needle position tolerance per module (the project's accuracy requirement).
TOLERANCE_M = {"sim-segmentation": 0.002, "color": 0.004}


def _random_needle(seed: int) -> ArcNeedle:
    rng = np.random.default_rng(seed)
    return ArcNeedle(
        centre=(float(rng.uniform(-0.05, 0.05)), float(rng.uniform(-0.05, 0.05))),
        yaw=float(rng.uniform(-math.pi, math.pi)),
        wire_radius=float(rng.uniform(0.0004, 0.0008)),
        arc_deg=float(rng.choice([150.0, 180.0])),
    )


def _box_centre_truth(needle: ArcNeedle) -> np.ndarray:
    """Centre of the chord-aligned bounding box of the arc's centre line."""
    half = math.radians(needle.arc_deg) / 2
    offset = needle.radius * (1 + math.cos(half)) / 2
    return needle.circle_centre + offset * np.array([math.cos(needle.yaw), math.sin(needle.yaw), 0.0])


@pytest.fixture(scope="module")
def single_needle_frames() -> list[tuple[ArcNeedle, CameraFrame]]:
    needles = [_random_needle(seed) for seed in range(5)]
    return [(needle, render_scene(SyntheticScene(needles=(needle,)))) for needle in needles]


@pytest.fixture(scope="module")
def busy_scene() -> tuple[SyntheticScene, CameraFrame]:
    scene = SyntheticScene(
        needles=(ArcNeedle((0.01, -0.02), yaw=0.7), ArcNeedle((-0.04, 0.03), yaw=2.5, wire_radius=0.0004)),
        cylinders=(
            Cylinder("vessel", (0.04, 0.05), yaw=0.3, radius=0.004),
            Cylinder("shunt", (-0.05, -0.05), yaw=1.2, radius=0.002),
            Cylinder("tube", (0.06, -0.06), yaw=-0.4, radius=0.003),
        ),
        covers=(Cover((-0.05, 0.065), (0.02, 0.01)),),  # a dark instrument-like plate, hiding nothing
    )
    return scene, render_scene(scene)


def test_both_modules_are_registered():
    assert {"sim-segmentation", "color"} <= set(perception_names())
    assert get_perception("sim-segmentation").uses_ground_truth_masks is True
    assert get_perception("color").uses_ground_truth_masks is False
    with pytest.raises(UnknownName, match="sim-seg"):
        get_perception("sim-seg")


@pytest.mark.parametrize("module_name", MODULES)
def test_needle_position_and_circle_match_ground_truth(module_name, single_needle_frames):
    module = get_perception(module_name)
    tolerance = TOLERANCE_M[module_name]
    for needle, frame in single_needle_frames:
        (detection,) = module.detect(frame, "needle")
        assert not detection.partly_occluded
        assert np.linalg.norm(detection.position - _box_centre_truth(needle)) < tolerance, needle
        circle = detection.circle
        assert circle is not None
        assert np.linalg.norm(circle.centre - needle.circle_centre) < tolerance, needle
        assert circle.radius == pytest.approx(needle.radius, abs=tolerance / 2)
        assert circle.normal[2] > 0.98
        assert circle.inlier_ratio > 0.9
        # The box lies flat with the chord as its long axis.
        assert detection.orientation[2, 2] == pytest.approx(1.0, abs=0.02)
        chord = needle.yaw + math.pi / 2  # the chord is perpendicular to the arc's middle direction
        assert abs(wrap_yaw(math.atan2(detection.orientation[1, 0], detection.orientation[0, 0]) - chord)) < math.radians(3)


@pytest.mark.parametrize("module_name", MODULES)
def test_grasp_candidates_are_on_the_wire_and_close_across_it(module_name, single_needle_frames):
    module = get_perception(module_name)
    for needle, frame in single_needle_frames:
        (detection,) = module.detect(frame, "needle")
        assert len(detection.grasp_candidates) >= 2
        line = needle.centreline(2000)
        for grasp in detection.grasp_candidates:
            distances = np.linalg.norm(line - grasp.position, axis=1)
            assert distances.min() < 0.001  # on the wire
            nearest = int(np.argmin(distances))
            assert 0.1 * len(line) < nearest < 0.9 * len(line)  # away from the tips
            radial = line[nearest, :2] - needle.circle_centre[:2]
            assert abs(wrap_yaw(grasp.yaw - math.atan2(radial[1], radial[0]))) < math.radians(8)


@pytest.mark.parametrize("module_name", MODULES)
def test_two_needles_give_two_detections(module_name, busy_scene):
    scene, frame = busy_scene
    detections = get_perception(module_name).detect(frame, "needle")
    assert len(detections) == 2
    found = sorted(tuple(np.round(d.circle.centre[:2], 3)) for d in detections)
    truth = sorted(tuple(np.round(n.circle_centre[:2], 3)) for n in scene.needles)
    np.testing.assert_allclose(found, truth, atol=TOLERANCE_M[module_name])


@pytest.mark.parametrize("module_name", MODULES)
@pytest.mark.parametrize("label", ["vessel", "shunt", "tube"])
def test_cylinders_are_found_with_their_axis(module_name, label, busy_scene):
    scene, frame = busy_scene
    (cylinder,) = [c for c in scene.cylinders if c.label == label]
    (detection,) = get_perception(module_name).detect(frame, label)
    assert detection.circle is None and detection.grasp_candidates == ()
    # Only the upper side of a cylinder is visible: the box centre lies between its axis and its
    # top. Colour loses the silhouette pixels blended with the pad, which shifts the box a little.
    tolerance = TOLERANCE_M[module_name] / 2
    np.testing.assert_allclose(detection.position[:2], cylinder.axis_centre[:2], atol=tolerance)
    assert cylinder.axis_centre[2] - tolerance < detection.position[2] < cylinder.axis_centre[2] + cylinder.radius + tolerance
    assert detection.dimensions[0] == pytest.approx(2 * cylinder.half_length, abs=0.002)
    long_axis = detection.orientation[:, 0]
    assert abs(abs(long_axis @ [math.cos(cylinder.yaw), math.sin(cylinder.yaw), 0.0]) - 1) < 0.01


@pytest.mark.parametrize("module_name", MODULES)
def test_hidden_or_absent_objects_are_not_found(module_name, busy_scene):
    needle = ArcNeedle((0.0, 0.0), yaw=0.3)
    hidden = render_scene(SyntheticScene(needles=(needle,), covers=(Cover((0.0, 0.0), (0.035, 0.035)),)))
    empty = render_scene(SyntheticScene())
    module = get_perception(module_name)
    assert module.detect(hidden, "needle") == []
    assert module.detect(empty, "needle") == []
    assert module.detect(empty, "vessel") == []
    # Names are matched case-insensitively, in the plural and by common aliases.
    for name in ("Needle", "needles", "suture needle", "large tube"):
        assert module.detect(busy_scene[1], name) != [], name


@pytest.mark.parametrize("module_name", MODULES)
def test_a_needle_cut_in_two_by_an_instrument_is_one_detection(module_name):
    needle = ArcNeedle((0.0, 0.0), yaw=math.pi / 2)
    # A 3 mm wide bar (a jaw seen from above) 5 mm above the pad, across the middle of the arc.
    frame = render_scene(SyntheticScene(needles=(needle,), covers=(Cover((0.0, 0.02), (0.0015, 0.004), height=PAD_TOP_Z + 0.005),)))
    (detection,) = get_perception(module_name).detect(frame, "needle")
    assert detection.partly_occluded
    assert np.linalg.norm(detection.circle.centre - needle.circle_centre) < TOLERANCE_M[module_name]
    for grasp in detection.grasp_candidates:  # no grasp point on the covered part
        assert np.linalg.norm(needle.centreline(2000) - grasp.position, axis=1).min() < 0.001


@pytest.mark.parametrize("yaws", [(math.pi, 0.0), (0.0, math.pi)], ids=["bar-between", "bar-across-both"])
def test_two_needles_and_an_instrument_bar_give_two_detections(yaws):
    # Needles bulging away from a dark bar between them (their pieces are 5 cm apart), or
    # towards it (the bar cuts each in two): either way two needles, never one or four.
    needles = (ArcNeedle((-0.03, 0.0), yaw=yaws[0]), ArcNeedle((0.03, 0.0), yaw=yaws[1]))
    bar = Cover((0.0, 0.0), (0.011 if yaws[0] == 0.0 else 0.025, 0.004), height=PAD_TOP_Z + 0.002)
    frame = render_scene(SyntheticScene(needles=needles, covers=(bar,)))
    detections = get_perception("color").detect(frame, "needle")
    assert len(detections) == 2
    for detection, needle in zip(detections, needles):
        assert np.linalg.norm(detection.circle.centre - needle.circle_centre) < TOLERANCE_M["color"]


def test_color_never_reads_ground_truth_segmentation(busy_scene):
    _, frame = busy_scene
    blind = CameraFrame(
        rgb=frame.rgb,
        depth=frame.depth,
        segmentation=np.full_like(frame.segmentation, -1),
        labels={},
        intrinsics=frame.intrinsics,
        world_from_camera=frame.world_from_camera,
        sim_time_s=frame.sim_time_s,
    )
    color = get_perception("color")
    with_truth, without = color.detect(frame, "needle"), color.detect(blind, "needle")
    assert len(without) == 2
    for a, b in zip(with_truth, without):
        assert np.array_equal(a.position, b.position)
    assert get_perception("sim-segmentation").detect(blind, "needle") == []


def test_color_rejects_classes_it_cannot_see(busy_scene):
    with pytest.raises(UnknownName, match="scalpel"):
        get_perception("color").detect(busy_scene[1], "scalpel")


@pytest.mark.parametrize("module_name", MODULES)
def test_detection_is_deterministic(module_name, busy_scene):
    _, frame = busy_scene
    module = get_perception(module_name)
    first, second = module.detect(frame, "needle"), module.detect(frame, "needle")
    for a, b in zip(first, second, strict=True):
        assert np.array_equal(a.position, b.position) and np.array_equal(a.orientation, b.orientation)
        assert np.array_equal(a.circle.centre, b.circle.centre)
        assert [g.yaw for g in a.grasp_candidates] == [g.yaw for g in b.grasp_candidates]


IRREGULAR_NEEDLES = (
    ArcNeedle((0.02, 0.01), yaw=-0.8, arc_deg=200.0, ellipse_ratio=0.6),  # squashed, like N4
    ArcNeedle((-0.03, -0.01), yaw=1.9, arc_deg=140.0, tail_m=0.012),  # hooked, like N5
)


@pytest.fixture(scope="module")
def irregular_frames() -> list[tuple[ArcNeedle, CameraFrame]]:
    return [(needle, render_scene(SyntheticScene(needles=(needle,)))) for needle in IRREGULAR_NEEDLES]


@pytest.mark.parametrize("module_name", MODULES)
def test_irregular_needles_are_located_and_graspable(module_name, irregular_frames):
    module = get_perception(module_name)
    for needle, frame in irregular_frames:
        (detection,) = module.detect(frame, "needle")
        truth = oriented_box(needle.centreline(2000))
        assert np.linalg.norm(detection.position - truth.centre) < TOLERANCE_M[module_name]
        np.testing.assert_allclose(detection.dimensions[:2], truth.dimensions[:2], atol=0.0025)
        # The circle is only an approximation here, but it is reported and honest about it.
        assert detection.circle is not None and detection.circle.inlier_ratio < 0.95
        line = needle.centreline(2000)
        assert detection.grasp_candidates
        for grasp in detection.grasp_candidates:
            distances = np.linalg.norm(line - grasp.position, axis=1)
            assert distances.min() < 0.001
            # Jaws close perpendicular to the wire's local tangent.
            nearest = int(np.clip(np.argmin(distances), 1, len(line) - 2))
            tangent = line[nearest + 1, :2] - line[nearest - 1, :2]
            closing = np.array([math.cos(grasp.yaw), math.sin(grasp.yaw)])
            assert abs(closing @ tangent) / np.linalg.norm(tangent) < math.sin(math.radians(10))


_DIGEST_SCRIPT = """
import hashlib, sys
import numpy as np
from sufia.perception.base import get_perception
from sufia.records import CameraFrame, CameraIntrinsics
saved = np.load(sys.argv[1])
frame = CameraFrame(rgb=saved["rgb"], depth=saved["depth"], segmentation=saved["segmentation"],
    labels={int(k): str(v) for k, v in zip(saved["label_ids"], saved["label_names"])},
    intrinsics=CameraIntrinsics(*[float(v) if i > 1 else int(v) for i, v in enumerate(saved["intrinsics"])]),
    world_from_camera=saved["world_from_camera"], sim_time_s=0.0)
digest = hashlib.sha256()
for module in ("sim-segmentation", "color"):
    for name in ("needle", "vessel", "shunt", "tube"):
        for d in get_perception(module).detect(frame, name):
            for array in (d.position, d.orientation, d.dimensions, d.circle.centre if d.circle else np.zeros(0)):
                digest.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
            for g in d.grasp_candidates:
                digest.update(g.position.tobytes() + np.float64(g.yaw).tobytes())
print(digest.hexdigest())
"""


def test_detections_are_bitwise_identical_across_processes(busy_scene, tmp_path):
    import subprocess
    import sys

    _, frame = busy_scene
    k = frame.intrinsics
    saved = tmp_path / "frame.npz"
    np.savez(
        saved,
        rgb=frame.rgb,
        depth=frame.depth,
        segmentation=frame.segmentation,
        label_ids=np.array(list(frame.labels)),
        label_names=np.array(list(frame.labels.values())),
        intrinsics=np.array([k.width, k.height, k.fx, k.fy, k.cx, k.cy]),
        world_from_camera=frame.world_from_camera,
    )
    script = tmp_path / "digest.py"
    script.write_text(_DIGEST_SCRIPT)
    digests = {subprocess.run([sys.executable, str(script), str(saved)], capture_output=True, text=True, check=True).stdout for _ in range(2)}
    assert len(digests) == 1 and len(digests.pop().strip()) == 64
