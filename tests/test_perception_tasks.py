"""Both perception modules on frames of the real task workspaces, against simulator ground truth."""

import math
from functools import partial

import numpy as np
import pytest

from sufia.perception.base import get_perception
from sufia.perception.geometry import oriented_box
from sufia.records import CameraFrame
from sufia.sim.scene import PAD_TOP, SceneObject, build_scene
from sufia.sim.workspace import Workspace
from sufia.tasks.base import get_task
from sufia.tasks.needle_lift import HOME
from sufia.tasks.needles import VARIANTS, NeedleSpec, needle_spec
from sufia.tasks.plan_text import GRASP_DEPTH_M

MODULES = ("sim-segmentation", "color")
TOLERANCE_M = {"sim-segmentation": 0.002, "color": 0.004}  # the project's accuracy requirement
SEEDS = (0, 1, 2)
SEMICIRCLES = ("N1", "N2", "N3")


def _dense_centreline(spec: NeedleSpec) -> np.ndarray:
    return np.vstack([spec.point_at(t)[0] for t in np.linspace(0.0, 1.0, 1500)])


def _semicircle_centre_in_body(spec: NeedleSpec) -> np.ndarray:
    """The semicircle's centre in the needle body frame (origin at the centreline's box centre)."""
    raw = np.asarray(spec.centreline)
    return np.array([*(-(raw.min(axis=0) + raw.max(axis=0)) / 2), 0.0])


class NeedleTruth:
    def __init__(self, workspace: Workspace, spec: NeedleSpec):
        pose = workspace.object_pose("needle")
        rotation = workspace.object_rotation("needle")
        self.spec = spec
        self.body_position = pose.position
        self.centreline = pose.position + _dense_centreline(spec) @ rotation.T
        self.circle_centre = pose.position + rotation @ _semicircle_centre_in_body(spec)


@pytest.fixture(scope="module")
def needle_frames() -> list[tuple[NeedleTruth, CameraFrame]]:
    task = get_task("needle_lift")
    frames = []
    for variant in VARIANTS:
        for seed in SEEDS:
            with task.build(task.sample_scenario(seed, variant)) as workspace:
                frames.append((NeedleTruth(workspace, needle_spec(variant)), workspace.render()))
    return frames


@pytest.mark.parametrize("module_name", MODULES)
def test_needle_position_within_tolerance_on_every_variant(module_name, needle_frames):
    module, tolerance = get_perception(module_name), TOLERANCE_M[module_name]
    for truth, frame in needle_frames:
        (detection,) = module.detect(frame, "needle")
        variant = truth.spec.variant
        if variant in SEMICIRCLES:
            # The needle body sits at the centre of its centreline's box: what the detector reports.
            assert np.linalg.norm(detection.position - truth.body_position) < tolerance, variant
            assert np.linalg.norm(detection.circle.centre - truth.circle_centre) < tolerance, variant
            radius = float(np.linalg.norm(np.asarray(truth.spec.centreline)[0]))
            assert detection.circle.radius == pytest.approx(radius, abs=0.001), variant
            assert detection.circle.inlier_ratio > 0.9
        else:
            # Irregular needles: the body frame's box is not the tightest box, so compare with the
            # tightest box of the true centreline. Their circle fit is only approximate (reported).
            assert np.linalg.norm(detection.position - oriented_box(truth.centreline).centre) < tolerance, variant
            assert detection.circle is not None
        assert detection.circle.normal[2] > 0.98  # lying flat


@pytest.mark.parametrize("module_name", MODULES)
def test_grasp_candidates_are_on_the_wire_and_close_across_it(module_name, needle_frames):
    module = get_perception(module_name)
    for truth, frame in needle_frames:
        (detection,) = module.detect(frame, "needle")
        assert len(detection.grasp_candidates) >= 2
        for grasp in detection.grasp_candidates:
            distances = np.linalg.norm(truth.centreline - grasp.position, axis=1)
            # On the visible top of the wire: one wire radius from its centre line, give or take.
            assert distances.min() < truth.spec.wire_radius + 0.0005, truth.spec.variant
            nearest = int(np.clip(np.argmin(distances), 1, len(distances) - 2))
            assert 0.1 * len(distances) < nearest < 0.9 * len(distances)  # away from the ends
            tangent = truth.centreline[nearest + 1, :2] - truth.centreline[nearest - 1, :2]
            closing = np.array([math.cos(grasp.yaw), math.sin(grasp.yaw)])
            assert abs(closing @ tangent) / np.linalg.norm(tangent) < math.sin(math.radians(10)), truth.spec.variant


@pytest.mark.parametrize("module_name", MODULES)
@pytest.mark.parametrize("variant", VARIANTS)
def test_the_first_grasp_candidate_lifts_the_needle(module_name, variant):
    """Perception's grasp drives the simulated arm: pick there, lift, and the task checker agrees."""
    task = get_task("needle_lift")
    with task.build(task.sample_scenario(0, variant)) as workspace:
        (detection,) = get_perception(module_name).detect(workspace.render(), "needle")
        assert not detection.partly_occluded  # nothing in front of a needle on the pad
        grasp = detection.grasp_candidates[0]
        controller = workspace.controller
        x, y, z = grasp.position
        controller.open_jaw("PSM1")
        controller.move_to("PSM1", (x, y, z + 0.02), grasp.yaw)
        # Where the jaws hovering 2 cm above the needle hide part of it, the detection says so.
        (hovered,) = get_perception(module_name).detect(workspace.render(), "needle")
        if hovered.pixel_count < 0.9 * detection.pixel_count:
            assert hovered.partly_occluded
        # Close below the detected top surface, as the reference planner does: jaw tips on the
        # wire's crown only push it (the antipodal grasp rule).
        controller.move_to("PSM1", (x, y, z - GRASP_DEPTH_M), speed=0.015)
        controller.close_jaw("PSM1")
        controller.move_to("PSM1", (x, y, 0.045))
        controller.hold(0.3)
        result = task.check(workspace)
        assert result.success, result.reason
        # The lifted needle is still seen, in the jaws, where it now is.
        (lifted,) = get_perception(module_name).detect(workspace.render(), "needle")
        needle_z = workspace.object_pose("needle").position[2]
        assert abs(lifted.position[2] - needle_z) < 0.005


@pytest.mark.parametrize("module_name", MODULES)
def test_a_hidden_needle_is_not_found(module_name):
    task = get_task("needle_lift")
    scenario = task.sample_scenario(0, perturbations=({"kind": "hide_object", "object": "needle"},))
    with task.build(scenario) as workspace:
        assert get_perception(module_name).detect(workspace.render(), "needle") == []


@pytest.fixture(scope="module")
def two_needle_workspace():
    """The real workspace (arms, pad, lights, endoscope) with an N1 and an N3 needle."""
    task = get_task("needle_lift")
    scenario = task.sample_scenario(0)
    builders, objects = [], []
    for name, variant, xy, yaw in (("needle", "N1", (-0.02, 0.01), 0.4), ("needle_b", "N3", (0.035, -0.01), 2.2)):
        spec = needle_spec(variant)
        builders.append(partial(spec.add_to, name=name, position=(*xy, PAD_TOP + spec.wire_radius), yaw=yaw))
        objects.append(SceneObject(name, "needle", body=name, graspable=True))
    scene = build_scene(task.arms, objects, builders=builders)
    with Workspace(scene, scenario, HOME) as workspace:
        yield workspace


@pytest.mark.parametrize("module_name", MODULES)
def test_two_needles_give_two_detections(module_name, two_needle_workspace):
    detections = get_perception(module_name).detect(two_needle_workspace.render(), "needle")
    assert len(detections) == 2
    truth = sorted((two_needle_workspace.object_pose(n).position for n in ("needle", "needle_b")), key=lambda p: p[0])
    for detection, position in zip(detections, truth):  # detections come ordered by x
        assert np.linalg.norm(detection.position - position) < TOLERANCE_M[module_name]
    radii = sorted(d.circle.radius for d in detections)
    assert radii == pytest.approx([0.015, 0.020], abs=0.001)


@pytest.mark.parametrize("module_name", MODULES)
def test_vessel_is_found_with_its_size(module_name):
    task = get_task("vessel_dilation")
    for seed in (0, 1):
        with task.build(task.sample_scenario(seed)) as workspace:
            frame = workspace.render()
            geo = task.state(workspace).geo
        (vessel,) = get_perception(module_name).detect(frame, "vessel")
        tolerance = TOLERANCE_M[module_name] / 2
        np.testing.assert_allclose(vessel.position[:2], geo.centre, atol=tolerance)
        vertical = int(np.argmax(np.abs(vessel.orientation[2])))
        assert abs(vessel.orientation[2, vertical]) > 0.99  # an upright ring
        assert vessel.dimensions[vertical] == pytest.approx(geo.height, abs=0.003)
        outer_diameter = 2 * geo.radius + geo.wall_thickness
        across = [vessel.dimensions[i] for i in range(3) if i != vertical]
        assert across == pytest.approx([outer_diameter, outer_diameter], abs=tolerance)
        assert get_perception(module_name).detect(frame, "needle") == []


@pytest.mark.parametrize("module_name", MODULES)
def test_shunt_and_tube_are_found_along_their_axes(module_name):
    task = get_task("shunt_insertion")
    for seed in (0, 1):
        with task.build(task.sample_scenario(seed)) as workspace:
            frame = workspace.render()
            shunt_geo, tube_geo = task.geometries(workspace)
            shunt_position = workspace.object_pose("shunt").position
        module, tolerance = get_perception(module_name), TOLERANCE_M[module_name] / 2
        (shunt,) = module.detect(frame, "shunt")
        np.testing.assert_allclose(shunt.position[:2], shunt_position[:2], atol=tolerance)
        assert shunt.dimensions[0] == pytest.approx(shunt_geo.length, abs=0.002)
        axis = np.array([math.cos(shunt_geo.yaw), math.sin(shunt_geo.yaw), 0.0])
        assert abs(shunt.orientation[:, 0] @ axis) > 0.99
        (tube,) = module.detect(frame, "tube")
        assert tube.position[0] == pytest.approx(tube_geo.centre[0], abs=tolerance)
        # The oblique endoscope sees the tube's near (-y) side: its visible box leans that way.
        assert tube.position[1] == pytest.approx(tube_geo.centre[1], abs=tube_geo.outer_radius / 2)
        assert tube.dimensions[0] == pytest.approx(tube_geo.length, abs=0.002)
        assert abs(tube.orientation[0, 0]) > 0.99  # the bore runs along world x
        assert module.detect(frame, "needle") == [] and module.detect(frame, "vessel") == []
