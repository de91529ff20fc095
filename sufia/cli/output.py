"""CLI output plumbing without typer: consoles, output formats, store location, JSON.

With ``--format json`` stdout carries only the JSON document; progress, logs and warnings
go to stderr (``err_console``), so ``sufia ... --format json | jq`` always works. Nothing here
imports typer (or pydantic, which typer 0.29 loads to coerce parameters), so the commands that
answer before typer is loaded (cli/fast_path.py) use it too; cli/common.py adds the typer options.
"""

from __future__ import annotations

import json
import os
import sys
from enum import Enum
from pathlib import Path
from typing import Any

DEFAULT_STORE_DIR = "sufia-store"
STORE_ENV = "SUFIA_STORE"


class LazyConsole:
    """A rich Console made on first use: importing rich costs ~0.1 s, which `sufia --help` never needs.
    Attribute reads go to the real console; hand ``.real`` to rich itself (Progress(console=...))."""

    def __init__(self, stderr: bool = False):
        self._stderr = stderr
        self._real: Any = None

    @property
    def real(self):
        if self._real is None:
            from rich.console import Console

            self._real = Console(stderr=self._stderr)
        return self._real

    def __getattr__(self, name: str) -> Any:
        return getattr(self.real, name)

    def __setattr__(self, name: str, value: Any) -> None:
        # Settings (width, quiet, ...) belong to the real console, or a later print would not see them.
        if name.startswith("_"):
            object.__setattr__(self, name, value)
        else:
            setattr(self.real, name, value)


console = LazyConsole()
err_console = LazyConsole(stderr=True)


def stdout_is_terminal() -> bool:
    """rich's Console.is_terminal for stdout, without importing rich when stdout is a plain pipe or
    file and no variable rich reads (TTY_COMPATIBLE, FORCE_COLOR) could say otherwise."""
    if not sys.stdout.isatty() and "TTY_COMPATIBLE" not in os.environ and "FORCE_COLOR" not in os.environ:
        return False
    return bool(console.is_terminal)


class OutputFormat(str, Enum):
    table = "table"
    json = "json"


def resolve_store(store: Path | None) -> Path:
    """--store, else $SUFIA_STORE, else ./sufia-store in the working directory."""
    if store is not None:
        return store
    env = os.environ.get(STORE_ENV)
    return Path(env) if env else Path.cwd() / DEFAULT_STORE_DIR


class OutcomeFilter(str, Enum):
    success = "success"
    failure = "failure"
    transferred = "transferred"
    interrupted = "interrupted"
    incomplete = "incomplete"
    error = "error"


def open_store(store: Path | None, create: bool = False):
    """The store named by --store / $SUFIA_STORE / ./sufia-store."""
    from sufia.store.store import Store

    return Store.open(resolve_store(store), create=create)


def print_json(document: Any) -> None:
    # Indented for a person at a terminal; compact when piped (jq, files), which is 3x faster to write.
    indent = 2 if sys.stdout.isatty() else None
    sys.stdout.write(json.dumps(document, indent=indent, sort_keys=False, default=_json_default) + "\n")
    sys.stdout.flush()


def _json_default(value: Any) -> Any:
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serializable: {type(value).__name__}")
