"""The `trial ls` read path: rows straight from the index cursor, no pydantic model per row.

A store whose index is its own SQLite file (no ``$SUFIA_INDEX_URL``) of this code's layout is read
with the standard library's sqlite3 alone: importing SQLAlchemy and pydantic costs more than the
query over 10,000 trials. Anything else (another database, a missing index, an older layout that
must be rebuilt, a marker that Store.open would refuse) goes through Store.open, which builds,
rebuilds or refuses exactly as every other command does, then reads the same columns on the driver.
The filters, the order (oldest first, ties by id, in byte order) and the columns are the SQL's.
"""

from __future__ import annotations

import json
import os
import sqlite3
from pathlib import Path
from typing import Any

from sufia.store.layout import INDEX_FILE, INDEX_SCHEMA_VERSION, INDEX_URL_ENV, MARKER, STORE_FORMAT, STORE_VERSION, TRIALS_DIR

# TrialSummary's fields in its order (tests/test_trial_ls_lean.py checks they agree): the JSON object of a trial.
LISTING_FIELDS = (
    "id", "task", "seed", "variant", "model", "provider", "model_id", "scripted", "perception", "surgeon",
    "prompt_sha256", "instruction", "scene_sha256", "success", "outcome", "failure_mode", "reason",
    "planning_steps", "llm_calls", "errors", "prompt_tokens", "completion_tokens", "llm_latency_s",
    "sim_time_s", "wall_time_s", "started_at", "host", "operator", "file", "file_sha256", "status",
    "imported", "parent_id", "changes", "versions",
)
JSON_FIELDS = ("changes", "versions")
BOOL_FIELDS = ("scripted", "success", "imported")
# What the plain and rich tables show (plus file, for the 'missing' status).
TABLE_FIELDS = ("id", "task", "model", "variant", "seed", "outcome", "failure_mode", "planning_steps", "llm_calls",
                "sim_time_s", "status", "imported", "file")
FILTER_FIELDS = frozenset(("task", "model", "outcome", "variant", "perception", "parent_id"))


def listing(store_path: Path, fields: tuple[str, ...], filters: dict[str, Any]) -> list[dict[str, Any]]:
    """``fields`` of every trial matching ``filters`` (column == value), oldest first, as the index holds
    them, with bools as bools, JSON columns decoded and status 'missing' where the file is gone."""
    unknown = set(filters) - FILTER_FIELDS
    if unknown:
        raise ValueError(f"not a listing filter: {sorted(unknown)}")
    wanted = fields if "file" in fields else (*fields, "file")
    values = _sqlite_rows(store_path, wanted, filters)
    if values is None:
        values = _store_rows(store_path, wanted, filters)
    existing = {f"{TRIALS_DIR}/{name}" for name in os.listdir(store_path / TRIALS_DIR)}
    json_at = [i for i, name in enumerate(wanted) if name in JSON_FIELDS]
    bool_at = [i for i, name in enumerate(wanted) if name in BOOL_FIELDS]
    loads = _json_loader()
    file_at = wanted.index("file")
    out = []
    for row in values:
        row = list(row)
        for i in json_at:
            row[i] = loads(row[i])
        for i in bool_at:
            if row[i] is not None:
                row[i] = bool(row[i])
        item = dict(zip(wanted, row))
        if row[file_at] not in existing:
            item["status"] = "missing"
        if wanted is not fields:
            del item["file"]
        out.append(item)
    return out


def _select(fields: tuple[str, ...], filters: dict[str, Any], placeholder: str, collate: str) -> tuple[str, list[Any]]:
    where = " AND ".join(f"{name} = {placeholder}" for name in filters)
    sql = (f"SELECT {', '.join(fields)} FROM trials" + (f" WHERE {where}" if where else "")
           + f" ORDER BY started_at{collate}, id{collate}")
    return sql, list(filters.values())


def _sqlite_rows(store_path: Path, fields: tuple[str, ...], filters: dict[str, Any]) -> list[tuple] | None:
    """Rows through sqlite3 when the store's own index file is current; None where Store.open must decide."""
    if os.environ.get(INDEX_URL_ENV) or not _marker_accepted(store_path):
        return None
    index = store_path / INDEX_FILE
    if not index.is_file():
        return None
    # mode=ro never writes (a read-only store, a copy); SQLite still reads a -wal beside it.
    uri = index.resolve().as_uri() + "?mode=ro"
    try:
        db = sqlite3.connect(uri, uri=True, timeout=60.0)
    except sqlite3.Error:
        return None
    try:
        if db.execute("PRAGMA user_version").fetchone()[0] != INDEX_SCHEMA_VERSION:
            return None  # an older layout: Store.open rebuilds it from the files
        sql, parameters = _select(fields, filters, "?", "")
        return db.execute(sql, parameters).fetchall()
    except sqlite3.Error:  # another layout under the same version, a locked or unreadable file
        return None
    finally:
        db.close()


def _marker_accepted(store_path: Path) -> bool:
    try:
        info = json.loads((store_path / MARKER).read_text())
    except (OSError, ValueError):
        return False
    return (isinstance(info, dict) and info.get("format") == STORE_FORMAT
            and int(info.get("version", 0)) <= STORE_VERSION and (store_path / TRIALS_DIR).is_dir())


def _store_rows(store_path: Path, fields: tuple[str, ...], filters: dict[str, Any]) -> list[tuple]:
    from sufia.store.store import Store

    with Store.open(store_path) as store:
        return store.index.listing_rows(fields, filters)


def _json_loader():
    """JSON text to values (sqlite3 hands JSON columns over as text, psycopg already decoded); rows
    mostly share their versions/changes text, so each distinct text is parsed once."""
    cache: dict[str, Any] = {}

    def load(value: Any) -> Any:
        if not isinstance(value, str):
            return value
        if value not in cache:
            cache[value] = json.loads(value)
        return cache[value]

    return load
