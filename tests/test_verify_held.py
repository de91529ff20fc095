"""verify_object is fair to a needle held in the jaws: the jaws hide part of it, and the
position compared is that of the whole needle, not of its visible part."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from trial_helpers import open_store

from sufia.perception.base import get_perception
from sufia.planner.api import DEFAULT_VERIFY_TOLERANCE_M
from sufia.runner import TrialSpec, run_trial
from sufia.tasks.base import get_task

BENCH = Path(__file__).resolve().parent.parent / "bench" / "verify_held.py"


def _bench():
    spec = importlib.util.spec_from_file_location("verify_held", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_held_irregular_needle_verifies_at_the_default_tolerance():
    """N5 (irregular) is where the visible box strays most: the grasp hides one end of it."""
    bench = _bench()
    cases = [bench.one_case(get_task("needle_lift"), get_perception("sim-segmentation"), seed, "N5") for seed in range(4)]
    assert all(case["held"] and case["partly_occluded"] for case in cases), cases
    assert all(case["registered"] <= DEFAULT_VERIFY_TOLERANCE_M for case in cases), cases
    # The visible part alone would have failed at least one correctly held needle.
    assert any(case["visible-box"] > DEFAULT_VERIFY_TOLERANCE_M for case in cases), cases


def test_new_trials_record_the_verify_method_and_say_how_they_located_the_needle(tmp_path):
    store = open_store(tmp_path)
    summary = run_trial(TrialSpec(task="needle_lift", seed=3), store)
    trial = store.read_trial(summary.id, sensors=False)
    assert trial.header.config["verify_method"] == "registered"
    printed = [r.printed for r in trial.records if getattr(r, "kind", "") == "api_result" and r.function == "verify_object"]
    assert any("partly hidden: the whole needle is at" in text for text in printed), printed
