"""A trial store: ``<store>/trials/<id>.mcap`` (source of truth) + ``<store>/index.sqlite`` (rebuildable)."""

from __future__ import annotations

import json
import os
import re
import secrets
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sufia.errors import UnknownName, UsageError
from sufia.store.errors import CorruptTrialFile, StoreError, StoreIOError, StoreReadOnly, TrialNotFound
from sufia.store.index import FILTER_COLUMNS, Index, summary_from_row
from sufia.store.layout import INDEX_FILE, INDEX_URL_ENV, MARKER, STORE_FORMAT, STORE_VERSION, TRIALS_DIR
from sufia.store.ledger import Ledger
from sufia.store.summary import TrialSummary

if TYPE_CHECKING:  # the MCAP side (mcap, rosbags) is imported on first use: `trial ls` needs only the index
    from sufia.records import TrialHeader
    from sufia.store.reader import TrialFile
    from sufia.store.recorder import TrialRecorder
    from sufia.store.timeline import TimelineEntry

TRIAL_ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")


def check_trial_id(trial_id: object) -> str:
    """The trial id, if it can name a file in the store (trial file, manifest, annotation log)."""
    if not isinstance(trial_id, str) or not TRIAL_ID_PATTERN.match(trial_id):
        raise UsageError(f"invalid trial id {trial_id!r}: letters, digits, '.', '_' and '-' only (at most 128)")
    return trial_id


@dataclass
class ReindexReport:
    indexed: list[str] = field(default_factory=list)
    incomplete: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    """Index rows whose file is gone: kept, marked status 'missing'."""
    corrupt: dict[str, str] = field(default_factory=dict)
    """File name -> why it could not be read."""
    tampered: dict[str, str] = field(default_factory=dict)
    """File name -> how it disagrees with the ledger or its own name (indexed only if its name is its id)."""
    error: str | None = None
    """Why reindexing stopped early (a full disk): what was indexed before stays."""

    def as_dict(self) -> dict[str, Any]:
        out = {"indexed": len(self.indexed), "incomplete": self.incomplete, "missing": self.missing,
               "corrupt": self.corrupt, "tampered": self.tampered}
        if self.error:
            out["error"] = self.error
        return out


def _is_read_only(path: Path) -> bool:
    """A store we may not write: its directory or its index is not writable (a read-only mount, a copy)."""
    index = path / INDEX_FILE
    return not os.access(path, os.W_OK) or (index.exists() and not os.access(index, os.W_OK))


class Store:
    def __init__(self, path: Path, read_only: bool = False, index_url: str | None = None):
        self.path = Path(path)
        self.read_only = read_only
        self.trials_dir = self.path / TRIALS_DIR
        # The index: <store>/index.sqlite, or the database of --index / $SUFIA_INDEX_URL (store/index.py).
        self.index_url = index_url or os.environ.get(INDEX_URL_ENV) or None
        self.index = Index(self.path / INDEX_FILE, read_only=read_only, url=self.index_url)
        self.ledger = Ledger(self.path)

    # ------------------------------------------------------------ opening
    @classmethod
    def open(cls, path: Path | str, create: bool = False, index_url: str | None = None) -> Store:
        path = Path(path)
        marker = path / MARKER
        if path.exists() and not path.is_dir():
            raise StoreError(f"store path {path} is a file, not a store directory")
        if not marker.is_file():
            if not create:
                what = "does not exist" if not path.exists() else f"is not a sufia store (no {MARKER})"
                raise StoreError(f"store {path} {what}")
            # A concurrent creator may already have made trials/ or a temporary marker: both are ours.
            if path.exists() and any(p.name != TRIALS_DIR and not p.name.startswith(f".{MARKER}.") for p in path.iterdir()):
                raise StoreError(f"directory {path} is not empty and not a sufia store (no {MARKER}); refusing to use it")
            (path / TRIALS_DIR).mkdir(parents=True, exist_ok=True)
            tmp = path / f".{MARKER}.{secrets.token_hex(4)}"
            tmp.write_text(json.dumps({"format": STORE_FORMAT, "version": STORE_VERSION}) + "\n")
            tmp.replace(marker)  # atomic: concurrent creators agree on one marker
        try:
            info = json.loads(marker.read_text())
        except (OSError, ValueError) as exc:
            raise StoreError(f"store marker {marker} is unreadable: {exc}") from exc
        if info.get("format") != STORE_FORMAT:
            raise StoreError(f"{marker} does not describe a sufia store (format {info.get('format')!r})")
        if int(info.get("version", 0)) > STORE_VERSION:
            raise StoreError(f"store {path} has format version {info['version']}, newer than this sufia ({STORE_VERSION})")
        read_only = _is_read_only(path)
        if not read_only:
            (path / TRIALS_DIR).mkdir(exist_ok=True)
        store = cls(path, read_only=read_only, index_url=index_url)
        if store.index.rebuilt:
            store.reindex()  # on a read-only store, into an index held in memory
        return store

    def require_writable(self, action: str) -> None:
        if self.read_only:
            raise StoreReadOnly(self.path, action)

    def ledger_append(self, entry: dict[str, Any]) -> dict[str, Any]:
        """Append to the store's ledger; with SUFIA_SIGNING_KEY the new head is signed, and the first
        signed trial records the store's signing policy (signed, with that key) in the ledger."""
        from sufia.store import signing, signing_policy

        key = signing.configured_key()
        if key is None:
            return self.ledger.append(entry)
        sign = signing_policy.head_signer(self.path, key)
        if not self.ledger.has_signing_policy():
            self.ledger.append(signing_policy.policy_entry([signing.public_pem(key.public_key())],
                                                           "the first trial signed with SUFIA_SIGNING_KEY"), sign)
        return self.ledger.append(entry, sign)

    def close(self) -> None:
        self.index.close()

    def __reduce__(self):  # a Store sent to a worker process reopens there (read-only stays read-only)
        return (Store, (self.path, self.read_only, self.index_url))

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *_exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------ recording
    @staticmethod
    def new_trial_id() -> str:
        """Sortable by creation time, unique across processes: UTC time to the microsecond + 32 random bits."""
        now = datetime.now(UTC)
        return f"{now:%Y%m%dT%H%M%S%f}Z-{secrets.token_hex(4)}"

    def trial_file(self, trial_id: str) -> Path:
        return self.trials_dir / f"{check_trial_id(trial_id)}.mcap"

    def recorder(self, header: TrialHeader, attachments: dict[str, bytes] | None = None, **options: Any) -> TrialRecorder:
        """A context manager writing one trial: ``with store.recorder(header, {"scene.xml": xml}) as rec``."""
        from sufia.store.recorder import TrialRecorder

        return TrialRecorder(self, header, attachments, **options)

    # ------------------------------------------------------------ querying
    def trials(self, task: str | None = None, model: str | None = None, outcome: str | None = None,
               variant: str | None = None, perception: str | None = None, parent_id: str | None = None,
               where: dict[str, Any] | None = None) -> list[TrialSummary]:
        filters = {k: v for k, v in dict(task=task, model=model, outcome=outcome, variant=variant,
                                         perception=perception, parent_id=parent_id).items() if v is not None}
        for name, value in (where or {}).items():
            if name not in FILTER_COLUMNS:
                raise UnknownName("trial field", name, sorted(FILTER_COLUMNS))
            filters[name] = value
        existing = {f"{TRIALS_DIR}/{name}" for name in os.listdir(self.trials_dir)}
        return self.index.summaries(filters, existing)

    def get(self, trial_id: str) -> TrialSummary:
        row = self.index.trial_row(trial_id)
        if row is None:
            raise TrialNotFound(trial_id, self.path)
        return summary_from_row(row, self.path)

    def index_row(self, trial_id: str) -> dict[str, Any]:
        """The full index row: TrialSummary fields + chain_head, message_count, template_name, instruction, header, checker."""
        row = self.index.trial_row(trial_id)
        if row is None:
            raise TrialNotFound(trial_id, self.path)
        return row

    def index_children(self, trial_id: str) -> dict[str, list[dict[str, Any]]]:
        """The index's rows of a trial's LLM calls, API calls and events (tables llm_calls, api_calls, events)."""
        self.get(trial_id)
        return self.index.child_rows(trial_id)

    def timeline(self, trial_id: str) -> tuple[list[TimelineEntry], str | None]:
        """The trial's story and what is wrong with its file, if anything: built from the file's JSON
        records, or from the index's rows when the file cannot be read (the problem says why)."""
        from sufia.store.timeline import timeline, timeline_from_index

        self.get(trial_id)
        try:
            trial = self.read_trial(trial_id, sensors=False)
        except CorruptTrialFile as exc:
            return timeline_from_index(self.index.child_rows(trial_id)), str(exc)
        return timeline(trial.records, sensors_read=False), trial.problem

    def read_trial(self, trial_id: str, require_complete: bool = False, sensors: bool = True) -> TrialFile:
        """The trial's file read back (see read_trial_file; ``sensors=False`` decodes only the JSON records)."""
        from sufia.store.reader import read_trial_file

        path = self.trial_file(trial_id)
        if not path.is_file():
            if self.index.trial_row(trial_id) is None:
                raise TrialNotFound(trial_id, self.path)
            raise CorruptTrialFile(path, f"trial {trial_id!r} is indexed but its file is missing")
        trial = read_trial_file(path, require_complete=require_complete, sensors=sensors)
        if trial.trial_id != trial_id:  # renamed or swapped: never replay or audit one trial as another
            raise CorruptTrialFile(path, f"holds trial {trial.trial_id!r}, not {trial_id!r} (renamed or swapped; "
                                         "run `sufia audit verify --all`)")
        return trial

    # ------------------------------------------------------------ rebuilding
    def reindex(self) -> ReindexReport:
        """Rebuild every index row from the trial files alone; rows whose file vanished become 'missing'.

        The ledger is read, never written: a file that disagrees with its ledger entry is listed in
        ``tampered`` (and verify fails on it); a file named after another trial id is not indexed at all.
        A full disk stops the rebuild with StoreIOError, whose ``report`` says what was indexed."""
        from sufia.store.reader import read_trial_file
        from sufia.store.recorder import file_sha256

        if not self.index.in_memory:
            self.require_writable("rebuild its index")
        ledger = self.ledger.read().trials()
        report = ReindexReport()
        on_disk = set()
        try:
            for path in sorted(self.trials_dir.glob("*.mcap")):
                try:
                    trial = read_trial_file(path)
                except CorruptTrialFile as exc:
                    report.corrupt[path.name] = exc.reason
                    continue
                if trial.trial_id != path.stem:
                    report.tampered[path.name] = f"holds trial {trial.trial_id!r}: a file is named after its trial id"
                    continue
                on_disk.add(trial.trial_id)
                entry = ledger.get(trial.trial_id)
                if entry is not None and entry.get("file_sha256") != file_sha256(path):
                    report.tampered[path.name] = f"sha256 differs from ledger entry {entry.get('seq')}"
                if trial.trailing_bytes:
                    report.tampered[path.name] = f"{trial.trailing_bytes} bytes after the MCAP footer"
                self.index_file(trial)
                (report.indexed if trial.complete else report.incomplete).append(trial.trial_id)
            for row in self.index.trial_rows():
                if row["id"] not in on_disk and not (self.path / row["file"]).exists():
                    self.index.set_status(row["id"], "missing")
                    report.missing.append(row["id"])
        except StoreIOError as exc:
            report.error = str(exc)
            exc.report = report
            raise
        return report

    def index_file(self, trial: TrialFile) -> TrialSummary:
        from sufia.store.recorder import file_sha256
        from sufia.store.summarize import SummaryBuilder

        builder = SummaryBuilder(trial.header, str(trial.path.relative_to(self.path)))
        for record, log_time in zip(trial.records, trial.log_times_ns):
            builder.add(record, log_time)
        summary = builder.summary(trial.status, file_sha256(trial.path))
        self.index.put_trial(summary, **builder.index_kwargs(trial.chain_head, trial.message_count))
        return summary
