"""WriteQueue: one background thread that runs a trial file's writes in the order they were submitted.

The recorder encodes and frames each record on the caller's thread and hands each finished chunk
(its zstd compression and crc, the integrity chain's hashing of its messages, the file writes) to
this thread: work that releases the GIL, so it overlaps the simulator's Python. (Python work on a
second thread would not: mj_step holds the GIL.) One consumer, first in first out: the file is
byte for byte what writing inline gives.

The queue is bounded (``max_items`` submitted and not yet run, ``max_bytes`` of their payload): a
producer ahead by more waits for the thread to catch up. The first exception a task raises is
kept, every later task is skipped, and ``sync()`` (and every later ``submit``) raises it in the
producer's thread, so an I/O error surfaces where the recorder reports it today.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import Any

DEFAULT_MAX_ITEMS = 512
DEFAULT_MAX_BYTES = 32 * 1024 * 1024


class WriteQueue:
    def __init__(self, name: str, *, max_items: int = DEFAULT_MAX_ITEMS, max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        self.max_items, self.max_bytes = max_items, max_bytes
        self._tasks: deque[tuple[Callable[..., Any] | None, tuple, int]] = deque()
        self._wake = threading.Event()
        # Each counter has one writer (producer: submitted, thread: done), so no lock is needed under the GIL.
        self._submitted_items = self._submitted_bytes = 0
        self._done_items = self._done_bytes = 0
        self.failure: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, task: Callable[..., Any], *args: Any, nbytes: int = 0) -> None:
        """Run ``task(*args)`` after everything submitted before it; ``nbytes`` counts towards the bound."""
        if self.failure is not None:
            raise self.failure
        self._tasks.append((task, args, nbytes))
        self._submitted_items += 1
        self._submitted_bytes += nbytes
        if not self._wake.is_set():
            self._wake.set()
        if (self._submitted_items - self._done_items > self.max_items
                or self._submitted_bytes - self._done_bytes > self.max_bytes):
            self.sync()

    def sync(self) -> None:
        """Wait until everything submitted so far has run; raise the first failure, if any."""
        if self._thread.is_alive():
            reached = threading.Event()
            self._tasks.append((None, (reached,), 0))
            self._wake.set()
            while not reached.wait(1.0):
                if not self._thread.is_alive():  # cannot happen short of interpreter shutdown
                    break
        if self.failure is not None:
            raise self.failure

    def close(self) -> None:
        """Run what is queued, then stop the thread (does not raise: call sync() first for the failure)."""
        if self._closed:
            return
        self._closed = True
        self._tasks.append((None, (None,), 0))
        self._wake.set()
        self._thread.join()

    def _run(self) -> None:
        tasks, wake = self._tasks, self._wake
        while True:
            wake.wait()
            wake.clear()
            while tasks:
                task, args, nbytes = tasks.popleft()
                if task is None:  # a barrier (its Event) or the stop mark (None)
                    if args[0] is None:
                        return
                    args[0].set()
                    continue
                if self.failure is None:
                    try:
                        task(*args)
                    except BaseException as exc:  # noqa: BLE001 - handed to the producer by sync()
                        self.failure = exc
                self._done_items += 1
                self._done_bytes += nbytes
