"""Grasps are earned: the antipodal rule, the slip rule and the friction mode, through the real simulator.

Each grasp is one grasp-and-lift segment (sufia.tasks.grasp_probe) on the task's real scene: the
jaws at the expert's grasp point, descending, closing, lifting (or pulling the vessel rim)."""

from __future__ import annotations

import math
import os

import pytest
from chat_server import ChatServer, Reply
from trial_helpers import FAST_RETRY, open_store

from sufia.llm.registry import make_backend
from sufia.records import Event
from sufia.runner import TrialSpec, run_trial
from sufia.tasks.grasp_probe import GraspProbe

OBJECTS = [("needle", v) for v in ("N1", "N2", "N3", "N4", "N5")] + [("vessel_rim", None), ("shunt", None)]
MARGINAL_RIM_YAW = math.radians(25)  # inside the 26.6 degree cone, but with little friction left


@pytest.mark.parametrize(("probe", "variant"), OBJECTS, ids=[v or p for p, v in OBJECTS])
def test_the_right_yaw_engages_and_the_jaws_turned_90_degrees_do_not(probe, variant):
    with GraspProbe(probe, seed=0, variant=variant) as p:
        right = p.run(0.0)
        assert right.engaged and right.success and not right.slipped, right.reason
        turned = p.run(math.pi / 2)
    # Turned 90 degrees the jaws hold nothing: either the rule refuses the grasp (the object is
    # pushed), or, where the jaws pinch a curved wire across its arc inside the cone, the grasp
    # slips by the load rule as soon as it carries the needle, as the friction grasp loses it too.
    assert not turned.success, turned.reason
    if not turned.reason.startswith("not grasped: "):
        assert turned.slipped and turned.slip["kind"] == "slip" and turned.slip["reason"].startswith("grasp slipped: "), turned


def test_a_grasp_point_off_the_object_grasps_nothing():
    # 6 mm off the wire: the open jaws (7 mm apart at the tips) close beside the needle.
    with GraspProbe("needle", seed=0, variant="N1") as p:
        beside = p.run(0.0, 0.006)
    assert not beside.engaged and not beside.success


def test_a_marginal_grasp_slips_the_same_way_every_time():
    slips = []
    for _ in range(2):
        with GraspProbe("vessel_rim", seed=0) as p:
            result = p.run(MARGINAL_RIM_YAW)
        assert result.engaged and result.slipped and not result.success, result.reason
        slips.append(result.slip)
    assert slips[0] == slips[1]
    assert slips[0]["kind"] == "slip" and slips[0]["load_n"] > slips[0]["grip_n"] * slips[0]["friction_per_newton"]
    with GraspProbe("vessel_rim", seed=0) as p:
        assert p.run(0.0).success  # the same pull with the jaws across the wall holds


def _marginal_rim_plan(seed: int) -> str:
    """A plan that turns the jaws 25 degrees off across the wall, pulls and finishes without verifying."""
    from sufia.tasks.base import get_task
    from sufia.tasks.vessel_dilation import GRASP_BELOW_LEFT_POINT, PULL_DISTANCE

    task = get_task("vessel_dilation")
    with task.build(task.sample_scenario(seed)) as ws:
        left = task.state(ws).left_point()
    x, y, z = float(left[0]), float(left[1]), float(left[2] - GRASP_BELOW_LEFT_POINT)
    return (
        "Plan: grasp the rim and pull it left.\n```python\n"
        f"open_gripper(0)\nmove_gripper(0, [[{x}, {y}, {z + 0.027}]])\nrotate_gripper(0, {MARGINAL_RIM_YAW})\n"
        f"move_gripper(0, [[{x}, {y}, {z}]])\nclose_gripper(0)\nmove_gripper(0, [[{x - PULL_DISTANCE}, {y}, {z}]])\n"
        "task_completed()\n```"
    )


def test_a_marginal_grasp_that_slips_in_a_trial_is_an_execution_failure_and_slips_identically_again(tmp_path, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    store = open_store(tmp_path)
    plan = _marginal_rim_plan(0)
    results = []
    for _ in range(2):
        with ChatServer([Reply(plan)]) as server:
            backend = make_backend("gpt-4-turbo", base_url=server.base_url, retry=FAST_RETRY)
            results.append(run_trial(TrialSpec(task="vessel_dilation", seed=0, model="gpt-4-turbo"), store, backend=backend))
    slips = []
    for result in results:
        assert (result.outcome, result.failure_mode) == ("failure", "execution"), result.reason
        assert "lost without open_gripper" in result.reason
        events = [r for r in store.read_trial(result.id).records if isinstance(r, Event)]
        kinds = [e.event for e in events]
        assert kinds.index("grasp") < kinds.index("release") and "perturbation" not in kinds
        release = next(e for e in events if e.event == "release")
        assert release.detail["kind"] == "slip" and release.detail["reason"].startswith("grasp slipped: ")
        slips.append((release.sim_time_s, release.detail))
    assert slips[0] == slips[1]


# A fixed sample across objects and yaw errors: both modes must give the same outcome. It includes
# needles at 60 degrees, which the squeeze turns square in both modes, and the vessel rim at the
# task's depth (15 mm below the top, deeper than the 10.2 mm jaws): the stiff friction jaws stop with
# the wall at their root and grasp it there (held, as the weld mode's grasp is), while at 30 and 90
# degrees they are wedged open at their limit on it (not held; the weld rule refuses both).
AGREEMENT_SAMPLE = [
    ("needle", "N1", 0), ("needle", "N1", 90), ("needle", "N2", 60), ("needle", "N3", 15), ("needle", "N5", 75),
    ("vessel_rim", None, 0), ("vessel_rim", None, 30), ("vessel_rim", None, 90), ("shunt", None, 0), ("shunt", None, 60),
]


def test_weld_rule_and_friction_grasp_agree_on_a_fixed_sample():
    outcomes = {}
    objects = dict.fromkeys((probe, variant) for probe, variant, _ in AGREEMENT_SAMPLE)
    for mode in ("weld", "friction"):
        for probe, variant in objects:  # one compiled scene per object and mode
            with GraspProbe(probe, seed=1, variant=variant, grasp=mode) as p:
                for yaw_deg in [y for o, v, y in AGREEMENT_SAMPLE if (o, v) == (probe, variant)]:
                    outcomes[(mode, probe, variant, yaw_deg)] = p.run(math.radians(yaw_deg))
    for probe, variant, yaw_deg in AGREEMENT_SAMPLE:
        weld, friction = outcomes[("weld", probe, variant, yaw_deg)], outcomes[("friction", probe, variant, yaw_deg)]
        assert weld.success == friction.success, (probe, variant, yaw_deg, weld.reason, friction.reason)
    # The sample has both kinds of outcome, so agreeing is not trivial.
    assert {o.success for o in outcomes.values()} == {True, False}


def test_friction_mode_runs_the_expert_from_the_cli():
    import json
    import subprocess
    import sys

    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    done = subprocess.run([sys.executable, "-m", "sufia.cli", "sim", "solve", "--task", "needle_lift", "--seed", "1",
                           "--grasp", "friction", "--format", "json"], check=False, capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["grasp"] == "friction" and result["success"], result["reason"]
    bad = subprocess.run([sys.executable, "-m", "sufia.cli", "sim", "solve", "--task", "needle_lift", "--grasp", "glue"],
                         check=False, capture_output=True, text=True, env=env, timeout=300)
    assert bad.returncode == 2 and "unknown grasp mode 'glue'" in bad.stderr


def test_the_quick_slip_check_clears_only_loads_the_slip_rule_holds(monkeypatch):
    """grasp_slip.clearly_holds skips load() only where load() finds no slip: checked at every slip
    check of grasps that hold, that slip at once and that slip marginally, against load() itself."""
    from sufia.sim import grasp_slip

    exact_load, quick = grasp_slip.load, grasp_slip.clearly_holds
    verdicts: list[tuple[bool, str | None]] = []

    def both(*where):
        data, eq_id = where[1], where[2]
        assert grasp_slip._weld_force_floats(data, eq_id) == tuple(grasp_slip.weld_force(data, eq_id).tolist())
        verdicts.append((quick(*where), exact_load(*where).slip_reason()))
        return verdicts[-1][0]

    monkeypatch.setattr(grasp_slip, "clearly_holds", both)
    results = []
    with GraspProbe("needle", seed=0, variant="N4") as p:
        results += [p.run(0.0), p.run(math.pi / 2)]
    with GraspProbe("vessel_rim", seed=0) as p:
        results += [p.run(0.0), p.run(MARGINAL_RIM_YAW)]
    assert any(r.slipped for r in results) and any(r.success for r in results)
    cleared = [why for clear, why in verdicts if clear]
    assert cleared and all(why is None for why in cleared)
    # every slip the probes saw was found by load() after the quick check declined
    assert sum(1 for clear, why in verdicts if not clear and why is not None) == sum(r.slipped for r in results)
