"""``sufia sim solve`` and ``sufia sim render`` as a user runs them."""

import json
import subprocess
import sys

import numpy as np
from PIL import Image

SUFIA = [sys.executable, "-c", "from sufia.cli.main import main; main()"]


def _sufia(*args):
    return subprocess.run(SUFIA + list(args), capture_output=True, text=True)


def test_solve_prints_only_json_on_stdout():
    out = _sufia("sim", "solve", "--task", "needle_lift", "--seed", "3", "--format", "json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert set(result) == {"task", "seed", "variant", "grasp", "success", "reason", "metrics", "sim_time_s", "wall_time_s"}
    assert result["grasp"] == "weld"
    assert result["task"] == "needle_lift" and result["seed"] == 3 and result["variant"] == "N1"
    assert result["success"] is True and result["sim_time_s"] > 1.0


def test_render_writes_three_images_a_person_can_look_at(tmp_path):
    out = _sufia("sim", "render", "--task", "needle_handover", "--seed", "3", "--out", str(tmp_path))
    assert out.returncode == 0, out.stderr
    rgb = np.asarray(Image.open(tmp_path / "rgb.png"))
    depth = np.asarray(Image.open(tmp_path / "depth.png"))
    seg = np.asarray(Image.open(tmp_path / "segmentation.png"))
    assert rgb.shape == (512, 512, 3) and depth.shape == (512, 512) and seg.shape == (512, 512, 3)
    assert depth.max() - depth.min() > 100  # normalised, not a flat image
    assert len(np.unique(seg.reshape(-1, 3), axis=0)) >= 5  # table, pad, two arms, needle


def test_unknown_task_and_variant_are_usage_errors_listing_valid_names():
    out = _sufia("sim", "solve", "--task", "needle_lft", "--seed", "1")
    assert out.returncode == 2 and "needle_lift" in out.stderr and "needle_handover" in out.stderr
    out = _sufia("sim", "render", "--task", "needle_lift", "--variant", "N6", "--out", "/tmp/unused")
    assert out.returncode == 2 and "N1, N2, N3, N4, N5" in out.stderr
