"""Compare what a replay emits with what was recorded, record by record, bit for bit.

Records are compared per stream (LLM requests, API calls, API results, code blocks, events,
outcome, each arm's state, object poses, checkpoints, camera frames) in emission order. Fields
that measure the host rather than the trial (wall-clock times, latencies) are not compared.
The first difference found is the divergence reported.

A sensor record kept as its recorded messages (recording.LazyRecord) is first compared as bytes:
the replayed record encoded as the recorder encodes it, on the recording's clock. Equal bytes hold
equal values, so only records whose bytes differ are decoded and compared field by field, which
finds the field that differs (or that only host-dependent bytes did). A frame's CameraMeta (JSON)
holds its wall time: it counts as the same where its text is the same but for the host-dependent
fields, as comparable() leaves them out. The arm states and object poses of a recording read by
columns (recording.RecordedColumns) are compared with the column entries, without a LazyRecord each.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sufia.records import ArmState, FrameRecord, ObjectPoses, sim_time_ns
from sufia.records.names import JSON
from sufia.replay.recording import LazyRecord, RecordedColumns, Recording, decoded
from sufia.store.codecs import encode_messages, record_sim_time

# Host-dependent fields: never part of the trial's behaviour.
IGNORED_FIELDS = frozenset({"wall_time_s", "latency_s", "duration_s", "attempts", "raw", "cache_hit", "fingerprint",
                            "stream_chunks", "time_to_first_token_s"})


def stream_of(record: Any) -> str:
    """The stream a record is compared in: its kind (per arm for arm states)."""
    if type(record) is ObjectPoses:  # the state-rate records first, without isinstance's ABC checks
        return ObjectPoses.kind
    if isinstance(record, ArmState):
        return f"{record.kind}/{record.arm}"
    return str(record.kind)


def comparable(record: Any) -> dict[str, Any]:
    """A record as a flat dict of comparable fields (numpy arrays kept as arrays)."""
    if isinstance(record, FrameRecord):
        frame = record.frame
        return {
            "rgb": frame.rgb,
            "depth": frame.depth,
            "segmentation": frame.segmentation,
            "labels": {int(k): v for k, v in frame.labels.items()},
            "world_from_camera": np.asarray(frame.world_from_camera),
            "sim_time_ns": sim_time_ns(frame.sim_time_s),
            "query": record.meta.query,
            "reason": record.meta.reason,
        }
    if hasattr(record, "model_dump"):
        return {k: v for k, v in record.model_dump().items() if k not in IGNORED_FIELDS and k != "trial_id"}
    fields = dict(vars(record))
    # Sensor records keep their time as the message's integer-nanosecond stamp, so that is the
    # precision a recording holds (the exact time is inside the state checkpoints).
    fields["sim_time_ns"] = sim_time_ns(fields.pop("sim_time_s"))
    if isinstance(record, ObjectPoses):
        poses = fields.pop("poses")
        for name in sorted(poses):
            fields[f"poses.{name}.position"], fields[f"poses.{name}.quaternion"] = poses[name]
    return fields


@dataclass(frozen=True)
class Divergence:
    stream: str
    index: int
    field: str
    recorded: Any
    replayed: Any
    sim_time_s: float | None

    def describe(self) -> str:
        at = f" at sim time {self.sim_time_s:.3f} s" if self.sim_time_s is not None else ""
        return (
            f"first divergence: {self.stream} #{self.index}{at}, field {self.field!r}: "
            f"recorded {_short(self.recorded)} vs replayed {_short(self.replayed)}"
        )


def _short(value: Any, limit: int = 160) -> str:
    if isinstance(value, np.ndarray):
        return f"array{value.shape} {value.dtype} sha={_digest(value)[:12]}"
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _digest(array: np.ndarray) -> str:
    import hashlib

    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()


def first_field_difference(recorded: dict[str, Any], replayed: dict[str, Any], prefix: str = "") -> tuple[str, Any, Any] | None:
    for key in sorted(set(recorded) | set(replayed), key=str):
        path = f"{prefix}{key}"
        if key not in recorded or key not in replayed:
            return path, recorded.get(key, "<absent>"), replayed.get(key, "<absent>")
        a, b = recorded[key], replayed[key]
        if isinstance(a, dict) and isinstance(b, dict):
            found = first_field_difference(a, b, prefix=f"{path}.")
            if found:
                return found
        elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
            a_arr, b_arr = np.asarray(a), np.asarray(b)
            if a_arr.shape != b_arr.shape or a_arr.dtype != b_arr.dtype or a_arr.tobytes() != b_arr.tobytes():
                return path, a_arr, b_arr
        elif isinstance(a, float) and isinstance(b, float):
            if np.float64(a).tobytes() != np.float64(b).tobytes():
                return path, a, b
        elif a != b:
            return path, a, b
    return None


class ReplayComparator:
    """A RecordSink that checks each emitted record against the recording."""

    def __init__(self, recorded: Recording | list[Any]):
        """``recorded``: a recording, or its records in emission order (decoded or as recording.LazyRecord)."""
        records = [r for _, r in recorded.ordered] if isinstance(recorded, Recording) else recorded
        self._recorded: dict[str, Sequence[Any]] = {}
        for record in records:
            if isinstance(record, LazyRecord):
                self._recorded.setdefault(record.stream, []).append(record)  # type: ignore[attr-defined]
                continue
            if getattr(record, "kind", None) == "trial":
                continue
            self._recorded.setdefault(stream_of(record), []).append(record)  # type: ignore[attr-defined]
        if isinstance(recorded, Recording):
            assert not self._recorded.keys() & recorded.columns.keys()
            self._recorded.update(recorded.columns)
        self._seen: dict[str, int] = {}
        self.divergence: Divergence | None = None
        self.compared = 0
        # Whether the replay started from the recorded initial state, whatever happened later.
        self.first_checkpoint_identical: bool | None = None
        self._next_event_time = self._event_time(0)

    def emit(self, record: Any) -> None:
        stream = stream_of(record)
        index = self._seen.get(stream, 0)
        self._seen[stream] = index + 1
        if stream == "sim_checkpoint" and index == 0:
            checkpoints = self._recorded.get(stream, ())
            self.first_checkpoint_identical = bool(checkpoints) and checkpoints[0].state.tobytes() == record.state.tobytes()
        elif stream == "event":
            self._next_event_time = self._event_time(index + 1)
        if self.divergence is not None:
            return
        self.compared += 1
        sim_time = getattr(record, "sim_time_s", None)
        if sim_time is not None and self._next_event_time is not None and self._next_event_time < sim_time:
            self._missed_event()
            return
        recorded_stream = self._recorded.get(stream, ())
        if (type(recorded_stream) is RecordedColumns and index < recorded_stream.size
                and encodes_as_part(record, recorded_stream, index)):
            return  # the state-rate records, nearly all of a trial's
        if index >= len(recorded_stream):
            self.divergence = Divergence(stream, index, "<record>", "<absent>", "present", sim_time)
            return
        if type(recorded_stream) is RecordedColumns:
            recorded = recorded_stream[index]
        else:
            recorded = recorded_stream[index]
            if isinstance(recorded, LazyRecord) and encodes_as(record, recorded):
                return
        found = first_field_difference(comparable(decoded(recorded)), comparable(record))
        if found:
            self.divergence = Divergence(stream, index, found[0], found[1], found[2], sim_time)

    def _event_time(self, seen: int) -> float | None:
        """The sim time of recorded event ``seen`` (the next one the replay should emit), if it has one."""
        events = self._recorded.get("event", ())
        return events[seen].sim_time_s if seen < len(events) else None

    def _missed_event(self) -> None:
        """A recorded event (a grasp, a release...) earlier than the record being compared, that the replay
        never emitted: the replay has passed the moment it happened, so that is where it diverged."""
        seen = self._seen.get("event", 0)
        missed = self._recorded["event"][seen]
        self.divergence = Divergence("event", seen, "<record>", f"{missed.event}: {missed.message}", "<absent>", missed.sim_time_s)

    def note_llm_divergence(self, divergence) -> None:
        """The recorded model found the conversation disagreeing with the recording (a changed
        request, or a response that the next request does not repeat); first one wins."""
        if self.divergence is None:
            field = divergence.field if divergence.message_index is None else f"messages[{divergence.message_index}]"
            self.divergence = Divergence(divergence.stream, divergence.call_index, field,
                                         divergence.recorded, divergence.replayed, None)

    def finish(self) -> Divergence | None:
        """After the run: records that were recorded but never replayed are a divergence too."""
        if self.divergence is None:
            for stream, records in sorted(self._recorded.items()):
                seen = self._seen.get(stream, 0)
                if seen < len(records):
                    missing = decoded(records[seen])
                    self.divergence = Divergence(stream, seen, "<record>", "present", "<absent>", getattr(missing, "sim_time_s", None))
                    break
        return self.divergence


def encodes_as(record: Any, recorded: LazyRecord) -> bool:
    """Whether ``record``, encoded as the recorder encodes it at the recording's clock, is the recorded
    messages byte for byte, log times included: then every value comparable() holds is the same (a frame's
    CameraMeta may differ in its host-dependent fields, as comparable() leaves them out)."""
    return _encodes_as(record, recorded.epoch_ns, [(m.record_kind, m.log_time_ns, m.data) for m in recorded.messages])


def encodes_as_part(record: Any, recorded: RecordedColumns, index: int) -> bool:
    """encodes_as for record ``index`` of a recorded state-rate stream (arm states, object poses: CDR only)."""
    try:
        log_time = recorded.epoch_ns + sim_time_ns(record_sim_time(record))
        messages = encode_messages(record, log_time)
    except Exception:  # noqa: BLE001 - not encodable: the field comparison says what differs
        return False
    if len(messages) != len(recorded.keys):
        return False
    for (spec, data), key, part in zip(messages, recorded.keys, recorded.parts):
        _, recorded_log_time, recorded_data = part[index]
        if spec.record != key or recorded_log_time != log_time or data != recorded_data:
            return False
    return True


def _encodes_as(record: Any, epoch_ns: int, recorded: list[tuple[str | None, int, bytes]]) -> bool:
    try:
        log_time = epoch_ns + sim_time_ns(record_sim_time(record))
        messages = encode_messages(record, log_time)
    except Exception:  # noqa: BLE001 - not encodable: the field comparison says what differs
        return False
    if len(messages) != len(recorded):
        return False
    for (spec, data), (key, recorded_log_time, recorded_data) in zip(messages, recorded):
        if spec.record != key or recorded_log_time != log_time:
            return False
        if data != recorded_data and not (spec.message_encoding == JSON and _same_json_but_host(data, recorded_data)):
            return False
    return not isinstance(record, FrameRecord) or _meta_holds_frame(record)


def _same_json_but_host(replayed: bytes, recorded: bytes) -> bool:
    """Whether two JSON messages (a frame's CameraMeta) hold the same text but for host-dependent fields
    (its wall_time_s): numbers are compared as their text, which for floats is bit for bit."""
    def without_host(data: bytes) -> Any:
        fields = json.loads(data, parse_float=str, parse_int=str, parse_constant=str)
        return {k: v for k, v in fields.items() if k not in IGNORED_FIELDS} if isinstance(fields, dict) else fields

    try:
        return bool(without_host(replayed) == without_host(recorded))
    except ValueError:
        return False


def _meta_holds_frame(record: FrameRecord) -> bool:
    """A frame's labels and pose are written from its CameraMeta, and comparable() reads them from the
    frame: the bytes speak for the frame only where the two agree."""
    frame, meta = record.frame, record.meta
    pose, written = np.asarray(frame.world_from_camera), np.array(meta.world_from_camera, dtype=np.float64)
    return ({int(k): v for k, v in frame.labels.items()} == {int(k): v for k, v in meta.labels.items()}
            and pose.dtype == written.dtype and pose.shape == written.shape and pose.tobytes() == written.tobytes())
