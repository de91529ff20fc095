"""Running trials: scenario -> workspace -> planner loop -> recorded trial file + index row.

This is the one place where the pieces are wired together; `sufia trial run` and replay call it.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from sufia.records import Event
from sufia.store.provenance import current_host, current_operator, floating_point_platform, software_versions, utc_now_iso
from sufia.store.video import DEFAULT_VIDEO_RATE_HZ
from sufia.video import VideoTap


@dataclass(frozen=True)
class TrialSpec:
    """What a user asks for; everything else is derived from it deterministically."""

    task: str
    seed: int
    variant: str | None = None
    model: str = "reference"
    perception: str = "sim-segmentation"
    prompt_path: Path | None = None
    instruction: str | None = None
    surgeon: str = "scripted"
    perturbations: tuple[dict, ...] = ()
    grasp: str = "weld"  # grasp mode, sufia.sim.grasp.GRASP_MODES
    parameters: dict[str, Any] | None = None  # None: the model registry entry's parameters
    operator: str | None = None
    parent_trial_id: str | None = None
    changes: dict[str, Any] = field(default_factory=dict)
    # Replay rebuilds from the recording itself: its scenario (with perturbations) and template.
    scenario: dict[str, Any] | None = None
    template: Any = None
    # Replay with the recorded template sends the recorded system prompt as it was rendered, so a
    # later change to what the environment part says never alters a recorded conversation.
    system_prompt: str | None = None
    verify_method: str | None = None  # None: the current default (replay passes the recorded one)
    # Endoscope video stream (CompressedImage) frames per simulated second; 0 records none.
    video_rate_hz: float = DEFAULT_VIDEO_RATE_HZ
    # The sweep cell this trial fills ({"id": sweep id, "cell": cell key}; sufia/sweep), recorded in config.
    sweep: dict[str, str] | None = None
    # --scene-context: the vision model (registry name) that describes the endoscope image before
    # planning (sufia.planner.scene_context); None: no scene context, the trial is as before.
    scene_context: str | None = None
    scene_context_parameters: dict[str, Any] | None = None  # None: the registry entry's, answer shortened


def trial_versions(grasp: str = "weld") -> dict[str, str]:
    """Versions recorded in a trial header; ``grasp_rule`` names the grasp rule of the trial's mode,
    ``platform`` the machine's floating point (store.provenance.floating_point_platform)."""
    from sufia.sim.grasp import grasp_rule_name

    return {**software_versions(), "grasp_rule": grasp_rule_name(grasp), "platform": floating_point_platform()}


def build_trial(spec: TrialSpec, backend=None, workspace=None):
    """Everything a trial needs, built but not run: task, scenario, workspace, backend, prompt.
    ``workspace``: one already built for this spec's scenario (replay builds it to check the scene)."""
    from sufia.llm.prompt import ResolvedPrompt, render_system_prompt, resolve_prompt
    from sufia.llm.registry import get_model_spec, make_backend
    from sufia.perception.base import get_perception
    from sufia.sim.scenario import Scenario
    from sufia.tasks.base import get_task

    task = get_task(spec.task)
    variant = task.resolve_variant(spec.variant)
    perception = get_perception(spec.perception)
    backend = backend or make_backend(spec.model, task=spec.task)
    parameters = get_model_spec(spec.model).request_parameters() if spec.parameters is None else dict(spec.parameters)
    resolved = resolve_prompt(spec.prompt_path, task.instruction, f"task {task.name}")
    if spec.template is not None:
        resolved = ResolvedPrompt(spec.template, resolved.instruction, resolved.instruction_source)
    if spec.instruction is not None:
        resolved = ResolvedPrompt(resolved.template, spec.instruction, "recorded")
    if spec.scenario is not None:
        scenario = Scenario.from_dict(spec.scenario)
    else:
        scenario = replace(task.sample_scenario(spec.seed, variant, perturbations=tuple(spec.perturbations)), grasp=spec.grasp)
    workspace = workspace or task.build(scenario)
    if spec.system_prompt is not None:
        system_prompt = spec.system_prompt
    else:
        system_prompt = render_system_prompt(resolved.template, environment_info(workspace, task))
    return task, scenario, workspace, backend, perception, resolved, system_prompt, parameters


def environment_info(workspace, task=None) -> dict[str, Any]:
    """The limited environment information the prompt gives: robots and their gripper poses, and
    the success criteria the checker applies that the instruction does not say (``notes``)."""
    robots = []
    for index, arm in enumerate(workspace.arms):
        position, yaw = workspace.controller.commanded_tip(arm)
        robots.append(
            {
                "index": index,
                "arm": arm,
                "position": tuple(round(float(v), 4) for v in position),
                "yaw": round(float(yaw), 4),
                "jaw": "open" if workspace.jaw_angle(arm) > 0.2 else "closed",
            }
        )
    info: dict[str, Any] = {"robots": robots, "objects": sorted(workspace.object_names())}
    criteria = task.prompt_criteria() if task is not None else ""
    if criteria:
        info["notes"] = criteria
    return info


def scene_context_for(spec: TrialSpec, backend=None):
    """The trial's SceneContext (None without --scene-context) and what the header records of it.
    ``backend``: one to use instead of the registry's (replay passes the recorded answers)."""
    if spec.scene_context is None:
        return None, None
    from sufia.llm.registry import get_model_spec, make_backend
    from sufia.planner.scene_context import SceneContext, scene_parameters

    parameters = (scene_parameters(get_model_spec(spec.scene_context).request_parameters())
                  if spec.scene_context_parameters is None else dict(spec.scene_context_parameters))
    backend = backend or make_backend(spec.scene_context)
    recorded = {"model": backend.info.model_dump(mode="json"), "parameters": parameters}
    return SceneContext(backend, parameters), recorded


def run_trial(
    spec: TrialSpec,
    store,
    *,
    backend=None,
    ask_surgeon: Callable[[str], str] | None = None,
    extra_sink=None,
    workspace=None,
    scene_backend=None,
    recorded_video=None,
):
    """Run one trial and record it; returns the index summary. ``scene_backend``: the vision model
    of ``spec.scene_context`` to use instead of the registry's (replay serves the recorded answer).
    ``recorded_video``: VideoTap's source of recorded frames (exact replay writes those it matches)."""
    from sufia.llm.prompt import prompt_info
    from sufia.perception.base import perception_provenance
    from sufia.planner.api import DEFAULT_VERIFY_METHOD
    from sufia.planner.loop import PlannerLoop
    from sufia.planner.sandbox_process import SandboxLimits, check_confinement
    from sufia.planner.sandbox_server import fork_server
    from sufia.records import ModelInfo, TrialHeader

    fork_server()  # starts importing now, while the scene is built
    limits = SandboxLimits.from_env()
    task, scenario, workspace, backend, perception, resolved, system_prompt, parameters = build_trial(spec, backend, workspace)
    try:
        scene, scene_config = scene_context_for(spec, scene_backend)
    except Exception:
        workspace.close()
        raise
    try:
        # The scripted planner is ours and may run unconfined; an LLM's code may not, unless the user says so.
        confinement_warning = check_confinement(trusted=bool(backend.info.scripted))
    except Exception:
        workspace.close()
        raise
    if confinement_warning:
        import sys

        print(f"warning: {confinement_warning}", file=sys.stderr)
    template, instruction = resolved.template, resolved.instruction
    verify_method = spec.verify_method or DEFAULT_VERIFY_METHOD
    trial_id = store.new_trial_id()
    info: ModelInfo = backend.info
    header = TrialHeader(
        trial_id=trial_id,
        task=spec.task,
        seed=spec.seed,
        variant=scenario.variant,
        scenario=scenario.as_dict(),
        model=info,
        prompt=prompt_info(resolved, system_prompt),
        perception=spec.perception,
        surgeon=spec.surgeon,
        llm_parameters=parameters,
        scene_sha256=workspace.scene_sha256,
        versions={**trial_versions(scenario.grasp), **perception_provenance(perception)},
        host=current_host(),
        operator=current_operator(spec.operator),
        started_at=utc_now_iso(),
        parent_trial_id=spec.parent_trial_id,
        changes=dict(spec.changes),
        config={"state_rate_hz": workspace.state_rate_hz, "checkpoint_rate_hz": workspace.checkpoint_rate_hz,
                "verify_method": verify_method,
                "video_rate_hz": spec.video_rate_hz, **({"sweep": dict(spec.sweep)} if spec.sweep else {}),
                **({"scene_context": scene_config} if scene_config is not None else {})},
    )
    # scene.xml is readable MJCF (MuJoCo writes 6 significant digits); scene.mjb is the exact model that ran;
    # scene_objects.json names each object's body, for the 3D scene viewers draw (store/markers.py).
    attachments = {"scene.xml": workspace.mjcf.encode(), "scene.mjb": workspace.model_bytes,
                   "prompt_template": template.text.encode(),
                   "scene_objects.json": json.dumps(workspace.object_bodies(), sort_keys=True).encode()}
    started = time.perf_counter()
    try:
        with store.recorder(header, attachments) as recorder:
            sink = recorder if extra_sink is None else _Tee(recorder, extra_sink)
            sink = _WallStamp(sink, lambda: time.perf_counter() - started)
            if spec.video_rate_hz > 0 and hasattr(recorder, "write_video_frame"):
                sink = VideoTap(sink, recorder, workspace, spec.video_rate_hz, recorded=recorded_video)
            loop = PlannerLoop(
                workspace=workspace,
                task=task,
                backend=backend,
                perception=perception,
                sink=sink,
                system_prompt=system_prompt,
                instruction=instruction,
                parameters=parameters,
                clock=lambda: time.perf_counter() - started,
                surgeon=spec.surgeon,
                ask_surgeon=ask_surgeon,
                verify_method=verify_method,
                sandbox_limits=limits,
                require_seccomp=confinement_warning is None,
                scene_context=scene,
            )
            sink.emit(workspace.checkpoint())
            result = loop.run()
            sink.emit(workspace.checkpoint())
            if extra_sink is not None:  # the recorder writes the outcome in finish()
                extra_sink.emit(result.outcome)
            return recorder.finish(result.outcome)
    finally:
        workspace.close()
        if scene is not None and scene_backend is None:
            scene.backend.close()


class _WallStamp:
    """Gives events from the simulator (grasp, release, perturbation), which know only sim time, the
    trial's wall time when they are emitted; replay does not compare wall times."""

    def __init__(self, sink, clock):
        self.sink, self.clock = sink, clock

    def emit(self, record) -> None:
        if isinstance(record, Event) and record.wall_time_s == 0.0:
            record = record.model_copy(update={"wall_time_s": self.clock()})
        self.sink.emit(record)


class _Tee:
    def __init__(self, *sinks):
        self.sinks = sinks

    def emit(self, record) -> None:
        for sink in self.sinks:
            sink.emit(record)
