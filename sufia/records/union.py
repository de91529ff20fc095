"""The record union: every record type, tagged by its stable ``kind``, with its topic.

JSON records form one pydantic discriminated union on ``kind`` (:data:`JsonRecordUnion`,
validated with :data:`JSON_RECORD_ADAPTER`); sensor records (ArmState, ObjectPoses,
FrameRecord) carry ``kind`` as a class constant. :data:`Record` is any of them.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, TypeAdapter

from .base import JsonRecord, RecordError
from .camera import CameraMeta, FrameRecord
from .execution import ApiCall, ApiResult, CodeBlock, Event
from .llm import LLMRequest, LLMResponse
from .names import Topic
from .robot import ArmState, ObjectPoses, SimCheckpoint
from .trial import TrialHeader, TrialOutcome

JsonRecordUnion = Annotated[
    TrialHeader | LLMRequest | LLMResponse | CodeBlock | ApiCall | ApiResult | Event | TrialOutcome | CameraMeta
    | SimCheckpoint,
    Field(discriminator="kind"),
]
JSON_RECORD_ADAPTER: TypeAdapter[JsonRecord] = TypeAdapter(JsonRecordUnion)

Record = (TrialHeader | LLMRequest | LLMResponse | CodeBlock | ApiCall | ApiResult | Event | TrialOutcome | CameraMeta
          | SimCheckpoint | ArmState | ObjectPoses | FrameRecord)
SENSOR_TYPES = (ArmState, ObjectPoses, FrameRecord)
RECORD_TYPES = (JsonRecord, *SENSOR_TYPES)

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
    SimCheckpoint: Topic.SIM_STATE,
}

JSON_KINDS: dict[str, type[JsonRecord]] = {cls.model_fields["kind"].default: cls for cls in JSON_TOPICS}
"""Kind name -> JSON record type."""


def kind_of(record_type: type) -> str:
    """The stable kind name of a record type (what files and streams call it)."""
    if isinstance(record_type, type) and issubclass(record_type, JsonRecord) and "kind" in record_type.model_fields:
        return str(record_type.model_fields["kind"].default)
    kind = getattr(record_type, "kind", None)
    if isinstance(kind, str) and isinstance(record_type, type) and issubclass(record_type, SENSOR_TYPES):
        return kind
    raise RecordError(f"{getattr(record_type, '__name__', record_type)!r} is not a record type of sufia.records")

