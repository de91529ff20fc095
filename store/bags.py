"""Interoperability with ROS bags (rosbags): export a trial's ROS topics (robot, camera, tf, and the
viewer channels /tf_static and /rosout) to a rosbag2 (MCAP storage, zstd chunks) or ROS 1 bag, and import a dVRK recording as a trial for review.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Literal

from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from sufia.errors import UsageError
from sufia.records import ModelInfo, PromptInfo, TrialHeader
from sufia.store.codecs import TYPESTORE
from sufia.store.errors import CorruptTrialFile
from sufia.store.provenance import current_host, current_operator, software_versions
from sufia.store.reader import RawMessage, iter_raw
from sufia.store.store import Store
from sufia.store.summary import TrialSummary

BagFormat = Literal["rosbag2", "ros1"]
BAG_FORMATS = ("rosbag2", "ros1")
ROS1_TYPESTORE = get_typestore(Stores.ROS1_NOETIC)
IMPORTED_TASK = "imported"


@dataclass
class ExportReport:
    trial_id: str
    format: str
    out: str
    topics: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"trial_id": self.trial_id, "format": self.format, "out": self.out, "topics": self.topics,
                "messages": sum(self.topics.values())}


def _ros_messages(store: Store, trial_id: str) -> list[RawMessage]:
    store.get(trial_id)  # unknown id -> TrialNotFound
    path = store.trial_file(trial_id)
    if not path.is_file():
        raise CorruptTrialFile(path, f"trial {trial_id!r} is indexed but its file is missing")
    messages = []
    with open(path, "rb") as stream:
        try:
            for item in iter_raw(stream):
                if isinstance(item, RawMessage) and item.message_encoding == "cdr":
                    messages.append(item)
        except Exception as exc:  # noqa: BLE001 - export what was readable of an incomplete file
            if not messages:
                raise CorruptTrialFile(path, f"no readable ROS messages ({exc})") from exc
    return messages


def _ros1_typestore(msgtype: str):
    """ROS 1 Noetic types; types Noetic lacks (tf2_msgs/TFMessage) are copied from Humble, keeping Noetic's Header."""
    if msgtype not in ROS1_TYPESTORE.fielddefs:
        types = get_types_from_msg(TYPESTORE.generate_msgdef(msgtype, ros_version=1)[0], msgtype)
        types.pop("std_msgs/msg/Header", None)
        ROS1_TYPESTORE.register({k: v for k, v in types.items() if k not in ROS1_TYPESTORE.fielddefs})
    return ROS1_TYPESTORE


def export_trial(store: Store, trial_id: str, to: BagFormat, out: Path) -> ExportReport:
    """Write the trial's ROS topics (robot state, camera, tf) as they are recorded, in file order."""
    if to not in BAG_FORMATS:
        raise UsageError(f"unknown bag format {to!r}; valid: {', '.join(BAG_FORMATS)}")
    out = Path(out)
    if out.exists():
        raise UsageError(f"export target {out} exists already; not overwriting")
    messages = _ros_messages(store, trial_id)
    report = ExportReport(trial_id, to, str(out))
    if to == "rosbag2":
        writer = Ros2Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
        # zstd chunks inside the MCAP storage, as `ros2 bag record --storage-preset-profile zstd_fast` writes
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        with writer:
            connections = {}
            for m in messages:
                if m.topic not in connections:
                    connections[m.topic] = writer.add_connection(m.topic, m.msgtype, typestore=TYPESTORE)
                writer.write(connections[m.topic], m.log_time_ns, m.data)
                report.topics[m.topic] = report.topics.get(m.topic, 0) + 1
    else:
        with Ros1Writer(out) as ros1_writer:
            ros1_connections = {}
            for m in messages:
                if m.topic not in ros1_connections:
                    ros1_connections[m.topic] = ros1_writer.add_connection(m.topic, m.msgtype,
                                                                           typestore=_ros1_typestore(m.msgtype))
                ros1_writer.write(ros1_connections[m.topic], m.log_time_ns, bytes(TYPESTORE.cdr_to_ros1(m.data, m.msgtype)))
                report.topics[m.topic] = report.topics.get(m.topic, 0) + 1
    return report


def import_bag(store: Store, bag: Path, task: str = IMPORTED_TASK, operator: str | None = None) -> TrialSummary:
    """Copy every topic of a rosbag2 or ROS 1 bag (e.g. a dVRK recording: CRTK topics, camera images) into a
    new trial marked imported=True. Times become nanoseconds since the bag's first message."""
    bag = Path(bag)
    if not bag.exists():
        raise UsageError(f"bag {bag} does not exist")
    try:
        reader = AnyReader([bag], default_typestore=TYPESTORE)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises several types for unreadable bags
        raise UsageError(f"cannot read bag {bag}: {exc}") from exc
    try:
        start_ns = reader.start_time
        topics = {c.topic: c.msgtype for c in reader.connections}
        header = TrialHeader(
            trial_id=store.new_trial_id(), task=task, seed=0, variant=None,
            scenario={"source_bag": str(bag), "bag_start_ns": start_ns, "topics": topics,
                      "bag_format": "rosbag2" if reader.is2 else "ros1"},
            model=ModelInfo(name="none", provider="imported", model_id="none"),
            prompt=PromptInfo(template_name="", template_version="", template_sha256="", instruction="", rendered_system=""),
            perception="none", surgeon="none", scene_sha256=hashlib.sha256(b"").hexdigest(),
            versions=software_versions(), host=current_host(), operator=current_operator(operator),
            started_at=datetime.fromtimestamp(start_ns / 1e9, UTC).isoformat().replace("+00:00", "Z"),
            imported=True, source=str(bag),
        )
        # ROS 2 definitions of every type: Humble's where it has them, else the bag's own with ROS 2's Header.
        # rosbags converts ROS 1 bytes to CDR by the destination's definitions (dropping Header.seq).
        ros2_types = get_typestore(Stores.ROS2_HUMBLE)
        missing = {k: v for k, v in reader.typestore.fielddefs.items() if k not in ros2_types.fielddefs}
        if missing:
            ros2_types.register(missing)
        msgdefs: dict[str, str] = {}
        with store.recorder(header, {}) as rec:
            for connection, timestamp, raw in reader.messages():
                msgtype = connection.msgtype
                if msgtype not in msgdefs:
                    msgdefs[msgtype] = ros2_types.generate_msgdef(msgtype, ros_version=2)[0]
                cdr = bytes(raw) if reader.is2 else bytes(ros2_types.ros1_to_cdr(raw, msgtype))
                rec.write_ros_message(connection.topic, msgtype, cdr, timestamp - start_ns, msgdefs[msgtype])
            return rec.finish(None)
    finally:
        reader.close()
