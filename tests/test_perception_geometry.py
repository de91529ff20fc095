"""Geometry of the perception pipeline on exact synthetic data (no rendering)."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sufia.perception.geometry import back_project, drop_isolated_points, drop_silhouette_pixels, occluding_pixels, oriented_box
from sufia.perception.needle import fit_needle_circle, grasp_candidates, wrap_yaw
from sufia.records import CameraFrame, CameraIntrinsics


def _frame_from_depth(depth: np.ndarray, world_from_camera: np.ndarray, focal: float = 600.0) -> CameraFrame:
    height, width = depth.shape
    intrinsics = CameraIntrinsics(width, height, focal, focal, (width - 1) / 2, (height - 1) / 2)
    return CameraFrame(
        rgb=np.zeros((height, width, 3), np.uint8),
        depth=depth.astype(np.float32),
        segmentation=np.full((height, width), -1, np.int32),
        labels={},
        intrinsics=intrinsics,
        world_from_camera=world_from_camera,
        sim_time_s=0.0,
    )


def test_back_project_inverts_the_pinhole_projection():
    rng = np.random.default_rng(3)
    world_from_camera = np.eye(4)
    world_from_camera[:3, :3] = Rotation.from_euler("xyz", [170, 10, 35], degrees=True).as_matrix()
    world_from_camera[:3, 3] = [0.1, -0.05, 0.3]
    depth = rng.uniform(0.2, 0.4, size=(40, 60))
    frame = _frame_from_depth(depth, world_from_camera)
    mask = np.zeros(depth.shape, bool)
    mask[5:9, 10:30] = True
    points = back_project(frame, mask)
    assert points.shape == (80, 3)
    # Project back into the image: pixel coordinates and depths must come back exactly.
    camera_from_world = np.linalg.inv(world_from_camera)
    camera_points = points @ camera_from_world[:3, :3].T + camera_from_world[:3, 3]
    pixels = camera_points @ frame.intrinsics.matrix.T
    cols, rows = pixels[:, 0] / pixels[:, 2], pixels[:, 1] / pixels[:, 2]
    expected_rows, expected_cols = np.nonzero(mask)
    np.testing.assert_allclose(rows, expected_rows, atol=1e-4)
    np.testing.assert_allclose(cols, expected_cols, atol=1e-4)
    np.testing.assert_allclose(camera_points[:, 2], depth[mask], rtol=1e-6)


def test_back_project_skips_pixels_without_depth():
    depth = np.full((10, 10), 0.3)
    depth[2, 2] = np.nan
    depth[3, 3] = 0.0
    frame = _frame_from_depth(depth, np.eye(4))
    assert len(back_project(frame, np.ones((10, 10), bool))) == 98


def test_silhouette_pixels_that_see_the_background_are_dropped_but_a_thin_wire_is_kept():
    depth = np.full((20, 20), 0.30, np.float32)  # table
    depth[10, 2:18] = 0.295  # a one-pixel-wide wire 5 mm above it
    mask = np.zeros((20, 20), bool)
    mask[10, 2:18] = True
    mask[11, 5:8] = True  # mask bleeding onto table pixels next to the wire
    kept = drop_silhouette_pixels(depth, mask)
    assert kept[10, 2:18].all()
    assert not kept[11].any()


def test_something_in_front_along_the_outline_counts_as_occluding():
    depth = np.full((20, 20), 0.30, np.float32)
    depth[10, 2:18] = 0.295  # a wire above the table
    mask = depth < 0.299
    assert occluding_pixels(depth, mask) == 0  # only the table, behind it, around it
    depth[8:13, 12:15] = 0.25  # a jaw 4.5 cm nearer the camera across the wire's right part
    mask[8:13, 12:15] = False  # hiding it
    assert occluding_pixels(depth, mask) >= 3


def test_isolated_points_are_dropped():
    wire = np.column_stack((np.linspace(0, 0.03, 100), np.zeros(100), np.zeros(100)))
    strays = np.array([[0.01, 0.0, 0.04], [0.0101, 0.0, 0.0402]])  # two highlight pixels 4 cm above
    kept = drop_isolated_points(np.vstack((wire, strays)))
    assert len(kept) == 100 and kept[:, 2].max() == 0.0


def test_oriented_box_recovers_a_rotated_box():
    rng = np.random.default_rng(0)
    dims = np.array([0.04, 0.01, 0.004])
    local = rng.uniform(-0.5, 0.5, size=(4000, 3)) * dims
    local = np.vstack((local, np.array(np.meshgrid(*[[-0.5, 0.5]] * 3)).reshape(3, -1).T * dims))  # corners
    rotation = Rotation.from_euler("zyx", [50, 20, -10], degrees=True).as_matrix()
    centre = np.array([0.02, -0.03, 0.01])
    box = oriented_box(local @ rotation.T + centre)
    np.testing.assert_allclose(box.centre, centre, atol=1e-6)
    np.testing.assert_allclose(box.dimensions, dims, atol=1e-6)
    assert abs(abs(box.rotation[:, 0] @ rotation[:, 0]) - 1) < 1e-6
    assert np.linalg.det(box.rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(box.rotation.T @ box.rotation, np.eye(3), atol=1e-9)


def test_oriented_box_is_tight_for_a_square_footprint():
    # PCA alone is ambiguous for a square and can return the diagonal; the box must stay tight.
    xs, ys = np.meshgrid(np.linspace(-0.05, 0.05, 101), np.linspace(-0.05, 0.05, 101))
    square = np.column_stack((xs.ravel(), ys.ravel(), np.zeros(xs.size)))
    rotation = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    box = oriented_box(square @ rotation.T)
    np.testing.assert_allclose(box.dimensions[:2], [0.1, 0.1], atol=1e-6)


def _arc(centre, radius, start, stop, count, rng, noise=0.0003, z=0.001):
    angles = np.linspace(start, stop, count)
    points = np.column_stack((centre[0] + radius * np.cos(angles), centre[1] + radius * np.sin(angles), np.full(count, z)))
    return points + rng.normal(0, noise, points.shape)


def test_circle_fit_tolerates_outliers():
    rng = np.random.default_rng(1)
    arc = _arc((0.01, -0.02), 0.02, 0.3, 0.3 + math.pi, 400, rng)
    outliers = np.column_stack((rng.uniform(-0.03, 0.05, 80), rng.uniform(-0.06, 0.02, 80), rng.uniform(0, 0.004, 80)))
    fit = fit_needle_circle(np.vstack((arc, outliers)))
    assert fit is not None
    np.testing.assert_allclose(fit.centre[:2], [0.01, -0.02], atol=5e-4)
    assert fit.radius == pytest.approx(0.02, abs=3e-4)
    assert fit.normal[2] > 0.99
    assert 0.7 < fit.inlier_ratio < 0.9  # 400 of 480 points lie on the arc


def test_circle_fit_is_deterministic():
    rng = np.random.default_rng(2)
    points = _arc((0.0, 0.0), 0.02, 0.0, math.pi, 300, rng)
    first, second = fit_needle_circle(points), fit_needle_circle(points)
    assert np.array_equal(first.centre, second.centre) and first.radius == second.radius


def test_too_few_points_give_no_circle():
    assert fit_needle_circle(np.zeros((5, 3))) is None


def test_grasp_candidates_lie_on_the_arc_with_jaws_closing_radially():
    rng = np.random.default_rng(4)
    centre = np.array([0.01, -0.02])
    points = _arc(centre, 0.02, 0.5, 0.5 + math.pi, 500, rng, noise=0.0001)
    fit = fit_needle_circle(points)
    grasps = grasp_candidates(points, fit)
    assert len(grasps) == 5
    middle_angle = 0.5 + math.pi / 2
    # Middle first, then pairs symmetric about it, further out each time.
    offsets = [abs(math.atan2(*(g.position[:2] - centre)[::-1]) - middle_angle) for g in grasps]
    assert offsets[0] < 0.05 and offsets[1] == pytest.approx(offsets[2], abs=0.05) and offsets[3] > offsets[1]
    np.testing.assert_allclose(grasps[0].position[:2], centre + 0.02 * np.array([math.cos(middle_angle), math.sin(middle_angle)]), atol=5e-4)
    for grasp in grasps:
        radial = grasp.position[:2] - centre
        assert np.linalg.norm(radial) == pytest.approx(0.02, abs=5e-4)
        # Jaw closing direction parallel to the radial direction (undirected), yaw in [-pi/2, pi/2).
        assert -math.pi / 2 <= grasp.yaw < math.pi / 2
        assert abs(wrap_yaw(grasp.yaw - math.atan2(radial[1], radial[0]))) < math.radians(5)
        # Away from the tips: within the middle 70 % of the arc (0.35 of pi either side).
        angle = math.atan2(radial[1], radial[0])
        assert abs(wrap_yaw(angle - middle_angle)) <= 0.35 * math.pi + 0.05


def test_wrap_yaw_folds_opposite_directions_together():
    assert wrap_yaw(math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_yaw(math.radians(170)) == pytest.approx(math.radians(-10))
    assert wrap_yaw(-math.radians(100)) == pytest.approx(math.radians(80))
