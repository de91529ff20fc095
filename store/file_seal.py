"""The seal of a trial file: its message hash chain extended over everything else the file holds.

sha256-chain-v1 (files of sufia 0.1.0) chains only the messages, so an attachment (the scene and
prompt template counterfactual replay re-uses) could be edited unseen. sha256-chain-v2 seals:

    seal = sha256(b"sufia-seal-v2\\0" || trial_id || b"\\0" || message head (32 bytes)
                  || message_count as 8 bytes big-endian
                  || for each attachment in file order: name || b"\\0" || media_type || b"\\0" || sha256(data))

and the file's integrity metadata (``sufia.integrity``) carries the seal as ``chain_head``, the
message head as ``message_chain_head`` and each attachment's sha256. The trial id is inside the
seal, so a file renamed to another trial's id no longer matches; bytes after the MCAP footer are
outside every record and are flagged by the reader (TrialFile.trailing_bytes).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

CHAIN_V1 = "sha256-chain-v1"
CHAIN_V2 = "sha256-chain-v2"
INTEGRITY_KEYS = {"algorithm", "chain_head", "message_chain_head", "message_count", "trial_id", "attachments"}


@dataclass(frozen=True)
class AttachmentDigest:
    name: str
    media_type: str
    sha256: str


def attachment_digest(name: str, media_type: str, data: bytes) -> AttachmentDigest:
    return AttachmentDigest(name, media_type, hashlib.sha256(data).hexdigest())


def seal(trial_id: str, message_head: str, message_count: int, attachments: list[AttachmentDigest]) -> str:
    digest = hashlib.sha256(b"sufia-seal-v2\0")
    digest.update(trial_id.encode() + b"\0")
    digest.update(bytes.fromhex(message_head))
    digest.update(int(message_count).to_bytes(8, "big"))
    for item in attachments:
        digest.update(item.name.encode() + b"\0" + item.media_type.encode() + b"\0" + bytes.fromhex(item.sha256))
    return digest.hexdigest()
