"""Known trials for the report and audit tests: specs that become TrialSummary rows, or real
trial files recorded through the store's TrialRecorder (header, LLM turns, code, API calls,
perception frames, events, outcome)."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from sufia.records import (
    ApiCall,
    ApiResult,
    CameraFrame,
    CameraIntrinsics,
    CameraMeta,
    ChatMessage,
    CodeBlock,
    Event,
    FrameRecord,
    LLMRequest,
    LLMResponse,
    ModelInfo,
    PromptInfo,
    TokenUsage,
    TrialHeader,
    TrialOutcome,
)
from sufia.store.summary import TrialSummary

SCENE_XML = b"<mujoco model='report-test'><worldbody><geom type='plane' size='1 1 0.1'/></worldbody></mujoco>"
SCENE_SHA = hashlib.sha256(SCENE_XML).hexdigest()
PROMPT_SHA = hashlib.sha256(b"prompt template v1").hexdigest()


@dataclass(frozen=True)
class TrialSpec:
    id: str
    task: str
    model: str
    seed: int
    outcome: str = "success"  # success, failure, transferred, interrupted
    failure_mode: str | None = None
    reason: str = "checker passed"
    errors: int = 0
    planning_steps: int = 6
    llm_calls: int = 1
    variant: str | None = None
    perception: str = "sim-segmentation"
    parent_id: str | None = None
    frames: bool = True
    started_at: str = "2026-01-01T00:00:00+00:00"
    extra_events: tuple[str, ...] = field(default_factory=tuple)
    instruction: str = "Pick up the needle and lift it."  # needle_lift's own; "" as in trials recorded before instructions

    @property
    def scripted(self) -> bool:
        return self.model == "reference"

    @property
    def success(self) -> bool:
        return self.outcome == "success"

    def summary(self) -> TrialSummary:
        """The index row the store would make (for tests of the computations alone)."""
        return TrialSummary(
            id=self.id, task=self.task, seed=self.seed, variant=self.variant, model=self.model,
            provider="scripted" if self.scripted else "openai", model_id=self.model, scripted=self.scripted,
            perception=self.perception, prompt_sha256=PROMPT_SHA, scene_sha256=SCENE_SHA, success=self.success,
            outcome=self.outcome, failure_mode=self.failure_mode, reason=self.reason,
            planning_steps=self.planning_steps, llm_calls=self.llm_calls, errors=self.errors,
            prompt_tokens=100 * self.llm_calls, completion_tokens=40 * self.llm_calls,
            llm_latency_s=0.5 * self.llm_calls, sim_time_s=2.0, wall_time_s=3.0, started_at=self.started_at,
            file=f"trials/{self.id}.mcap", parent_id=self.parent_id,
        )

    def header(self) -> TrialHeader:
        return TrialHeader(
            trial_id=self.id, task=self.task, seed=self.seed, variant=self.variant,
            scenario={"task": self.task, "seed": self.seed, "variant": self.variant, "params": {"needle_xy": [0.01, -0.02]},
                      "perturbations": []},
            model=ModelInfo(name=self.model, provider="scripted" if self.scripted else "openai", model_id=self.model,
                            fingerprint=None if self.scripted else "fp_test123", scripted=self.scripted),
            prompt=PromptInfo(template_name="sufia_default.md", template_version="1", template_sha256=PROMPT_SHA,
                              instruction=self.instruction, rendered_system="You control a dVRK arm."),
            perception=self.perception, scene_sha256=SCENE_SHA, versions={"sufia": "0.1.0", "mujoco": "4.0.1"},
            host="test-host", operator="tester", started_at=self.started_at, parent_trial_id=self.parent_id,
            changes={"model": self.model} if self.parent_id else {},
        )


def frame_for(spec: TrialSpec, index: int, sim_time: float, reason: str, query: str | None) -> FrameRecord:
    size = 96
    rgb = np.zeros((size, size, 3), dtype=np.uint8)
    rgb[..., 0] = 200 if not spec.success else 30  # failed trials red, others blue: visible in screenshots
    rgb[..., 2] = 30 if not spec.success else 200
    rgb[size // 3: 2 * size // 3, size // 4: 3 * size // 4] = 255  # a white "needle"
    seg = np.full((size, size), -1, dtype=np.int32)
    seg[size // 3: 2 * size // 3, size // 4: 3 * size // 4] = 7
    intrinsics = CameraIntrinsics(size, size, 80.0, 80.0, size / 2, size / 2)
    frame = CameraFrame(rgb=rgb, depth=np.full((size, size), 0.1, dtype=np.float32), segmentation=seg,
                        labels={7: "needle"}, intrinsics=intrinsics, world_from_camera=np.eye(4), sim_time_s=sim_time)
    meta = CameraMeta(sim_time_s=sim_time, wall_time_s=sim_time, frame_index=index, reason=reason, query=query,
                      labels={7: "needle"}, world_from_camera=np.eye(4).tolist())
    return FrameRecord(frame=frame, meta=meta)


def record_trial(store, spec: TrialSpec) -> TrialSummary:
    """Record the spec as a real trial file through the store's recorder; returns the index row."""
    t = 0.0
    frame_index = 0
    with store.recorder(spec.header(), {"scene.xml": SCENE_XML, "prompt.md": b"prompt template v1"}) as rec:
        messages = [ChatMessage(role="system", content="You control a dVRK arm."),
                    ChatMessage(role="user", content="Pick up the needle and lift it.")]
        for call in range(spec.llm_calls):
            t += 0.01
            rec.emit(LLMRequest(sim_time_s=t, wall_time_s=t, call_index=call, model_id=spec.model, messages=list(messages),
                                parameters={"temperature": 0}, request_sha256=hashlib.sha256(f"{spec.id}{call}".encode()).hexdigest()))
            answer = f"```python\ndetect_object('needle')\n```  # call {call}"
            rec.emit(LLMResponse(sim_time_s=t, wall_time_s=t + 0.5, call_index=call, text=answer, finish_reason="stop",
                                 usage=TokenUsage(prompt_tokens=100, completion_tokens=40), latency_s=0.5, model_id=spec.model))
            messages += [ChatMessage(role="assistant", content=answer), ChatMessage(role="user", content=f"output of call {call}")]
            rec.emit(CodeBlock(sim_time_s=t, wall_time_s=t + 0.5, call_index=call, block_index=call, code="detect_object('needle')",
                               accepted=True, stdout="needle at (0.01, -0.02, 0.001)",
                               exception="Traceback: ReachError" if call < spec.errors else None, duration_s=0.2))
        for step in range(spec.planning_steps):
            t += 0.1
            function = "detect_object" if step == 0 else "move_gripper"
            rec.emit(ApiCall(sim_time_s=t, wall_time_s=t + 1, call_id=step, block_index=0, function=function,
                             arguments={"name": "needle"} if step == 0 else {"arm": "PSM1", "target": [0.0, 0.0, 0.02 * step]}))
            if step == 0 and spec.frames:
                rec.emit(frame_for(spec, frame_index, t, "perception", "needle"))
                frame_index += 1
            rec.emit(ApiResult(sim_time_s=t + 0.05, wall_time_s=t + 1.05, call_id=step, function=function,
                               result={"ok": True}, printed="done"))
        for event in spec.extra_events:
            t += 0.1
            rec.emit(Event(sim_time_s=t, wall_time_s=t + 1, event=event, message=f"{event} during trial"))
        if spec.frames:
            rec.emit(frame_for(spec, frame_index, t + 0.1, "periodic", None))
        if spec.outcome != "interrupted":  # an interrupted trial leaves the block unfinished: the recorder ends it
            return rec.finish(TrialOutcome(
                sim_time_s=t + 0.2, wall_time_s=3.0, success=spec.success, outcome=spec.outcome,
                failure_mode=spec.failure_mode, reason=spec.reason, planning_steps=spec.planning_steps,
                llm_calls=spec.llm_calls, errors=spec.errors,
                checker={"success": spec.success, "lift_mm": 25.0 if spec.success else 2.0},
            ))
    return store.get(spec.id)


def _ids(prefix: str):
    counter = iter(range(1000))
    return lambda: f"{prefix}{next(counter):03d}"


def table1_specs() -> list[TrialSpec]:
    """Known Table I set (mirrors the paper's sim rows, plus one handed back and one interrupted)."""
    specs: list[TrialSpec] = []
    nid = _ids("t1-")
    for seed in range(10):  # needle_lift, scripted baseline: 10/10, 6 steps
        specs.append(TrialSpec(nid(), "needle_lift", "reference", seed, planning_steps=6, llm_calls=1, variant="N1"))
    for seed in range(10):  # needle_handover gpt-4: 9/10, one error-limit failure (P)
        failed = seed == 3
        specs.append(TrialSpec(nid(), "needle_handover", "gpt-4", seed, outcome="failure" if failed else "success",
                               reason="error limit reached" if failed else "checker passed", errors=5 if failed else 0,
                               planning_steps=14 + seed % 3, llm_calls=2))
    for seed in range(10):  # vessel_dilation gpt-4: 6/10, 3 (P) wrong grasp target, 1 (E) grasp lost
        outcome, reason = "success", "checker passed"
        if seed in (1, 4, 7):
            outcome, reason = "failure", "wrong target: gripper not rotated to the vessel rim"
        elif seed == 9:
            outcome, reason = "failure", "grasp lost while pulling"
        specs.append(TrialSpec(nid(), "vessel_dilation", "gpt-4", seed, outcome=outcome, reason=reason,
                               planning_steps=6 + seed % 3, llm_calls=1))
    specs.append(TrialSpec(nid(), "vessel_dilation", "gpt-4", 10, outcome="interrupted", reason="interrupted"))
    for seed in range(10):  # shunt_insertion gpt-4: 7/10, 3 recorded planning failures
        failed = seed in (0, 5, 8)
        specs.append(TrialSpec(nid(), "shunt_insertion", "gpt-4", seed, outcome="failure" if failed else "success",
                               failure_mode="planning" if failed else None,
                               reason="shunt not inside vessel" if failed else "checker passed", planning_steps=8 + seed % 2))
    specs.append(TrialSpec(nid(), "shunt_insertion", "gpt-4", 10, outcome="transferred", reason="control handed back", planning_steps=8,
                           extra_events=("transfer_control",)))
    return specs


# (A success, B success) per scenario for the paired comparison: 5 both, 2 neither, 4 A only, 1 B only
PAIR_PATTERN = [(True, True)] * 5 + [(False, False)] * 2 + [(True, False)] * 4 + [(False, True)]
PAIR_P_VALUE = 2 * (1 + 5) / 32  # exact McNemar, discordant 4 vs 1: 2 * P(X <= 1 | n=5, p=1/2) = 0.375


def pair_specs() -> list[TrialSpec]:
    specs = []
    for seed, (a_ok, b_ok) in enumerate(PAIR_PATTERN):
        original = TrialSpec(f"p-orig-{seed:02d}", "needle_lift", "gpt-4", 100 + seed, variant="N1",
                             outcome="success" if a_ok else "failure", reason="checker passed" if a_ok else "needle dropped",
                             started_at=f"2026-01-02T00:00:{seed:02d}+00:00", frames=False)
        replay = TrialSpec(f"p-rep-{seed:02d}", "needle_lift", "mixtral", 100 + seed, variant="N1", parent_id=original.id,
                           outcome="success" if b_ok else "failure", reason="checker passed" if b_ok else "wrong target",
                           started_at=f"2026-01-03T00:00:{seed:02d}+00:00", frames=False)
        specs += [original, replay]
    return specs


def table2_specs() -> list[TrialSpec]:
    """Needle variants x perception: the paper's Table II counts (5 trials each)."""
    paper = {"sim-segmentation": [5, 4, 5, 5, 4], "langsam": [4, 5, 4, 3, 3]}
    specs = []
    for perception, successes in paper.items():
        for v, k in enumerate(successes):
            for seed in range(5):
                ok = seed < k
                specs.append(TrialSpec(f"v-{perception}-N{v + 1}-{seed}", "needle_lift", "gpt-4", seed, variant=f"N{v + 1}",
                                       perception=perception, outcome="success" if ok else "failure",
                                       reason="checker passed" if ok else "needle slipped from the jaws", frames=False))
    return specs


@dataclass
class CliOutcome:
    exit_code: int
    stdout: str
    message: str  # stderr / error text


def run_cli(*args: str) -> CliOutcome:
    """Invoke the real typer app; a SufiaError gets the exit code and message main() would give it."""
    from typer.testing import CliRunner

    from sufia.cli.main import app
    from sufia.errors import SufiaError

    result = CliRunner().invoke(app, [str(a) for a in args])
    error = result.exception
    if isinstance(error, SufiaError):
        return CliOutcome(error.exit_code, result.stdout, str(error))
    if error is not None and not isinstance(error, SystemExit):
        raise error
    return CliOutcome(result.exit_code, result.stdout, result.output)
