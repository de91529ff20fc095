"""Public entry points behind ``sufia sim``: run a task's expert, render a task's first frame, describe tasks."""

from __future__ import annotations

import time
from pathlib import Path

from sufia.sim.images import instance_colours, write_frame_images
from sufia.tasks.base import get_task, task_names


def solve(task_name: str, seed: int, variant: str | None = None, perturbations: tuple[dict, ...] = ()) -> dict:
    """Build the scenario, run the task's expert, apply its checker."""
    task = get_task(task_name)
    scenario = task.sample_scenario(seed, variant, perturbations)
    started = time.perf_counter()
    with task.build(scenario) as workspace:
        task.expert(workspace)
        result = task.check(workspace)
        sim_time = workspace.sim_time
    return {
        "task": task.name,
        "seed": scenario.seed,
        "variant": scenario.variant,
        "success": result.success,
        "reason": result.reason,
        "metrics": result.metrics,
        "sim_time_s": sim_time,
        "wall_time_s": time.perf_counter() - started,
    }


def render(task_name: str, seed: int, out_dir: Path, variant: str | None = None) -> dict:
    """Write rgb.png, depth.png and segmentation.png of the scenario's initial state."""
    task = get_task(task_name)
    scenario = task.sample_scenario(seed, variant)
    with task.build(scenario) as workspace:
        frame = workspace.render()
        paths = write_frame_images(frame, Path(out_dir))
    return {
        "task": task.name,
        "seed": scenario.seed,
        "variant": scenario.variant,
        "files": paths,
        "labels": {str(k): v for k, v in frame.labels.items()},
        "segmentation_colours": instance_colours(frame.labels),
        "intrinsics": {"fx": frame.intrinsics.fx, "fy": frame.intrinsics.fy, "cx": frame.intrinsics.cx, "cy": frame.intrinsics.cy},
    }


def describe_tasks(tag: str | None = None) -> list[dict]:
    """Each registered task (with ``tag``: those tagged so): arms, variants, tags, instruction, criteria."""
    rows = []
    for name in task_names(tag):
        task = get_task(name)
        rows.append(
            {
                "name": name,
                "arms": list(task.arms),
                "variants": list(task.variants),
                "default_variant": task.default_variant,
                "tags": sorted(task.tags),
                "instruction": task.instruction,
                "success_criteria": task.success_criteria,
            }
        )
    return rows
