"""Canonical JSON: the one serialization that is hashed or signed (LLM request hashes, index
columns, signed manifests, annotation chains). Sorted keys, no whitespace, UTF-8 text (no
``\\u`` escapes); numpy values in free-form fields become plain numbers and lists."""

from __future__ import annotations

import json
from typing import Any

import numpy as np


def json_fallback(value: Any) -> Any:
    """numpy values in free-form fields (API arguments and results) as plain JSON numbers and lists."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (set, frozenset, tuple)):
        return list(value)
    raise TypeError(f"value of type {type(value).__name__} is not JSON serializable")


def canonical_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=json_fallback)


def canonical_bytes(value: Any) -> bytes:
    """canonical_json as UTF-8: what is hashed."""
    return canonical_json(value).encode("utf-8")
