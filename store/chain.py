"""Tamper evidence: the hash chain over every message of a trial file, in the order written.

h_0 = sha256(b"sufia-chain-v1\\0" + trial_id)
h_i = sha256(h_{i-1} || topic || b"\\0" || log_time_ns as 8 bytes big-endian || sha256(data))

The recorder feeds each message it writes; verification re-reads the file in file order and
recomputes the head. Any changed, dropped, added or reordered message changes the head.
"""

from __future__ import annotations

import hashlib

CHAIN_ALGORITHM = "sha256-chain-v1"
_sha256 = hashlib.sha256


class HashChain:
    def __init__(self, trial_id: str):
        self._head = hashlib.sha256(b"sufia-chain-v1\0" + trial_id.encode()).digest()
        self.count = 0
        self._topics: dict[str, bytes] = {}  # topic -> its bytes and the 0 separator

    def update(self, topic: str, log_time_ns: int, data: bytes) -> None:
        prefix = self._topics.get(topic)
        if prefix is None:
            prefix = self._topics[topic] = topic.encode() + b"\0"
        # One sha256 over the concatenation: the same digest as feeding the parts one by one.
        self._head = _sha256(b"".join((self._head, prefix, int(log_time_ns).to_bytes(8, "big"), _sha256(data).digest()))).digest()
        self.count += 1

    def update_many(self, topics: list[str], log_time_ns: int, datas: list[bytes]) -> None:
        """``update(topic, log_time_ns, data)`` for each topic and data in order (one record's messages)."""
        self.update_records(topics, datas, [log_time_ns], [len(datas)])

    def update_records(self, topics: list[str], datas: list[bytes], log_times_ns: list[int], counts: list[int]) -> None:
        """``update_many`` for each record of a run: its ``counts[i]`` messages (of the flat ``topics`` and ``datas``,
        in order) at ``log_times_ns[i]``."""
        prefixes, head, sha256 = self._topics, self._head, _sha256
        at = 0
        for log_time_ns, count in zip(log_times_ns, counts):
            time = int(log_time_ns).to_bytes(8, "big")
            for k in range(at, at + count):
                topic = topics[k]
                prefix = prefixes.get(topic)
                if prefix is None:
                    prefix = prefixes[topic] = topic.encode() + b"\0"
                head = sha256(b"".join((head, prefix, time, sha256(datas[k]).digest()))).digest()
            at += count
        self._head = head
        self.count += at

    @property
    def head(self) -> str:
        return self._head.hex()
