"""The summary a reviewer reads first: what the system did and whether it was right.

One function, ``audit_summary``, builds every row, so a change to what the summary holds
(e.g. a new outcome, a criterion and its measured value) happens in one place.
"""

from __future__ import annotations

import json
import re
from typing import Any

from sufia.records import CodeBlock, Event, LLMResponse, TrialOutcome
from sufia.reports.failure import ClassifiedTrial, rule_text
from sufia.store.summary import TrialSummary


def rule_sentence(rule: str) -> str:
    """The text of numbered rule ``rule`` of the classification rule (failure.py), on one line."""
    match = re.search(rf"(?ms)^{re.escape(str(rule))}\.\s+(.*?)(?=^\d+\.\s|\Z)", rule_text())
    return " ".join(match.group(1).split()) if match else f"rule {rule}"


def _measured(outcome: TrialOutcome | None) -> str:
    if outcome is None:
        return "not measured: the trial did not finish"
    checker = outcome.checker or {}
    metrics = checker.get("metrics") or {}
    parts = [f"{name} = {value * 1000:.1f} mm" if name.endswith("_m") and isinstance(value, (int, float))
             else f"{name} = {value:g}" if isinstance(value, (int, float)) else f"{name} = {json.dumps(value)}"
             for name, value in sorted(metrics.items())]
    verdict = checker.get("reason") or outcome.reason
    return verdict + (f" ({'; '.join(parts)})" if parts else "")


def audit_summary(summary: TrialSummary, outcome: TrialOutcome | None, classification: ClassifiedTrial,
                  criteria: str, records: list[Any]) -> list[tuple[str, str, str]]:
    """(label, value, tone) rows; tone is ok, bad or '' (neutral)."""
    events = [r for r in records if isinstance(r, Event)]
    count = lambda *names: sum(e.event in names for e in events)  # noqa: E731
    responses = [r for r in records if isinstance(r, LLMResponse) and r.purpose == "planner"]  # the planner's turns
    blocks = [r for r in records if isinstance(r, CodeBlock)]
    code_errors = sum(1 for b in blocks if b.exception or not b.accepted)
    if outcome is not None:
        result = outcome.outcome + (f" ({outcome.failure_mode} failure)" if outcome.failure_mode else "")
        tone = "ok" if outcome.success else "bad"
        reason = outcome.reason
    else:
        result, tone, reason = summary.status, "bad", summary.reason
    final = classification.final
    by = (f"reviewer annotation by {classification.annotation.get('reviewer')}" if classification.annotation
          else f"rule {classification.rule} — {rule_sentence(classification.rule.split(':', 1)[0])}")
    handbacks = count("transfer_control")
    return [
        ("Outcome", f"{result} — {reason}", tone),
        ("Classification", f"{final} (automatic: {classification.automatic}; decided by {by})",
         "ok" if final == "success" else "bad"),
        ("Success criterion", criteria, ""),
        ("Measured", _measured(outcome), tone),
        ("LLM turns", f"{len(responses)} ({sum(1 for r in responses if r.error)} without an answer)", ""),
        ("Errors", f"{outcome.errors if outcome else summary.errors} counted by the loop; {code_errors} code block(s) "
                   f"raised or were refused; {count('error', 'error_limit')} error event(s)",
         "bad" if (outcome.errors if outcome else summary.errors) else ""),
        ("Replans", f"{count('replan')} (verify mismatches: {count('verify_mismatch')})", ""),
        ("Hand-backs", f"{handbacks}" + (" — control returned to the surgeon" if handbacks else ""),
         "bad" if handbacks else ""),
        ("Perturbations", str(count("perturbation")), ""),
    ]
