"""`audit verify`: every trial file against the ledger, its own seal and its name; every index row re-derived.

A trial is verified from three sources that must agree: the file (its bytes, its hash chain and
seal, its name), the ledger entry written when it finished (file sha256, seal, attachments), and
the index row with its child rows (re-derived field by field from the file's records). The store
walk goes both ways: files without a row, rows without a file, ledger entries without either.
Each disagreement is an IntegrityDifference (what / recorded / found).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from sufia.errors import UsageError
from sufia.store.errors import CorruptTrialFile, TrialNotFound
from sufia.store.file_seal import CHAIN_V1, INTEGRITY_KEYS
from sufia.store.integrity import IntegrityReport
from sufia.store.ledger import LedgerState
from sufia.store.ros_channels import CLOCK_METADATA, clock_metadata, epoch_ns
from sufia.store.signing_policy import check_head, key_fingerprint, keys_in_force

if TYPE_CHECKING:
    from sufia.store.reader import TrialFile
    from sufia.store.store import Store

SUMMARY_FIELDS_NOT_FROM_FILE = {"status", "file_sha256"}
EXTRA_COLUMNS = ("template_name", "instruction", "header", "checker")
MAX_PATHS_PER_FIELD = 5
LEGACY = "legacy: not in a ledger"


@dataclass
class TrialVerification(IntegrityReport):
    ledger: str = "absent"
    """'entry N', 'legacy: not in a ledger' (a sha256-chain-v1 file of sufia 0.1.0), or 'absent'."""

    def as_dict(self) -> dict[str, Any]:
        return {**super().as_dict(), "ledger": self.ledger}


@dataclass
class StoreVerification:
    ledger: dict[str, Any]
    trials: dict[str, TrialVerification] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.ledger["ok"] and all(t.ok for t in self.trials.values())

    def as_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "ledger": self.ledger, "trials": {k: v.as_dict() for k, v in self.trials.items()}}


def ledger_status(store: Store, ledger: LedgerState) -> dict[str, Any]:
    """The ledger checked against itself, and its head signature against the signing policy."""
    status = ledger.summary()
    status["signature"], problems = check_head(store.path, ledger)
    status["signing_policy"] = [key_fingerprint(k) for k in keys_in_force(ledger)]
    status["problems"] = status["problems"] + problems
    status["ok"] = not status["problems"]
    return status


def verify_store(store: Store, trial_ids: list[str] | None = None) -> StoreVerification:
    """Verify the ledger and the given trials, or (None) every trial any of files, rows and ledger names."""
    ledger = store.ledger.read()
    result = StoreVerification(ledger_status(store, ledger))
    if trial_ids is None:
        on_disk = {p.stem for p in store.trials_dir.glob("*.mcap")}
        rows = {row["id"] for row in store.index.trial_rows()}
        trial_ids = sorted(on_disk | rows | set(ledger.trials()))
    for trial_id in trial_ids:
        try:
            result.trials[trial_id] = verify_trial(store, trial_id, ledger)
        except TrialNotFound:
            raise  # an id nothing knows is bad input (exit 2), not a failed check
        except UsageError as exc:  # a file named so that it cannot be a trial id
            report = TrialVerification(trial_id, f"trials/{trial_id}.mcap")
            report.differ("file_name", "a valid trial id", str(exc))
            result.trials[trial_id] = report
    return result


def verify_trial(store: Store, trial_id: str, ledger: LedgerState | None = None) -> TrialVerification:
    """Re-derive everything the ledger, the index and the file's metadata claim about one trial."""
    from sufia.store.reader import read_trial_file
    from sufia.store.recorder import file_sha256

    ledger = ledger if ledger is not None else store.ledger.read()
    entry = ledger.trials().get(trial_id)
    row = store.index.trial_row(trial_id)
    path = store.trial_file(trial_id)
    relative = str(path.relative_to(store.path))
    if row is None and entry is None and not path.is_file():
        raise TrialNotFound(trial_id, store.path)
    report = TrialVerification(trial_id, relative)
    if entry is not None:
        report.ledger = f"entry {entry['seq']}"
    if row is None:
        report.differ("index", "a row for the trial", "no row (removed from the index)")
    elif row["file"] != relative:
        report.differ("index.file", row["file"], relative)
    if not path.is_file():
        report.differ("file", "present", "missing")
        return report
    sha = file_sha256(path)
    if row is not None and row["file_sha256"] is not None:
        report.check("file_sha256", row["file_sha256"], sha)
    if entry is not None:
        report.check("ledger.file_sha256", entry.get("file_sha256"), sha)
    try:
        trial = read_trial_file(path)
    except CorruptTrialFile as exc:
        report.differ("file", "readable", exc.reason)
        return report
    _check_file(report, trial, trial_id)
    _check_ledger(report, trial, entry)
    if row is not None:
        _check_row(store, report, trial, row)
    _check_signature(store, report, trial, row, entry, ledger, sha)
    return report


def _check_file(report: TrialVerification, trial: TrialFile, trial_id: str) -> None:
    report.check("file_name", trial.header.trial_id, trial_id)
    if trial.trailing_bytes:
        report.differ("file", "ends at the MCAP footer", f"{trial.trailing_bytes} bytes after the MCAP footer")
    if not trial.complete:
        report.differ("file", "complete", trial.problem)
        return
    from sufia.store.reader import INTEGRITY_METADATA, REPAIR_METADATA

    written = trial.metadata.get(INTEGRITY_METADATA, {})
    report.check("chain_head", written.get("chain_head"), trial.chain_head)
    report.check("message_count", int(written.get("message_count", -1)), trial.message_count)
    # The clock record is derived from the chained header, so it is checked by re-deriving it.
    extra_metadata = sorted(set(trial.metadata) - {INTEGRITY_METADATA, CLOCK_METADATA, REPAIR_METADATA})
    if extra_metadata:
        report.differ("metadata", "only sufia.integrity and sufia.clock", extra_metadata)
    if CLOCK_METADATA in trial.metadata:
        report.check("metadata.sufia.clock", trial.metadata[CLOCK_METADATA], clock_metadata(epoch_ns(trial.header)))
    if trial.chain_algorithm == CHAIN_V1:
        return
    report.check("metadata.trial_id", written.get("trial_id"), trial.header.trial_id)
    report.check("metadata.message_chain_head", written.get("message_chain_head"), trial.message_chain_head)
    unknown = sorted(set(written) - INTEGRITY_KEYS)
    if unknown:
        report.differ("metadata.sufia.integrity", sorted(INTEGRITY_KEYS), sorted(written))
    try:
        recorded = json.loads(written.get("attachments", "null"))
    except ValueError:
        recorded = written.get("attachments")
    report.check("metadata.attachments", recorded, {a.name: a.sha256 for a in trial.attachment_digests})


def _check_ledger(report: TrialVerification, trial: TrialFile, entry: dict[str, Any] | None) -> None:
    if entry is None:
        if trial.chain_algorithm == CHAIN_V1:
            report.ledger = LEGACY  # recorded before stores had ledgers: only its own chain vouches for it
        elif trial.complete:
            report.differ("ledger", "an entry for the trial", "none: no recorder of this store entered this file")
        return
    report.check("ledger.chain_head", entry.get("chain_head"), trial.chain_head)
    report.check("ledger.message_count", entry.get("message_count"), trial.message_count)
    report.check("ledger.attachments", entry.get("attachments"), {a.name: a.sha256 for a in trial.attachment_digests})


def _check_row(store: Store, report: TrialVerification, trial: TrialFile, row: dict[str, Any]) -> None:
    from sufia.store.summarize import SummaryBuilder

    builder = SummaryBuilder(trial.header, row["file"])
    for record, log_time in zip(trial.records, trial.log_times_ns):
        builder.add(record, log_time)
    status = trial.status
    from_file = builder.summary(status, row["file_sha256"]).model_dump()
    for name, found in from_file.items():
        if name not in SUMMARY_FIELDS_NOT_FROM_FILE:
            report.check(f"index.{name}", row[name], found)
    if row["status"] != "missing":
        report.check("index.status", row["status"], status)
    report.check("index.chain_head", row["chain_head"], trial.chain_head)
    report.check("index.message_count", row["message_count"], trial.message_count)
    extra = builder.extra_columns()
    for name in EXTRA_COLUMNS:
        _compare_nested(report, f"index.{name}", row[name], extra[name])
    if row["status"] == "incomplete" and row["chain_head"] is None:
        return  # the row a running recorder wrote at the start: no child rows yet
    indexed = store.index.child_rows(trial.trial_id)
    for table, derived in zip(("llm_calls", "api_calls", "events"), builder.child_rows()):
        rows = [{k: v for k, v in r.items() if k != "trial_id"} for r in indexed[table]]
        report.checked.append(f"index.{table}")
        if len(rows) != len(derived):
            report.differ(f"index.{table}", f"{len(rows)} rows", f"{len(derived)} rows")
        for i, (stored, expected) in enumerate(zip(rows, derived)):
            for key in sorted(set(stored) | set(expected)):
                if stored.get(key) != expected.get(key):
                    report.differ(f"index.{table}[{i}].{key}", stored.get(key), expected.get(key))


def _compare_nested(report: TrialVerification, what: str, recorded: Any, found: Any) -> None:
    """Name the differing paths inside a JSON column (index.header.seed), not just the column."""
    report.checked.append(what)
    differences: list[tuple[str, Any, Any]] = []
    _walk(what, recorded, found, differences)
    for path, a, b in differences[:MAX_PATHS_PER_FIELD]:
        report.differ(path, a, b)


def _walk(path: str, a: Any, b: Any, out: list[tuple[str, Any, Any]]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b), key=str):
            _walk(f"{path}.{key}", a.get(key), b.get(key), out)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            _walk(f"{path}[{i}]", x, y, out)
    elif a != b or (type(a) is not type(b) and not (isinstance(a, (int, float)) and isinstance(b, (int, float)))):
        out.append((path, a, b))


def _check_signature(store: Store, report: TrialVerification, trial: TrialFile, row: dict[str, Any] | None,
                     entry: dict[str, Any] | None, ledger: LedgerState, sha: str) -> None:
    """Under the store's signing policy (trials entered after it): manifest and a policy signer required."""
    import os

    from sufia.store import signing
    from sufia.store.index import summary_from_row

    policy_keys = keys_in_force(ledger, entry["seq"]) if entry is not None else []
    manifest_file = signing.manifest_path(store, trial.trial_id)
    if not manifest_file.is_file():
        if policy_keys:
            report.differ("signature", "a manifest signed by a key of the store's signing policy", "no manifest")
        elif os.environ.get(signing.SIGNING_KEY_ENV):
            report.differ("signature", "manifest signed with the configured key", "no manifest")
        return
    try:
        document = json.loads(manifest_file.read_text())
        manifest = document["manifest"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        report.differ("signature", "a readable manifest", f"{manifest_file.name}: {exc}")
        return
    if row is not None:
        expected = signing.manifest_for(summary_from_row(row), trial.chain_head)
        expected["file_sha256"] = sha
        for name, found in expected.items():
            report.check(f"manifest.{name}", manifest.get(name), found)
    report.checked.append("signature")
    if policy_keys:
        valid, detail = _signature_valid(document)
        signer = document.get("public_key", "").strip()
        if not valid:
            report.signature = "invalid"
            report.differ("signature", "valid", detail)
        elif signer not in {k.strip() for k in policy_keys}:
            report.signature = "valid (unknown signer)"
            report.differ("signature", f"by a key of the store's signing policy ({', '.join(map(key_fingerprint, policy_keys))})",
                          f"signed by an unknown key {key_fingerprint(signer)}")
        else:
            report.signature = "valid"  # by a key of the store's signing policy
        return
    valid, trusted, detail = signing.check_signature(document)
    report.signature = ("valid" if trusted else "valid (untrusted signer)") if valid else "invalid"
    if not valid:
        report.differ("signature", "valid", detail)


def _signature_valid(document: dict[str, Any]) -> tuple[bool, str]:
    import base64

    from cryptography.exceptions import InvalidSignature
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

    from sufia.store.summarize import canonical_json

    try:
        public = serialization.load_pem_public_key(document["public_key"].encode())
        if not isinstance(public, Ed25519PublicKey):
            raise TypeError("not an Ed25519 key")
        public.verify(base64.b64decode(document["signature"]), canonical_json(document["manifest"]).encode())
    except (KeyError, ValueError, TypeError, InvalidSignature) as exc:
        return False, f"signature does not verify against the manifest's key ({type(exc).__name__})"
    return True, "signature valid"
