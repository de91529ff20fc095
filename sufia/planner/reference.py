"""The `reference` model: a deterministic scripted planner, labelled as a scripted baseline.

It is not an LLM. It answers through exactly the same path as one (prompt in, text with a plan
and a ```python block out) and sees only the conversation text. It plays one task, named when it
is built (the model registry passes the trial's task name), and its plan is that task's own
(``Task.reference_plan``), a pure function of the conversation; see :mod:`sufia.tasks.plan_text`.
Replaying a conversation therefore reproduces it. The plans mirror the tasks' expert scripts.
"""

from __future__ import annotations

import time

from sufia.llm.base import LLMBackend, LLMReply
from sufia.records import ChatMessage, ModelInfo, TokenUsage
from sufia.tasks.base import Task, get_task
from sufia.tasks.plan_text import Conversation, give_up


class ReferencePlanner(LLMBackend):
    """Scripted baseline that plays ``task`` by its reference plan (not an LLM)."""

    plays_one_task = True

    def __init__(self, spec=None, *, task: str):
        # spec: the registry entry (sufia.llm.registry.ModelSpec); None outside the registry.
        self.info = spec.model_info() if spec is not None else ModelInfo(
            name="reference", provider="scripted", model_id="sufia-reference-planner", scripted=True
        )
        self.task: Task = get_task(task)

    def complete(self, messages: list[ChatMessage], parameters: dict) -> LLMReply:
        started = time.perf_counter()
        text = self.answer(messages)
        return LLMReply(
            text=text,
            finish_reason="stop",
            usage=TokenUsage(prompt_tokens=0, completion_tokens=0),
            latency_s=time.perf_counter() - started,
            model_id=self.info.model_id,
            fingerprint=None,
            attempts=1,
            raw={},
        )

    def answer(self, messages: list[ChatMessage]) -> str:
        conversation = Conversation.of(messages)
        if conversation.last_failed:
            return give_up("my previous step failed with an error I cannot resolve safely")
        return self.task.reference_plan(conversation)
