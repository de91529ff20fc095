"""Take the code out of an LLM answer.

The answer is Markdown; markdown-it-py (CommonMark) finds the fenced blocks, so fences inside
list items, ``~~~`` fences and longer backtick runs are handled as any Markdown viewer would.

Rules (the prompt asks for exactly one ```python block; these say what happens otherwise):

* Blocks tagged ``python``, ``py``, ``python3`` (any case) are code, in the order they appear.
* Untagged blocks (a bare ```) are code only when the answer has no tagged Python block at all
  and the block parses as Python; open-source models often forget the tag, while an untagged
  block next to a tagged one is usually expected output or prose.
* Blocks tagged with another language (``bash``, ``json``, ``text``...) are never code.
* A fence that is never closed (the answer was cut off, e.g. ``finish_reason == "length"``) is
  not code: running half a plan on a robot is worse than not running it.
  :func:`unterminated_code_block` tells the loop so it can say why nothing ran.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass

from markdown_it import MarkdownIt

PYTHON_TAGS = frozenset({"python", "py", "python3"})

_markdown = MarkdownIt("commonmark")


@dataclass(frozen=True)
class Fence:
    """One fenced block of the answer."""

    language: str  # first word of the info string, lower case; "" when untagged
    code: str
    closed: bool


def find_fences(text: str) -> list[Fence]:
    """Every fenced block of ``text``, in order, with its language tag and whether it was closed."""
    lines = text.splitlines()
    fences = []
    for token in _markdown.parse(text):
        if token.type != "fence" or token.map is None:
            continue
        language = token.info.strip().split(" ")[0].lower() if token.info.strip() else ""
        fences.append(Fence(language=language, code=token.content, closed=_is_closed(token, lines)))
    return fences


def _is_closed(token, lines: list[str]) -> bool:
    # CommonMark lets an unclosed fence run to the end of the document; the block is closed only
    # when its last line is a fence of the same character, at least as long as the opening one.
    start, end = token.map
    if end - start < 2:
        return False
    last = lines[end - 1].strip()
    marker = token.markup
    return last.startswith(marker) and set(last) == {marker[0]}


def extract_code_blocks(text: str) -> list[str]:
    """The Python code blocks of an LLM answer, in order (see the module docstring for the rules)."""
    fences = [fence for fence in find_fences(text) if fence.closed]
    tagged = [fence.code for fence in fences if fence.language in PYTHON_TAGS]
    if tagged:
        return tagged
    return [fence.code for fence in fences if fence.language == "" and _parses(fence.code)]


def unterminated_code_block(text: str) -> bool:
    """True when the answer opens a Python (or untagged) fence and never closes it."""
    return any(
        not fence.closed and fence.language in PYTHON_TAGS | {""} for fence in find_fences(text)
    )


def _parses(code: str) -> bool:
    try:
        ast.parse(code)
    except (SyntaxError, ValueError):
        return False
    return bool(code.strip())
