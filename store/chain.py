"""Tamper evidence: the hash chain over every message of a trial file, in the order written.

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
