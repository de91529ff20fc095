"""The index of a store (SQLAlchemy 2): trials, llm_calls, api_calls, events, sweeps.

The index is a SQLAlchemy URL: SQLite by default (``<store>/index.sqlite``, WAL mode), or any other
database SQLAlchemy speaks, PostgreSQL (``postgresql+psycopg://...``) being the one tested, for many
writers on many machines. The trial files stay the source of truth either way.

On SQLite several processes write one file at once: every write is one short ``BEGIN IMMEDIATE``
transaction (so writers queue on the busy timeout instead of failing on a lock upgrade), and
readers use plain deferred transactions, which WAL lets run beside a writer. On PostgreSQL each
write is an ordinary READ COMMITTED transaction: writers of different trials take row locks only.
"""

from __future__ import annotations

import json
import os
import weakref
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    Float,
    ForeignKey,
    Integer,
    String,
    Table,
    Text,
    bindparam,
    create_engine,
    delete,
    event,
    func,
    inspect,
    select,
    text,
)
from sqlalchemy import Index as SqlIndex
from sqlalchemy.engine import Connection, Engine, make_url
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column
from sqlalchemy.pool import StaticPool

from sufia.store.derived import configuration_row, derived_columns
from sufia.store.errors import StoreIOError, StoreReadOnly
from sufia.store.layout import INDEX_SCHEMA_VERSION
from sufia.store.listing import listing_json_parts
from sufia.store.summary import TrialSummary

BUSY_TIMEOUT_S = 60.0
SUMMARY_FIELDS = tuple(TrialSummary.model_fields)


class Base(DeclarativeBase):
    pass


class TrialRow(Base):
    __tablename__ = "trials"
    # Oldest first, ties by id: `trial ls` on SQLite reads in this index's order instead of sorting every row.
    # PostgreSQL orders the listing byte by byte (COLLATE "C", _listing_order), which an index in the database's
    # collation does not serve: without its own index it sorts 100,000 rows of listing text (spilling to disk).
    __table_args__ = (SqlIndex("ix_trials_started_at_id", "started_at", "id"),
                      SqlIndex("ix_trials_started_at_id_bytes", text('started_at COLLATE "C"'), text('id COLLATE "C"'))
                      .ddl_if(dialect="postgresql"))

    id: Mapped[str] = mapped_column(String, primary_key=True)
    task: Mapped[str] = mapped_column(String, index=True)
    seed: Mapped[int] = mapped_column(Integer)
    variant: Mapped[str | None] = mapped_column(String, index=True)
    model: Mapped[str] = mapped_column(String, index=True)
    provider: Mapped[str] = mapped_column(String)
    model_id: Mapped[str] = mapped_column(String)
    scripted: Mapped[bool] = mapped_column(Boolean)
    perception: Mapped[str] = mapped_column(String, index=True)
    surgeon: Mapped[str] = mapped_column(String)
    prompt_sha256: Mapped[str] = mapped_column(String)
    scene_sha256: Mapped[str] = mapped_column(String)
    success: Mapped[bool | None] = mapped_column(Boolean)
    outcome: Mapped[str] = mapped_column(String, index=True)
    failure_mode: Mapped[str | None] = mapped_column(String)
    reason: Mapped[str] = mapped_column(Text)
    planning_steps: Mapped[int] = mapped_column(Integer)
    llm_calls: Mapped[int] = mapped_column(Integer)
    errors: Mapped[int] = mapped_column(Integer)
    prompt_tokens: Mapped[int] = mapped_column(Integer)
    completion_tokens: Mapped[int] = mapped_column(Integer)
    llm_latency_s: Mapped[float] = mapped_column(Float)
    sim_time_s: Mapped[float] = mapped_column(Float)
    wall_time_s: Mapped[float] = mapped_column(Float)
    started_at: Mapped[str] = mapped_column(String)  # indexed with id (__table_args__): the listing order
    host: Mapped[str] = mapped_column(String)
    operator: Mapped[str] = mapped_column(String)
    file: Mapped[str] = mapped_column(String)
    file_sha256: Mapped[str | None] = mapped_column(String)
    status: Mapped[str] = mapped_column(String)
    imported: Mapped[bool] = mapped_column(Boolean)
    parent_id: Mapped[str | None] = mapped_column(String, index=True)
    changes: Mapped[dict] = mapped_column(JSON)
    versions: Mapped[dict] = mapped_column(JSON)
    # Not part of TrialSummary: integrity of the file as written, and the rest of header and outcome.
    chain_head: Mapped[str | None] = mapped_column(String)
    message_count: Mapped[int] = mapped_column(Integer, default=0)
    template_name: Mapped[str] = mapped_column(String, default="")
    instruction: Mapped[str] = mapped_column(Text, default="")
    header: Mapped[dict] = mapped_column(JSON, default=dict)
    """The whole TrialHeader (scenario, prompt, LLM parameters, config...)."""
    checker: Mapped[dict] = mapped_column(JSON, default=dict)
    """The outcome's CheckResult (success, reason, metrics)."""
    sweep_id: Mapped[str | None] = mapped_column(String, index=True, default=None)
    """The sweep that ran this trial (header config 'sweep'), and the cell of its plan it fills."""
    cell_key: Mapped[str | None] = mapped_column(String, index=True, default=None)
    # Derived from the summary when indexed (store/derived.py), so reports group and count in SQL.
    classification: Mapped[str] = mapped_column(String, default="")
    classification_rule: Mapped[str] = mapped_column(String, default="")
    exclusion_cause: Mapped[str | None] = mapped_column(String, default=None)
    instruction_sha256: Mapped[str] = mapped_column(String, default="")
    configuration_key: Mapped[int | None] = mapped_column(BigInteger, default=None)
    """The trial's row in the configurations table (store/derived.py): what reports group by."""


class TrialListingRow(Base):
    """A trial's `trial ls --format json` object, before and after its status (store/listing.py's
    listing_json_parts), written with its row. A table of its own: the reports scan every trials row, and
    ~850 bytes more per row there made those scans read twice the pages."""

    __tablename__ = "trial_listings"
    # One b-tree keyed by trial_id (no rowid table beside it): the listing's join reads it alone.
    __table_args__ = ({"sqlite_with_rowid": False},)

    trial_id: Mapped[str] = mapped_column(ForeignKey("trials.id"), primary_key=True)
    head: Mapped[str] = mapped_column(Text)
    tail: Mapped[str] = mapped_column(Text)


class ConfigurationRow(Base):
    """Each distinct input of a report's configuration labels, once: a report computes the labels of these
    few rows and groups the trials by their integer key. Written with the trials, never deleted (a key no
    trial has any more labels nothing)."""

    __tablename__ = "configurations"

    configuration_key: Mapped[int] = mapped_column(BigInteger, primary_key=True, autoincrement=False)
    task: Mapped[str] = mapped_column(String)
    model: Mapped[str] = mapped_column(String)
    scripted: Mapped[bool] = mapped_column(Boolean)
    imported: Mapped[bool] = mapped_column(Boolean)
    perception: Mapped[str] = mapped_column(String)
    variant: Mapped[str | None] = mapped_column(String)
    prompt_sha256: Mapped[str] = mapped_column(String)
    instruction: Mapped[str] = mapped_column(Text)
    instruction_sha256: Mapped[str] = mapped_column(String)


class SweepRow(Base):
    """A sweep (sufia/sweep): its plan as normalized, so a re-run with the same file is the same sweep."""

    __tablename__ = "sweeps"

    id: Mapped[str] = mapped_column(String, primary_key=True)
    name: Mapped[str] = mapped_column(String)
    cells: Mapped[int] = mapped_column(Integer)
    plan: Mapped[dict] = mapped_column(JSON)
    created_at: Mapped[str] = mapped_column(String)


class SchemaRow(Base):
    """The index layout version, for databases without SQLite's PRAGMA user_version."""

    __tablename__ = "sufia_index_schema"

    version: Mapped[int] = mapped_column(Integer, primary_key=True)


class LLMCallRow(Base):
    __tablename__ = "llm_calls"

    trial_id: Mapped[str] = mapped_column(ForeignKey("trials.id"), primary_key=True)
    call_index: Mapped[int] = mapped_column(Integer, primary_key=True)
    model_id: Mapped[str | None] = mapped_column(String)
    request_sha256: Mapped[str | None] = mapped_column(String, index=True)
    messages: Mapped[int | None] = mapped_column(Integer)
    parameters: Mapped[str | None] = mapped_column(Text)
    sim_time_s: Mapped[float | None] = mapped_column(Float)
    wall_time_s: Mapped[float | None] = mapped_column(Float)
    finish_reason: Mapped[str | None] = mapped_column(String)
    prompt_tokens: Mapped[int | None] = mapped_column(Integer)
    completion_tokens: Mapped[int | None] = mapped_column(Integer)
    latency_s: Mapped[float | None] = mapped_column(Float)
    fingerprint: Mapped[str | None] = mapped_column(String)
    error: Mapped[str | None] = mapped_column(Text)
    cache_hit: Mapped[bool | None] = mapped_column(Boolean)
    response_chars: Mapped[int | None] = mapped_column(Integer)


class ApiCallRow(Base):
    __tablename__ = "api_calls"

    trial_id: Mapped[str] = mapped_column(ForeignKey("trials.id"), primary_key=True)
    call_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    block_index: Mapped[int | None] = mapped_column(Integer)
    function: Mapped[str | None] = mapped_column(String, index=True)
    arguments: Mapped[str | None] = mapped_column(Text)
    result: Mapped[str | None] = mapped_column(Text)
    printed: Mapped[str | None] = mapped_column(Text)
    error: Mapped[str | None] = mapped_column(Text)
    sim_time_s: Mapped[float | None] = mapped_column(Float)
    wall_time_s: Mapped[float | None] = mapped_column(Float)
    result_sim_time_s: Mapped[float | None] = mapped_column(Float)


class EventRow(Base):
    __tablename__ = "events"

    trial_id: Mapped[str] = mapped_column(ForeignKey("trials.id"), primary_key=True)
    seq: Mapped[int] = mapped_column(Integer, primary_key=True)
    event: Mapped[str] = mapped_column(String, index=True)
    message: Mapped[str] = mapped_column(Text)
    detail: Mapped[str] = mapped_column(Text)
    sim_time_s: Mapped[float] = mapped_column(Float)
    wall_time_s: Mapped[float] = mapped_column(Float)


CHILD_TABLES = (LLMCallRow, ApiCallRow, EventRow)


# A trial's rows, children first: built once (put_trial runs twice a trial, and building the statements cost
# more than running them).
_DELETE_TRIAL = (*(delete(table).where(table.trial_id == bindparam("trial_id")) for table in (*CHILD_TABLES, TrialListingRow)),
                 delete(TrialRow).where(TrialRow.id == bindparam("trial_id")))


def _table(model: type[Base]) -> Table:
    """The Core table of a row class (SQLAlchemy types ``__table__`` as any FromClause; here it is a Table)."""
    table = model.__table__
    assert isinstance(table, Table)
    return table
SUMMARY_JSON_FIELDS = tuple(n for n in SUMMARY_FIELDS if isinstance(TrialRow.__table__.c[n].type, JSON))
LISTED_COLUMNS = (*SUMMARY_FIELDS, "chain_head", "message_count")  # not the (large) header: listing stays fast
JSON_COLUMNS = tuple(n for n in LISTED_COLUMNS if isinstance(TrialRow.__table__.c[n].type, JSON))
BOOL_COLUMNS = tuple(n for n in LISTED_COLUMNS if isinstance(TrialRow.__table__.c[n].type, Boolean))
FILTER_COLUMNS = {c.name for c in TrialRow.__table__.columns}


def _read_only_url(db_path: Path) -> str:
    """SQLite URI for an index we may not write. With its -wal beside it (a copy taken while a writer was
    open), mode=ro reads the log too; without one, immutable=1, since a read-only WAL database cannot
    create its -shm file and the copy cannot change under us."""
    uri = db_path.resolve().as_uri()
    wal = db_path.with_name(db_path.name + "-wal")
    return f"sqlite:///{uri}?{'mode=ro' if wal.exists() else 'immutable=1'}&uri=true"


def _make_engine(db_path: Path | None, read_only: bool = False, url: str | None = None) -> Engine:
    if url is not None:  # another database (PostgreSQL): its server does the locking
        return create_engine(url, pool_pre_ping=True, pool_size=2, max_overflow=4)
    if db_path is None:  # an in-memory index: one connection shared, or every connection is a new database
        engine = create_engine("sqlite://", poolclass=StaticPool, connect_args={"check_same_thread": False})
    elif read_only:
        engine = create_engine(_read_only_url(db_path), connect_args={"timeout": BUSY_TIMEOUT_S})
    else:
        engine = create_engine(f"sqlite:///{db_path}", connect_args={"timeout": BUSY_TIMEOUT_S})

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # SQLAlchemy's "begin" event issues BEGIN itself
        cursor = dbapi_connection.cursor()
        cursor.execute(f"PRAGMA busy_timeout={int(BUSY_TIMEOUT_S * 1000)}")
        if db_path is not None and not read_only:
            cursor.execute("PRAGMA journal_mode=WAL")  # a write: never on a read-only index
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Connection) -> None:
        immediate = connection.get_execution_options().get("sufia_write", False)
        connection.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return engine


def _tables_differ(conn: Connection) -> bool:
    """True when some table of ours exists with other columns than this code defines."""
    inspector = inspect(conn)
    existing = set(inspector.get_table_names())
    for table in Base.metadata.sorted_tables:
        if table.name in existing:
            found = {c["name"] for c in inspector.get_columns(table.name)}
            if found != {c.name for c in table.columns}:
                return True
    return False


def _schema_version(conn: Connection) -> int:
    """The layout version the index was written with; 0 for a new (empty) one."""
    if conn.dialect.name == "sqlite":
        return int(conn.exec_driver_sql("PRAGMA user_version").scalar() or 0)
    if not inspect(conn).has_table(SchemaRow.__tablename__):
        return -1 if inspect(conn).has_table(TrialRow.__tablename__) else 0
    return int(conn.execute(select(SchemaRow.version)).scalar() or 0)


def _set_schema_version(conn: Connection) -> None:
    if conn.dialect.name == "sqlite":
        conn.exec_driver_sql(f"PRAGMA user_version={INDEX_SCHEMA_VERSION}")
    else:
        conn.execute(delete(SchemaRow))
        conn.execute(_table(SchemaRow).insert(), [{"version": INDEX_SCHEMA_VERSION}])


def _usable_read_only(db_path: Path) -> bool:
    """True when a read-only index file exists with this code's layout (else it is rebuilt in memory)."""
    if not db_path.is_file():
        return False
    engine = _make_engine(db_path, read_only=True)
    try:
        with engine.connect() as conn:
            return _schema_version(conn) == INDEX_SCHEMA_VERSION and not _tables_differ(conn)
    except OperationalError:
        return False
    finally:
        engine.dispose()


def describe_url(url: str) -> str:
    """The URL without its password, for messages."""
    return make_url(url).render_as_string(hide_password=True)


class Index:
    """``read_only``: the file is opened read-only (mode=ro / immutable) and never written; when it is
    missing or of another layout, the store's index is built in memory from the files instead."""

    def __init__(self, db_path: Path, read_only: bool = False, url: str | None = None):
        if url is not None and make_url(url).get_backend_name() == "sqlite":
            db_path, url = Path(make_url(url).database or db_path), None
        self.db_path = db_path
        self.url = url
        self.read_only = read_only
        self.in_memory = url is None and read_only and not _usable_read_only(db_path)
        if self.in_memory:
            self.read_only = False
        self.engine = _make_engine(None if self.in_memory else db_path, read_only=self.read_only, url=url)
        self.dialect = self.engine.dialect.name
        # A forked worker must not reuse the parent's SQLite connections (SQLAlchemy's documented recipe).
        engine_ref = weakref.ref(self.engine)

        def dispose_in_child() -> None:
            engine = engine_ref()
            if engine is not None:
                engine.dispose(close=False)

        os.register_at_fork(after_in_child=dispose_in_child)
        self.rebuilt = self.in_memory
        if self.read_only:
            return
        with self._write() as conn:
            if self.dialect == "postgresql":  # many workers open a new index at once: one creates it
                conn.execute(text("SELECT pg_advisory_xact_lock(4207001)"))
            version = _schema_version(conn)
            if version == 0 and _tables_differ(conn):
                version = -1  # an unversioned index from an earlier layout
            if version not in (0, INDEX_SCHEMA_VERSION):
                # An index of another layout: it is only a cache of the trial files, so start it afresh.
                Base.metadata.drop_all(conn)
                self.rebuilt = True
            Base.metadata.create_all(conn)
            if version != INDEX_SCHEMA_VERSION:
                _set_schema_version(conn)

    @classmethod
    def new_in_memory(cls) -> Index:
        """An empty index in memory (a read-only index whose file does not exist is built there)."""
        return cls(Path("/nonexistent/sufia-in-memory/index.sqlite"), read_only=True)

    @property
    def where(self) -> str:
        """The index for messages: its file, or its URL without the password."""
        return str(self.db_path) if self.url is None else describe_url(self.url)

    @contextmanager
    def _write(self) -> Iterator[Connection]:
        if self.read_only:
            raise StoreReadOnly(self.db_path.parent, f"write its index {self.where}")
        try:
            with self.engine.connect() as conn:
                conn.execution_options(sufia_write=True)
                with conn.begin():
                    yield conn
        except OperationalError as exc:
            message = str(exc.orig)
            if self.url is not None:
                raise StoreIOError(self.where, exc.orig or exc) from exc
            if "readonly" in message:
                raise StoreReadOnly(self.db_path.parent, f"write its index {self.db_path}") from exc
            if "full" in message or "I/O error" in message:
                raise StoreIOError(self.db_path, exc.orig or exc) from exc
            raise

    def close(self) -> None:
        self.engine.dispose()

    def put_trial(self, summary: TrialSummary, *, chain_head: str | None, message_count: int, extra: dict[str, Any],
                  llm: Iterable[dict] = (), api: Iterable[dict] = (), events: Iterable[dict] = ()) -> None:
        """Replace one trial's rows in one short transaction."""
        row = summary.model_dump()
        row.update(extra, chain_head=chain_head, message_count=message_count)
        row.update(derived_columns(summary))
        with self._write() as conn:
            self._delete(conn, summary.id)
            conn.execute(_table(TrialRow).insert(), [row])
            conn.execute(_table(TrialListingRow).insert(), [_listing_row(row)])
            _add_configurations(conn, [configuration_row(summary)])
            for table, rows in zip(CHILD_TABLES, (llm, api, events)):
                rows = [dict(r, trial_id=summary.id) for r in rows]
                if rows:
                    conn.execute(_table(table).insert(), rows)

    def put_trials(self, trials: Iterable[tuple[TrialSummary, dict[str, Any]]]) -> None:
        """Insert many trials without child rows in one transaction (a bulk load: the benchmark's 100,000
        rows); each item is (summary, put_trial's chain_head/message_count/extra keywords)."""
        rows = []
        configurations: dict[int, dict[str, Any]] = {}
        for summary, kwargs in trials:
            row = summary.model_dump()
            row.update(kwargs.get("extra", {}), chain_head=kwargs.get("chain_head"), message_count=kwargs.get("message_count", 0))
            row.update(derived_columns(summary))
            rows.append(row)
            if row["configuration_key"] not in configurations:
                configurations[row["configuration_key"]] = configuration_row(summary)
        with self._write() as conn:
            for start in range(0, len(rows), 5000):
                conn.execute(_table(TrialRow).insert(), rows[start:start + 5000])
            # After every trials row, not chunk by chunk between them: the trials table's pages stay together in
            # the SQLite file (the reports scan them; interleaved, Table I took ~15 % more CPU over 100,000 trials).
            for start in range(0, len(rows), 5000):
                conn.execute(_table(TrialListingRow).insert(), [_listing_row(row) for row in rows[start:start + 5000]])
            _add_configurations(conn, list(configurations.values()))
        if self.dialect == "postgresql":
            # Fresh planner statistics for what a bulk load added (autovacuum would get there within minutes): without
            # them the report's estimates are off by half and its plans worse (EXPLAIN ANALYZE).
            with self._write() as conn:
                conn.exec_driver_sql("ANALYZE trials, trial_listings")

    def set_status(self, trial_id: str, status: str) -> None:
        with self._write() as conn:
            conn.execute(_table(TrialRow).update().where(TrialRow.id == trial_id).values(status=status))

    @staticmethod
    def _delete(conn: Connection, trial_id: str) -> None:
        for statement in _DELETE_TRIAL:
            conn.execute(statement, {"trial_id": trial_id})

    def trial_rows(self, filters: dict[str, Any] | None = None) -> list[dict[str, Any]]:
        """Trial rows as plain dicts, oldest first. Runs the compiled statement on the driver directly:
        SQLAlchemy's per-row result processing would double the cost of listing 10,000 trials."""
        table = TrialRow.__table__
        statement = _where_equal(select(*(table.c[name] for name in LISTED_COLUMNS)), filters or {})
        with self.engine.connect() as conn:
            keys, values = _fetch_raw(conn, statement.order_by(*_listing_order(conn)))
        rows = [dict(zip(keys, row)) for row in values]
        loads = _json_loader()
        for row in rows:
            for name in JSON_COLUMNS:
                row[name] = loads(row[name])
            for name in BOOL_COLUMNS:
                if row[name] is not None:
                    row[name] = bool(row[name])
        return rows

    def listing_rows(self, fields: tuple[str, ...], filters: dict[str, Any], newest: int | None = None) -> list[tuple]:
        """``fields`` of the matching trials as driver rows, oldest first (store/listing.py finishes them);
        ``newest``: only the newest that many."""
        table = TrialRow.__table__
        statement = _where_equal(select(*(table.c[name] for name in fields)), filters)
        with self.engine.connect() as conn:
            return _newest_rows(conn, statement, newest)

    def count_trials(self, filters: dict[str, Any]) -> int:
        table = TrialRow.__table__
        statement = _where_equal(select(func.count()).select_from(table), filters)
        with self.engine.connect() as conn:
            return int(conn.execute(statement).scalar() or 0)

    def listing_json_rows(self, filters: dict[str, Any], newest: int | None = None) -> list[tuple] | None:
        """On PostgreSQL, each matching trial as (its JSON object before its status, status, file, the object after
        its status: TrialListingRow), oldest first; None on other databases (their listing builds the text)."""
        if self.dialect != "postgresql":
            return None
        table, listed = TrialRow.__table__, _table(TrialListingRow)
        statement = _where_equal(select(listed.c.head, table.c.status, table.c.file, listed.c.tail)
                                 .select_from(table.join(listed, listed.c.trial_id == table.c.id)), filters)
        with self.engine.connect() as conn:
            return _newest_rows(conn, statement, newest)

    def summaries(self, filters: dict[str, Any] | None = None, existing_files: set[str] | None = None) -> list[TrialSummary]:
        """TrialSummary of every matching trial, oldest first: the `trial ls` path, kept lean for 10,000 rows
        (driver-level fetch of the summary columns only, one dict per row, pydantic's lax int->bool)."""
        table = TrialRow.__table__
        statement = _where_equal(select(*(table.c[name] for name in SUMMARY_FIELDS)), filters or {})
        with self.engine.connect() as conn:
            _keys, values = _fetch_raw(conn, statement.order_by(*_listing_order(conn)))
        loads = _json_loader()
        validate = TrialSummary.model_validate
        out = []
        for row in values:
            fields = dict(zip(SUMMARY_FIELDS, row))
            for name in SUMMARY_JSON_FIELDS:
                fields[name] = loads(fields[name])
            if existing_files is not None and fields["file"] not in existing_files:
                fields["status"] = "missing"
            out.append(validate(fields))
        return out

    # ------------------------------------------------------------ sweeps
    def put_sweep(self, sweep_id: str, name: str, cells: int, plan: dict[str, Any], created_at: str) -> bool:
        """Record a sweep once (a re-run of the same plan finds it); True when it was new."""
        with self._write() as conn:
            if conn.execute(select(SweepRow.id).where(SweepRow.id == sweep_id)).first() is not None:
                return False
            conn.execute(_table(SweepRow).insert(), [dict(id=sweep_id, name=name, cells=cells, plan=plan, created_at=created_at)])
            return True

    def sweeps(self) -> list[dict[str, Any]]:
        with self.engine.connect() as conn:
            return [dict(r._mapping) for r in conn.execute(select(SweepRow.__table__).order_by(SweepRow.created_at, SweepRow.id))]

    def sweep_cells(self, sweep_id: str) -> list[dict[str, Any]]:
        """Every trial of a sweep: id, cell_key, status, outcome, oldest first."""
        table = TrialRow.__table__
        statement = (select(table.c.id, table.c.cell_key, table.c.status, table.c.outcome, table.c.success,
                            table.c.failure_mode, table.c.wall_time_s)
                     .where(table.c.sweep_id == sweep_id))
        with self.engine.connect() as conn:
            keys, values = _fetch_raw(conn, statement.order_by(*_listing_order(conn)))
        return [dict(zip(keys, row)) for row in values]

    def trial_row(self, trial_id: str) -> dict[str, Any] | None:
        with self.engine.connect() as conn:
            row = conn.execute(select(TrialRow.__table__).where(TrialRow.id == trial_id)).first()
        return dict(row._mapping) if row else None

    def child_rows(self, trial_id: str) -> dict[str, list[dict[str, Any]]]:
        out = {}
        with self.engine.connect() as conn:
            for table in CHILD_TABLES:
                key = next(c for c in _table(table).primary_key.columns if c.name != "trial_id")
                rows = conn.execute(select(table.__table__).where(table.trial_id == trial_id).order_by(key))
                out[table.__tablename__] = [dict(r._mapping) for r in rows]
        return out

    def dump(self) -> dict[str, list[dict[str, Any]]]:
        """Every row of every table in a stable order (for comparing a live index with a rebuilt one)."""
        out = {}
        with self.engine.connect() as conn:
            for table in (TrialRow, *CHILD_TABLES, TrialListingRow):
                keys = list(_table(table).primary_key.columns)
                out[table.__tablename__] = [dict(r._mapping) for r in conn.execute(select(table.__table__).order_by(*keys))]
        return out


def _listing_row(row: dict[str, Any]) -> dict[str, Any]:
    head, tail = listing_json_parts(row)
    return {"trial_id": row["id"], "head": head, "tail": tail}


def _add_configurations(conn: Connection, rows: list[dict[str, Any]]) -> None:
    """Insert the configurations not yet in the table (concurrent writers may add the same one: the first wins,
    and both wrote the same values)."""
    table = _table(ConfigurationRow)
    if not rows:
        return
    if conn.dialect.name in ("sqlite", "postgresql"):
        if conn.dialect.name == "sqlite":
            from sqlalchemy.dialects.sqlite import insert as dialect_insert
        else:
            from sqlalchemy.dialects.postgresql import insert as dialect_insert  # type: ignore[assignment]
        conn.execute(dialect_insert(table).on_conflict_do_nothing(index_elements=["configuration_key"]), rows)
        return
    known = set(conn.execute(select(table.c.configuration_key).where(
        table.c.configuration_key.in_([row["configuration_key"] for row in rows]))).scalars())
    missing = [row for row in rows if row["configuration_key"] not in known]
    if missing:
        conn.execute(table.insert(), missing)


def _listing_order(conn: Connection) -> tuple[Any, ...]:
    """Oldest first, ties by id, in byte order on every database (PostgreSQL's default collation
    follows the locale, which would order ids unlike SQLite)."""
    if conn.dialect.name == "postgresql":
        return TrialRow.started_at.collate("C"), TrialRow.id.collate("C")
    return TrialRow.started_at, TrialRow.id


def _where_equal(statement: Any, filters: dict[str, Any]) -> Any:
    """``statement`` limited to the trials whose columns equal ``filters``' values."""
    table = TrialRow.__table__
    for name, value in filters.items():
        statement = statement.where(table.c[name] == value)
    return statement


def _newest_rows(conn: Connection, statement: Any, newest: int | None) -> list[Any]:
    """The rows of ``statement`` oldest first; with ``newest``, the newest that many (read newest first, then turned)."""
    if newest is None:
        return _fetch_raw(conn, statement.order_by(*_listing_order(conn)))[1]
    rows = _fetch_raw(conn, statement.order_by(*(c.desc() for c in _listing_order(conn))).limit(newest))[1]
    rows.reverse()
    return rows


def _fetch_raw(conn: Connection, statement: Any) -> tuple[list[str], list[Any]]:
    """Column names and rows of ``statement`` fetched on the driver directly: SQLAlchemy's per-row
    result processing would double the cost of listing 10,000 trials."""
    compiled = statement.compile(conn)
    if compiled.positiontup is not None:  # qmark (sqlite3)
        parameters: Any = tuple(compiled.params[k] for k in compiled.positiontup)
    else:  # pyformat (psycopg)
        parameters = dict(compiled.params)
    result = conn.exec_driver_sql(str(compiled), parameters)
    keys = list(result.keys())
    values = list(result.cursor.fetchall())
    result.close()
    return keys, values


def _json_loader():
    """JSON text to values (sqlite3 hands JSON columns over as text, psycopg already decoded)."""
    loads = lru_cache(maxsize=1024)(json.loads)  # rows mostly share their versions/changes text

    def load(value: Any) -> Any:
        return loads(value) if isinstance(value, str) else value

    return load


def summary_from_row(row: dict[str, Any], store_root: Path | None = None,
                     existing_files: set[str] | None = None) -> TrialSummary:
    """The TrialSummary of an index row; status becomes 'missing' when its file is gone.

    ``existing_files`` (relative paths) spares a stat per row when listing many trials."""
    fields = {k: row[k] for k in SUMMARY_FIELDS}
    if existing_files is not None:
        if row["file"] not in existing_files:
            fields["status"] = "missing"
    elif store_root is not None and not os.path.exists(store_root / row["file"]):
        fields["status"] = "missing"
    return TrialSummary.model_validate(fields)
