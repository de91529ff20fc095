"""Static check of the LLM's code before it runs: what it may import, name and touch.

The check is an allow-list for imports and a deny-list for names and attributes; it works on the
syntax tree, so it sees what the code *says*. What the code can *reach* at run time is limited
separately by the restricted builtins and the module proxies in :mod:`sufia.planner.sandbox_modules`
(no real module object is ever handed to the code). Messages are written for the LLM: they say
what was refused, on which line, and what to do instead.
"""

from __future__ import annotations

import _string
import ast
import re

from sufia.errors import SufiaError

ALLOWED_IMPORTS = frozenset({"math", "numpy", "numpy.linalg", "numpy.fft"})

# Names refused wherever they appear. Other builtins that are not provided (type, object, super...)
# simply fail with NameError at run time, so variables may still be called ``object`` or ``type``.
FORBIDDEN_NAMES = frozenset(
    {
        "exec", "eval", "compile", "open", "__import__", "globals", "locals", "vars", "getattr",
        "setattr", "delattr", "input", "breakpoint", "help", "dir", "exit", "quit",
        "os", "sys", "subprocess", "socket", "shutil", "pathlib", "importlib", "builtins",
        "ctypes", "inspect", "signal", "threading", "multiprocessing", "pickle", "marshal",
    }
)
_HINTS = {
    "exit": "call task_completed() when the task is done or transfer_control(reason) to stop",
    "quit": "call task_completed() when the task is done or transfer_control(reason) to stop",
    "input": "you cannot ask for input here; call transfer_control(reason) to hand over to the surgeon",
    "open": "files cannot be accessed; use detect_object to sense the scene",
    "random": "random numbers are not available: a plan must do the same thing every time",
}

# Attributes that lead to files, processes, frames, code objects or interpreter internals,
# whatever object they are looked up on (numpy's and Python's own escape hatches).
FORBIDDEN_ATTRIBUTES = frozenset(
    {
        # numpy file and foreign-memory access, global numpy state
        "load", "save", "savez", "savez_compressed", "savetxt", "loadtxt", "genfromtxt",
        "fromfile", "tofile", "fromregex", "memmap", "open_memmap", "DataSource", "dump", "dumps",
        "ctypes", "ctypeslib", "lib", "distutils", "f2py", "testing", "core", "rec", "random",
        "show_config", "show_runtime", "set_printoptions", "seterr", "seterrcall", "setbufsize",
        "info", "get_include",
        # frames, code objects, generators, tracebacks
        "gi_frame", "gi_code", "gi_yieldfrom", "cr_frame", "cr_code", "cr_await", "ag_frame",
        "ag_code", "f_globals", "f_locals", "f_builtins", "f_back", "f_code", "tb_frame", "tb_next",
        "func_globals", "func_code", "mro",
        # builtins and modules reached as attributes
        "exec", "eval", "compile", "open", "system", "popen", "spawn", "fork", "modules",
        "builtins", "import_module", "getattr_static",
    }
)

# Only this dunder may be read: ``if __name__ == "__main__":`` is a habit of many models.
ALLOWED_DUNDER_NAMES = frozenset({"__name__"})

# "{0.__class__}".format(x) reads attributes the syntax tree never shows.
_FORMAT_ATTRIBUTE = re.compile(r"\{[^{}]*[.\[]\s*_")


MAX_FORMAT_WIDTH = 10_000  # '{:>8000000000}'.format('x') asks for 8 GB in one C call
_SPEC_NUMBERS = re.compile(r"^(?:.?[<>=^])?[-+ ]?z?#?0?(\d*)[,_]?(?:\.(\d+))?")


class FormatRefused(Exception):
    """A format string read an attribute the code may not read, or asked for a huge field."""


def check_format_string(template: str) -> None:
    """Refuse a format string (literal or built at run time) whose fields read attributes
    starting with '_' or forbidden ones, or whose width or precision is huge."""
    try:
        for _literal, field, spec, _conversion in _string.formatter_parser(template):
            if field is not None:
                _check_format_field(field)
            if spec:
                check_format_spec(spec)
    except ValueError:
        return  # malformed: str.format raises the same error before it reads anything further


def _check_format_field(field: str) -> None:
    _first, rest = _string.formatter_field_name_split(field)
    for is_attribute, key in rest:
        if is_attribute and (str(key).startswith("_") or key in FORBIDDEN_ATTRIBUTES):
            raise FormatRefused(f"format fields may not read the attribute '{key}'")


def check_format_spec(spec: str) -> None:
    if "{" in spec:  # nested fields: '{:{width}}'
        check_format_string(spec)
        return
    match = _SPEC_NUMBERS.match(spec)
    for number in (match.group(1), match.group(2)) if match else ():
        if (number and len(number) > 6) or (number and int(number) > MAX_FORMAT_WIDTH):
            raise FormatRefused(f"format width or precision {number} is over the limit of {MAX_FORMAT_WIDTH}")


class SandboxRejected(SufiaError):
    """The code was refused before it ran; the message is meant for the LLM."""

    def __init__(self, message: str, line: int | None = None):
        self.line = line
        super().__init__(f"line {line}: {message}" if line is not None else message)


def check_code(code: str, filename: str = "<code>") -> ast.Module:
    """Parse and check ``code``; raise :class:`SandboxRejected` naming the first violation.

    Returns the parsed module so the caller compiles exactly what was checked.
    """
    try:
        tree = ast.parse(code, filename=filename)
    except SyntaxError as error:
        raise SandboxRejected(f"SyntaxError: {error.msg}; the code did not run", error.lineno) from None
    except ValueError as error:  # e.g. null bytes
        raise SandboxRejected(f"the code could not be parsed: {error}") from None
    _PolicyVisitor().visit(tree)
    try:  # what only the compiler sees: 'return' outside a function, a late 'global'...
        compile(tree, filename, "exec", dont_inherit=True)
    except SyntaxError as error:
        raise SandboxRejected(f"SyntaxError: {error.msg}; the code did not run", error.lineno) from None
    return tree


class _PolicyVisitor(ast.NodeVisitor):
    def _reject(self, node: ast.AST, message: str) -> None:
        raise SandboxRejected(message, getattr(node, "lineno", None))

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._check_module(node, alias.name)
            self._check_binding(node, alias.asname or "")
        self.generic_visit(node)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level:
            self._reject(node, "relative imports are not allowed")
        module = node.module or ""
        self._check_module(node, module)
        for alias in node.names:
            if alias.name == "*":
                self._reject(node, f"'from {module} import *' is not allowed; import the names you need")
            self._check_attribute_name(node, alias.name)
            self._check_binding(node, alias.asname or "")
        self.generic_visit(node)

    def _check_module(self, node: ast.AST, module: str) -> None:
        if module not in ALLOWED_IMPORTS:
            self._reject(
                node,
                f"import of '{module}' is not allowed; only math and numpy (import numpy as np) can be "
                "imported. Use the API functions to sense and move the robot.",
            )

    def visit_Name(self, node: ast.Name) -> None:
        name = node.id
        if name.startswith("__") and name not in ALLOWED_DUNDER_NAMES:
            self._reject(node, f"names with double underscores such as '{name}' are not available")
        if name in FORBIDDEN_NAMES:
            hint = f"; {_HINTS[name]}" if name in _HINTS else ""
            self._reject(node, f"'{name}' is not available in this environment{hint}")
        self.generic_visit(node)

    def visit_Attribute(self, node: ast.Attribute) -> None:
        self.generic_visit(node)  # report the first violation in reading order: a.__x__.y -> __x__
        self._check_attribute_name(node, node.attr)
        if (node.attr in ("format", "format_map") and isinstance(node.value, ast.Constant)
                and isinstance(node.value.value, str) and _FORMAT_ATTRIBUTE.search(node.value.value)):
            self._reject(node, "format fields may not read attributes starting with '_'")

    def _check_attribute_name(self, node: ast.AST, attr: str) -> None:
        if attr.startswith("_"):
            self._reject(node, f"attributes starting with an underscore such as '{attr}' are not available")
        if attr in FORBIDDEN_ATTRIBUTES:
            hint = f"; {_HINTS[attr]}" if attr in _HINTS else ""
            self._reject(node, f"the attribute '{attr}' is not available in this environment{hint}")

    def visit_Global(self, node: ast.Global | ast.Nonlocal) -> None:
        for name in node.names:
            self._check_binding(node, name)

    visit_Nonlocal = visit_Global

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        self._check_binding(node, node.name)
        self.generic_visit(node)

    def visit_ExceptHandler(self, node: ast.ExceptHandler) -> None:
        self._check_binding(node, node.name or "")
        self.generic_visit(node)

    def visit_arg(self, node: ast.arg) -> None:
        self._check_binding(node, node.arg)
        self.generic_visit(node)

    def _check_binding(self, node: ast.AST, name: str) -> None:
        if name.startswith("__"):
            self._reject(node, f"names with double underscores such as '{name}' are not available")

    def visit_MatchClass(self, node: ast.MatchClass) -> None:
        # "case int(__class__=c)" reads an attribute the way obj.__class__ does.
        for attr in node.kwd_attrs:
            self._check_attribute_name(node, attr)
        self.generic_visit(node)

    def visit_MatchAs(self, node: ast.MatchAs) -> None:
        self._check_binding(node, node.name or "")
        self.generic_visit(node)

    def visit_MatchStar(self, node: ast.MatchStar) -> None:
        self._check_binding(node, node.name or "")
        self.generic_visit(node)

    def visit_MatchMapping(self, node: ast.MatchMapping) -> None:
        self._check_binding(node, node.rest or "")
        self.generic_visit(node)

    def visit_ClassDef(self, node: ast.ClassDef) -> None:
        self._reject(node, "class definitions are not supported here; use functions, lists and dicts")

    def visit_AsyncFunctionDef(self, node: ast.AsyncFunctionDef) -> None:
        self._reject(node, "async code is not supported here; call the API functions directly")

    def visit_Await(self, node: ast.Await) -> None:
        self._reject(node, "async code is not supported here; call the API functions directly")

    def visit_AsyncFor(self, node: ast.AsyncFor) -> None:
        self._reject(node, "async code is not supported here; call the API functions directly")

    def visit_AsyncWith(self, node: ast.AsyncWith) -> None:
        self._reject(node, "async code is not supported here; call the API functions directly")
