"""The SuFIA planner loop: prompt -> LLM -> code blocks -> confined worker -> API -> feedback.

The code runs in a worker process (sufia.planner.sandbox_process); its API calls come back here,
where they are validated, executed and recorded. A limit the code reached (deadline, memory, API
calls, waypoints) or a worker that died is an error like any exception, told to the LLM.

A trial ends when the LLM calls task_completed(), when control goes back to the surgeon, when
the error budget is spent (5 errors, the paper's limit), when the turn limit is reached, when
the model endpoint cannot be used (any LLMError: refused connection, DNS, TLS, 401/403/404, a
protocol mismatch, a timeout after the retries, an exhausted recording; or the trial's LLM time
budget is spent), or when the surgeon interrupts (Ctrl-C).

Outcome and failure mode (applied automatically; reviewers may override by annotation):
- success: the task's checker passes at the end and control was not handed back.
- transferred: transfer_control() was called and the (scripted) surgeon took over.
- interrupted: the surgeon pressed Ctrl-C.
- error: infrastructure, not the model: the LLM endpoint could not be used. ``error_cause``
  names why; such trials are left out of success rates and pairs.
- failure, execution: the checker fails although the plan was carried out, and the record shows
  the physics failed it: the target was grasped and the grasp was then lost without an
  open_gripper command (slip or drop).
- failure, planning: everything else: the error limit or turn limit was reached, the LLM never
  finished, or it finished with the task not done (wrong target, missing step).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from sufia.llm.base import LLMBackend, LLMError, LLMReply, request_record
from sufia.planner import feedback
from sufia.planner.api import DEFAULT_VERIFY_METHOD, RobotAPI
from sufia.planner.code_blocks import extract_code_blocks
from sufia.planner.sandbox_process import CodeWorker, SandboxLimits
from sufia.records import CameraMeta, ChatMessage, Event, FrameRecord, ImageReference, LLMPurpose, RecordSink, TrialOutcome
from sufia.text_safety import escape_surrogates_in

if TYPE_CHECKING:
    from sufia.perception.base import PerceptionModule
    from sufia.planner.scene_context import SceneContext
    from sufia.sim.workspace import Workspace
    from sufia.tasks.base import Task

MAX_ERRORS = 5
MAX_TURNS = 15
# Wall time a trial may spend waiting for the LLM, all calls together; each call is bounded by
# its RetryPolicy, so a hung endpoint ends a trial within this plus one call.
LLM_BUDGET_S = 600.0


@dataclass
class LoopResult:
    outcome: TrialOutcome
    messages: list[ChatMessage]


class _GraspWatcher:
    """Tees records to the real sink and notes grasps lost without an open_gripper command."""

    def __init__(self, sink: RecordSink):
        self.sink = sink
        self.commanded_release = False
        self.grasped: set[str] = set()
        self.lost: list[str] = []

    def emit(self, record) -> None:
        kind = getattr(record, "kind", None)
        if kind == "event" and record.event == "grasp":
            self.grasped.add(str(record.detail.get("object", "")))
        elif kind == "event" and record.event == "release" and not self.commanded_release:
            self.lost.append(str(record.detail.get("object", "")))
        elif kind == "api_call" and record.function == "open_gripper":
            self.commanded_release = True
        elif kind == "api_result" and record.function == "open_gripper":
            self.commanded_release = False
        self.sink.emit(record)


@dataclass
class PlannerLoop:
    workspace: Workspace
    task: Task
    backend: LLMBackend
    perception: PerceptionModule
    sink: RecordSink
    system_prompt: str
    instruction: str
    parameters: dict
    clock: Callable[[], float]
    surgeon: str = "scripted"
    ask_surgeon: Callable[[str], str] | None = None
    max_errors: int = MAX_ERRORS
    max_turns: int = MAX_TURNS
    llm_budget_s: float = LLM_BUDGET_S
    verify_method: str = DEFAULT_VERIFY_METHOD
    sandbox_limits: SandboxLimits | None = None
    require_seccomp: bool = True  # False only where the caller accepted unconfined code (check_confinement)
    scene_context: SceneContext | None = None  # --scene-context: a vision model describes the scene first
    _errors: int = field(default=0, init=False)
    _llm_calls: int = field(default=0, init=False)
    _blocks: int = field(default=0, init=False)
    _llm_seconds: float = field(default=0.0, init=False)
    _infrastructure: tuple[str, str] | None = field(default=None, init=False)  # (cause, message): the endpoint failed

    def _event(self, event: str, message: str, **detail) -> None:
        self.watcher.emit(
            Event(event=event, message=message, detail=detail, sim_time_s=self.workspace.sim_time, wall_time_s=self.clock())
        )

    def run(self) -> LoopResult:
        self.watcher = _GraspWatcher(self.sink)
        self.workspace.sink = self.watcher
        self.api = RobotAPI(self.workspace, self.perception, self.watcher, self.clock, verify_method=self.verify_method)
        with CodeWorker(self.sandbox_limits, require_seccomp=self.require_seccomp) as self.code_worker:
            return self._run()

    def _run(self) -> LoopResult:
        instruction = self.instruction
        if self.scene_context is not None:
            try:
                description = self._describe_scene(self.scene_context)
            except KeyboardInterrupt:
                self._event("interrupted", "the surgeon took control (Ctrl-C)")
                return LoopResult(self._outcome("interrupted", "the surgeon took control (Ctrl-C)"), [])
            if description is None:  # the vision endpoint failed: no planning without the context asked for
                return LoopResult(self._outcome(None, ""), [])
            from sufia.planner.scene_context import with_scene_description

            instruction = with_scene_description(instruction, description)
        messages = [ChatMessage(role="system", content=self.system_prompt), ChatMessage(role="user", content=instruction)]
        end_reason = ""
        try:
            while True:
                if self._llm_calls >= self.max_turns:
                    end_reason = f"turn limit of {self.max_turns} LLM calls reached without task_completed()"
                    self._event("error_limit", end_reason, limit="turns")
                    break
                reply_text = self._ask(messages)
                if reply_text is None:  # the endpoint failed: nothing the model did
                    break
                messages.append(ChatMessage(role="assistant", content=reply_text))
                sent_back = self._execute(reply_text)
                if self.api.state.transferred:
                    follow_up = self._surgeon_follow_up()
                    if follow_up is None:
                        end_reason = f"control transferred to the surgeon: {self.api.state.transfer_reason}"
                        break
                    self.api.state.transferred = False
                    messages.append(ChatMessage(role="user", content=sent_back + "\n\nThe surgeon says: " + follow_up))
                    continue
                if self.api.state.completed:
                    end_reason = "task_completed() called"
                    break
                if self._errors >= self.max_errors:
                    end_reason = f"error limit of {self.max_errors} reached"
                    self._event("error_limit", end_reason, errors=self._errors)
                    break
                messages.append(ChatMessage(role="user", content=sent_back))
        except KeyboardInterrupt:
            self._event("interrupted", "the surgeon took control (Ctrl-C)")
            return LoopResult(self._outcome("interrupted", "the surgeon took control (Ctrl-C)"), messages)
        return LoopResult(self._outcome(None, end_reason), messages)

    # ---- one LLM turn --------------------------------------------------------------------
    def _ask(self, messages: list[ChatMessage]) -> str | None:
        if self._llm_seconds > self.llm_budget_s:  # a slow endpoint, not a model mistake
            message = f"the trial's LLM time budget of {self.llm_budget_s:g} s is spent ({self._llm_seconds:.0f} s)"
            self._infrastructure = ("LLM time budget", message)
            self._event("infrastructure_error", message, cause="LLM time budget", kind="timeout")
            return None
        call_index = self._llm_calls
        self._llm_calls += 1
        reply = self._exchange(self.backend, call_index, messages, self.parameters, purpose="planner",
                               send=lambda: self.backend.complete(list(messages), dict(self.parameters)))
        return None if reply is None else reply.text

    def _exchange(self, backend: LLMBackend, call_index: int, messages: list[ChatMessage], parameters: dict, *,
                  purpose: LLMPurpose, send: Callable[[], LLMReply], images: tuple[ImageReference, ...] = ()) -> LLMReply | None:
        """One recorded LLM call: the request record, the call, then its reply (or its failure) record.
        None when the endpoint failed, which ends the trial as an infrastructure error."""
        model_id = backend.info.model_id
        self.watcher.emit(request_record(call_index, model_id, messages, parameters, purpose=purpose, images=images,
                                         sim_time_s=self.workspace.sim_time, wall_time_s=self.clock()))
        started = time.monotonic()
        try:
            reply = send()
        except LLMError as exc:
            self.watcher.emit(exc.to_record(call_index, model_id=model_id, purpose=purpose,
                                            sim_time_s=self.workspace.sim_time, wall_time_s=self.clock()))
            scene = purpose == "scene_context"
            self._infrastructure = (exc.cause, f"scene context: {exc}" if scene else str(exc))
            self._event("infrastructure_error", f"{'scene-context' if scene else 'LLM'} call failed: {exc}",
                        cause=exc.cause, kind=exc.kind)
            return None
        finally:
            self._llm_seconds += time.monotonic() - started
        if not reply.model_id:
            reply.model_id = model_id
        # A lone surrogate in the answer (JSON allows "\ud800") must not stop the recorder.
        reply.text, reply.raw = escape_surrogates_in(reply.text), escape_surrogates_in(reply.raw)
        self.watcher.emit(reply.to_record(call_index, purpose=purpose, sim_time_s=self.workspace.sim_time, wall_time_s=self.clock()))
        return reply

    # ---- scene context (before planning) ------------------------------------------------------
    def _describe_scene(self, scene: SceneContext) -> str | None:
        """Render the endoscope frame as perception does, record it, and ask the vision model about
        it; the description, or None when the endpoint failed (an infrastructure error, as for the planner)."""
        import hashlib

        from sufia.planner.scene_context import png_bytes, scene_messages

        frame = self.workspace.render()
        frame_index = self.api.state.frames
        self.api.state.frames += 1  # perception frames keep unique indices after this one
        self.watcher.emit(FrameRecord(frame=frame, meta=CameraMeta(
            frame_index=frame_index, reason="scene_context", labels={int(k): v for k, v in frame.labels.items()},
            world_from_camera=frame.world_from_camera.tolist(), sim_time_s=frame.sim_time_s, wall_time_s=self.clock(),
        )))
        image = png_bytes(frame.rgb)
        reference = ImageReference(frame_index=frame_index, sha256=hashlib.sha256(image).hexdigest())
        messages = scene_messages(self.instruction)
        call_index = -1  # scene-context calls count down, so the planner's keep 0, 1, ...
        model_id = scene.backend.info.model_id
        reply = self._exchange(scene.backend, call_index, messages, scene.parameters, purpose="scene_context", images=(reference,),
                               send=lambda: scene.backend.complete_with_image(list(messages), dict(scene.parameters), image))
        if reply is None:
            return None
        if not reply.text.strip():
            message = f"scene context: model {scene.backend.info.name!r} ({model_id}) gave an empty description"
            self._infrastructure = ("empty scene description", message)
            self._event("infrastructure_error", message, cause="empty scene description", kind="malformed")
            return None
        return reply.text

    def _execute(self, text: str) -> str:
        """Run the answer's code blocks in order; return the feedback message for the LLM."""
        blocks = extract_code_blocks(text)
        if not blocks:
            self._errors += 1
            self._event("error", "answer contained no python code block", errors=self._errors)
            return feedback.missing_code(text, self._errors, self.max_errors)
        outputs: list[str] = []
        mismatches_before = self.api.state.verify_mismatches
        for code in blocks:
            block_index = self._blocks
            self._blocks += 1
            self.api.block_index = block_index
            result = self.code_worker.run(code, self.api.functions())
            self.watcher.emit(
                result.to_record(code, call_index=self._llm_calls - 1, block_index=block_index,
                                 sim_time_s=self.workspace.sim_time, wall_time_s=self.clock())
            )
            if result.stdout:
                outputs.append(result.stdout.rstrip("\n"))
            if isinstance(result.signal, KeyboardInterrupt):
                raise result.signal  # the block is recorded; the surgeon takes over
            if self.api.state.transferred:
                break
            if not result.accepted:
                self._errors += 1
                self._event("error", f"code rejected: {result.rejection}", errors=self._errors)
                return feedback.code_rejected(result.rejection, outputs, self._errors, self.max_errors)
            if result.exception:
                self._errors += 1
                self._event("error", "code raised an exception", errors=self._errors, exception=result.exception)
                return feedback.code_raised(result.exception, outputs, self._errors, self.max_errors)
            if self.api.state.completed:
                break
        if self.api.state.verify_mismatches > mismatches_before and not self.api.state.completed:
            self._event("replan", "verify_object found an object away from where the plan expected; asking for a new plan")
            return feedback.replan(outputs)
        return feedback.executed(outputs)

    def _surgeon_follow_up(self) -> str | None:
        if self.surgeon != "interactive" or self.ask_surgeon is None:
            self._event("surgeon", "scripted surgeon took over after transfer_control", mode=self.surgeon)
            return None
        answer = self.ask_surgeon(self.api.state.transfer_reason)
        if not answer or not answer.strip():
            self._event("surgeon", "surgeon took over and ended the trial", mode="interactive")
            return None
        self._event("surgeon", "surgeon gave a follow-up instruction", mode="interactive", instruction=answer.strip())
        return answer.strip()

    # ---- outcome -------------------------------------------------------------------------
    def _outcome(self, forced: str | None, reason: str) -> TrialOutcome:
        check = self.task.check(self.workspace)
        checker = {"success": check.success, "reason": check.reason, "metrics": dict(check.metrics)}
        state = self.api.state
        common = dict(
            planning_steps=state.planning_steps,
            llm_calls=self._llm_calls,
            errors=self._errors,
            checker=checker,
            sim_time_s=self.workspace.sim_time,
            wall_time_s=self.clock(),
        )
        if forced == "interrupted":
            return TrialOutcome(success=False, outcome="interrupted", reason=reason, **common)
        if self._infrastructure is not None:
            cause, message = self._infrastructure
            return TrialOutcome(success=False, outcome="error", error_cause=cause,
                                reason=f"infrastructure error ({cause}): {message}", **common)
        if state.transferred:
            return TrialOutcome(success=False, outcome="transferred", reason=reason, **common)
        if check.success and state.completed:
            return TrialOutcome(success=True, outcome="success", reason=f"{reason}; {check.reason}", **common)
        if state.completed and self.watcher.lost:
            mode, why = "execution", f"grasp on {', '.join(sorted(set(self.watcher.lost)))} lost without open_gripper"
        else:
            mode, why = "planning", reason if not state.completed else "task_completed() called but the task is not done"
        return TrialOutcome(success=False, outcome="failure", failure_mode=mode, reason=f"{why}; checker: {check.reason}", **common)
