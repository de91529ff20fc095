"""The report of a trial's verification: each check made and each difference found.

The checks themselves (file, ledger, index rows, signature) are in :mod:`sufia.store.verification`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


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
