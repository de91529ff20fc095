"""Canonical hash of an LLM request: what the response cache and exact replay compare."""

from __future__ import annotations

import hashlib
import json
from typing import Any


def request_sha256(model_id: str, messages: list[dict[str, str]], parameters: dict[str, Any]) -> str:
    canonical = json.dumps(
        {"model_id": model_id, "messages": messages, "parameters": parameters},
        sort_keys=True,
        separators=(",", ":"),
        ensure_ascii=False,
    )
    return hashlib.sha256(canonical.encode()).hexdigest()
