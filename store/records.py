"""Typed records of a trial: the one contract between the components that emit them
(simulator, planner loop, API library, perception) and the Recorder that writes them.

JSON records are pydantic models (their JSON Schema goes into the MCAP file); sensor and state
records are dataclasses of numpy arrays that the recorder serializes as ROS 2 messages (CDR).
Every record knows its topic. Components never write files; they call ``sink.emit(record)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sufia.sim.types import CameraFrame

RECORD_SCHEMA_VERSION = 1


class Topic:
    """Well-known topic names, in one place."""

    TRIAL = "/sufia/trial"
    LLM_REQUEST = "/sufia/llm/request"
    LLM_RESPONSE = "/sufia/llm/response"
    CODE = "/sufia/code"
    API_CALL = "/sufia/api/call"
    API_RESULT = "/sufia/api/result"
    EVENT = "/sufia/event"
    OUTCOME = "/sufia/outcome"
    CAMERA_META = "/sufia/camera/meta"
    SIM_STATE = "/sim/state"
    TF = "/tf"
    COLOR = "/camera/color/image_raw"
    DEPTH = "/camera/depth/image_raw"
    SEGMENTATION = "/camera/segmentation"
    CAMERA_INFO = "/camera/color/camera_info"

    @staticmethod
    def measured_js(arm: str) -> str:
        return f"/{arm}/measured_js"

    @staticmethod
    def measured_cp(arm: str) -> str:
        return f"/{arm}/measured_cp"

    @staticmethod
    def jaw_measured_js(arm: str) -> str:
        return f"/{arm}/jaw/measured_js"


class JsonRecord(BaseModel):
    """Base of every JSON record."""

    model_config = ConfigDict(extra="forbid")

    sim_time_s: float = Field(0.0, description="Simulated time when the record was emitted, seconds.")
    wall_time_s: float = Field(0.0, description="Seconds of wall-clock time since the trial started.")


class ModelInfo(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str = Field(description="Short name from the model registry, e.g. 'reference', 'gpt-4-turbo', 'mixtral'.")
    provider: str = Field(description="'scripted', 'openai', 'anthropic', 'recorded'.")
    model_id: str = Field(description="The model id sent to the provider.")
    base_url: str | None = Field(None, description="Endpoint for OpenAI-compatible servers.")
    fingerprint: str | None = Field(None, description="Server-reported system fingerprint, where given.")
    scripted: bool = Field(False, description="True for the deterministic scripted baseline (not an LLM).")


class PromptInfo(BaseModel):
    model_config = ConfigDict(extra="forbid")

    template_name: str = Field(description="Template file name, or the path given with --prompt.")
    template_version: str = Field(description="Version declared by the template.")
    template_sha256: str = Field(description="sha256 of the template text as loaded.")
    instruction: str = Field(description="The surgeon's instruction for this trial.")
    rendered_system: str = Field(description="The system prompt exactly as sent.")


class TrialHeader(JsonRecord):
    """First record of every trial file: everything needed to know and rebuild the trial."""

    kind: Literal["trial"] = "trial"
    version: int = Field(RECORD_SCHEMA_VERSION, description="Record schema version; readers refuse newer ones.")
    trial_id: str
    task: str
    seed: int
    variant: str | None = None
    scenario: dict[str, Any] = Field(description="Sampled scenario parameters (JSON), including perturbations.")
    model: ModelInfo
    prompt: PromptInfo
    perception: str
    surgeon: Literal["scripted", "interactive", "none"] = "scripted"
    llm_parameters: dict[str, Any] = Field(default_factory=dict, description="temperature, seed, max_tokens...")
    scene_sha256: str = Field(description="sha256 of the MJCF scene attached to the file.")
    versions: dict[str, str] = Field(description="sufia, mujoco, python, ... versions.")
    host: str
    operator: str
    started_at: str = Field(description="ISO 8601 UTC start time.")
    parent_trial_id: str | None = Field(None, description="For replays: the trial replayed.")
    changes: dict[str, Any] = Field(default_factory=dict, description="For replays: what differs from the parent.")
    config: dict[str, Any] = Field(default_factory=dict, description="Recording rates and other settings.")
    imported: bool = Field(False, description="Imported from a bag for review (not produced by sufia); not replayable.")
    source: str | None = Field(None, description="For imported trials: the bag it came from.")


class ChatMessage(BaseModel):
    model_config = ConfigDict(extra="forbid")

    role: Literal["system", "user", "assistant"]
    content: str


class LLMRequest(JsonRecord):
    kind: Literal["llm_request"] = "llm_request"
    call_index: int
    model_id: str
    messages: list[ChatMessage]
    parameters: dict[str, Any] = Field(default_factory=dict)
    request_sha256: str = Field(description="Canonical hash of model id, messages and parameters.")


class TokenUsage(BaseModel):
    model_config = ConfigDict(extra="forbid")

    prompt_tokens: int = 0
    completion_tokens: int = 0


class LLMResponse(JsonRecord):
    kind: Literal["llm_response"] = "llm_response"
    call_index: int
    text: str
    finish_reason: str | None = None
    usage: TokenUsage = Field(default_factory=TokenUsage)
    latency_s: float = 0.0
    model_id: str = ""
    fingerprint: str | None = None
    attempts: int = Field(1, description="HTTP attempts including retries.")
    cache_hit: bool = False
    error: str | None = Field(None, description="Set when no usable answer came back (timeout, HTTP error).")
    raw: dict[str, Any] | None = Field(None, description="Provider payload as received.")
    stream_chunks: int | None = Field(None, description="Streamed answers: SSE chunks received.")
    time_to_first_token_s: float | None = Field(None, description="Streamed answers: seconds to the first text.")


class CodeBlock(JsonRecord):
    kind: Literal["code"] = "code"
    call_index: int = Field(description="The LLM call whose answer held the block.")
    block_index: int = Field(description="Index of the block over the whole trial.")
    code: str
    accepted: bool = Field(description="False when the sandbox refused to run it.")
    rejection: str | None = None
    stdout: str = ""
    exception: str | None = Field(None, description="Traceback text sent back to the LLM.")
    duration_s: float = 0.0


class ApiCall(JsonRecord):
    kind: Literal["api_call"] = "api_call"
    call_id: int
    block_index: int
    function: str
    arguments: dict[str, Any]


class ApiResult(JsonRecord):
    kind: Literal["api_result"] = "api_result"
    call_id: int
    function: str
    result: Any = None
    printed: str = Field("", description="Text the call printed (what the LLM sees).")
    error: str | None = None


EventType = Literal[
    "verify_ok",
    "verify_mismatch",
    "replan",
    "transfer_control",
    "error",
    "error_limit",
    "perturbation",
    "grasp",
    "release",
    "surgeon",
    "interrupted",
    "infrastructure_error",
    "note",
]


class Event(JsonRecord):
    kind: Literal["event"] = "event"
    event: EventType
    message: str
    detail: dict[str, Any] = Field(default_factory=dict)


class TrialOutcome(JsonRecord):
    """Last JSON record of a completed trial. A file without it is incomplete."""

    kind: Literal["outcome"] = "outcome"
    success: bool
    outcome: Literal["success", "failure", "transferred", "interrupted", "error"]
    failure_mode: Literal["planning", "execution"] | None = None
    reason: str
    error_cause: str | None = Field(
        None, description="Outcome 'error' (infrastructure: the LLM endpoint failed): the short cause, e.g. 'connection refused'.")
    planning_steps: int = Field(description="Number of API calls that command the robot or perception.")
    llm_calls: int
    errors: int
    checker: dict[str, Any] = Field(default_factory=dict, description="CheckResult: success, reason, metrics.")


class CameraMeta(JsonRecord):
    """Describes the camera frame recorded at the same sim time (labels are not in sensor_msgs)."""

    kind: Literal["camera_meta"] = "camera_meta"
    frame_index: int
    reason: Literal["perception", "periodic"]
    query: str | None = None
    labels: dict[int, str]
    world_from_camera: list[list[float]]


JsonRecordUnion = Union[
    TrialHeader, LLMRequest, LLMResponse, CodeBlock, ApiCall, ApiResult, Event, TrialOutcome, CameraMeta
]

JSON_TOPICS: dict[type[JsonRecord], str] = {
    TrialHeader: Topic.TRIAL,
    LLMRequest: Topic.LLM_REQUEST,
    LLMResponse: Topic.LLM_RESPONSE,
    CodeBlock: Topic.CODE,
    ApiCall: Topic.API_CALL,
    ApiResult: Topic.API_RESULT,
    Event: Topic.EVENT,
    TrialOutcome: Topic.OUTCOME,
    CameraMeta: Topic.CAMERA_META,
}


@dataclass(frozen=True)
class ArmState:
    """One arm's measured state: CRTK measured_js, measured_cp and jaw/measured_js."""

    arm: str
    sim_time_s: float
    joint_names: tuple[str, ...]
    positions: np.ndarray
    velocities: np.ndarray
    tip_position: np.ndarray  # (3,)
    tip_quaternion: np.ndarray  # (4,) w, x, y, z
    jaw_angle: float
    jaw_velocity: float = 0.0


@dataclass(frozen=True)
class ObjectPoses:
    """Ground-truth poses of the scene objects and tool tips (published on /tf)."""

    sim_time_s: float
    poses: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (position (3,), quaternion wxyz (4,))


@dataclass(frozen=True)
class SimCheckpoint:
    """MuJoCo integration state (mjSTATE_INTEGRATION) for bit-for-bit comparisons."""

    sim_time_s: float
    step: int
    state: np.ndarray  # float64
    sha256: str


@dataclass(frozen=True)
class FrameRecord:
    """A camera frame and why it was taken."""

    frame: CameraFrame
    meta: CameraMeta


Record = Union[JsonRecordUnion, ArmState, ObjectPoses, SimCheckpoint, FrameRecord]


class RecordSink(Protocol):
    """Anything that accepts records: the MCAP Recorder, a list in tests, a replay comparator."""

    def emit(self, record: Record) -> None: ...


class NullSink:
    """Recording off: records are dropped."""

    def emit(self, record: Record) -> None:
        return None


@dataclass
class ListSink:
    """Keeps records in memory (replay comparison, tests)."""

    records: list = field(default_factory=list)

    def emit(self, record: Record) -> None:
        self.records.append(record)
