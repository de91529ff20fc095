"""Code is taken from the answer's ```python fences, in order."""

from sufia.planner.code_blocks import (
    extract_code_blocks,
    find_fences,
    unterminated_code_block,
)
from sufia.planner.feedback import missing_code_message


def test_python_blocks_in_order_other_languages_ignored():
    answer = (
        "Plan:\n1. Detect the needle.\n\n"
        "```python\ndetect_object('needle')\n```\n"
        "Expected output:\n```text\nneedle at [0.01, 0.02]\n```\n"
        "Then:\n```Python\nopen_gripper(0)\n```\n"
        "```bash\nrm -rf /\n```\n"
    )
    assert extract_code_blocks(answer) == ["detect_object('needle')\n", "open_gripper(0)\n"]


def test_untagged_block_used_only_when_no_python_block_and_it_parses():
    assert extract_code_blocks("Here:\n```\nclose_gripper(0)\n```") == ["close_gripper(0)\n"]
    assert extract_code_blocks("```\nThe needle is at the left.\n```") == []
    mixed = "```python\nopen_gripper(0)\n```\n```\nclose_gripper(0)\n```"
    assert extract_code_blocks(mixed) == ["open_gripper(0)\n"]


def test_fence_inside_list_item_and_tilde_fences():
    answer = "1. First:\n\n   ```python\n   x = 1\n   y = 2\n   ```\n\n~~~py\nz = 3\n~~~\n"
    assert extract_code_blocks(answer) == ["x = 1\ny = 2\n", "z = 3\n"]


def test_unterminated_fence_is_not_code():
    cut_off = "Plan:\n```python\nmove_gripper(0, [[0.0, 0.0, 0.05]])\nclose_gr"
    assert extract_code_blocks(cut_off) == []
    assert unterminated_code_block(cut_off)
    assert not unterminated_code_block("```python\nx = 1\n```")
    assert [fence.closed for fence in find_fences(cut_off)] == [False]


def test_no_code():
    assert extract_code_blocks("I cannot do that.") == []
    assert extract_code_blocks("") == []


def test_missing_code_messages_say_why():
    assert "empty" in missing_code_message("  ")
    assert "cut off" in missing_code_message("```python\nopen_gripper(0)\n")
    assert "no ```python code block" in missing_code_message("I will lift the needle.")
