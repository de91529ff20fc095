"""The records that open and close a trial: its header (with the model and prompt it ran) and its outcome."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from .base import JsonRecord
from .names import FORMAT_VERSION


class ModelInfo(BaseModel):
    """Which model answered the trial's LLM calls."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(description="Short name from the model registry, e.g. 'reference', 'gpt-4-turbo', 'mixtral'.")
    provider: str = Field(description="'scripted', 'openai', 'anthropic', 'recorded'.")
    model_id: str = Field(description="The model id sent to the provider.")
    base_url: str | None = Field(None, description="Endpoint for OpenAI-compatible servers.")
    fingerprint: str | None = Field(None, description="Server-reported system fingerprint, where given.")
    scripted: bool = Field(False, description="True for the deterministic scripted baseline (not an LLM).")


class PromptInfo(BaseModel):
    """The prompt template and instruction of the trial, as sent."""

    model_config = ConfigDict(extra="forbid")

    template_name: str = Field(description="Template file name, or the path given with --prompt.")
    template_version: str = Field(description="Version declared by the template.")
    template_sha256: str = Field(description="sha256 of the template text as loaded.")
    instruction: str = Field(description="The surgeon's instruction for this trial.")
    rendered_system: str = Field(description="The system prompt exactly as sent.")


class TrialHeader(JsonRecord):
    """First record of every trial file: everything needed to know and rebuild the trial."""

    kind: Literal["trial"] = Field("trial", description="Record kind tag.")
    version: int = Field(FORMAT_VERSION, description="File format version (sufia.records.FORMAT_VERSION); readers refuse newer ones.")
    trial_id: str = Field(description="The trial's id in its store (also the file name).")
    task: str = Field(description="Task name from the task registry, e.g. 'needle_lift'.")
    seed: int = Field(description="Seed of the scenario's random draws.")
    variant: str | None = Field(None, description="Needle variant (N1-N5) where the task has one.")
    scenario: dict[str, Any] = Field(description="Sampled scenario parameters (JSON), including perturbations.")
    model: ModelInfo = Field(description="The model that answered the LLM calls.")
    prompt: PromptInfo = Field(description="The prompt template and instruction.")
    perception: str = Field(description="Perception module name, e.g. 'sim-segmentation', 'color'.")
    surgeon: Literal["scripted", "interactive", "none"] = Field("scripted", description="Who answers transfer_control.")
    llm_parameters: dict[str, Any] = Field(default_factory=dict, description="temperature, seed, max_tokens...")
    scene_sha256: str = Field(description="sha256 of the MJCF scene attached to the file.")
    versions: dict[str, str] = Field(description="sufia, mujoco, python, ... versions.")
    host: str = Field(description="Host name of the machine that ran the trial.")
    operator: str = Field(description="User who ran the trial.")
    started_at: str = Field(description="ISO 8601 UTC start time.")
    parent_trial_id: str | None = Field(None, description="For replays: the trial replayed.")
    changes: dict[str, Any] = Field(default_factory=dict, description="For replays: what differs from the parent.")
    config: dict[str, Any] = Field(default_factory=dict, description="Recording rates and other settings.")
    imported: bool = Field(False, description="Imported from a bag for review (not produced by sufia); not replayable.")
    source: str | None = Field(None, description="For imported trials: the bag it came from.")


class TrialOutcome(JsonRecord):
    """Last JSON record of a completed trial. A file without it is incomplete."""

    kind: Literal["outcome"] = Field("outcome", description="Record kind tag.")
    success: bool = Field(description="True when the task's success checker passed.")
    outcome: Literal["success", "failure", "transferred", "interrupted", "error"] = Field(
        description="How the trial ended; 'error': infrastructure (the LLM endpoint failed), never model behaviour.")
    failure_mode: Literal["planning", "execution"] | None = Field(
        None, description="For failures: planning or execution, by the documented rule (docs/reports.md).")
    reason: str = Field(description="One line saying why the trial ended so.")
    error_cause: str | None = Field(
        None, description="Outcome 'error' (infrastructure: the LLM endpoint failed): the short cause, e.g. 'connection refused'.")
    planning_steps: int = Field(description="Number of API calls that command the robot or perception.")
    llm_calls: int = Field(description="LLM calls that were answered.")
    errors: int = Field(description="Errors sent back to the LLM (the loop stops at its limit).")
    checker: dict[str, Any] = Field(default_factory=dict, description="CheckResult: success, reason, metrics.")
