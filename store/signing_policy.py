"""A store's signing policy, kept in its ledger, and the signed ledger head.

Once the ledger holds a ``signing-policy`` entry (written by the first trial finished with
SUFIA_SIGNING_KEY set, or by ``sufia store ledger trust KEY``), every trial entered after it must
have a manifest signed by one of the policy's public keys, and ``<store>/ledger.head.json`` must
carry a signature of the current ledger head by one of them. What the verifying environment says
(SUFIA_SIGNING_KEY set or not) no longer matters: a stripped manifest or a foreign signer fails.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
from pathlib import Path
from typing import Any, Callable

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from sufia.store.ledger import LedgerState, canonical

HEAD_FILE = "ledger.head.json"


def key_fingerprint(public_pem: str) -> str:
    return "sha256:" + hashlib.sha256(public_pem.strip().encode()).hexdigest()[:16]


def policy_entry(public_keys: list[str], reason: str) -> dict[str, Any]:
    return {"kind": "signing-policy", "signed": True, "public_keys": sorted(set(public_keys)), "reason": reason}


def keys_in_force(ledger: LedgerState, seq: int | None = None) -> list[str]:
    """The public keys of the policy in force before ledger entry ``seq`` (all policies when None)."""
    keys: set[str] = set()
    for entry in ledger.policies():
        if seq is None or entry.get("seq", 0) < seq:
            keys.update(entry.get("public_keys", []))
    return sorted(keys)


def head_document(entry: dict[str, Any], key: Ed25519PrivateKey) -> dict[str, Any]:
    from sufia.store.signing import public_pem

    signed = {"seq": entry["seq"], "head": entry["entry_sha256"]}
    return {**signed, "algorithm": "ed25519", "public_key": public_pem(key.public_key()),
            "signature": base64.b64encode(key.sign(canonical(signed))).decode()}


def head_signer(store_path: Path, key: Ed25519PrivateKey) -> Callable[[dict[str, Any]], None]:
    """A ledger after_append hook that writes the signed head atomically (under the ledger's lock)."""
    path = Path(store_path) / HEAD_FILE

    def write(entry: dict[str, Any]) -> None:
        tmp = path.with_name(f".{HEAD_FILE}.{os.getpid()}")
        tmp.write_text(json.dumps(head_document(entry, key), indent=2, sort_keys=True) + "\n")
        os.replace(tmp, path)

    return write


def check_head(store_path: Path, ledger: LedgerState) -> tuple[str, list[str]]:
    """(what the head signature says, problems). Problems only under a signing policy or with a bad signature."""
    keys = keys_in_force(ledger)
    path = Path(store_path) / HEAD_FILE
    if not path.is_file():
        return "unsigned", ([f"ledger head is not signed ({HEAD_FILE} missing) though the store's signing policy requires it"]
                            if keys else [])
    try:
        document = json.loads(path.read_text())
        public = serialization.load_pem_public_key(document["public_key"].encode())
        assert isinstance(public, Ed25519PublicKey)
        public.verify(base64.b64decode(document["signature"]), canonical({"seq": document["seq"], "head": document["head"]}))
    except (OSError, ValueError, KeyError, AssertionError, InvalidSignature) as exc:
        return "invalid", [f"ledger head signature in {path} does not verify ({type(exc).__name__})"]
    problems = []
    signer = key_fingerprint(document["public_key"])
    if keys and document["public_key"].strip() not in {k.strip() for k in keys}:
        problems.append(f"ledger head signed by {signer}, which is not a key of the store's signing policy")
    seq = document["seq"]
    if seq >= len(ledger.entries) or ledger.entries[seq].get("entry_sha256") != document["head"]:
        problems.append(f"signed ledger head (entry {seq}, {document['head'][:16]}) is not an entry of the ledger: "
                        "the ledger was rewritten or cut")
    elif keys and seq != len(ledger.entries) - 1:
        problems.append(f"{len(ledger.entries) - 1 - seq} ledger entries after the signed head (entry {seq}) are unsigned")
    return f"signed by {signer} at entry {seq}", problems
