"""The base of every JSON record, and the one conversion of a record's time to a file stamp."""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field


class RecordError(ValueError):
    """A value that cannot be part of a record (a negative or non-finite time, an unknown kind)."""


class JsonRecord(BaseModel):
    """Base of every JSON record: its times. Each subclass adds a literal ``kind`` (its tag in the
    :data:`sufia.records.JsonRecordUnion` and its name in files)."""

    model_config = ConfigDict(extra="forbid")

    sim_time_s: float = Field(0.0, description="Simulated time when the record was emitted, seconds.")
    wall_time_s: float = Field(0.0, description="Seconds of wall-clock time since the trial started.")


def sim_time_ns(sim_time_s: float) -> int:
    """A record's sim time as the integer nanoseconds a file stamps it with (log time, ROS header)."""
    if not math.isfinite(sim_time_s) or sim_time_s < 0:
        raise RecordError(f"record sim_time_s must be finite and >= 0, got {sim_time_s!r}")
    return round(sim_time_s * 1e9)
