"""Replaying recorded trials: exactly (recorded LLM, compared bit for bit) or counterfactually
(same scenario and initial state, a new model, prompt or perception module)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from sufia.errors import CheckFailed, UsageError
from sufia.planner.api import LEGACY_VERIFY_METHOD
from sufia.records import LLMRequest, LLMResponse, ModelInfo, SimCheckpoint
from sufia.replay.compare import Divergence, ReplayComparator
from sufia.replay.recorded import RecordedModel
from sufia.replay.recorded_video import RecordedVideo
from sufia.replay.recording import read_recording
from sufia.store.video import DEFAULT_VIDEO_RATE_HZ


class ReplayRefused(CheckFailed):
    """Strict replay of a trial recorded with another scene or software version."""


@dataclass
class ReplayReport:
    original_id: str
    replay_id: str | None
    mode: str  # "exact" or "counterfactual"
    changes: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    divergence: Divergence | None = None
    initial_state_identical: bool | None = None
    compared_records: int = 0
    original_outcome: str | None = None
    replay_outcome: str | None = None
    replay_reason: str | None = None

    @property
    def identical(self) -> bool:
        return self.mode == "exact" and self.divergence is None

    def as_dict(self) -> dict[str, Any]:
        divergence = None
        if self.divergence is not None:
            d = self.divergence
            divergence = {"stream": d.stream, "index": d.index, "field": d.field, "recorded": _plain(d.recorded),
                          "replayed": _plain(d.replayed), "sim_time_s": d.sim_time_s, "description": d.describe()}
        return {
            "original_id": self.original_id,
            "replay_id": self.replay_id,
            "mode": self.mode,
            "changes": self.changes,
            "identical": self.identical if self.mode == "exact" else None,
            "divergence": divergence,
            "initial_state_identical": self.initial_state_identical,
            "compared_records": self.compared_records,
            "original_outcome": self.original_outcome,
            "replay_outcome": self.replay_outcome,
            "replay_reason": self.replay_reason,
            "warnings": self.warnings,
        }


def _plain(value: Any) -> Any:
    import numpy as np

    if isinstance(value, np.ndarray):
        return f"array{value.shape} {value.dtype}"
    try:
        import json

        json.dumps(value)
        return value
    except TypeError:
        return repr(value)


def provenance_warnings(header, attachments: dict[str, bytes], workspace) -> list[str]:
    """What differs between the recording's software and scene and this software's, the grasp rule
    first (it decides what the arms hold, so a replay that diverges at a grasp is explained by it)."""
    from sufia.runner import trial_versions
    from sufia.sim.grasp import LEGACY_GRASP_RULE

    warnings = []
    now = trial_versions(header.scenario.get("grasp", "weld"))
    recorded_rule = header.versions.get("grasp_rule", LEGACY_GRASP_RULE)
    if recorded_rule != now["grasp_rule"]:
        warnings.append(f"software change: recorded with grasp rule {recorded_rule}, replaying with grasp rule {now['grasp_rule']}")
    recorded_platform = header.versions.get("platform")  # recorded since 2026-12-22
    if recorded_platform is not None and recorded_platform != now["platform"]:
        warnings.append(
            f"platform change: recorded on {recorded_platform}, replaying on {now['platform']}: their floating point "
            "differs (numerical kernels are chosen by CPU), so the replay may diverge from its first record"
        )
    for key in ("sufia", "mujoco"):
        if header.versions.get(key) != now.get(key):
            warnings.append(f"recorded with {key} {header.versions.get(key)}, replaying with {key} {now.get(key)}")
    recorded_weights = header.versions.get("perception_model_sha256")
    if recorded_weights is not None:
        warnings.extend(_perception_weights_warning(header.perception, recorded_weights))
    if recorded_model_bytes(attachments) != workspace.model_bytes:
        warnings.append(
            f"scene differs: the recorded scene (sha256 {header.scene_sha256[:12]}…) compiles to another model than the "
            f"one this software builds (scene sha256 {workspace.scene_sha256[:12]}…)"
        )
    return warnings


def _perception_weights_warning(perception: str, recorded_sha256: str) -> list[str]:
    """A learned perception module whose weights are not the recorded ones (the file was retrained or replaced)."""
    from sufia.perception.base import get_perception, perception_provenance

    try:
        now = perception_provenance(get_perception(perception)).get("perception_model_sha256")
    except UsageError as exc:  # the model file is gone: the replay itself reports it
        return [f"perception {perception}: {exc}"]
    if now != recorded_sha256:
        return [f"perception weights differ: recorded with {perception} sha256 {recorded_sha256[:12]}…, "
                f"replaying with sha256 {(now or 'none')[:12]}…"]
    return []


def recorded_model_bytes(attachments: dict[str, bytes]) -> bytes | None:
    """The compiled model a trial ran: its scene.mjb, or for files without one (sufia 0.1.0) its scene.xml compiled."""
    if "scene.mjb" in attachments:
        return attachments["scene.mjb"]
    if "scene.xml" not in attachments:
        return None
    import mujoco

    from sufia.sim.scene import model_bytes

    return model_bytes(mujoco.MjModel.from_xml_string(attachments["scene.xml"].decode()))


def replay_trial(
    store,
    trial_id: str,
    *,
    model: str | None = None,
    prompt_path=None,
    perception: str | None = None,
    strict: bool = False,
    force: bool = False,
    backend=None,
    cache: bool = False,
    sweep: dict[str, str] | None = None,
) -> ReplayReport:
    """Replay one trial. ``model`` None or "recorded" with no other change is an exact replay.
    ``sweep``: the sweep cell the replay fills (TrialSpec.sweep)."""
    from sufia.sim.scenario import Scenario
    from sufia.tasks.base import get_task

    summary = store.get(trial_id)
    if summary.imported:
        raise UsageError(f"trial {trial_id} was imported from a bag for review; it has no scenario to replay")
    trial = read_recording(store, trial_id)
    task = get_task(trial.header.task)
    scenario = Scenario.from_dict(trial.header.scenario)
    workspace = task.build(scenario)  # built once: checked here, then run
    try:
        return _replay_on(workspace, store, trial, summary, model, prompt_path, perception, strict, force, backend, cache, sweep)
    finally:
        workspace.close()  # run_trial closes it too; closing twice is harmless


def _replay_on(workspace, store, trial, summary, model, prompt_path, perception, strict, force, backend, cache,
               sweep=None) -> ReplayReport:
    from sufia.runner import TrialSpec, run_trial

    header, trial_id = trial.header, summary.id
    exact = (model in (None, "recorded")) and prompt_path is None and perception is None
    changes: dict[str, Any] = {}
    if model not in (None, "recorded"):
        changes["model"] = {"from": header.model.name, "to": model}
    if prompt_path is not None:
        changes["prompt"] = {"from": header.prompt.template_name, "to": str(prompt_path)}
    if perception is not None and perception != header.perception:
        changes["perception"] = {"from": header.perception, "to": perception}
    warnings = provenance_warnings(header, trial.attachments, workspace)
    if warnings and strict and not force:
        raise ReplayRefused(f"strict replay of {trial_id} refused: " + "; ".join(warnings) + " (use --force to replay anyway)")
    if not exact and model is None and header.model.provider == "recorded":
        raise UsageError(
            f"trial {trial_id} is itself an exact replay (of {header.parent_trial_id}); give --model, "
            "or replay the original"
        )
    comparator: ReplayComparator | _InitialStateProbe
    if exact:
        template = _recorded_template(trial, header)
        comparator = ReplayComparator(trial)
        backend = RecordedModel(
            header.model,
            trial.records_of(LLMRequest),
            trial.records_of(LLMResponse),
            on_divergence=comparator.note_llm_divergence,
        )
        changes = {"mode": "exact"}
    else:
        if cache and backend is None:
            from sufia.llm.registry import make_backend
            from sufia.replay.cache import CachingBackend, store_lookup

            backend = CachingBackend(make_backend(model or header.model.name, task=header.task), store_lookup(store))
        # A new --prompt may be a template or a plain instruction; resolve_prompt tells them apart.
        template = _recorded_template(trial, header) if _keeps_recorded_template(prompt_path) else None
    spec = TrialSpec(
        task=header.task,
        seed=header.seed,
        variant=header.variant,
        model=header.model.name if exact else (model or header.model.name),
        perception=perception or header.perception,
        instruction=header.prompt.instruction if prompt_path is None else None,
        surgeon="scripted" if header.surgeon == "interactive" else header.surgeon,
        parameters=dict(header.llm_parameters),
        parent_trial_id=trial_id,
        changes=changes,
        scenario=header.scenario,
        template=template,
        prompt_path=prompt_path,
        # The recorded template (a new instruction goes in the user message, not the system
        # prompt): send the system prompt exactly as recorded, so that what a later release adds
        # to the environment part (e.g. success criteria) never changes an old trial's conversation.
        system_prompt=header.prompt.rendered_system if _keeps_recorded_template(prompt_path) else None,
        # How verify_object located objects is part of the recorded environment (0.1.0: visible box).
        verify_method=header.config.get("verify_method", LEGACY_VERIFY_METHOD),
        video_rate_hz=float(header.config.get("video_rate_hz", DEFAULT_VIDEO_RATE_HZ)),
        sweep=sweep,
    )
    if not exact:
        comparator = _InitialStateProbe(trial.records_of(SimCheckpoint))
    scene_backend = None
    recorded_scene = header.config.get("scene_context")
    if recorded_scene is not None:
        # The recorded description is served again, in exact and counterfactual replays alike: it
        # is part of the recorded scene's inputs, and asking a vision model again is not a replay.
        scene_backend = RecordedModel(
            ModelInfo.model_validate(recorded_scene["model"]),
            trial.records_of(LLMRequest),
            trial.records_of(LLMResponse),
            on_divergence=comparator.note_llm_divergence if isinstance(comparator, ReplayComparator) else None,
            purpose="scene_context",
        )
        spec = replace(spec, scene_context=str(recorded_scene["model"]["name"]),
                       scene_context_parameters=dict(recorded_scene["parameters"]))
    report = ReplayReport(original_id=trial_id, replay_id=None, mode="exact" if exact else "counterfactual",
                          changes=changes, warnings=warnings)
    # An identical exact replay writes the recorded video frames again (the same bytes as rendering them).
    video = RecordedVideo(trial.video, trial.epoch_ns, comparator) if isinstance(comparator, ReplayComparator) else None
    new_summary = run_trial(spec, store, backend=backend, extra_sink=comparator, workspace=workspace,
                            scene_backend=scene_backend, recorded_video=video)
    report.replay_id = new_summary.id
    report.replay_outcome = new_summary.outcome
    report.replay_reason = new_summary.reason
    report.original_outcome = summary.outcome
    if isinstance(comparator, ReplayComparator):  # an exact replay
        report.divergence = comparator.finish()
        report.compared_records = comparator.compared
        report.initial_state_identical = comparator.first_checkpoint_identical
    else:
        report.initial_state_identical = comparator.identical
    return report


def _keeps_recorded_template(prompt_path) -> bool:
    if prompt_path is None:
        return True
    from pathlib import Path

    from sufia.llm.prompt import is_template_text

    try:
        return not is_template_text(Path(prompt_path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError):
        return False  # resolve_prompt reports the unreadable file


def _recorded_template(trial, header):
    from sufia.llm.prompt import load_template, template_from_text

    text = trial.attachments.get("prompt_template")
    if text is None:
        return load_template(None)
    return template_from_text(text.decode(), name=header.prompt.template_name)


class _InitialStateProbe:
    """Counterfactual replays only promise the same start: compare the first checkpoint."""

    def __init__(self, checkpoints: list[SimCheckpoint]):
        self.recorded = checkpoints[0] if checkpoints else None
        self.identical: bool | None = None

    def emit(self, record) -> None:
        if self.identical is None and isinstance(record, SimCheckpoint):
            self.identical = self.recorded is not None and self.recorded.state.tobytes() == record.state.tobytes()

