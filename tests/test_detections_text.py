"""The text detect_object prints is the only channel to the LLM; the reference planner parses it back."""

import numpy as np

from sufia.perception.base import CircleFit, Detection, GraspCandidate
from sufia.perception.detections_text import format_detections, parse_detections


def _needle(x: float) -> Detection:
    return Detection(
        name="needle",
        position=np.array([x, -0.0123, 0.0011]),
        orientation=np.eye(3),
        dimensions=np.array([0.04, 0.021, 0.0015]),
        pixel_count=420,
        circle=CircleFit(centre=np.array([x, -0.002, 0.001]), radius=0.0201, normal=np.array([0, 0, 1.0]), inlier_ratio=0.97),
        grasp_candidates=(GraspCandidate(np.array([x + 0.01, -0.01, 0.001]), 0.7854), GraspCandidate(np.array([x - 0.01, -0.01, 0.001]), -0.5)),
    )


def test_round_trip_keeps_every_instance_and_grasp():
    text = format_detections("needle", [_needle(0.01), _needle(-0.02)])
    parsed = parse_detections("Execution output:\n" + text + "\nverify_object('needle'): OK", "needle")
    assert [p.index for p in parsed] == [0, 1]
    assert np.allclose(parsed[1].position, [-0.02, -0.0123, 0.0011])
    assert parsed[0].circle_radius == 0.0201
    assert [round(g.yaw, 4) for g in parsed[0].grasps] == [0.7854, -0.5]
    assert np.allclose(parsed[0].grasps[1].position, [0.0, -0.01, 0.001])


def test_not_found_parses_to_nothing_and_latest_output_wins():
    first = format_detections("needle", [_needle(0.01)])
    second = format_detections("needle", [])
    assert "no instance of 'needle' found" in second
    assert parse_detections(first + "\n" + second, "needle") == []
    assert len(parse_detections(second + "\n" + first, "needle")) == 1
