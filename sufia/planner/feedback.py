"""Every text the planner loop sends back to the LLM after an answer, in one place.

The wording is part of the recorded conversation: exact replay re-sends it and compares it with
the recorded requests, so a change here makes recorded trials diverge (tests/test_legacy_files.py).
"""

from __future__ import annotations

from sufia.planner.code_blocks import unterminated_code_block


def missing_code(text: str, errors: int, max_errors: int) -> str:
    """The answer gave no code to run (the loop counts it as an error)."""
    return f"{missing_code_message(text)} (error {errors} of {max_errors})"


def missing_code_message(text: str) -> str:
    """Why nothing of the answer ran."""
    if not text.strip():
        return "Your answer was empty. Write a short plan and then one ```python code block."
    if unterminated_code_block(text):
        return (
            "Your answer was cut off inside a code block, so none of it was run. "
            "Answer again with a shorter plan and one complete ```python code block."
        )
    return (
        "Your answer contained no ```python code block, so nothing was run. "
        "Write the code for the next steps in one ```python block, or call transfer_control(reason) "
        "if you cannot proceed."
    )


def code_failed(headline: str, detail: str | None, outputs: list[str], errors: int, max_errors: int) -> str:
    """A block was rejected or raised: what it printed first, and the error budget left."""
    before = ("\nOutput before the error:\n" + "\n".join(outputs)) if outputs else ""
    return (
        f"{headline}:\n{detail}{before}\n\nFix the problem and answer with the complete corrected code. "
        f"(error {errors} of {max_errors}; at {max_errors} the trial ends)"
    )


def code_rejected(rejection: str | None, outputs: list[str], errors: int, max_errors: int) -> str:
    return code_failed("Your code was rejected before it ran", rejection, outputs, errors, max_errors)


def code_raised(exception: str | None, outputs: list[str], errors: int, max_errors: int) -> str:
    return code_failed("Your code raised an error", exception, outputs, errors, max_errors)


def _output_text(outputs: list[str]) -> str:
    return "\n".join(outputs) if outputs else "(no output)"


def replan(outputs: list[str]) -> str:
    """verify_object found an object away from where the plan expected it."""
    return (
        f"Execution output:\n{_output_text(outputs)}\n\nverify_object reported a MISMATCH: the object is not where "
        "your plan expected it. Make a new plan from new observations (call detect_object again) and write the "
        "complete code."
    )


def executed(outputs: list[str]) -> str:
    """Every block ran: what they printed."""
    return f"Execution output:\n{_output_text(outputs)}\n\nContinue with the next step, or call task_completed() if the task is done."
