"""The store ledger: an append-only, hash-chained log of every finished trial (``<store>/ledger.jsonl``).

One JSON line per entry, written by the recorder when a trial's file is finished and never
rewritten (reindex rebuilds the index, not the ledger):

    {"seq": n, "kind": "trial", "time": ..., "trial_id": ..., "file": "trials/<id>.mcap",
     "file_sha256": ..., "chain_algorithm": ..., "chain_head": ..., "message_count": ...,
     "attachments": {name: sha256}, "prev": <entry_sha256 of entry n-1>, "entry_sha256": ...}

``entry_sha256`` is the sha256 of the entry's canonical JSON without that field; the first entry's
``prev`` is sha256(b"sufia-ledger-v1"). The head (the last entry_sha256) therefore commits to every
entry before it, as a git commit or a Certificate Transparency tree head does; export it and keep it
elsewhere to anchor the store. A ``signing-policy`` entry records that the store is signed and with
which public keys (see signing_policy.py).

Several worker processes finish trials at once: an append takes an exclusive flock on the ledger,
reads the last entry, writes one line with a single O_APPEND write and fsyncs before releasing.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sufia.store.errors import StoreIOError

LEDGER_FILE = "ledger.jsonl"
LEDGER_VERSION = 1
GENESIS = hashlib.sha256(b"sufia-ledger-v1").hexdigest()
TAIL_READ_BYTES = 64 * 1024


def canonical(entry: dict[str, Any]) -> bytes:
    return json.dumps(entry, sort_keys=True, separators=(",", ":"), ensure_ascii=False).encode()


def entry_hash(entry: dict[str, Any]) -> str:
    return hashlib.sha256(canonical({k: v for k, v in entry.items() if k != "entry_sha256"})).hexdigest()


def utc_now() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds").replace("+00:00", "Z")


@dataclass
class LedgerState:
    """The ledger read back and checked against itself."""

    entries: list[dict[str, Any]] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    """Each break of the chain: a bad line, a wrong seq, a prev that does not link, an edited entry."""
    exists: bool = False

    @property
    def head(self) -> str:
        return self.entries[-1]["entry_sha256"] if self.entries else GENESIS

    @property
    def ok(self) -> bool:
        return not self.problems

    def trials(self) -> dict[str, dict[str, Any]]:
        """trial id -> its (first) trial entry."""
        out: dict[str, dict[str, Any]] = {}
        for entry in self.entries:
            if entry.get("kind") == "trial":
                out.setdefault(entry["trial_id"], entry)
        return out

    def policies(self) -> list[dict[str, Any]]:
        return [e for e in self.entries if e.get("kind") == "signing-policy"]

    def summary(self) -> dict[str, Any]:
        kinds: dict[str, int] = {}
        for entry in self.entries:
            kinds[entry.get("kind", "?")] = kinds.get(entry.get("kind", "?"), 0) + 1
        return {"head": self.head, "entries": len(self.entries), "kinds": kinds, "ok": self.ok,
                "problems": self.problems}


def check_lines(lines: list[bytes]) -> LedgerState:
    state = LedgerState(exists=True)
    prev: str | None = GENESIS
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            state.problems.append(f"line {number}: empty line")
            continue
        try:
            entry = json.loads(line)
        except ValueError as exc:
            state.problems.append(f"line {number}: not JSON ({exc})")
            continue
        if not isinstance(entry, dict):
            state.problems.append(f"line {number}: not an entry object")
            continue
        seq = len(state.entries)
        if entry.get("seq") != seq:
            state.problems.append(f"line {number}: seq {entry.get('seq')!r}, expected {seq} (an entry was removed or inserted)")
        if entry.get("prev") != prev:
            state.problems.append(f"line {number}: prev {entry.get('prev')!r} does not link to the entry before ({prev})")
        if entry.get("entry_sha256") != entry_hash(entry):
            state.problems.append(f"line {number}: entry_sha256 does not match the entry (it was edited)")
        state.entries.append(entry)
        prev = entry.get("entry_sha256")
    return state


class Ledger:
    """The ledger of one store."""

    def __init__(self, store_path: Path):
        self.path = Path(store_path) / LEDGER_FILE

    def read(self) -> LedgerState:
        try:
            data = self.path.read_bytes()
        except FileNotFoundError:
            return LedgerState()
        lines = data.split(b"\n")
        if lines and lines[-1] == b"":
            lines.pop()
        return check_lines(lines)

    def has_signing_policy(self) -> bool:
        """Whether any line is a signing-policy entry (a byte search: canonical lines have no spaces)."""
        try:
            return b'"kind":"signing-policy"' in self.path.read_bytes()
        except FileNotFoundError:
            return False

    def append(self, entry: dict[str, Any], after_append=None) -> dict[str, Any]:
        """Append one entry (seq, prev, time and entry_sha256 are filled in); returns it as written.

        ``after_append(entry)`` runs while the lock is still held (signing the new head)."""
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        except OSError as exc:
            raise StoreIOError(self.path, exc) from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            last, torn = self._last_entry()
            entry = {"seq": last["seq"] + 1 if last else 0, "time": utc_now(), **entry,
                     "prev": last["entry_sha256"] if last else GENESIS}
            entry["entry_sha256"] = entry_hash(entry)
            line = canonical(entry) + b"\n"
            os.write(fd, (b"\n" if torn else b"") + line)  # one write: O_APPEND puts it at the end whole
            os.fsync(fd)
            if after_append is not None:
                after_append(entry)
            return entry
        except OSError as exc:
            raise StoreIOError(self.path, exc) from exc
        finally:
            os.close(fd)  # closing releases the flock

    def _last_entry(self) -> tuple[dict[str, Any] | None, bool]:
        """The last complete entry (read from the tail only), and whether the file ends in a torn line."""
        with open(self.path, "rb") as f:
            size = f.seek(0, os.SEEK_END)
            if size == 0:
                return None, False
            block = TAIL_READ_BYTES
            while True:
                start = max(0, size - block)
                f.seek(start)
                data = f.read(size - start)
                torn = not data.endswith(b"\n")
                lines = data.rstrip(b"\n").split(b"\n")
                if start == 0 or len(lines) > 1 + (1 if torn else 0):
                    break
                block *= 4
        candidates = lines[:-1] if torn else lines
        for line in reversed(candidates):
            try:
                entry = json.loads(line)
            except ValueError:
                continue
            if isinstance(entry, dict) and "seq" in entry and "entry_sha256" in entry:
                return entry, torn
        return None, torn


def trial_entry(trial_id: str, file: str, file_sha256: str, chain_algorithm: str, chain_head: str,
                message_count: int, attachments: dict[str, str]) -> dict[str, Any]:
    return {"kind": "trial", "trial_id": trial_id, "file": file, "file_sha256": file_sha256,
            "chain_algorithm": chain_algorithm, "chain_head": chain_head, "message_count": message_count,
            "attachments": dict(sorted(attachments.items()))}
