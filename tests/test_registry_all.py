"""Every registered task and every registered perception module, whatever declares them.

Each task: its scenario is a pure function of the seed, its scene compiles and steps the same way
twice, MuJoCo raises no warning over its scene and its expert run, its expert solves it, and it
owns an instruction, success criteria and a reference plan that starts by looking. Each
perception module finds every whole task object in each task's first frame."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sufia.llm.prompt import load_template, render_system_prompt
from sufia.perception.base import get_perception, perception_names
from sufia.runner import environment_info
from sufia.tasks.base import get_task, task_names
from sufia.tasks.plan_text import Conversation

TASK_NAMES = task_names()
PERCEPTION_NAMES = perception_names()
SEED = 7
XY_TOLERANCE_M = 0.01  # a detection's box centre to the object's body origin, in the table plane


def mujoco_warnings(data: mujoco.MjData) -> dict[str, int]:
    return {mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(data.warning) if w.number}


class _Message:
    def __init__(self, role: str, content: str):
        self.role, self.content = role, content


@pytest.mark.parametrize("name", TASK_NAMES)
def test_task_is_deterministic_warning_free_and_solved_by_its_expert(name):
    task = get_task(name)
    scenario = task.sample_scenario(SEED)
    assert scenario == task.sample_scenario(SEED) and scenario.task == name
    assert task.sample_scenario(SEED + 1).params != scenario.params
    assert task.instruction.strip() and task.success_criteria.strip() and task.arms
    with task.build(scenario) as first, task.build(task.sample_scenario(SEED)) as second:
        assert first.scene_sha256 == second.scene_sha256
        for workspace in (first, second):
            workspace.step(200)
        assert first.checkpoint().sha256 == second.checkpoint().sha256
        assert mujoco_warnings(first.data) == {}
        task.expert(first)
        result = task.check(first)
        assert result.success, result.reason
        assert mujoco_warnings(first.data) == {}, f"MuJoCo warnings over {name}'s expert run"
        system = render_system_prompt(load_template(), environment_info(second))
    opening = task.reference_plan(Conversation.of([_Message("system", system), _Message("user", task.instruction)]))
    assert opening.startswith("Step: locate") and "detect_object(" in opening


@pytest.fixture(scope="module")
def first_frames():
    """Each task's first endoscope frame and the true position of each whole object in it."""
    frames = {}
    for name in TASK_NAMES:
        task = get_task(name)
        with task.build(task.sample_scenario(SEED)) as workspace:
            whole = {o.name for o in workspace.scene.objects if o.name == o.label and o.name in workspace.object_names()}
            frames[name] = (workspace.render(), {obj: workspace.object_pose(obj).position for obj in sorted(whole)})
    return frames


@pytest.mark.parametrize("module_name", PERCEPTION_NAMES)
def test_perception_module_finds_every_task_object(module_name, first_frames):
    module = get_perception(module_name)
    assert module.name == module_name
    for task_name, (frame, truth) in first_frames.items():
        assert truth, f"{task_name} has no whole object to detect"
        for obj, position in truth.items():
            detections = module.detect(frame, obj)
            assert detections, f"{module_name} found no {obj} in {task_name}'s first frame"
            nearest = min(float(np.linalg.norm(d.position[:2] - position[:2])) for d in detections)
            assert nearest < XY_TOLERANCE_M, (module_name, task_name, obj, nearest)
