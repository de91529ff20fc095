"""The `reference` model: a deterministic scripted planner, labelled as a scripted baseline.

It is not an LLM. It answers through exactly the same path as one (prompt in, text with a plan
and a ```python block out) and sees only the conversation text: the instruction, the robots'
poses written in the system prompt, and what detect_object / verify_object printed. It never
touches simulator state. Its plans mirror the tasks' expert scripts.

Each answer is a pure function of the conversation, so replaying a conversation reproduces it.
"""

from __future__ import annotations

import re
import time

import numpy as np

from sufia.llm.base import LLMBackend, LLMReply
from sufia.planner.detections_text import ParsedDetection, parse_detections
from sufia.store.records import ChatMessage, ModelInfo, TokenUsage

APPROACH_HEIGHT_M = 0.02  # hover above a grasp point before descending
LIFT_HEIGHT_M = 0.03  # above the needle's resting height: clears the 20 mm success threshold
HANDOVER_HEIGHT_M = 0.05

_ROBOT_LINE = re.compile(r"robot (\d+) \((PSM\d)\): gripper tip at \[(-?[\d.]+), (-?[\d.]+), (-?[\d.]+)\]")


def _code(lines: list[str]) -> str:
    return "```python\n" + "\n".join(lines) + "\n```"


def _fmt(point) -> str:
    return "[" + ", ".join(f"{float(v):.4f}" for v in point) + "]"


def robot_positions(system_prompt: str) -> dict[int, np.ndarray]:
    """Robot index -> gripper position, as written in the prompt's environment section."""
    return {int(m.group(1)): np.array([float(m.group(i)) for i in (3, 4, 5)]) for m in _ROBOT_LINE.finditer(system_prompt)}


def identify_task(instruction: str) -> str:
    text = instruction.lower()
    if "vessel" in text or "dilat" in text:
        return "vessel_dilation"
    if "shunt" in text or "insert" in text:
        return "shunt_insertion"
    if "handover" in text or "hand over" in text or "other robot arm" in text:
        return "needle_handover"
    return "needle_lift"


class ReferencePlanner(LLMBackend):
    """Scripted baseline for the four SuFIA tasks (not an LLM)."""

    def __init__(self, spec=None):
        # spec: the registry entry (sufia.llm.registry.ModelSpec); None outside the registry.
        self.info = spec.model_info() if spec is not None else ModelInfo(
            name="reference", provider="scripted", model_id="sufia-reference-planner", scripted=True
        )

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

    # ---- the policy ----------------------------------------------------------------------
    def answer(self, messages: list[ChatMessage]) -> str:
        system = next((m.content for m in messages if m.role == "system"), "")
        instruction = next((m.content for m in messages if m.role == "user"), "")
        last = messages[-1].content if len(messages) > 2 and messages[-1].role == "user" else ""
        task = identify_task(instruction)
        handler = getattr(self, f"_plan_{task}")
        return handler(system, instruction, last, messages)

    @staticmethod
    def _observe(obj: str, why: str) -> str:
        return f"Plan: {why}\n1. Detect the {obj} with the perception module.\n\n" + _code([f"detect_object('{obj}')"])

    @staticmethod
    def _give_up(why: str) -> str:
        return f"Plan: {why} I will not act on insufficient information and hand control back to the surgeon.\n\n" + _code(
            [f"transfer_control({why!r})"]
        )

    def _needs_fresh_look(self, last: str) -> bool:
        return not last or "MISMATCH" in last or "raised an error" in last or "rejected" in last

    def _plan_needle_lift(self, system: str, instruction: str, last: str, messages) -> str:
        if "raised an error" in last:
            return self._give_up("My previous step failed with an error I cannot resolve.")
        needles = parse_detections(last, "needle")
        if self._needs_fresh_look(last) or "detect_object('needle')" not in last:
            return self._observe("needle", "first locate the needle; detect_object prints what it finds.")
        if not needles:
            return self._give_up("The needle is not visible to the perception module.")
        needle = _pick_needle(needles)
        if not needle.grasps:
            return self._give_up("The perception module gave no grasp point on the needle.")
        grasp = needle.grasps[0]
        above = grasp.position + [0, 0, APPROACH_HEIGHT_M]
        lifted = needle.position + [0, 0, LIFT_HEIGHT_M]
        plan = (
            "Plan:\n1. Open the gripper and align its yaw with the grasp point.\n2. Move above the grasp point.\n"
            "3. Verify the needle is still where it was detected.\n4. Descend to the grasp point and close the gripper.\n"
            "5. Lift the needle.\n6. Verify it was lifted, then report completion.\n\n"
        )
        return plan + _code(
            [
                "open_gripper(0)",
                f"rotate_gripper(0, {grasp.yaw:.4f})",
                f"move_gripper(0, [{_fmt(above)}])",
                f"if verify_object('needle', {_fmt(needle.position)}):",
                f"    move_gripper(0, [{_fmt(grasp.position)}])",
                "    close_gripper(0)",
                f"    move_gripper(0, [{_fmt(grasp.position + [0, 0, LIFT_HEIGHT_M])}])",
                f"    if verify_object('needle', {_fmt(lifted)}, tolerance=0.008):",
                "        task_completed()",
            ]
        )

    def _plan_needle_handover(self, system, instruction, last, messages) -> str:
        raise NotImplementedError("needle_handover reference plan")

    def _plan_vessel_dilation(self, system, instruction, last, messages) -> str:
        raise NotImplementedError("vessel_dilation reference plan")

    def _plan_shunt_insertion(self, system, instruction, last, messages) -> str:
        raise NotImplementedError("shunt_insertion reference plan")


def _pick_needle(needles: list[ParsedDetection]) -> ParsedDetection:
    """Prefer a detection with a fitted circle (a real needle), then the smallest box."""
    with_circle = [n for n in needles if n.circle_centre is not None]
    pool = with_circle or needles
    return min(pool, key=lambda n: float(np.prod(n.dimensions[:2])))
