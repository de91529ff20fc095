"""How a failed trial is classified: planning or execution failure.

The rule (applied in this order to the recorded outcome; the report renders this docstring):

1. A trial that succeeded has no failure mode.
2. A trial whose assistant handed control back to the surgeon (outcome ``transferred``) is
   counted as *handed back*: the fail-safe worked, so it is neither a planning nor an
   execution failure, but it is not a success either.
3. A trial that did not finish (outcome ``interrupted`` or ``incomplete``) is *excluded* from
   success rates: it says nothing about the planner. A trial ended by the infrastructure
   (outcome ``error``: the LLM endpoint refused the connection, failed DNS or TLS, answered
   401/403/404, spoke another protocol, or timed out after its retries) is *infrastructure*:
   excluded from rates and pairs and counted apart with its cause ("excluded: N (cause)").
   It says nothing about the model.
4. A failure that reached the error limit (``errors >= 5``, or the reason says "error limit")
   is a **planning** failure: the generated code kept failing.
5. Otherwise the failure mode recorded by the planner loop (from the task's checker) is used
   when present.
6. Otherwise the reason text decides: words of physics going wrong (grasp lost, dropped,
   slipped, collision, unreachable...) make it **execution**; anything else -- wrong target,
   missing step, no code, wrong height -- is **planning**, because a sound plan that the
   physics then defeats leaves a physical trace in the reason, while a wrong plan does not.
7. A reviewer annotation (``sufia audit annotate``) overrides all of the above; the latest
   entry for a trial wins (earlier entries are kept, not erased). Verdicts ``planning`` and
   ``execution`` set the mode, ``excluded`` drops the trial from the statistics, ``confirmed``
   keeps the automatic classification. A checked success stays a success: a ``planning`` or
   ``execution`` verdict on it is shown in the audit but does not change the tables.

(Rules 1-6 are applied when a trial is indexed, sufia/store/derived.py, so reports count in SQL.)
"""

from __future__ import annotations

from dataclasses import dataclass

from sufia.store.derived import ERROR_LIMIT, EXECUTION_WORDS, Classification, classify_automatic, infrastructure_cause
from sufia.store.summary import TrialSummary

__all__ = ["ERROR_LIMIT", "EXECUTION_WORDS", "NOT_COUNTED", "VERDICTS", "ClassifiedTrial", "classify", "classify_automatic",
           "infrastructure_cause", "rule_text"]

NOT_COUNTED = ("excluded", "infrastructure")
VERDICTS = ("planning", "execution", "excluded", "confirmed")


@dataclass(frozen=True)
class ClassifiedTrial:
    """A trial with its automatic classification and the one the report uses."""

    summary: TrialSummary
    automatic: Classification
    rule: str  # which rule of this module's docstring decided ``automatic``
    final: Classification
    annotation: dict | None = None  # the latest reviewer entry, when it changed or confirmed the result

    @property
    def counted(self) -> bool:
        return self.final not in NOT_COUNTED

    @property
    def excluded_because(self) -> str | None:
        """Why the trial is not counted: its infrastructure cause, 'interrupted', 'reviewer'..."""
        if self.counted:
            return None
        if self.final == "infrastructure":
            return infrastructure_cause(self.summary)
        if self.automatic == "excluded":
            return self.summary.outcome
        return "reviewer"

    @property
    def success(self) -> bool:
        return self.final == "success"


def classify(trial: TrialSummary, annotation: dict | None = None) -> ClassifiedTrial:
    """Apply the rule, then the latest reviewer annotation (if any)."""
    automatic, rule = classify_automatic(trial)
    final: Classification = automatic
    if annotation is not None:
        verdict = annotation["verdict"]
        if verdict in ("planning", "execution"):
            # A reviewer can reclassify a failure, never turn a checked success (or an endpoint
            # that failed: the model was never heard) into a failure mode silently.
            final = verdict if automatic not in ("success", "infrastructure") else automatic
        elif verdict == "excluded":
            final = "excluded"
    return ClassifiedTrial(trial, automatic, rule, final, annotation)


def rule_text() -> str:
    return __doc__ or ""
