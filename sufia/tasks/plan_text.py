"""What the tasks' reference plans share: the conversation as the reference planner reads it, and
the pieces of the answers it writes.

A reference plan (``Task.reference_plan``) is a pure function of the conversation text: the robots'
poses written in the system prompt, what detect_object / verify_object printed, and the planner's
own earlier answers, each of which starts with a ``Step: <name>`` line, as an LLM's plan would say
where it is. It never touches simulator state, so replaying a conversation reproduces it.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sufia.perception.detections_text import ParsedDetection

APPROACH_HEIGHT_M = 0.02  # hover above a grasp point before descending
GRASP_DEPTH_M = 0.001  # close the jaws this far below the detected top surface of a thin object
# A held needle is partly hidden by the jaws, which shifts its visible box by up to ~1 cm; a failed
# grasp leaves it on the table, 25 mm or more from where a lifted needle is expected.
HELD_VERIFY_TOLERANCE_M = 0.015
# Hovering 20 mm above the needle, the jaws hide part of it and move its visible box by a few mm;
# the re-planning demonstration moves it by 15 mm.
HOVER_VERIFY_TOLERANCE_M = 0.008

_ROBOT_LINE = re.compile(r"robot (\d+) \((PSM\d)\): gripper tip at \[(-?[\d.]+), (-?[\d.]+), (-?[\d.]+)\]")
_STEP_LINE = re.compile(r"^Step: ([\w-]+)", re.MULTILINE)


class Message(Protocol):
    @property
    def role(self) -> str: ...
    @property
    def content(self) -> str: ...


@dataclass(frozen=True)
class Conversation:
    """The conversation so far, as a reference plan reads it."""

    messages: tuple[Message, ...]
    robots: dict[int, np.ndarray]  # robot index -> gripper position, from the system prompt
    last_step: str | None  # the ``Step:`` name of the planner's latest answer
    last: str  # the message after the latest answer (what its code printed); "" before the first

    @classmethod
    def of(cls, messages: Sequence[Message]) -> Conversation:
        system = next((m.content for m in messages if m.role == "system"), "")
        previous = [m.content for m in messages if m.role == "assistant"]
        last_step = None
        if previous and (found := _STEP_LINE.search(previous[-1])):
            last_step = found.group(1)
        last = messages[-1].content if previous and messages[-1].role == "user" else ""
        return cls(tuple(messages), robot_positions(system), last_step, last)

    @property
    def last_failed(self) -> bool:
        """The latest answer's code raised an error or was rejected."""
        return "raised an error" in self.last or "was rejected" in self.last

    def answer_starting(self, prefix: str) -> str | None:
        """The planner's first earlier answer that starts with ``prefix``."""
        return next((m.content for m in self.messages if m.role == "assistant" and m.content.startswith(prefix)), None)


def robot_positions(system_prompt: str) -> dict[int, np.ndarray]:
    """Robot index -> gripper position, as written in the prompt's environment section."""
    return {int(m.group(1)): np.array([float(m.group(i)) for i in (3, 4, 5)]) for m in _ROBOT_LINE.finditer(system_prompt)}


def code(lines: list[str]) -> str:
    return "```python\n" + "\n".join(lines) + "\n```"


def fmt(point) -> str:
    return "[" + ", ".join(f"{float(v):.4f}" for v in point) + "]"


def observe(step: str, obj: str, why: str, prefix: list[str] | None = None, extra: list[str] | None = None) -> str:
    """An answer that only detects ``obj`` (and runs ``prefix`` / ``extra`` around it)."""
    return (
        f"Step: {step}\nPlan: {why}.\n1. Detect the {obj} with the perception module and read what it prints.\n\n"
        + code([*(prefix or []), f"detect_object('{obj}')", *(extra or [])])
    )


def give_up(why: str) -> str:
    """An answer that hands control back to the surgeon, saying why."""
    return (
        f"Step: hand-back\nPlan: {why}. I will not act on insufficient information and hand control back to the surgeon.\n\n"
        + code([f"transfer_control({why!r})"])
    )


def grasp_lines(robot: int, target: ParsedDetection, point: np.ndarray, yaw: float) -> list[str]:
    """Open, align, hover, verify the object has not moved, descend and close (indented body)."""
    return [
        f"open_gripper({robot})",
        f"rotate_gripper({robot}, {yaw:.4f})",
        f"move_gripper({robot}, [{fmt(point + [0, 0, APPROACH_HEIGHT_M])}])",
        f"if verify_object('{target.name}', {fmt(target.position)}, tolerance={HOVER_VERIFY_TOLERANCE_M}):",
        f"    move_gripper({robot}, [{fmt(point - [0, 0, GRASP_DEPTH_M])}])",
        f"    close_gripper({robot})",
    ]


def pick_needle(needles: list[ParsedDetection]) -> ParsedDetection | None:
    """Prefer a detection with a fitted circle (a real needle), then the smallest box."""
    if not needles:
        return None
    with_circle = [n for n in needles if n.circle_centre is not None]
    return min(with_circle or needles, key=lambda n: float(np.prod(n.dimensions[:2])))


def box_rotation(detection: ParsedDetection) -> np.ndarray:
    """The rotation matrix of a detection's box (scipy's, whose bits are recorded in the plans).

    Imported here, not with the module: scipy.spatial costs ~1 s of imports, and the tasks' modules are
    also imported by commands that never plan (`sufia report` reads their default instructions)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", detection.rpy).as_matrix()


def world_extent(detection: ParsedDetection) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds (min corner, max corner) of a detection's oriented box."""
    rotation = box_rotation(detection)
    half = np.abs(rotation) @ (detection.dimensions / 2)
    return detection.position - half, detection.position + half


def box_axis_yaw(detection: ParsedDetection) -> float:
    """Yaw of the box's longest axis in the horizontal plane."""
    axis = box_rotation(detection)[:, 0]
    return math.atan2(axis[1], axis[0])


def half_turn(angle: float) -> float:
    """Angle wrapped to [-pi/2, pi/2): jaws are symmetric, yaw and yaw + pi grasp alike."""
    return (angle + math.pi / 2) % math.pi - math.pi / 2
