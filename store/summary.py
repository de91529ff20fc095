"""The per-trial summary: one row of the index, one object of `trial ls --format json`."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field


class TrialSummary(BaseModel):
    model_config = ConfigDict(extra="forbid")

    id: str
    task: str
    seed: int
    variant: str | None = None
    model: str = Field(description="Registry short name, e.g. 'reference'.")
    provider: str
    model_id: str
    scripted: bool = Field(False, description="True for the scripted reference baseline (not an LLM).")
    perception: str
    surgeon: str = "scripted"
    prompt_sha256: str = Field(description="sha256 of the prompt template.")
    instruction: str = Field("", description="The surgeon's instruction sent with the template.")
    scene_sha256: str
    success: bool | None = Field(None, description="None while a trial is incomplete.")
    outcome: Literal["success", "failure", "transferred", "interrupted", "incomplete", "error"]
    failure_mode: Literal["planning", "execution"] | None = None
    reason: str = ""
    planning_steps: int = 0
    llm_calls: int = 0
    errors: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    llm_latency_s: float = 0.0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    started_at: str
    host: str = ""
    operator: str = ""
    file: str = Field(description="Path of the MCAP file relative to the store.")
    file_sha256: str | None = None
    status: Literal["complete", "incomplete", "missing"] = "complete"
    imported: bool = Field(False, description="Imported from a bag for review; not replayable.")
    parent_id: str | None = None
    changes: dict[str, Any] = Field(default_factory=dict)
    versions: dict[str, str] = Field(default_factory=dict)
