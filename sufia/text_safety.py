"""Make untrusted text (what the LLM's code printed or raised) safe for each sink.

- The recorder writes UTF-8: a lone surrogate (``print(chr(0xd800))``) cannot be encoded, so
  :func:`escape_surrogates` turns it into its ``\\ud800`` escape.
- A terminal obeys escape sequences and an HTML page shows control characters as garbage:
  :func:`neutralise_controls` writes every C0/C1 control character except newline and tab as a
  visible ``\\x1b``-style escape, so recorded text is shown, never executed.
"""

from __future__ import annotations

import re

_CONTROLS = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f]")


def escape_surrogates(text: str) -> str:
    """``text`` with each lone surrogate written as its backslash escape; other text unchanged."""
    try:
        text.encode("utf-8")
        return text  # the common case: no copy
    except UnicodeEncodeError:
        return text.encode("utf-8", "backslashreplace").decode("utf-8")


def escape_surrogates_in(value):
    """:func:`escape_surrogates` applied to every string inside JSON-like data (dicts, lists)."""
    if isinstance(value, str):
        return escape_surrogates(value)
    if isinstance(value, dict):
        return {escape_surrogates_in(key): escape_surrogates_in(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [escape_surrogates_in(item) for item in value]
    return value


def neutralise_controls(text: str) -> str:
    """``text`` with control characters (ESC, CR, BEL, backspace, C1...) shown as ``\\xNN``."""
    return _CONTROLS.sub(lambda match: f"\\x{ord(match.group()):02x}", escape_surrogates(text))
