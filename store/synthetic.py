"""Synthetic but realistic record streams (for the store's tests and benchmarks).

The shapes and rates are those of a real trial: 512x512 RGB-D + segmentation frames, 50 Hz arm
states for two PSMs, /tf at 50 Hz, integration-state checkpoints, LLM turns, code blocks, API calls
and events. Values are drawn from a seeded generator, so a stream is reproducible bit for bit.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from sufia.records import (
    ApiCall,
    ApiResult,
    ArmState,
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
    ObjectPoses,
    PromptInfo,
    SimCheckpoint,
    TokenUsage,
    TrialHeader,
    TrialOutcome,
)

PSM_JOINTS = ("psm_yaw_joint", "psm_pitch_end_joint", "psm_main_insertion_joint", "psm_tool_roll_joint",
              "psm_tool_pitch_joint", "psm_tool_yaw_joint")
SCENE_XML = b"<mujoco model='synthetic'><worldbody><geom type='plane' size='1 1 0.1'/></worldbody></mujoco>\n"


@dataclass(frozen=True)
class StreamConfig:
    duration_s: float = 3.0
    arm_rate_hz: float = 50.0
    tf_rate_hz: float = 50.0
    checkpoint_rate_hz: float = 10.0
    frame_rate_hz: float = 1.0
    resolution: int = 512
    arms: tuple[str, ...] = ("PSM1", "PSM2")
    llm_turns: int = 2
    api_calls_per_turn: int = 4
    state_size: int = 120


def make_header(trial_id: str, task: str = "needle_lift", seed: int = 0, model: str = "reference",
                variant: str | None = "N1", perception: str = "sim-segmentation", **extra: Any) -> TrialHeader:
    template = "You control a da Vinci PSM. API: detect_object(name), ..."
    fields = dict(
        trial_id=trial_id, task=task, seed=seed, variant=variant, scenario={"needle_xy": [0.01, -0.02], "perturbations": []},
        model=ModelInfo(name=model, provider="scripted" if model == "reference" else "openai", model_id=model,
                        scripted=model == "reference"),
        prompt=PromptInfo(template_name="needle_lift.md", template_version="1",
                          template_sha256=hashlib.sha256(template.encode()).hexdigest(),
                          instruction="Lift the needle.", rendered_system=template),
        perception=perception, scene_sha256=hashlib.sha256(SCENE_XML).hexdigest(),
        versions={"sufia": "0.1.0", "mujoco": "4.0.1", "python": "3.11"}, host="test-host", operator="tester",
        started_at="2026-12-13T08:00:00Z",
    )
    fields.update(extra)
    return TrialHeader(**fields)


def frame_record(rng: np.random.Generator, t: float, index: int, size: int, reason: str,
                 call_id: int | None = None) -> FrameRecord:
    rgb = rng.integers(0, 256, (size, size, 3), dtype=np.uint8)
    # Depth and segmentation are smooth with few distinct values, as rendered ones are.
    yy, xx = np.mgrid[0:size, 0:size]
    depth = (0.12 + 0.0001 * yy + 0.00001 * xx).astype(np.float32)
    seg = np.full((size, size), -1, np.int32)
    seg[size // 3: size // 2, size // 4: size // 2] = 3
    f = 0.5 * size / np.tan(np.radians(45) / 2)
    intrinsics = CameraIntrinsics(size, size, f, f, size / 2, size / 2)
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.0, 0.15]
    frame = CameraFrame(rgb=rgb, depth=depth, segmentation=seg, labels={3: "needle", 5: "PSM1"}, intrinsics=intrinsics,
                        world_from_camera=pose, sim_time_s=t)
    meta = CameraMeta(sim_time_s=t, frame_index=index, reason=reason, query="needle" if reason == "perception" else None,
                      call_id=call_id, labels={3: "needle", 5: "PSM1"}, world_from_camera=pose.tolist())
    return FrameRecord(frame=frame, meta=meta)


def record_stream(config: StreamConfig = StreamConfig(), seed: int = 0) -> Iterator[Any]:
    """Every record of one trial except header and outcome, in emission order (sim time non-decreasing)."""
    rng = np.random.default_rng(seed)
    dt = 0.002  # simulator step; every rate is a whole number of steps
    steps = round(config.duration_s / dt)
    every = {name: max(1, round(1.0 / (rate * dt))) if rate > 0 else steps + 1 for name, rate in
             (("arm", config.arm_rate_hz), ("tf", config.tf_rate_hz), ("ckpt", config.checkpoint_rate_hz),
              ("frame", config.frame_rate_hz))}
    turn_steps = {int(steps * (k + 0.5) / max(1, config.llm_turns)): k for k in range(config.llm_turns)}
    frame_index = call_id = 0
    state = rng.standard_normal(config.state_size)
    for step in range(steps):
        t = step * dt
        if step in turn_steps:
            k = turn_steps[step]
            code = "detect_object('needle')\nmove_gripper_to([0.0, 0.0, 0.03])\nclose_gripper()\n"
            yield LLMRequest(sim_time_s=t, call_index=k, model_id="reference",
                             messages=[ChatMessage(role="system", content="You control a PSM."),
                                       ChatMessage(role="user", content=f"Turn {k}: lift the needle.")],
                             parameters={"temperature": 0}, request_sha256=hashlib.sha256(f"{k}".encode()).hexdigest())
            yield LLMResponse(sim_time_s=t, call_index=k, text=f"```python\n{code}```", finish_reason="stop",
                              usage=TokenUsage(prompt_tokens=800 + k, completion_tokens=60), latency_s=0.5 + k / 10,
                              model_id="reference")
            for j in range(config.api_calls_per_turn):
                yield ApiCall(sim_time_s=t, call_id=call_id, block_index=k, function="detect_object" if j == 0 else "move_gripper_to",
                              arguments={"name": "needle"} if j == 0 else {"target": [0.0, 0.0, 0.03 + j / 100]})
                if j == 0:  # detect_object takes its frame inside the call
                    yield frame_record(rng, t, frame_index, config.resolution, "perception", call_id)
                    frame_index += 1
                yield ApiResult(sim_time_s=t, call_id=call_id, function="detect_object" if j == 0 else "move_gripper_to",
                                result=None, printed="needle 0: position [0.01, -0.02, 0.0]" if j == 0 else "")
                call_id += 1
            yield CodeBlock(sim_time_s=t, call_index=k, block_index=k, code=code, accepted=True, stdout="ok\n")
            yield Event(sim_time_s=t, event="verify_ok" if k == 0 else "grasp", message=f"turn {k} done", detail={"turn": k})
        if step % every["arm"] == 0:
            for arm in config.arms:
                q = rng.standard_normal(6) * 0.1
                yield ArmState(arm=arm, sim_time_s=t, joint_names=PSM_JOINTS, positions=q, velocities=q * 0.5,
                               tip_position=rng.standard_normal(3) * 0.01, tip_quaternion=np.array([1.0, 0.0, 0.0, 0.0]),
                               jaw_angle=float(rng.uniform(0, 1)), jaw_velocity=0.0)
        if step % every["tf"] == 0:
            yield ObjectPoses(sim_time_s=t, poses={
                "needle": (rng.standard_normal(3) * 0.01, np.array([1.0, 0.0, 0.0, 0.0])),
                "PSM1_tip": (rng.standard_normal(3) * 0.01, np.array([0.0, 1.0, 0.0, 0.0]))})
        if step % every["ckpt"] == 0:
            state = state + rng.standard_normal(config.state_size) * 1e-3
            yield SimCheckpoint(  # type: ignore[call-arg]  # state= becomes state_f64le_b64 in its before-validator
                sim_time_s=t, step=step, state=state.copy(), sha256=hashlib.sha256(state.tobytes()).hexdigest())
        if step % every["frame"] == 0 and step > 0:
            yield frame_record(rng, t, frame_index, config.resolution, "periodic")
            frame_index += 1





def make_outcome(records_emitted: list[Any] | None = None, sim_time_s: float = 3.0, success: bool = True) -> TrialOutcome:
    llm_calls = sum(isinstance(r, LLMResponse) for r in records_emitted or [])
    steps = sum(isinstance(r, ApiCall) for r in records_emitted or [])
    return TrialOutcome(sim_time_s=sim_time_s, wall_time_s=1.25, success=success,
                        outcome="success" if success else "failure", failure_mode=None if success else "execution",
                        reason="needle lifted 25 mm" if success else "needle dropped", planning_steps=steps,
                        llm_calls=llm_calls, errors=0, checker={"success": success, "metrics": {"lift_mm": 25.0}})


def record_trial(store: Any, trial_id: str | None = None, config: StreamConfig = StreamConfig(), seed: int = 0,
                 success: bool = True, **header_fields: Any):
    """Record one complete synthetic trial; returns (summary, the records emitted)."""
    trial_id = trial_id or store.new_trial_id()
    header = make_header(trial_id, seed=seed, **header_fields)
    emitted = []
    with store.recorder(header, {"scene.xml": SCENE_XML, "prompt.md": header.prompt.rendered_system.encode()}) as rec:
        for record in record_stream(config, seed):
            rec.emit(record)
            emitted.append(record)
        summary = rec.finish(make_outcome(emitted, config.duration_s, success))
    return summary, emitted
