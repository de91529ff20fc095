"""A regulatory-style review of one trial, reconstructed from its recorded file alone.

``build_audit(store, trial_id)`` gathers the reviewer's summary (audit_summary.py), identity,
the success criteria in force, plots over sim time (audit_plots.py), the complete timeline, key
frames at each perception query with the detections drawn (audit_frames.py), outcome and
classification, reviewer annotations and the integrity check into an :class:`AuditDocument`;
render_audit.py turns it into html or markdown.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any

from sufia.errors import SufiaError
from sufia.records import (
    ApiCall,
    ApiResult,
    ArmState,
    CameraMeta,
    CodeBlock,
    Event,
    FrameRecord,
    LLMRequest,
    LLMResponse,
    TrialHeader,
    TrialOutcome,
)
from sufia.reports.annotations import Annotation, AnnotationLog, AnnotationTampered
from sufia.reports.audit_plots import trial_plots
from sufia.reports.audit_summary import audit_summary
from sufia.reports.failure import ClassifiedTrial, classify
from sufia.reports.tables import model_label
from sufia.sim.images import segmentation_image
from sufia.store.store import Store
from sufia.store.summary import TrialSummary
from sufia.store.timeline import TimelineEntry, timeline
from sufia.store.verification import verify_trial


@dataclass
class ReviewEntry:
    """One row of the review's timeline: a shared timeline entry (sufia.store.timeline) as a reviewer reads it."""

    index: int
    sim_time_s: float
    wall_time_s: float
    kind: str  # prompt, response, code, api_call, api_result, event, frame, outcome
    title: str
    body: str = ""
    safety: bool = False
    frame_index: int | None = None


@dataclass
class KeyFrame:
    frame_index: int
    sim_time_s: float
    query: str | None
    uri: str
    width: int
    height: int
    segmentation_uri: str = ""
    labels: dict[int, str] = field(default_factory=dict)
    overlay: Any = None  # audit_frames.FrameAnnotation: what is drawn on the colour image


@dataclass
class AuditDocument:
    summary: TrialSummary
    header: TrialHeader
    identity: list[tuple[str, str]]
    success_criteria: str
    timeline: list[ReviewEntry]
    key_frames: list[KeyFrame]
    outcome: TrialOutcome | None
    classification: ClassifiedTrial
    annotations: list[Annotation]
    annotation_problem: str | None
    integrity: dict[str, Any]
    record_counts: dict[str, int] = field(default_factory=dict)
    attachments: dict[str, int] = field(default_factory=dict)
    criteria: list[dict[str, Any]] = field(default_factory=list)  # each test beside its measured value
    summary_rows: list[tuple[str, str, str]] = field(default_factory=list)
    """What a reviewer reads first (audit_summary.audit_summary): (label, value, tone)."""
    plots_svg: str | None = None


def _pretty(value: Any) -> str:
    """One line when short (API arguments), indented when long."""
    compact = json.dumps(value, sort_keys=True, default=str, ensure_ascii=False)
    if len(compact) <= 100:
        return compact
    return json.dumps(value, indent=2, sort_keys=True, default=str, ensure_ascii=False)


def criteria_measured(task: str, metrics: dict[str, Any]) -> list[dict[str, Any]]:
    """The task's criteria, each next to what the checker measured at the end ('–': not measured)."""
    from sufia.tasks.base import criteria_table, get_task

    try:
        return criteria_table(get_task(task), metrics)
    except SufiaError:
        return []


def success_criteria_for(task: str) -> str:
    """The task's documented success criteria; a task module that is not installed is said so."""
    from sufia.tasks.base import get_task

    try:
        return get_task(task).success_criteria
    except SufiaError as exc:  # e.g. an imported bag's task name, or a task since removed
        return f"(task {task!r} is not registered: {exc})"


def _ended_at(started_at: str, wall_time_s: float) -> str:
    """Start time plus the recorded wall time (the file holds no separate end stamp)."""
    try:
        start = datetime.fromisoformat(started_at)
    except ValueError:
        return "–"
    return (start + timedelta(seconds=wall_time_s)).isoformat(timespec="milliseconds")


def _scene_context_identity(header: TrialHeader) -> list[tuple[str, str]]:
    """The --scene-context model of the trial, where it had one."""
    scene = header.config.get("scene_context")
    if not isinstance(scene, dict):
        return []
    model = scene.get("model", {})
    return [("Scene-context model", f"{model.get('name')} ({model.get('model_id')} at {model.get('base_url') or '–'})")]


def _identity(header: TrialHeader, summary: TrialSummary, responses: list[LLMResponse]) -> list[tuple[str, str]]:
    fingerprints = sorted({r.fingerprint for r in responses if r.fingerprint})
    served_ids = sorted({r.model_id for r in responses if r.model_id})
    model = header.model
    rows = [
        ("Trial id", header.trial_id),
        ("File status", summary.status + (" (incomplete file rewritten by `sufia store repair`; its outcome was never "
                                          "recorded)" if summary.status == "repaired" else "")),
        ("Started (UTC)", header.started_at),
        ("Ended (UTC)", _ended_at(header.started_at, summary.wall_time_s)),
        ("Wall time", f"{summary.wall_time_s:.3f} s"),
        ("Simulated time", f"{summary.sim_time_s:.3f} s"),
        ("Host", header.host),
        ("Operator", header.operator),
        ("Surgeon", header.surgeon),
        ("Task", header.task),
        ("Seed", str(header.seed)),
        ("Needle variant", header.variant or "–"),
        ("Model", model_label(summary)),
        ("Provider", model.provider),
        ("Model id", model.model_id + (f" (served as {', '.join(served_ids)})" if served_ids and served_ids != [model.model_id] else "")),
        ("Endpoint", model.base_url or "–"),
        ("Model fingerprint", ", ".join(fingerprints) or model.fingerprint or "–"),
        *_scene_context_identity(header),
        ("LLM parameters", _pretty(header.llm_parameters) if header.llm_parameters else "–"),
        ("Prompt template", f"{header.prompt.template_name} v{header.prompt.template_version}"),
        ("Prompt template sha256", header.prompt.template_sha256),
        ("Instruction", header.prompt.instruction),
        ("Perception module", header.perception),
        ("Scene sha256", header.scene_sha256),
        ("Software versions", ", ".join(f"{k} {v}" for k, v in sorted(header.versions.items()))),
        ("Replay of", header.parent_trial_id or "–"),
    ]
    if header.changes:
        rows.append(("Changes from parent", _pretty(header.changes)))
    if header.imported:
        rows.append(("Imported from", f"{header.source or 'a bag'} (recorded outside sufia; not replayable)"))
    return rows


def _prompt_body(request: LLMRequest, previous: list) -> str:
    """The messages an earlier request of the same conversation did not already show.

    Only a true prefix is elided: a request whose history differs from the previous one is shown whole.
    """
    is_continuation = bool(previous) and request.messages[: len(previous)] == previous
    new = request.messages[len(previous):] if is_continuation else request.messages
    parts = [f"[{len(previous)} earlier message(s) of this conversation are shown above]"] if is_continuation else []
    parts += [f"--- {m.role} ---\n{m.content}" for m in new]
    parts += [f"[image sent with the last message: camera frame {image.frame_index} as {image.media_type}, "
              f"sha256 {image.sha256}]" for image in request.images]
    if request.parameters:
        parts.append(f"parameters: {json.dumps(request.parameters, sort_keys=True)}")
    parts.append(f"request sha256: {request.request_sha256}")
    return "\n".join(parts)


def _purpose(record: LLMRequest | LLMResponse) -> str:
    """'Scene-context ' before the --scene-context call's titles; nothing before the planner's."""
    return "" if record.purpose == "planner" else record.purpose.replace("_", "-").capitalize() + " "


def review_entry(entry: TimelineEntry, previous_messages: list) -> ReviewEntry:
    """Title and body of one timeline entry; ``previous_messages`` is the conversation shown so far."""
    record = entry.record
    frame_index = None
    if isinstance(record, LLMRequest):
        kind, title, body = "prompt", f"{_purpose(record)}LLM request #{record.call_index} to {record.model_id}", _prompt_body(record, previous_messages)
    elif isinstance(record, LLMResponse):
        details = (f"tokens {record.usage.prompt_tokens} in / {record.usage.completion_tokens} out · "
                   f"latency {record.latency_s:.3f} s · finish {record.finish_reason} · attempts {record.attempts}"
                   + (" · cache hit" if record.cache_hit else ""))
        body = record.text + f"\n\n[{details}]" + (f"\nerror: {record.error}" if record.error else "")
        kind, title = "response", f"{_purpose(record)}LLM response #{record.call_index}"
    elif isinstance(record, CodeBlock):
        status = "ran" if record.accepted else f"refused: {record.rejection}"
        body = record.code + (f"\n--- stdout ---\n{record.stdout}" if record.stdout else "")
        body += f"\n--- exception ---\n{record.exception}" if record.exception else ""
        kind, title = "code", (f"Code block {record.block_index} (from LLM call {record.call_index}), {status}, "
                               f"{record.duration_s:.3f} s")
    elif isinstance(record, ApiCall):
        kind, title, body = "api_call", f"API call {record.call_id}: {record.function}", _pretty(record.arguments)
    elif isinstance(record, ApiResult):
        body = f"result: {_pretty(record.result)}" + (f"\nprinted:\n{record.printed}" if record.printed else "")
        body += f"\nerror: {record.error}" if record.error else ""
        kind, title = "api_result", f"API result {record.call_id}: {record.function}"
    elif isinstance(record, Event):
        kind, title, body = "event", f"Event {record.event}: {record.message}", _pretty(record.detail) if record.detail else ""
    elif isinstance(record, CameraMeta):
        kind, body = "frame", ""
        if entry.frame_recorded:
            title, frame_index = (f"Camera frame {record.frame_index} ({record.reason}"
                                  f"{': ' + record.query if record.query else ''})"), record.frame_index
        else:
            title = f"Camera frame {record.frame_index} ({record.reason}) — image not recorded"
    elif isinstance(record, TrialOutcome):
        kind, title = "outcome", f"Outcome: {record.outcome} — {record.reason}"
        body = _pretty(record.checker) if record.checker else ""
    else:
        raise TypeError(f"timeline entry of kind {entry.kind!r} has no review form")
    return ReviewEntry(entry.index, entry.sim_time_s, entry.wall_time_s, kind, title, body, entry.safety, frame_index)


def build_timeline(records: list[Any]) -> list[ReviewEntry]:
    """The review's rows over the trial's shared timeline."""
    rows: list[ReviewEntry] = []
    previous_messages: list[Any] = []  # the messages of the latest LLM request
    for entry in timeline(records):
        rows.append(review_entry(entry, previous_messages))
        if isinstance(entry.record, LLMRequest):
            previous_messages = list(entry.record.messages)
    return rows


def key_frames(records: list[Any], size: int = 384, perception: str | None = None) -> list[KeyFrame]:
    """The frames of perception queries and the one a scene-context model saw; with ``perception``, the
    detections drawn on them (audit_frames)."""
    from sufia.reports.audit_frames import annotated_frames
    from sufia.reports.thumbnails import png_data_uri

    drawn = annotated_frames(records, perception) if perception else {}
    frames = []
    for record in records:
        if isinstance(record, FrameRecord) and record.meta.reason in ("perception", "scene_context"):
            rgb, overlay = drawn.get(record.meta.frame_index, (record.frame.rgb, None))
            height, width = rgb.shape[:2]
            scale = min(size / width, size / height, 1.0)
            frames.append(KeyFrame(record.meta.frame_index, record.meta.sim_time_s, record.meta.query,
                                   png_data_uri(rgb, (size, size)), max(1, round(width * scale)), max(1, round(height * scale)),
                                   png_data_uri(segmentation_image(record.frame.segmentation), (size, size)),
                                   dict(sorted(record.meta.labels.items())), overlay))
    return frames


def _count_records(records: list[Any]) -> dict[str, int]:
    """How many records of each stream the file holds (kinds; arm states per arm; other topics of an imported bag)."""
    counts: dict[str, int] = {}
    for record in records:
        if isinstance(record, ArmState):
            name = f"{record.kind}/{record.arm}"
        else:
            name = str(getattr(record, "kind", None) or getattr(record, "topic", "?"))
        counts[name] = counts.get(name, 0) + 1
    return dict(sorted(counts.items()))


def run_verify(store: Store, trial_id: str) -> dict[str, Any]:
    """The integrity check of one trial as plain data (an unreadable trial is a failed check)."""
    try:
        return verify_trial(store, trial_id).as_dict()
    except SufiaError as exc:
        return {"ok": False, "error": str(exc)}


def build_audit(store: Store, trial_id: str) -> AuditDocument:
    summary = store.get(trial_id)
    trial_file = store.read_trial(trial_id)
    records = list(trial_file.records)
    header = trial_file.header
    log = AnnotationLog(store.path)
    try:
        annotations, problem = log.entries(trial_id), None
    except AnnotationTampered as exc:
        annotations, problem = [], str(exc)
    latest = annotations[-1].model_dump() if annotations else None
    outcomes = [r for r in records if isinstance(r, TrialOutcome)]
    attachments = getattr(trial_file, "attachments", {}) or {}
    outcome = outcomes[-1] if outcomes else None
    classification = classify(summary, latest)
    criteria = success_criteria_for(header.task)
    return AuditDocument(
        summary=summary,
        header=header,
        identity=_identity(header, summary, [r for r in trial_file.records_of(LLMResponse) if r.purpose == "planner"]),
        success_criteria=success_criteria_for(header.task),
        criteria=criteria_measured(header.task, trial_file.outcome.checker.get("metrics", {}) if trial_file.outcome else {}),
        timeline=build_timeline(records),
        key_frames=key_frames(records, perception=None if header.imported else header.perception),
        outcome=outcome,
        classification=classification,
        annotations=annotations,
        annotation_problem=problem,
        integrity=run_verify(store, trial_id),
        record_counts=_count_records(records),
        attachments={name: len(data) for name, data in sorted(attachments.items())},
        summary_rows=audit_summary(summary, outcome, classification, criteria, records),
        plots_svg=trial_plots(records),
    )
