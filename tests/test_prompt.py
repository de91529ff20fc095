"""Prompt templates (data, versioned, hashed) and the paper's task instructions, which their tasks own."""

import hashlib
from importlib import resources

import pytest

from sufia.errors import UnknownName, UsageError
from sufia.llm.prompt import (
    is_template_text,
    load_template,
    prompt_info,
    render_system_prompt,
    resolve_prompt,
)
from sufia.tasks.base import get_task

TWO_ARMS = {
    "robots": [
        {"index": 0, "arm": "PSM1", "position": [0.0123, -0.0456, 0.05], "yaw": 0.5, "jaw": "open"},
        {"index": 1, "arm": "PSM2", "position": [-0.03, 0.02, 0.06], "yaw": -1.25, "jaw": "closed"},
    ],
    "objects": ["needle"],
}


def test_builtin_template_version_and_hash_of_the_file_text():
    template = load_template()
    file_text = resources.files("sufia.prompts").joinpath("system.md").read_text(encoding="utf-8")
    assert template.version == "1" and template.name == "sufia-system"
    assert template.text == file_text
    assert template.sha256 == hashlib.sha256(file_text.encode()).hexdigest()
    assert "version:" not in template.body  # front matter is not sent to the model


def test_rendered_prompt_has_the_four_parts_and_the_environment():
    prompt = render_system_prompt(load_template(), TWO_ARMS)
    parts = ["## 1. API library", "## 2. Environment", "## 3. How to answer", "## 4. Think step by step"]
    positions = [prompt.index(part) for part in parts]
    assert positions == sorted(positions) and prompt.startswith("You are SuFIA")
    for signature in (
        "detect_object(name: str) -> None",
        "verify_object(name: str, expected_position: list[float], tolerance: float = 0.005) -> bool",
        "move_gripper(robot: int, waypoints: list[list[float]]) -> None",
        "rotate_gripper(robot: int, yaw: float) -> None",
        "open_gripper(robot: int) -> None",
        "close_gripper(robot: int) -> None",
        "transfer_control(reason: str) -> None",
        "task_completed() -> None",
    ):
        assert signature in prompt
    assert "robot 0 (PSM1): gripper tip at [0.0123, -0.0456, 0.0500], yaw 0.500 rad, jaws open" in prompt
    assert "robot 1 (PSM2): gripper tip at [-0.0300, 0.0200, 0.0600], yaw -1.250 rad, jaws closed" in prompt
    assert "There are 2 robot arms" in prompt and "table surface is at z = 0.000" in prompt
    assert "RETURNS NOTHING" in prompt and "```python" in prompt
    assert render_system_prompt(load_template(), TWO_ARMS) == prompt  # deterministic


def test_missing_environment_is_a_clear_error(tmp_path):
    with pytest.raises(UsageError, match="robots"):
        render_system_prompt(load_template(), {"objects": ["needle"]})
    custom = tmp_path / "custom.md"
    custom.write_text("---\nversion: 7\n---\nArms: {{ robots | length }}; {{ tool_name }}\n")
    with pytest.raises(UsageError, match="tool_name"):
        render_system_prompt(load_template(custom), TWO_ARMS)
    # extra keys reach custom templates
    assert render_system_prompt(load_template(custom), {**TWO_ARMS, "tool_name": "LND"}) == "Arms: 2; LND\n"


def test_the_paper_prompts_verbatim_in_their_tasks():
    assert get_task("needle_lift").instruction == "Pick up the needle and lift it."
    assert get_task("shunt_insertion").instruction.startswith("Lift the small shunt from the middle")
    assert "15 millimeters below the left point" in get_task("vessel_dilation").instruction
    assert get_task("needle_handover").instruction.endswith("release the needle from the first robot and stay put.")
    with pytest.raises(UnknownName, match="needle_lift"):
        get_task("knot_tying")


def test_prompt_file_is_a_template_or_an_instruction(tmp_path):
    template_file = tmp_path / "t.md"
    template_file.write_text("---\nname: terse\nversion: 2b\n---\nYou control {{ robots | length }} arm(s).\n")
    instruction_file = tmp_path / "i.txt"
    instruction_file.write_text("Lift the needle by 3 cm.\n")
    assert is_template_text(template_file.read_text()) and not is_template_text(instruction_file.read_text())

    with_template = resolve_prompt(template_file, "Pick up the needle and lift it.", "task needle_lift")
    assert with_template.template.version == "2b" and with_template.template.path == str(template_file)
    assert with_template.instruction == "Pick up the needle and lift it."

    with_instruction = resolve_prompt(instruction_file, "Pick up the needle and lift it.", "task needle_lift")
    assert with_instruction.template == load_template()
    assert with_instruction.instruction == "Lift the needle by 3 cm."
    assert with_instruction.instruction_source == str(instruction_file)

    rendered = render_system_prompt(with_template.template, TWO_ARMS)
    info = prompt_info(with_template, rendered)
    assert info.template_sha256 == hashlib.sha256(template_file.read_bytes()).hexdigest()
    assert info.rendered_system == "You control 2 arm(s).\n"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("---\nname: x\n---\nbody", "must declare 'version:'"),
        ("---\nversion: 1\nbody without end", "never closed"),
        ("---\nversion 1\n---\nbody", "expected 'key: value'"),
        ("---\nversion: 1\n---\n{% if %}", "line 4"),
    ],
)
def test_bad_templates_name_the_file_and_problem(tmp_path, text, message):
    path = tmp_path / "bad.md"
    path.write_text(text)
    with pytest.raises(UsageError, match=message) as caught:
        load_template(path)
    assert str(path) in str(caught.value)


def test_missing_and_instruction_files_given_as_templates(tmp_path):
    with pytest.raises(UsageError, match="does not exist"):
        resolve_prompt(tmp_path / "nope.md", "Lift it.", "task needle_lift")
    plain = tmp_path / "plain.txt"
    plain.write_text("Lift it.")
    with pytest.raises(UsageError, match="is not a template"):
        load_template(plain)
    empty = tmp_path / "empty.txt"
    empty.write_text("  \n")
    with pytest.raises(UsageError, match="empty"):
        resolve_prompt(empty, "Lift it.", "task needle_lift")
