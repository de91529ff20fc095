"""Well-known names of the trial file format, in one place: its version, topics, schema and
message encodings, ROS message types, and the channel metadata that names each record's kind.

A channel's ``sufia.record`` metadata holds the *kind* of the record it carries (a stable name,
never a Python class name): ``trial``, ``llm_request``, ... for whole records, and
``<kind>:<part>`` (``arm_state:js:PSM1``, ``camera_frame:color``) for the messages of a record
written as several. Files of format version 1 named them by class (``json:TrialHeader``,
``ArmState:js:PSM1``); :func:`canonical_record_key` reads both.
"""

from __future__ import annotations

FORMAT_VERSION = 2
"""Version of the trial file format (header field ``version``); readers refuse newer ones.
1: sufia 0.1.0, records named by Python class. 2: records named by kind; CameraMeta.call_id."""

RECORD_KEY = "sufia.record"
"""Channel metadata key naming the record kind (and part) a channel carries."""

SCHEMA_PREFIX = "sufia."
"""JSON channels' schema name is this prefix and the record kind, e.g. ``sufia.llm_request``."""

# Schema and message encodings (MCAP well-known values).
JSONSCHEMA = "jsonschema"
ROS2MSG = "ros2msg"
JSON = "json"
CDR = "cdr"

# ROS 2 message types of the sensor channels.
JOINT_STATE = "sensor_msgs/msg/JointState"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
WORLD_FRAME = "world"


class Topic:
    """Well-known topic names."""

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


class Kind:
    """The stable kind names of the records (the ``kind`` of each record type)."""

    TRIAL = "trial"
    LLM_REQUEST = "llm_request"
    LLM_RESPONSE = "llm_response"
    CODE = "code"
    API_CALL = "api_call"
    API_RESULT = "api_result"
    EVENT = "event"
    OUTCOME = "outcome"
    CAMERA_META = "camera_meta"
    SIM_CHECKPOINT = "sim_checkpoint"
    ARM_STATE = "arm_state"
    OBJECT_POSES = "object_poses"
    CAMERA_FRAME = "camera_frame"


SENSOR_KINDS = frozenset({Kind.SIM_CHECKPOINT, Kind.ARM_STATE, Kind.OBJECT_POSES, Kind.CAMERA_FRAME})
"""Kinds a reader may skip when it needs only the planner's story (``sensors=False``)."""

# Format 1 named the records by Python class; these are the class names it used.
_LEGACY_CLASS_KINDS = {
    "TrialHeader": Kind.TRIAL, "LLMRequest": Kind.LLM_REQUEST, "LLMResponse": Kind.LLM_RESPONSE,
    "CodeBlock": Kind.CODE, "ApiCall": Kind.API_CALL, "ApiResult": Kind.API_RESULT, "Event": Kind.EVENT,
    "TrialOutcome": Kind.OUTCOME, "CameraMeta": Kind.CAMERA_META, "SimCheckpoint": Kind.SIM_CHECKPOINT,
    "ArmState": Kind.ARM_STATE, "ObjectPoses": Kind.OBJECT_POSES, "FrameRecord": Kind.CAMERA_FRAME,
}


def canonical_record_key(key: str) -> str:
    """The format-2 record key of a channel, given its ``sufia.record`` metadata in any format.

    ``json:TrialHeader`` -> ``trial``; ``ArmState:js:PSM1`` -> ``arm_state:js:PSM1``;
    ``SimCheckpoint`` -> ``sim_checkpoint``; a format-2 key comes back as it is."""
    key = key.removeprefix("json:")
    head, sep, rest = key.partition(":")
    legacy = _LEGACY_CLASS_KINDS.get(head)
    return f"{legacy}{sep}{rest}" if legacy else key


def record_key_kind(key: str) -> str:
    """The record kind of a (canonical) record key: ``arm_state:js:PSM1`` -> ``arm_state``."""
    return key.partition(":")[0]
