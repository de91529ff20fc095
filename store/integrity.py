"""Tamper evidence: a hash chain over every message of a trial file, in the order written.

h_0 = sha256(b"sufia-chain-v1\\0" + trial_id)
h_i = sha256(h_{i-1} || topic || b"\\0" || log_time_ns as 8 bytes big-endian || sha256(data))

The recorder feeds each message it writes; verification re-reads the file in file order and
recomputes the head. Any changed, dropped, added or reordered message changes the head.
"""

from __future__ import annotations

import hashlib

CHAIN_ALGORITHM = "sha256-chain-v1"


class HashChain:
    def __init__(self, trial_id: str):
        self._head = hashlib.sha256(b"sufia-chain-v1\0" + trial_id.encode()).digest()
        self.count = 0

    def update(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self.update_digest(topic, log_time_ns, hashlib.sha256(data).digest())

    def update_digest(self, topic: str, log_time_ns: int, data_sha256: bytes) -> None:
        """The same step as update(), given sha256(data) computed elsewhere (e.g. beside compression)."""
        digest = hashlib.sha256()
        digest.update(self._head)
        digest.update(topic.encode())
        digest.update(b"\0")
        digest.update(int(log_time_ns).to_bytes(8, "big"))
        digest.update(data_sha256)
        self._head = digest.digest()
        self.count += 1

    @property
    def head(self) -> str:
        return self._head.hex()


# ---------------------------------------------------------------- verification of a stored trial
from dataclasses import dataclass, field  # noqa: E402
from typing import TYPE_CHECKING, Any  # noqa: E402

if TYPE_CHECKING:
    from sufia.store.store import Store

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


def verify_trial(store: "Store", trial_id: str) -> IntegrityReport:
    """Re-derive everything the ledger, the index and the file's metadata claim about a trial (verification.py)."""
    from sufia.store.verification import verify_trial as verify_against_store

    return verify_against_store(store, trial_id)
