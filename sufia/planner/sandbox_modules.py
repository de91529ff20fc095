"""What the LLM's code can reach at run time: restricted builtins and module proxies.

No real module object is ever handed to the code. ``math`` and ``numpy`` are read-only proxies:
math's public names, and numpy's allow-list (sufia.planner.sandbox_numpy) with the linalg and fft
submodules (themselves proxies). Every ``.format``/``.format_map`` the code looks up and the
``format`` builtin go through :func:`guarded_format_attribute` / :func:`guarded_format`, which check
the format string at run time, whoever built it. ``import numpy as np`` works through a restricted ``__import__`` that only hands out
these proxies.
"""

from __future__ import annotations

import builtins
import math
import types
from collections.abc import Callable, Iterable
from typing import Any

import numpy

from sufia.planner.sandbox_numpy import FFT_NAMES, LINALG_NAMES, NUMPY_NAMES, allowed_attributes
from sufia.planner.sandbox_policy import FORBIDDEN_ATTRIBUTES, check_format_spec, check_format_string

MAX_INT_POWER_BITS = 100_000
MAX_SEQUENCE_ITEMS = 10_000_000


class SandboxLimitError(Exception):
    """Raised inside the LLM's code when it asks for something too large to compute safely."""


class SafeModule:
    """A read-only view of a module's allowed public attributes."""

    __slots__ = ("_attributes", "_name")

    def __init__(self, name: str, attributes: dict[str, Any]):
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_attributes", attributes)

    def __getattr__(self, attr: str) -> Any:
        attributes = object.__getattribute__(self, "_attributes")
        if attr in attributes:
            return attributes[attr]
        name = object.__getattribute__(self, "_name")
        raise AttributeError(f"module '{name}' has no attribute '{attr}' available in this environment")

    def __setattr__(self, attr: str, value: Any) -> None:
        raise AttributeError(f"module '{object.__getattribute__(self, '_name')}' is read-only")

    def __delattr__(self, attr: str) -> None:
        raise AttributeError(f"module '{object.__getattribute__(self, '_name')}' is read-only")

    def __repr__(self) -> str:
        return f"<module '{object.__getattribute__(self, '_name')}' (sandboxed)>"

    def __dir__(self) -> Iterable[str]:
        return sorted(object.__getattribute__(self, "_attributes"))


def _public_attributes(module: types.ModuleType, submodules: dict[str, SafeModule]) -> dict[str, Any]:
    attributes: dict[str, Any] = {}
    for attr in dir(module):
        if attr.startswith("_") or attr in FORBIDDEN_ATTRIBUTES:
            continue
        try:
            value = getattr(module, attr)
        except AttributeError:  # lazily deprecated aliases
            continue
        if isinstance(value, types.ModuleType):
            continue  # only the vetted submodules below
        attributes[attr] = value
    attributes.update(submodules)
    return attributes


def _build_numpy() -> SafeModule:
    linalg = SafeModule("numpy.linalg", allowed_attributes(numpy.linalg, LINALG_NAMES))
    fft = SafeModule("numpy.fft", allowed_attributes(numpy.fft, FFT_NAMES))
    return SafeModule("numpy", {**allowed_attributes(numpy, NUMPY_NAMES), "linalg": linalg, "fft": fft})


SAFE_MATH = SafeModule("math", _public_attributes(math, {}))
SAFE_NUMPY = _build_numpy()
SAFE_MODULES: dict[str, SafeModule] = {
    "math": SAFE_MATH,
    "numpy": SAFE_NUMPY,
    "numpy.linalg": SAFE_NUMPY.linalg,
    "numpy.fft": SAFE_NUMPY.fft,
}


def safe_import(name: str, globals=None, locals=None, fromlist=(), level=0) -> Any:
    """``__import__`` for the sandbox: the LLM's import statements get the proxies above.

    The policy lets only the names of SAFE_MODULES reach an import statement, and the code can
    never name ``__import__`` itself. Any other name comes from inside a library: CPython imports
    through the builtins of the innermost Python frame, so numpy's lazy internal imports
    (``numpy._core._methods`` when ``x.sum()`` first runs) arrive here while the LLM's frame is
    innermost. Those get the real import, and the module goes back to the library, not the code.
    """
    if name in SAFE_MODULES and not level:
        return SAFE_MODULES[name] if fromlist else SAFE_MODULES[name.split(".")[0]]
    return builtins.__import__(name, globals, locals, fromlist, level)


def guarded_pow(base: Any, exponent: Any, modulus: Any = None) -> Any:
    """``**`` and ``pow``: refuse integer powers whose result would take minutes to compute."""
    if (
        modulus is None
        and isinstance(base, int)
        and isinstance(exponent, int)
        and exponent > 0
        and abs(base) > 1
        and exponent * abs(base).bit_length() > MAX_INT_POWER_BITS
    ):
        raise SandboxLimitError(f"integer power {base}**{exponent} is too large to compute")
    return builtins.pow(base, exponent) if modulus is None else builtins.pow(base, exponent, modulus)


_SEQUENCE_TYPES = frozenset({str, bytes, bytearray, list, tuple, numpy.str_, numpy.bytes_})


def guarded_mul(left: Any, right: Any) -> Any:
    """``*``: refuse repeating a str/list/tuple into more than MAX_SEQUENCE_ITEMS items."""
    if type(left) not in _SEQUENCE_TYPES and type(right) not in _SEQUENCE_TYPES:
        return left * right  # numbers and arrays: the hot path
    for sequence, count in ((left, right), (right, left)):
        if type(sequence) in _SEQUENCE_TYPES and isinstance(count, int) and len(sequence) * count > MAX_SEQUENCE_ITEMS:
            raise SandboxLimitError(f"repeating a sequence of {len(sequence)} items {count} times is too large")
    return left * right


def guarded_range(*args: int) -> range:
    """``range``: loops are bounded by the line budget, but ``sum(range(10**12))`` runs in C."""
    result = range(*args)
    if len(result) > MAX_SEQUENCE_ITEMS:
        raise SandboxLimitError(f"range of {len(result)} items is too large")
    return result


def guarded_iter(iterable: Any) -> Any:
    """``iter`` without the two-argument form, whose endless iterators run in C, out of budget."""
    return iter(iterable)


def guarded_format_attribute(value: Any, attr: str) -> Any:
    """``value.format`` / ``value.format_map`` as the code looks it up: the format string is
    checked when it is called (it may have been built at run time), also for ``str.format(fmt, x)``."""
    method = getattr(value, attr)
    if isinstance(value, str):
        def bound_format(*args: Any, **kwargs: Any) -> Any:
            check_format_string(value)
            return method(*args, **kwargs)

        bound_format.__name__ = bound_format.__qualname__ = attr
        return bound_format
    if isinstance(value, type) and issubclass(value, str):
        def unbound_format(template: Any = None, *args: Any, **kwargs: Any) -> Any:
            if isinstance(template, str):
                check_format_string(template)
            return method(template, *args, **kwargs) if template is not None else method(*args, **kwargs)

        unbound_format.__name__ = unbound_format.__qualname__ = attr
        return unbound_format
    return method


def guarded_format(value: Any, spec: Any = "") -> str:
    """``format(value, spec)``: the spec is checked like a format string's field spec."""
    if isinstance(spec, str):
        check_format_spec(spec)
    return builtins.format(value, spec)


# Error messages such as "iter() takes 1 positional argument" should name what the code called.
for _function, _name in ((guarded_iter, "iter"), (guarded_range, "range"), (guarded_pow, "pow"), (guarded_format, "format")):
    _function.__name__ = _function.__qualname__ = _name


_SAFE_BUILTIN_NAMES = (
    "abs", "all", "any", "bool", "chr", "complex", "dict", "divmod", "enumerate", "filter",
    "float", "format", "frozenset", "hash", "int", "isinstance", "issubclass", "len",
    "list", "map", "max", "min", "next", "ord", "repr", "reversed", "round", "set", "slice",
    "sorted", "str", "sum", "tuple", "zip", "callable",
    "ArithmeticError", "AssertionError", "AttributeError", "Exception", "IndexError", "KeyError",
    "LookupError", "NameError", "NotImplementedError", "OverflowError", "RuntimeError",
    "StopIteration", "TypeError", "ValueError", "ZeroDivisionError", "True", "False", "None",
)

# Names inserted by the sandbox's own rewriting of the code (the LLM cannot write dunder names).
POW_HOOK = "__sufia_pow__"
MUL_HOOK = "__sufia_mul__"
TICK_HOOK = "__sufia_step__"
FORMAT_HOOK = "__sufia_format__"
CHECK_HOOK = "__sufia_check__"


def restricted_builtins(print_function: Callable[..., None]) -> dict[str, Any]:
    """The ``__builtins__`` of the sandboxed code."""
    table = {name: getattr(builtins, name) for name in _SAFE_BUILTIN_NAMES}
    table.update(
        {
            "print": print_function,
            "range": guarded_range,
            "iter": guarded_iter,
            "pow": guarded_pow,
            "format": guarded_format,
            "__import__": safe_import,
            FORMAT_HOOK: guarded_format_attribute,
            POW_HOOK: guarded_pow,
            MUL_HOOK: guarded_mul,
            "SandboxLimitError": SandboxLimitError,
        }
    )
    return table
