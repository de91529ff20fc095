"""Ctrl-C as a terminal delivers it, for tests that press it.

A process started from a background job (``nohup``, ``cmd &`` in a script, some CI runners)
inherits SIGINT ignored, and Python then installs no KeyboardInterrupt handler: a test of what
Ctrl-C does would see it ignored. A terminal's foreground process has SIGINT at its default.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager


def sigint_at_default() -> None:
    """``preexec_fn`` of a child a test will Ctrl-C: SIGINT at its default, so Python handles it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@contextmanager
def sigint_raises() -> Iterator[None]:
    """In this process, SIGINT raises KeyboardInterrupt while inside, as at a terminal."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
