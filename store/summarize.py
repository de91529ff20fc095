"""Folds a trial's records into its index rows: one TrialSummary plus LLM-call, API-call and event rows.

The live recorder and reindex feed the same builder (the recorder with what it writes, reindex with
what it reads back), so the live index and the rebuilt one agree by construction.
"""

from __future__ import annotations

from typing import Any

from sufia.records import ApiCall, ApiResult, ArmState, Event, LLMRequest, LLMResponse, ObjectPoses, TrialHeader, TrialOutcome
from sufia.records.canonical import canonical_json
from sufia.store.summary import TrialSummary

_STATE_TYPES = frozenset((ArmState, ObjectPoses))
INCOMPLETE_REASON = "no outcome recorded: the trial was interrupted or is still running"


class SummaryBuilder:
    def __init__(self, header: TrialHeader, file: str):
        self.header = header
        self.file = file
        self.outcome: TrialOutcome | None = None
        self.last_log_time_ns = 0
        self.max_wall_time_s = 0.0
        self.llm_rows: dict[int, dict[str, Any]] = {}
        self.api_rows: dict[int, dict[str, Any]] = {}
        self.event_rows: list[dict[str, Any]] = []
        self._usage = [0, 0, 0.0]  # prompt tokens, completion tokens, latency
        self.fingerprint: str | None = None  # the server's system_fingerprint, from its first answer

    def add(self, record: Any, log_time_ns: int) -> None:
        if log_time_ns > self.last_log_time_ns:
            self.last_log_time_ns = log_time_ns
        if type(record) in _STATE_TYPES:  # most records: no wall time, no row
            return
        wall = getattr(record, "wall_time_s", None)
        if isinstance(wall, float):
            self.max_wall_time_s = max(self.max_wall_time_s, wall)
        if isinstance(record, LLMRequest):
            row = self._llm_row(record.call_index)
            row.update(model_id=record.model_id, request_sha256=record.request_sha256, messages=len(record.messages),
                       parameters=canonical_json(record.parameters), sim_time_s=record.sim_time_s,
                       wall_time_s=record.wall_time_s)
        elif isinstance(record, LLMResponse):
            row = self._llm_row(record.call_index)
            row.update(finish_reason=record.finish_reason, prompt_tokens=record.usage.prompt_tokens,
                       completion_tokens=record.usage.completion_tokens, latency_s=record.latency_s,
                       fingerprint=record.fingerprint, error=record.error, cache_hit=record.cache_hit,
                       response_chars=len(record.text), answered=True)
            if not row.get("model_id"):
                row["model_id"] = record.model_id
            if record.purpose == "planner":  # the planner model's fingerprint, not the scene-context model's
                self.fingerprint = self.fingerprint or record.fingerprint
            self._usage[0] += record.usage.prompt_tokens
            self._usage[1] += record.usage.completion_tokens
            self._usage[2] += record.latency_s
        elif isinstance(record, ApiCall):
            row = self._api_row(record.call_id)
            row.update(block_index=record.block_index, function=record.function,
                       arguments=canonical_json(record.arguments), sim_time_s=record.sim_time_s,
                       wall_time_s=record.wall_time_s)
        elif isinstance(record, ApiResult):
            row = self._api_row(record.call_id)
            row.update(result=canonical_json(record.result), printed=record.printed, error=record.error,
                       result_sim_time_s=record.sim_time_s)
            row.setdefault("function", record.function)
        elif isinstance(record, Event):
            self.event_rows.append({
                "seq": len(self.event_rows), "event": record.event, "message": record.message,
                "detail": canonical_json(record.detail), "sim_time_s": record.sim_time_s, "wall_time_s": record.wall_time_s,
            })
        elif isinstance(record, TrialOutcome):
            self.outcome = record

    def _llm_row(self, call_index: int) -> dict[str, Any]:
        return self.llm_rows.setdefault(call_index, {"call_index": call_index})

    def _api_row(self, call_id: int) -> dict[str, Any]:
        return self.api_rows.setdefault(call_id, {"call_id": call_id})

    def summary(self, status: str, file_sha256: str | None) -> TrialSummary:
        h, o = self.header, self.outcome
        common = dict(
            id=h.trial_id, task=h.task, seed=h.seed, variant=h.variant, model=h.model.name, provider=h.model.provider,
            model_id=h.model.model_id, scripted=h.model.scripted, perception=h.perception, surgeon=h.surgeon,
            prompt_sha256=h.prompt.template_sha256, instruction=h.prompt.instruction, scene_sha256=h.scene_sha256, started_at=h.started_at, host=h.host,
            operator=h.operator, file=self.file, file_sha256=file_sha256, status=status, imported=h.imported,
            parent_id=h.parent_trial_id, changes=h.changes, versions=h.versions,
            prompt_tokens=self._usage[0], completion_tokens=self._usage[1], llm_latency_s=self._usage[2],
            sim_time_s=self.last_log_time_ns / 1e9,
        )
        if o is None:
            errors = sum(1 for e in self.event_rows if e["event"] == "error")
            reason = f"imported from {h.source} for review: no outcome" if h.imported else INCOMPLETE_REASON
            return TrialSummary(**common, success=None, outcome="incomplete", reason=reason,
                                planning_steps=len(self.api_rows), llm_calls=sum(1 for r in self.llm_rows.values()
                                              if r.get("answered") and r["call_index"] >= 0),
                                errors=errors, wall_time_s=self.max_wall_time_s)
        return TrialSummary(**common, success=o.success, outcome=o.outcome, failure_mode=o.failure_mode, reason=o.reason,
                            planning_steps=o.planning_steps, llm_calls=o.llm_calls, errors=o.errors,
                            wall_time_s=o.wall_time_s)

    def extra_columns(self) -> dict[str, Any]:
        """Index columns beyond TrialSummary: the whole header and the checker's result."""
        header = self.header.model_dump(mode="json")
        # The header is written before the first call; the server's fingerprint arrives with its answers.
        if header["model"].get("fingerprint") is None and self.fingerprint is not None:
            header["model"]["fingerprint"] = self.fingerprint
        sweep = self.header.config.get("sweep") or {}  # set by sufia.sweep for each cell it runs
        return {"template_name": self.header.prompt.template_name, "instruction": self.header.prompt.instruction,
                "header": header, "checker": self.outcome.checker if self.outcome else {},
                "sweep_id": sweep.get("id"), "cell_key": sweep.get("cell")}

    def index_kwargs(self, chain_head: str | None, message_count: int, with_children: bool = True) -> dict[str, Any]:
        """Keyword arguments of Index.put_trial for what this builder has seen."""
        llm, api, events = self.child_rows() if with_children else ([], [], [])
        return dict(chain_head=chain_head, message_count=message_count, extra=self.extra_columns(), llm=llm, api=api,
                    events=events)

    def child_rows(self) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]]]:
        llm = [{k: v for k, v in row.items() if k != "answered"} for _, row in sorted(self.llm_rows.items())]
        api = [row for _, row in sorted(self.api_rows.items())]
        return _uniform(llm), _uniform(api), list(self.event_rows)


def _uniform(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Same keys in every row (None where a record is missing, e.g. a request whose response never
    came because the trial was interrupted), as a multi-row insert needs."""
    keys = {key for row in rows for key in row}
    return [{key: row.get(key) for key in keys} for row in rows]
