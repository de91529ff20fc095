"""Optional Ed25519 signature over a trial's manifest, when SUFIA_SIGNING_KEY names a PEM private key.

The manifest (trial id, file sha256, chain head, canonical hash of the index row) and its signature
go beside the trial file as ``<id>.manifest.json``; verification re-derives every manifest field
and checks the signature against the configured key (or, without one, the key in the manifest,
reported as untrusted).
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from sufia.records.canonical import canonical_json
from sufia.store.errors import StoreError
from sufia.store.summary import TrialSummary

if TYPE_CHECKING:
    from sufia.store.store import Store

SIGNING_KEY_ENV = "SUFIA_SIGNING_KEY"
MANIFEST_VERSION = 1
# status is derived at read time (missing file), not recorded; instruction joined the summary
# later (it is in the hash-chained header) and stays out so that manifests signed before still verify.
ROW_HASH_EXCLUDE = {"status", "instruction"}


def row_hash(summary: TrialSummary) -> str:
    document = summary.model_dump(mode="json", exclude=ROW_HASH_EXCLUDE)
    return hashlib.sha256(canonical_json(document).encode()).hexdigest()


def manifest_for(summary: TrialSummary, chain_head: str | None) -> dict[str, Any]:
    return {"version": MANIFEST_VERSION, "trial_id": summary.id, "file_sha256": summary.file_sha256,
            "chain_head": chain_head, "index_row_sha256": row_hash(summary)}


def manifest_path(store: Store, trial_id: str) -> Path:
    return store.trials_dir / f"{trial_id}.manifest.json"


def load_private_key(path: str | os.PathLike) -> Ed25519PrivateKey:
    try:
        key = serialization.load_pem_private_key(Path(path).read_bytes(), password=None)
    except (OSError, ValueError, TypeError) as exc:
        raise StoreError(f"cannot load signing key {path} ({SIGNING_KEY_ENV}): {exc}") from exc
    if not isinstance(key, Ed25519PrivateKey):
        raise StoreError(f"signing key {path} is not an Ed25519 private key")
    return key


def configured_key() -> Ed25519PrivateKey | None:
    path = os.environ.get(SIGNING_KEY_ENV)
    return load_private_key(path) if path else None


def public_pem(key: Ed25519PublicKey) -> str:
    return key.public_bytes(serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo).decode()


def sign_if_configured(store: Store, summary: TrialSummary, chain_head: str | None) -> Path | None:
    key = configured_key()
    if key is None:
        return None
    manifest = manifest_for(summary, chain_head)
    signature = key.sign(canonical_json(manifest).encode())
    document = {"manifest": manifest, "signature": base64.b64encode(signature).decode(),
                "algorithm": "ed25519", "public_key": public_pem(key.public_key())}
    path = manifest_path(store, summary.id)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(document, indent=2, sort_keys=True))
    os.replace(tmp, path)
    return path


def check_signature(document: dict[str, Any]) -> tuple[bool, bool, str]:
    """(signature valid, signer is the configured key, detail)."""
    configured = configured_key()
    embedded = serialization.load_pem_public_key(document["public_key"].encode())
    if not isinstance(embedded, Ed25519PublicKey):
        return False, False, "the manifest's key is not an Ed25519 key"
    public = configured.public_key() if configured else embedded
    trusted = configured is not None and public_pem(public) == document["public_key"]
    try:
        public.verify(base64.b64decode(document["signature"]), canonical_json(document["manifest"]).encode())
    except InvalidSignature:
        return False, trusted, "signature does not verify against " + ("the configured key" if configured else "the manifest's key")
    return True, trusted, "signature valid" + ("" if trusted else " (signer key not configured here: untrusted)")
