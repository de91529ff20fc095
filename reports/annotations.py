"""Append-only reviewer annotations, kept outside the index so that reindex never loses them.

One JSON Lines file per trial: ``<store>/annotations/<trial_id>.jsonl``. Each entry records who,
when, what (verdict) and why (reason), and is hash-chained to the previous entry:

    prev_0 = sha256("sufia-annotations-v1\\0" + trial_id)
    sha256_i = sha256(canonical JSON of entry i without its "sha256" field)   (prev_sha256 included)

so an edited, removed or reordered line is evident when the log is read. Entries are only ever
appended (under an exclusive file lock); a later entry supersedes an earlier one but never erases it.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
from datetime import UTC, datetime
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from sufia.errors import CheckFailed, UsageError
from sufia.records.canonical import canonical_bytes
from sufia.reports.failure import VERDICTS
from sufia.store.store import check_trial_id

ANNOTATION_DIR = "annotations"


class Annotation(BaseModel):
    model_config = ConfigDict(extra="forbid")

    trial_id: str
    seq: int = Field(description="0-based position in the trial's log.")
    reviewer: str
    verdict: str = Field(description="One of planning, execution, excluded, confirmed.")
    reason: str
    created_at: str = Field(description="ISO 8601 UTC time of the entry.")
    prev_sha256: str
    sha256: str = ""


class AnnotationTampered(CheckFailed):
    """An annotation log whose hash chain does not hold."""


def _entry_hash(entry: Annotation) -> str:
    return hashlib.sha256(canonical_bytes(entry.model_dump(exclude={"sha256"}))).hexdigest()


def genesis_hash(trial_id: str) -> str:
    return hashlib.sha256(b"sufia-annotations-v1\0" + trial_id.encode()).hexdigest()


class AnnotationLog:
    """The annotation logs of one store."""

    def __init__(self, store_path: Path):
        self.directory = Path(store_path) / ANNOTATION_DIR

    def path(self, trial_id: str) -> Path:
        return self.directory / f"{check_trial_id(trial_id)}.jsonl"

    def append(self, trial_id: str, reviewer: str, verdict: str, reason: str, now: datetime | None = None) -> Annotation:
        if verdict not in VERDICTS:
            raise UsageError(f"unknown verdict {verdict!r}; valid: {', '.join(VERDICTS)}")
        if not reviewer.strip():
            raise UsageError("an annotation needs a reviewer name (--reviewer)")
        if not reason.strip():
            raise UsageError("an annotation needs a reason (--reason)")
        self.directory.mkdir(parents=True, exist_ok=True)
        created = (now or datetime.now(UTC)).astimezone(UTC).isoformat(timespec="microseconds")
        with open(self.path(trial_id), "a+", encoding="utf-8") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)  # two reviewers at once must not fork the chain
            handle.seek(0)
            existing = self._parse(trial_id, handle.read())
            entry = Annotation(
                trial_id=trial_id,
                seq=len(existing),
                reviewer=reviewer,
                verdict=verdict,
                reason=reason,
                created_at=created,
                prev_sha256=existing[-1].sha256 if existing else genesis_hash(trial_id),
            )
            entry.sha256 = _entry_hash(entry)
            handle.seek(0, 2)
            handle.write(json.dumps(entry.model_dump(), sort_keys=True, ensure_ascii=False) + "\n")
            handle.flush()
        return entry

    def entries(self, trial_id: str) -> list[Annotation]:
        """All entries, oldest first; raises AnnotationTampered naming the file and line if the chain breaks."""
        path = self.path(trial_id)
        if not path.exists():
            return []
        return self._parse(trial_id, path.read_text(encoding="utf-8"))

    def latest(self, trial_id: str) -> Annotation | None:
        entries = self.entries(trial_id)
        return entries[-1] if entries else None

    def latest_by_trial(self) -> dict[str, Annotation]:
        if not self.directory.is_dir():
            return {}
        result = {}
        for path in sorted(self.directory.glob("*.jsonl")):
            latest = self.latest(path.stem)
            if latest is not None:
                result[path.stem] = latest
        return result

    def _parse(self, trial_id: str, text: str) -> list[Annotation]:
        path = self.path(trial_id)
        entries: list[Annotation] = []
        previous = genesis_hash(trial_id)
        for number, line in enumerate(text.splitlines(), start=1):
            if not line.strip():
                continue
            try:
                entry = Annotation.model_validate_json(line)
            except ValueError as exc:
                raise AnnotationTampered(f"{path}: line {number} is not a valid annotation: {exc}") from None
            if entry.trial_id != trial_id or entry.seq != len(entries):
                raise AnnotationTampered(f"{path}: line {number} is out of place (trial {entry.trial_id}, seq {entry.seq})")
            if entry.prev_sha256 != previous:
                raise AnnotationTampered(f"{path}: line {number} does not follow line {number - 1} (an entry was removed or reordered)")
            if _entry_hash(entry) != entry.sha256:
                raise AnnotationTampered(f"{path}: line {number} was edited after it was written (hash mismatch)")
            previous = entry.sha256
            entries.append(entry)
        return entries
