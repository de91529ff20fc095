"""Verification of a stored trial: re-derive what the index, the file's integrity metadata and
the signed manifest claim (the hash chain of :mod:`sufia.store.chain` among it) and say what differs."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

from sufia.store import signing
from sufia.store.errors import CorruptTrialFile
from sufia.store.index import summary_from_row
from sufia.store.reader import INTEGRITY_METADATA, read_trial_file
from sufia.store.store import Store
from sufia.store.recorder import file_sha256
from sufia.store.summarize import SummaryBuilder

SUMMARY_FIELDS_NOT_FROM_FILE = {"status", "file_sha256"}


@dataclass(frozen=True)
class IntegrityDifference:
    what: str
    """What differs: 'file', 'file_sha256', 'chain_head', 'message_count', 'index.<field>', 'manifest.<field>', 'signature'."""
    recorded: Any
    """What the index / the file's integrity metadata / the manifest says."""
    found: Any
    """What the file holds now."""


@dataclass
class IntegrityReport:
    trial_id: str
    file: str
    ok: bool = True
    differences: list[IntegrityDifference] = field(default_factory=list)
    checked: list[str] = field(default_factory=list)
    signature: str = "absent"
    """'absent', 'valid', 'valid (untrusted signer)' or 'invalid'."""

    def differ(self, what: str, recorded: Any, found: Any) -> None:
        self.ok = False
        self.differences.append(IntegrityDifference(what, recorded, found))

    def check(self, what: str, recorded: Any, found: Any) -> None:
        self.checked.append(what)
        if recorded != found:
            self.differ(what, recorded, found)

    def as_dict(self) -> dict[str, Any]:
        return {"trial_id": self.trial_id, "file": self.file, "ok": self.ok, "signature": self.signature,
                "checked": self.checked,
                "differences": [{"what": d.what, "recorded": d.recorded, "found": d.found} for d in self.differences]}


def verify_trial(store: Store, trial_id: str) -> IntegrityReport:
    """Re-derive everything the index and the file's metadata claim about a trial, and say what differs."""
    row = store.index_row(trial_id)
    path = store.path / row["file"]
    report = IntegrityReport(trial_id, row["file"])
    if not path.is_file():
        report.differ("file", "present", "missing")
        return report
    report.check("file_sha256", row["file_sha256"], file_sha256(path))
    try:
        trial = read_trial_file(path)
    except CorruptTrialFile as exc:
        report.differ("file", "readable", exc.reason)
        return report
    if not trial.complete:
        report.differ("file", "complete", trial.problem)
    written = trial.metadata.get(INTEGRITY_METADATA, {})
    report.check("chain_head", written.get("chain_head", row["chain_head"]), trial.chain_head)
    report.check("message_count", int(written.get("message_count", row["message_count"])), trial.message_count)
    report.check("index.chain_head", row["chain_head"], trial.chain_head)
    report.check("index.message_count", row["message_count"], trial.message_count)
    builder = SummaryBuilder(trial.header, row["file"])
    for record, log_time in zip(trial.records, trial.log_times_ns):
        builder.add(record, log_time)
    from_file = builder.summary("complete" if trial.complete else "incomplete", row["file_sha256"]).model_dump()
    for name, found in from_file.items():
        if name not in SUMMARY_FIELDS_NOT_FROM_FILE:
            report.check(f"index.{name}", row[name], found)
    if row["status"] != "missing":
        report.check("index.status", row["status"], from_file["status"])

    manifest_file = signing.manifest_path(store, trial_id)
    if manifest_file.is_file():
        document = json.loads(manifest_file.read_text())
        expected = signing.manifest_for(summary_from_row(row), trial.chain_head)
        expected["file_sha256"] = file_sha256(path)
        for name, found in expected.items():
            report.check(f"manifest.{name}", document["manifest"].get(name), found)
        valid, trusted, detail = signing.check_signature(document)
        report.checked.append("signature")
        report.signature = ("valid" if trusted else "valid (untrusted signer)") if valid else "invalid"
        if not valid:
            report.differ("signature", "valid", detail)
    elif os.environ.get(signing.SIGNING_KEY_ENV):
        report.differ("signature", "manifest signed with the configured key", "no manifest")
    return report
