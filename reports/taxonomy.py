"""The error taxonomy of the paper's LLM comparison, derived from what each trial recorded.

Rule (applied automatically; rendered into the report): every ``error`` event the planner loop
recorded (one per error counted against the limit of 5) goes into the first category whose test
matches its message and the exception or rejection text it carries:

1. **None from detect_object used**: the exception is about a ``NoneType`` value (detect_object
   prints and returns None; code that indexes or unpacks its value fails so).
2. **millimetres for metres**: the API refused a point as outside the workspace with the hint
   that the numbers look like millimetres.
3. **undefined name**: a ``NameError``.
4. **syntax error**: the code does not parse (a ``SyntaxError``, whether the sandbox's check or
   the compiler found it).
5. **sandbox refusal**: any other rejection by the sandbox (a forbidden import, attribute or call).
6. **reach error**: the arm cannot reach a target (workspace, joint limit, straight path, table).
7. **no code**: the answer held no python code block (or was empty).
8. **other exception**: anything else the code raised.

Besides the errors, per trial: **verify mismatches** (``verify_mismatch`` events), **replans**
(``replan`` events), and whether the trial was **ended by the error limit** (an ``error_limit``
event). The index's database groups the events by message (reports/queries.py); categorize names each one.
"""

from __future__ import annotations

import re
from typing import Any

ERROR_CATEGORIES = (
    ("none_used", "None from detect_object used", re.compile(r"NoneType")),
    ("mm_for_m", "millimetres for metres", re.compile(r"look like millimetres")),
    ("undefined_name", "undefined name", re.compile(r"\bNameError\b")),
    ("syntax_error", "syntax error", re.compile(r"\b(SyntaxError|IndentationError|TabError)\b")),
    ("sandbox_refusal", "sandbox refusal", re.compile(r"^code rejected")),
    ("reach_error", "reach error", re.compile(r"cannot reach target|cannot move to target|outside the surgical workspace")),
    ("no_code", "no code", re.compile(r"no python code block|answer was empty")),
)
OTHER = ("other_exception", "other exception")
COUNTED_EVENTS = ("error", "verify_mismatch", "replan", "error_limit")
CATEGORY_LABELS = {key: label for key, label, _ in ERROR_CATEGORIES} | {OTHER[0]: OTHER[1]}


def categorize(message: str, detail: dict[str, Any]) -> str:
    """The category of one recorded error event (first match in ERROR_CATEGORIES)."""
    text = message + "\n" + str(detail.get("exception") or "")
    for key, _label, pattern in ERROR_CATEGORIES:
        if pattern.search(text):
            return key
    return OTHER[0]


def rule_text() -> str:
    return __doc__ or ""
