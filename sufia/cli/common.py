"""Shared CLI plumbing: output formats, stdout/stderr discipline, store location, errors.

With ``--format json`` stdout carries only the JSON document; progress, logs and warnings
go to stderr (``err_console``), so ``sufia ... --format json | jq`` always works.
"""

from __future__ import annotations

import json
import os
import sys
from enum import Enum
from pathlib import Path
from typing import Any

from rich.console import Console

DEFAULT_STORE_DIR = "sufia-store"
STORE_ENV = "SUFIA_STORE"

console = Console()
err_console = Console(stderr=True)


class OutputFormat(str, Enum):
    table = "table"
    json = "json"


def resolve_store(store: Path | None) -> Path:
    """--store, else $SUFIA_STORE, else ./sufia-store in the working directory."""
    if store is not None:
        return store
    env = os.environ.get(STORE_ENV)
    return Path(env) if env else Path.cwd() / DEFAULT_STORE_DIR


def print_json(document: Any) -> None:
    sys.stdout.write(json.dumps(document, indent=2, sort_keys=False, default=_json_default) + "\n")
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
