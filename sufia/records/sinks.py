"""Where records go: the RecordSink protocol, and the two sinks that need no store."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from .union import Record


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

    records: list[Record] = field(default_factory=list)

    def emit(self, record: Record) -> None:
        self.records.append(record)
