"""Index columns derived from a trial's summary when it is indexed, so that reports count in SQL.

The automatic part of the failure rule (rules 1-6 of sufia/reports/failure.py, which renders the
rule into every report) lives here: it needs the reason text matched against a Python regex,
which neither SQLite nor PostgreSQL can do alike. Reviewer annotations (rule 7) change a trial's
classification at report time and never touch the index.

Changing what a function here returns changes what an existing index holds: bump
INDEX_SCHEMA_VERSION (store/layout.py) with it, so old indexes are rebuilt from the trial files.
"""

from __future__ import annotations

import hashlib
import json
import re
from typing import Any, Literal

from sufia.store.summary import TrialSummary

ERROR_LIMIT = 5
# Whole words only: "reached" or "contacted the wrong object" say nothing about physics failing.
EXECUTION_WORDS = re.compile(
    r"\b(grasp (was )?lost|lost (the |its )?grasp|drop(s|ped)?|slip(s|ped|page)?|fell|fall(s|en)?|"
    r"collision|collided|unreachable|out of reach|joint limit|released early|not held|physics)\b"
)
Classification = Literal["success", "planning", "execution", "handed_back", "excluded", "infrastructure"]
_CAUSE = re.compile(r"^infrastructure error \(([^)]*)\)")


def classify_automatic(trial: TrialSummary) -> tuple[Classification, str]:
    """(classification, rule) for a trial from its recorded outcome alone."""
    if trial.outcome == "success" or trial.success:
        return "success", "1: succeeded"
    if trial.outcome == "transferred":
        return "handed_back", "2: control handed back to the surgeon"
    if trial.outcome in ("interrupted", "incomplete"):
        return "excluded", f"3: trial {trial.outcome}"
    if trial.outcome == "error":
        return "infrastructure", f"3: infrastructure error ({infrastructure_cause(trial)})"
    reason = trial.reason.lower()
    if trial.errors >= ERROR_LIMIT or "error limit" in reason:
        return "planning", "4: error limit reached"
    if trial.failure_mode is not None:
        return trial.failure_mode, f"5: recorded failure mode {trial.failure_mode}"
    if EXECUTION_WORDS.search(reason):
        return "execution", "6: reason describes a physical failure"
    return "planning", "6: reason describes no physical failure"


def infrastructure_cause(trial: TrialSummary) -> str:
    """The cause the planner loop wrote at the start of an infrastructure error's reason."""
    found = _CAUSE.match(trial.reason)
    return found.group(1) if found else "infrastructure"


CONFIGURATION_INPUTS = ("task", "model", "scripted", "imported", "perception", "variant", "prompt_sha256", "instruction")
"""What a report's configuration labels are computed from (the configurations table holds them once per key)."""


def configuration_key(trial: TrialSummary) -> int:
    """A 63-bit integer naming the trial's CONFIGURATION_INPUTS (a sha256 prefix): reports group by it,
    an integer sort instead of one over five text labels. Two inputs sharing a key would need a 2**-63 chance."""
    inputs = json.dumps([getattr(trial, name) for name in CONFIGURATION_INPUTS], ensure_ascii=False)
    return int.from_bytes(hashlib.sha256(inputs.encode("utf-8")).digest()[:8], "big") >> 1


def configuration_row(trial: TrialSummary) -> dict[str, Any]:
    """The configurations-table row of a trial: its key and the inputs of its labels."""
    return {"configuration_key": configuration_key(trial), **{name: getattr(trial, name) for name in CONFIGURATION_INPUTS},
            "instruction_sha256": hashlib.sha256(trial.instruction.encode("utf-8")).hexdigest()}


def derived_columns(trial: TrialSummary) -> dict[str, Any]:
    """The trials-table columns computed from the summary (Index.put_trial and put_trials add them)."""
    classification, rule = classify_automatic(trial)
    cause = {"infrastructure": infrastructure_cause(trial), "excluded": trial.outcome}.get(classification)
    return {
        "classification": classification,
        "classification_rule": rule,
        # Why an automatically uncounted trial is left out; a reviewer's exclusion says "reviewer" instead.
        "exclusion_cause": cause,
        # The prompt label of a report shows this hash of a non-default instruction (SQL has no sha256).
        "instruction_sha256": hashlib.sha256(trial.instruction.encode("utf-8")).hexdigest(),
        "configuration_key": configuration_key(trial),
    }
