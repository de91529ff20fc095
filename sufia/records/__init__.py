"""The records of a trial: the one contract between the components that emit them (simulator,
planner loop, API library, perception) and those that read them (recorder, replay, reports).

A leaf package: it imports nothing else of sufia (numpy and pydantic only), so every other
package may depend on it and it on none of them.

- JSON records are pydantic models, each field documented, tagged by a literal ``kind``
  (:data:`JsonRecordUnion`); their JSON Schema goes into the MCAP file.
- Sensor records (ArmState, ObjectPoses, FrameRecord with its CameraFrame) are frozen
  dataclasses of numpy arrays, written as ROS 2 messages; ``kind`` is a class constant and
  field descriptions live in ``dataclasses.fields(...)[i].metadata``.
- :mod:`sufia.records.names` holds the file format's version and well-known names.

Components never write files; they call ``sink.emit(record)``.
"""

from .base import JsonRecord, RecordError, sim_time_ns
from .camera import CameraFrame, CameraIntrinsics, CameraMeta, FrameRecord, opencv_camera_pose
from .execution import ApiCall, ApiResult, CodeBlock, Event, EventType
from .llm import ChatMessage, ImageReference, LLMPurpose, LLMRequest, LLMResponse, TokenUsage
from .names import FORMAT_VERSION, Kind, Topic
from .robot import ArmState, ObjectPoses, SimCheckpoint
from .sinks import ListSink, NullSink, RecordSink
from .trial import ModelInfo, PromptInfo, TrialHeader, TrialOutcome
from .union import (
    JSON_KINDS,
    JSON_RECORD_ADAPTER,
    JSON_TOPICS,
    RECORD_TYPES,
    SENSOR_TYPES,
    JsonRecordUnion,
    Record,
    kind_of,
)

__all__ = [
    "FORMAT_VERSION",
    "JSON_KINDS",
    "JSON_RECORD_ADAPTER",
    "JSON_TOPICS",
    "RECORD_TYPES",
    "SENSOR_TYPES",
    "ApiCall",
    "ApiResult",
    "ArmState",
    "CameraFrame",
    "CameraIntrinsics",
    "CameraMeta",
    "ChatMessage",
    "CodeBlock",
    "Event",
    "EventType",
    "FrameRecord",
    "ImageReference",
    "JsonRecord",
    "JsonRecordUnion",
    "Kind",
    "LLMPurpose",
    "LLMRequest",
    "LLMResponse",
    "ListSink",
    "ModelInfo",
    "NullSink",
    "ObjectPoses",
    "PromptInfo",
    "Record",
    "RecordError",
    "RecordSink",
    "SimCheckpoint",
    "TokenUsage",
    "Topic",
    "TrialHeader",
    "TrialOutcome",
    "kind_of",
    "opencv_camera_pose",
    "sim_time_ns",
]
