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
import math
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
FLOAT_FIELDS = ("llm_latency_s", "sim_time_s", "wall_time_s")
# What the plain and rich tables show (plus file, for the 'missing' status).
TABLE_FIELDS = ("id", "task", "model", "variant", "seed", "outcome", "failure_mode", "planning_steps", "llm_calls",
                "sim_time_s", "status", "imported", "file")
FILTER_FIELDS = frozenset(("task", "model", "outcome", "variant", "perception", "parent_id"))
STATUS_AT = LISTING_FIELDS.index("status")
LISTED_JSON = "trials JOIN trial_listings ON trial_listings.trial_id = trials.id"
"""Each trial's JSON object (listing_json_parts) around its status, written when the trial is indexed (the index's
trial_listings table): `trial ls --format json` reads that text instead of building 35 values into JSON per row,
which cost SQLite ~0.8 s and PostgreSQL ~1.2 s of CPU over 100,000 trials (json_build_object looks each
argument's type up again on every row)."""


def listing_json_parts(row: dict[str, Any]) -> tuple[str, str]:
    """A trial's JSON object (LISTING_FIELDS in order, from its index ``row``) as the text before its status
    value and the text after it, byte for byte what SQLite's json_object wrote: compact, strings as they are
    (control characters escaped), bools as JSON booleans, floats by Python's repr (null where not finite), and
    the JSON columns as their stored text minified (json.dumps' ASCII escapes kept)."""
    head = _json_members(row, LISTING_FIELDS[:STATUS_AT])
    tail = _json_members(row, LISTING_FIELDS[STATUS_AT + 1:])
    return "{" + head + ',"status":', "," + tail + "}"


def _json_members(row: dict[str, Any], names: tuple[str, ...]) -> str:
    """``"name":value`` of each of ``names``, comma-separated; runs of plain values written by one json.dumps."""
    parts: list[str] = []
    plain: dict[str, Any] = {}
    for name in names:
        value = row[name]
        if name in JSON_FIELDS:
            if plain:
                parts.append(json.dumps(plain, ensure_ascii=False, separators=(",", ":"))[1:-1])
                plain = {}
            parts.append(f'"{name}":' + json.dumps(value, separators=(",", ":")))
            continue
        if name in BOOL_FIELDS and value is not None:
            value = bool(value)
        elif name in FLOAT_FIELDS and value is not None:
            value = float(value) + 0.0 if math.isfinite(value) else None  # + 0.0: -0.0 reads back from SQLite as 0.0
        plain[name] = value
    if plain:
        parts.append(json.dumps(plain, ensure_ascii=False, separators=(",", ":"))[1:-1])
    return ",".join(parts)


def listing(store_path: Path, fields: tuple[str, ...], filters: dict[str, Any], newest: int | None = None) -> list[dict[str, Any]]:
    """``fields`` of every trial matching ``filters`` (column == value), oldest first, as the index holds
    them, with bools as bools, JSON columns decoded and status 'missing' where the file is gone;
    ``newest``: only the newest that many (still oldest first)."""
    unknown = set(filters) - FILTER_FIELDS
    if unknown:
        raise ValueError(f"not a listing filter: {sorted(unknown)}")
    wanted = fields if "file" in fields else (*fields, "file")
    values = _sqlite_rows(store_path, wanted, filters, newest=newest)
    if values is None:
        values = _store_rows(store_path, wanted, filters, newest)
    return _finish(values, wanted, fields, _existing_files(store_path))


def _existing_files(store_path: Path) -> set[str]:
    return {f"{TRIALS_DIR}/{name}" for name in os.listdir(store_path / TRIALS_DIR)}


def _finish(values: list[tuple], wanted: tuple[str, ...], fields: tuple[str, ...], existing: set[str]) -> list[dict[str, Any]]:
    json_at = [i for i, name in enumerate(wanted) if name in JSON_FIELDS]
    bool_at = [i for i, name in enumerate(wanted) if name in BOOL_FIELDS]
    loads = _json_loader()
    file_at = wanted.index("file")
    out = []
    for fetched in values:
        row = list(fetched)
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


def json_objects(store_path: Path, filters: dict[str, Any], newest: int | None = None) -> list[str]:
    """Each matching trial's JSON object (LISTING_FIELDS, in order), oldest first, as the index stored it when
    the trial was indexed (LISTED_JSON), its status spliced in ('missing' where the file is gone): by
    SQLite itself on a store's own current SQLite index, by Python on PostgreSQL; other databases get
    listing()'s rows written by orjson."""
    unknown = set(filters) - FILTER_FIELDS
    if unknown:
        raise ValueError(f"not a listing filter: {sorted(unknown)}")
    existing = _existing_files(store_path) if (store_path / TRIALS_DIR).is_dir() else set()
    status = "json_quote(CASE WHEN sufia_present(file) THEN status ELSE 'missing' END)"
    rows = _sqlite_rows(store_path, (f"head || {status} || tail",), filters, {"sufia_present": existing.__contains__},
                        newest, source=LISTED_JSON)
    if rows is None:
        return _server_json_objects(store_path, filters, existing, newest)
    return [text for (text,) in rows]


def _server_json_objects(store_path: Path, filters: dict[str, Any], existing: set[str], newest: int | None) -> list[str]:
    """The objects as the index stored them (Index.listing_json_rows), status spliced in; elsewhere (an index
    rebuilt in memory, another database) listing()'s rows written by orjson."""
    from sufia.store.store import Store

    with Store.open(store_path) as store:
        rows = store.index.listing_json_rows(filters, newest)
        if rows is None:
            import orjson

            values = store.index.listing_rows(LISTING_FIELDS, filters, newest)
            existing = _existing_files(store_path)
            return [orjson.dumps(item).decode() for item in _finish(values, LISTING_FIELDS, LISTING_FIELDS, existing)]
    status_text = {status: json.dumps(status, ensure_ascii=False) for status in ("complete", "incomplete", "repaired", "missing")}
    missing = status_text["missing"]
    return [f"{head}{status_text.get(status) or json.dumps(status, ensure_ascii=False) if file in existing else missing}{tail}"
            for head, status, file, tail in rows]


def _select(fields: tuple[str, ...], filters: dict[str, Any], placeholder: str, collate: str,
            newest: int | None = None, source: str = "trials") -> tuple[str, list[Any]]:
    """The listing's SELECT; with ``newest``, newest first and limited (the caller turns the rows round)."""
    order = "" if newest is None else " DESC"
    sql = (f"SELECT {', '.join(fields)} FROM {source}{_where(filters, placeholder)}"
           + f" ORDER BY started_at{collate}{order}, id{collate}{order}")
    parameters = list(filters.values())
    if newest is not None:
        sql += f" LIMIT {placeholder}"
        parameters.append(newest)
    return sql, parameters


def _where(filters: dict[str, Any], placeholder: str) -> str:
    """The listing's WHERE clause: each filtered column equal to its parameter."""
    return " WHERE " + " AND ".join(f"{name} = {placeholder}" for name in filters) if filters else ""


def count(store_path: Path, filters: dict[str, Any]) -> int:
    """How many trials match ``filters`` (what a listing of the newest few leaves out)."""
    found = _sqlite_rows(store_path, ("count(*)",), filters, count=True)
    if found is not None:
        return int(found[0][0])
    from sufia.store.store import Store

    with Store.open(store_path) as store:
        return store.index.count_trials(filters)


def _sqlite_rows(store_path: Path, fields: tuple[str, ...], filters: dict[str, Any],
                 functions: dict[str, Any] | None = None, newest: int | None = None, count: bool = False,
                 source: str = "trials") -> list[tuple] | None:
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
        for name, function in (functions or {}).items():
            db.create_function(name, 1, function, deterministic=True)
        if count:
            return db.execute(f"SELECT count(*) FROM trials{_where(filters, '?')}", list(filters.values())).fetchall()
        sql, parameters = _select(fields, filters, "?", "", newest, source)
        rows = db.execute(sql, parameters).fetchall()
        if newest is not None:
            rows.reverse()
        return rows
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


def _store_rows(store_path: Path, fields: tuple[str, ...], filters: dict[str, Any], newest: int | None = None) -> list[tuple]:
    from sufia.store.store import Store

    with Store.open(store_path) as store:
        return store.index.listing_rows(fields, filters, newest)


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
