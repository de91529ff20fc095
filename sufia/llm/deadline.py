"""A total deadline for one HTTP attempt, body included.

httpx's timeouts bound each read, so a server that drips one byte a second never trips them. The
guard arms a timer when the attempt starts; the client's response hook hands it the connection's
socket; at the deadline the timer shuts that socket down, which ends the blocked read at once.
"""

from __future__ import annotations

import contextlib
import socket
import threading
from typing import Any


class AttemptDeadline:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._socket: socket.socket | None = None
        self._timer: threading.Timer | None = None
        self.fired = False

    def on_response(self, response: Any) -> None:
        """httpx 'response' event hook: called after the headers, before the body is read."""
        stream = response.extensions.get("network_stream")
        sock = stream.get_extra_info("socket") if stream is not None else None
        with self._lock:
            self._socket = sock
            if self.fired:
                self._shutdown()

    def __call__(self, seconds: float) -> AttemptDeadline:
        self.fired, self._socket = False, None
        self._timer = threading.Timer(seconds, self._fire)
        self._timer.daemon = True
        return self

    def __enter__(self) -> AttemptDeadline:
        assert self._timer is not None, "call the guard with the deadline first"
        self._timer.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self._timer is not None:
            self._timer.cancel()
        with self._lock:
            self._socket = None

    def _fire(self) -> None:
        with self._lock:
            self.fired = True
            self._shutdown()

    def _shutdown(self) -> None:
        if self._socket is None:
            return
        with contextlib.suppress(OSError):  # already closed
            self._socket.shutdown(socket.SHUT_RDWR)
