"""The `reference` model: a deterministic scripted planner, labelled as a scripted baseline.

It is not an LLM. It answers through exactly the same path as one (prompt in, text with a plan
and a ```python block out) and sees only the conversation text: the instruction, the robots'
poses written in the system prompt, what detect_object / verify_object printed, and its own
earlier answers (each starts with a ``Step: <name>`` line, as an LLM's plan would say where it
is). It never touches simulator state. Its plans mirror the tasks' expert scripts.

Each answer is a pure function of the conversation, so replaying a conversation reproduces it.
"""

from __future__ import annotations

import math
import re
import time

import numpy as np
from scipy.spatial.transform import Rotation

from sufia.llm.base import LLMBackend, LLMReply
from sufia.planner.detections_text import ParsedDetection, parse_detections
from sufia.records import ChatMessage, ModelInfo, TokenUsage

APPROACH_HEIGHT_M = 0.02  # hover above a grasp point before descending
GRASP_DEPTH_M = 0.001  # close the jaws this far below the detected top surface of a thin object
LIFT_HEIGHT_M = 0.03  # needle lift: clears the 20 mm success threshold with margin
# A held needle is partly hidden by the jaws, which shifts its visible box by up to ~1 cm; a failed
# grasp leaves it on the table, 25 mm or more from where a lifted needle is expected.
HELD_VERIFY_TOLERANCE_M = 0.015
# Hovering 20 mm above the needle, the jaws hide part of it and move its visible box by a few mm;
# the re-planning demonstration moves it by 15 mm.
HOVER_VERIFY_TOLERANCE_M = 0.008
HANDOVER_HEIGHT_M = 0.045  # z of the handover location between the two arms
VESSEL_GRASP_BELOW_M = 0.015  # the instruction: "grasp it 15 millimeters below the left point"
VESSEL_WALL_INSET_M = 0.00075  # jaws centred on the wall, half a typical phantom wall inside its outer face
VESSEL_PULL_M = 0.005  # the instruction: "pull it backward to the left by 5 millimeters"
SHUNT_LIFT_M = 0.008  # the instruction: "only lift the tube by 8 millimeters"
SHUNT_APPROACH_GAP_M = 0.005  # the shunt's tip stops this far left of the opening before going in
SHUNT_JAW_CLEARANCE_M = 0.004  # the jaws stop this far short of the opening's face

_ROBOT_LINE = re.compile(r"robot (\d+) \((PSM\d)\): gripper tip at \[(-?[\d.]+), (-?[\d.]+), (-?[\d.]+)\]")
_STEP_LINE = re.compile(r"^Step: ([\w-]+)", re.MULTILINE)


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


def world_extent(detection: ParsedDetection) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds (min corner, max corner) of a detection's oriented box."""
    rotation = Rotation.from_euler("xyz", detection.rpy).as_matrix()
    half = np.abs(rotation) @ (detection.dimensions / 2)
    return detection.position - half, detection.position + half


def box_axis_yaw(detection: ParsedDetection) -> float:
    """Yaw of the box's longest axis in the horizontal plane."""
    axis = Rotation.from_euler("xyz", detection.rpy).as_matrix()[:, 0]
    return math.atan2(axis[1], axis[0])


def half_turn(angle: float) -> float:
    """Angle wrapped to [-pi/2, pi/2): jaws are symmetric, yaw and yaw + pi grasp alike."""
    return (angle + math.pi / 2) % math.pi - math.pi / 2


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
        previous = [m.content for m in messages if m.role == "assistant"]
        last_step = None
        if previous and (found := _STEP_LINE.search(previous[-1])):
            last_step = found.group(1)
        last = messages[-1].content if previous and messages[-1].role == "user" else ""
        if "raised an error" in last or "was rejected" in last:
            return _give_up("my previous step failed with an error I cannot resolve safely")
        task = identify_task(instruction)
        return getattr(self, f"_plan_{task}")(robot_positions(system), last_step, last, messages)

    # ---- needle lift ---------------------------------------------------------------------
    def _plan_needle_lift(self, robots, last_step, last, messages) -> str:
        if last_step != "locate" or "detect_object('needle')" not in last:
            return _observe("locate", "needle", "first locate the needle; detect_object prints what it finds")
        needle = _pick_needle(parse_detections(last, "needle"))
        if needle is None:
            return _give_up("the needle is not visible to the perception module")
        if not needle.grasps:
            return _give_up("the perception module gave no grasp point on the needle")
        grasp = needle.grasps[0]
        lifted = needle.position + [0, 0, LIFT_HEIGHT_M]
        return (
            "Step: lift\nPlan:\n1. Open the gripper and align its yaw with the grasp point.\n2. Move above the grasp point.\n"
            "3. Verify the needle is still where it was detected.\n4. Descend to the grasp point and close the gripper.\n"
            "5. Lift the needle.\n6. Verify it was lifted, then report completion.\n\n"
            + _code(
                _grasp_lines(0, needle, grasp.position, grasp.yaw)
                + [
                    f"    move_gripper(0, [{_fmt(grasp.position + [0, 0, LIFT_HEIGHT_M])}])",
                    f"    if verify_object('needle', {_fmt(lifted)}, tolerance={HELD_VERIFY_TOLERANCE_M}):",
                    "        task_completed()",
                ]
            )
        )

    # ---- needle handover -----------------------------------------------------------------
    def _plan_needle_handover(self, robots, last_step, last, messages) -> str:
        if len(robots) < 2:
            return _give_up("the handover needs two robots, and the prompt lists fewer")
        if last_step == "first-grasp" and "MISMATCH" not in last and "detect_object('needle')" in last:
            return self._handover_second_grasp(robots, last, messages)
        if last_step != "locate" or "detect_object('needle')" not in last:
            return _observe("locate", "needle", "locate the needle to decide which arm is closest to it",
                            prefix=["open_gripper(0)", "open_gripper(1)"] if last_step else [])
        needle = _pick_needle(parse_detections(last, "needle"))
        if needle is None:
            return _give_up("the needle is not visible to the perception module")
        if not needle.grasps:
            return _give_up("the perception module gave no grasp point on the needle")
        first = min(robots, key=lambda i: float(np.linalg.norm(robots[i][:2] - needle.position[:2])))
        side = np.sign(robots[first][0] - np.mean([p[0] for p in robots.values()])) or 1.0
        grasp = max(needle.grasps, key=lambda g: side * g.position[0])
        handover_xy = np.mean([p[:2] for p in robots.values()], axis=0)
        offset = grasp.position[:2] - needle.position[:2]
        tip_at_handover = np.array([*(handover_xy + offset), HANDOVER_HEIGHT_M])
        needle_at_handover = np.array([*handover_xy, HANDOVER_HEIGHT_M + (needle.position[2] - grasp.position[2])])
        return (
            f"Step: first-grasp\nPlan: robot {first} is closest to the needle, so it grasps the needle on its own side,\n"
            "lifts it and carries it to the handover location midway between the arms. There I verify the needle\n"
            "and detect it again so the other arm can grasp it.\n\n"
            + _code(
                _grasp_lines(first, needle, grasp.position, grasp.yaw)
                + [
                    f"    move_gripper({first}, [{_fmt([grasp.position[0], grasp.position[1], HANDOVER_HEIGHT_M])}, {_fmt(tip_at_handover)}])",
                    f"    if verify_object('needle', {_fmt(needle_at_handover)}, tolerance={HELD_VERIFY_TOLERANCE_M}):",
                    "        detect_object('needle')",
                ]
            )
        )

    def _handover_second_grasp(self, robots, last, messages) -> str:
        first_answer = next(m.content for m in messages if m.role == "assistant" and m.content.startswith("Step: first-grasp"))
        first = int(re.search(r"robot (\d+) is closest", first_answer).group(1))
        second = next(i for i in sorted(robots) if i != first)
        needle = _pick_needle(parse_detections(last, "needle"))
        if needle is None or not needle.grasps:
            return _give_up("the needle is not visible at the handover location")
        side = np.sign(robots[second][0] - robots[first][0]) or 1.0
        grasp = max(needle.grasps, key=lambda g: side * g.position[0])
        target = grasp.position - [0, 0, GRASP_DEPTH_M]
        return (
            f"Step: second-grasp\nPlan: robot {second} grasps the needle on its own side while robot {first} holds it,\n"
            f"then robot {first} releases it and moves up slightly; robot {second} stays put.\n\n"
            + _code(
                [
                    f"open_gripper({second})",
                    f"rotate_gripper({second}, {grasp.yaw:.4f})",
                    f"move_gripper({second}, [{_fmt(grasp.position + [0, 0, APPROACH_HEIGHT_M])}, {_fmt(target)}])",
                    f"close_gripper({second})",
                    f"open_gripper({first})",
                    f"move_gripper({first}, [{_fmt(_first_tip(first_answer) + [0, 0, 0.01])}])",
                    f"if verify_object('needle', {_fmt(needle.position)}, tolerance={HELD_VERIFY_TOLERANCE_M}):",
                    "    task_completed()",
                ]
            )
        )

    # ---- vessel dilation -----------------------------------------------------------------
    def _plan_vessel_dilation(self, robots, last_step, last, messages) -> str:
        if last_step != "locate" or "detect_object('vessel')" not in last:
            return _observe("locate", "vessel", "locate the vessel phantom to find its leftmost point")
        vessels = parse_detections(last, "vessel")
        if not vessels:
            return _give_up("the vessel is not visible to the perception module")
        vessel = max(vessels, key=lambda v: float(np.prod(v.dimensions)))
        low, high = world_extent(vessel)
        left_point = np.array([low[0] + VESSEL_WALL_INSET_M, vessel.position[1], high[2]])
        grasp = left_point - [0, 0, VESSEL_GRASP_BELOW_M]
        above = np.array([grasp[0], grasp[1], left_point[2] + 0.012])
        pulled = grasp - [VESSEL_PULL_M, 0, 0]
        return (
            "Step: dilate\nPlan: the vessel stands upright, held by the clamps, so no lifting. Robot 0 turns its jaws to\n"
            "close across the wall (along x), comes down over the leftmost point of the rim, descends 15 mm below it,\n"
            "closes, and pulls 5 mm to the left while holding on.\n\n"
            + _code(
                [
                    "open_gripper(0)",
                    f"move_gripper(0, [{_fmt(above)}])",
                    "rotate_gripper(0, 0.0)",
                    f"move_gripper(0, [{_fmt(grasp)}])",
                    "close_gripper(0)",
                    f"move_gripper(0, [{_fmt(pulled)}])",
                    "task_completed()",
                ]
            )
        )

    # ---- shunt insertion -----------------------------------------------------------------
    def _plan_shunt_insertion(self, robots, last_step, last, messages) -> str:
        if last_step != "locate" or "detect_object('tube')" not in last:
            return _observe("locate", "shunt", "locate the small shunt and the large tube",
                            extra=["detect_object('tube')"])
        shunts, tubes = parse_detections(last, "shunt"), parse_detections(last, "tube")
        if not shunts or not tubes:
            missing = "shunt" if not shunts else "large tube"
            return _give_up(f"the {missing} is not visible to the perception module")
        shunt = min(shunts, key=lambda s: float(np.prod(s.dimensions)))
        tube = max(tubes, key=lambda t: float(np.prod(t.dimensions)))
        axis_yaw = box_axis_yaw(shunt)
        grasp_yaw = half_turn(axis_yaw + math.pi / 2)  # jaws close across the shunt
        insert_yaw = grasp_yaw + half_turn(-axis_yaw)  # turns the shunt's axis onto world x
        grasp = shunt.position - [0, 0, GRASP_DEPTH_M]
        lifted_z = grasp[2] + SHUNT_LIFT_M
        tube_low, _ = world_extent(tube)
        opening_x, half = tube_low[0], shunt.dimensions[0] / 2
        return (
            "Step: insert\nPlan: grasp the shunt from the middle, lift it by 8 mm only, turn it onto the tube's axis,\n"
            "approach the large tube's left opening from the left, move horizontally in, release and back off upward.\n\n"
            + _code(
                [
                    "open_gripper(0)",
                    f"move_gripper(0, [{_fmt(grasp + [0, 0, 0.012])}])",
                    f"rotate_gripper(0, {grasp_yaw:.4f})",
                    f"move_gripper(0, [{_fmt(grasp)}])",
                    "close_gripper(0)",
                    f"move_gripper(0, [{_fmt([grasp[0], grasp[1], lifted_z])}])",
                    f"rotate_gripper(0, {insert_yaw:.4f})",
                    f"move_gripper(0, [{_fmt([opening_x - half - SHUNT_APPROACH_GAP_M, tube.position[1], lifted_z])}])",
                    f"move_gripper(0, [{_fmt([opening_x - SHUNT_JAW_CLEARANCE_M, tube.position[1], lifted_z])}])",
                    "open_gripper(0)",
                    f"move_gripper(0, [{_fmt([opening_x - SHUNT_JAW_CLEARANCE_M, tube.position[1], lifted_z + 0.015])}])",
                    "task_completed()",
                ]
            )
        )


def _observe(step: str, obj: str, why: str, prefix: list[str] | None = None, extra: list[str] | None = None) -> str:
    return (
        f"Step: {step}\nPlan: {why}.\n1. Detect the {obj} with the perception module and read what it prints.\n\n"
        + _code([*(prefix or []), f"detect_object('{obj}')", *(extra or [])])
    )


def _give_up(why: str) -> str:
    return (
        f"Step: hand-back\nPlan: {why}. I will not act on insufficient information and hand control back to the surgeon.\n\n"
        + _code([f"transfer_control({why!r})"])
    )


def _grasp_lines(robot: int, target: ParsedDetection, point: np.ndarray, yaw: float) -> list[str]:
    """Open, align, hover, verify the object has not moved, descend and close (indented body)."""
    return [
        f"open_gripper({robot})",
        f"rotate_gripper({robot}, {yaw:.4f})",
        f"move_gripper({robot}, [{_fmt(point + [0, 0, APPROACH_HEIGHT_M])}])",
        f"if verify_object('{target.name}', {_fmt(target.position)}, tolerance={HOVER_VERIFY_TOLERANCE_M}):",
        f"    move_gripper({robot}, [{_fmt(point - [0, 0, GRASP_DEPTH_M])}])",
        f"    close_gripper({robot})",
    ]


_TIP_LINE = re.compile(r"move_gripper\(\d, \[\[[^\]]+\], \[(-?[\d.]+), (-?[\d.]+), (-?[\d.]+)\]\]\)")


def _first_tip(first_answer: str) -> np.ndarray:
    """Where the first arm's tip was sent at the handover location (read back from that answer)."""
    found = _TIP_LINE.search(first_answer)
    return np.array([float(found.group(i)) for i in (1, 2, 3)])


def _pick_needle(needles: list[ParsedDetection]) -> ParsedDetection | None:
    """Prefer a detection with a fitted circle (a real needle), then the smallest box."""
    if not needles:
        return None
    with_circle = [n for n in needles if n.circle_centre is not None]
    return min(with_circle or needles, key=lambda n: float(np.prod(n.dimensions[:2])))
