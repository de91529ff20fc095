"""The messages between the evaluator and a code worker: length-prefixed JSON over a socket.

JSON, never pickle: the worker runs untrusted code, and unpickling what it sends would run code in
the evaluator. Values the LLM's code passes to the API keep the types the API looks at (tuples,
numpy arrays and scalars of numeric dtypes); anything else arrives as :class:`Opaque`, which only
carries the worker's repr of it, so the API refuses it with the same message it gives in-process.
Every string from the worker has its lone surrogates escaped, so the recorder can write it.
"""

from __future__ import annotations

import json
import socket
import struct
from typing import Any

import numpy as np

from sufia.text_safety import escape_surrogates

MAX_MESSAGE_BYTES = 4 * 2**20  # a message from the worker above this ends it
MAX_REPR_CHARS = 200
_LENGTH = struct.Struct("!I")
_NUMERIC_KINDS = frozenset("biuf")


class WireError(Exception):
    """The peer closed the socket, or sent something that is not a message."""


class Opaque:
    """A value of a type the wire does not carry: only its type name and repr cross."""

    __slots__ = ("text", "type_name")

    def __init__(self, type_name: str, text: str):
        self.type_name, self.text = type_name, text

    def __repr__(self) -> str:
        return self.text

    __str__ = __repr__


def frame(message: dict[str, Any]) -> bytes:
    """``message`` as the bytes :func:`send` writes."""
    data = json.dumps(message, separators=(",", ":"), allow_nan=True).encode("utf-8", "backslashreplace")
    return _LENGTH.pack(len(data)) + data


def send(sock: socket.socket, message: dict[str, Any]) -> None:
    sock.sendall(frame(message))


def decode_frame(data: bytes) -> dict[str, Any]:
    """The message of one whole frame received at once (the fork server's reply with a socket)."""
    (length,) = _LENGTH.unpack(data[: _LENGTH.size])
    if length != len(data) - _LENGTH.size:
        raise WireError("a frame was cut")
    message = json.loads(data[_LENGTH.size:].decode("utf-8", "backslashreplace"))
    if not isinstance(message, dict):
        raise WireError("not a message: not a JSON object")
    return message


def receive(sock: socket.socket, limit: int = MAX_MESSAGE_BYTES) -> dict[str, Any]:
    (length,) = _LENGTH.unpack(_read_exactly(sock, _LENGTH.size))
    if length > limit:
        raise WireError(f"message of {length} bytes is over the limit of {limit}")
    try:
        message = json.loads(_read_exactly(sock, length).decode("utf-8", "backslashreplace"))
    except (ValueError, RecursionError) as error:  # RecursionError: JSON nested deeper than the stack
        raise WireError(f"not a message: {error}") from None
    if not isinstance(message, dict):
        raise WireError("not a message: not a JSON object")
    return message


def _read_exactly(sock: socket.socket, count: int) -> bytes:
    chunks, left = [], count
    while left:
        chunk = sock.recv(min(left, 1 << 20))
        if not chunk:
            raise WireError("the peer closed the connection")
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


# ---- values ----------------------------------------------------------------------------------
def encode(value: Any, depth: int = 0) -> Any:
    """A JSON-able form of ``value`` that :func:`decode` turns back into the same types."""
    if value is None or type(value) in (bool, str, float) or (type(value) is int and value.bit_length() <= 1024):
        return value
    if isinstance(value, np.generic) and value.dtype.kind in _NUMERIC_KINDS:
        return {"t": "scalar", "dtype": value.dtype.str, "v": value.item()}
    if depth > 8:
        return _opaque(value)
    if type(value) is list:
        return [encode(item, depth + 1) for item in value[:100_000]] if len(value) <= 100_000 else _opaque(value)
    if type(value) is tuple:
        return {"t": "tuple", "v": [encode(item, depth + 1) for item in value]} if len(value) <= 100_000 else _opaque(value)
    if type(value) is dict and all(type(key) is str for key in value) and len(value) <= 10_000:
        return {"t": "dict", "v": {key: encode(item, depth + 1) for key, item in value.items()}}
    if isinstance(value, np.ndarray) and value.dtype.kind in _NUMERIC_KINDS and value.size <= 100_000:
        return {"t": "ndarray", "dtype": value.dtype.str, "shape": list(value.shape), "v": value.ravel().tolist()}
    return _opaque(value)


def _opaque(value: Any) -> dict[str, Any]:
    try:
        text = repr(value)
    except Exception as error:  # a repr that fails is still described
        text = f"<{type(value).__name__} object (repr failed: {type(error).__name__})>"
    if len(text) > MAX_REPR_CHARS:
        text = text[:MAX_REPR_CHARS] + "...]"
    return {"t": "opaque", "type": type(value).__name__, "v": text}


def decode(data: Any) -> Any:
    """The value :func:`encode` described, built from plain data only (safe on untrusted input)."""
    if isinstance(data, str):
        return escape_surrogates(data)
    if data is None or isinstance(data, (bool, int, float)):
        return data
    if isinstance(data, list):
        return [decode(item) for item in data]
    if not isinstance(data, dict):
        raise WireError(f"not a value: {type(data).__name__}")
    tag = data.get("t")
    if tag == "tuple":
        return tuple(decode(item) for item in _list(data.get("v")))
    if tag == "dict":
        items = data.get("v")
        if not isinstance(items, dict):
            raise WireError("not a value: dict without items")
        return {escape_surrogates(key): decode(item) for key, item in items.items()}
    if tag in ("ndarray", "scalar"):
        dtype = _numeric_dtype(data.get("dtype"))
        if tag == "scalar":
            return dtype.type(_number(data.get("v")))
        shape = tuple(int(n) for n in _list(data.get("shape")))
        values = [_number(v) for v in _list(data.get("v"))]
        array = np.array(values, dtype=dtype)
        if array.size != int(np.prod(shape, dtype=np.int64)):
            raise WireError("not a value: array of the wrong size")
        return array.reshape(shape)
    if tag == "opaque":
        return Opaque(escape_surrogates(str(data.get("type"))), escape_surrogates(str(data.get("v")))[: MAX_REPR_CHARS + 4])
    raise WireError(f"not a value: tag {tag!r}")


def _list(value: Any) -> list:
    if not isinstance(value, list):
        raise WireError("not a value: expected a list")
    return value


def _number(value: Any) -> Any:
    if isinstance(value, (bool, int, float)):
        return value
    raise WireError("not a value: expected a number")


def _numeric_dtype(text: Any) -> np.dtype:
    try:
        dtype = np.dtype(str(text))
    except TypeError:
        raise WireError(f"not a value: dtype {text!r}") from None
    if dtype.kind not in _NUMERIC_KINDS:
        raise WireError(f"not a value: dtype {text!r} is not numeric")
    return dtype
