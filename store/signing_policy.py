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
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from sufia.store.ledger import LedgerState, canonical

HEAD_FILE = "ledger.head.json"


def key_fingerprint(public_pem: str) -> str:
    return "sha256:" + hashlib.sha256(public_pem.strip().encode()).hexdigest()[:16]


def policy_entry(public_keys: list[str], reason: str) -> dict[str, Any]:
    return {"kind": "signing-policy", "signed": True, "public_keys": sorted({k.strip() for k in public_keys}),
            "reason": reason}


def _authorization_valid(entry: dict[str, Any], keys: set[str]) -> bool:
    """A policy entry after the first must be signed by a key already in force."""
    auth = entry.get("authorization") or {}
    signer = str(auth.get("public_key", "")).strip()
    if signer not in keys:
        return False
    try:
        public = serialization.load_pem_public_key(signer.encode())
        assert isinstance(public, Ed25519PublicKey)
        public.verify(base64.b64decode(auth["signature"]), canonical(_policy_content(entry)))
    except (ValueError, KeyError, TypeError, AssertionError, InvalidSignature):
        return False
    return True


def _policy_content(entry: dict[str, Any]) -> dict[str, Any]:
    return {k: entry.get(k) for k in ("kind", "signed", "public_keys", "reason")}


def _walk_policies(ledger: LedgerState, seq: int | None) -> tuple[set[str], list[str]]:
    keys: set[str] = set()
    problems = []
    for entry in ledger.policies():
        if seq is not None and entry.get("seq", 0) >= seq:
            break
        new = {str(k).strip() for k in entry.get("public_keys", [])}
        if not keys or _authorization_valid(entry, keys):
            keys |= new
        else:
            problems.append(f"ledger entry {entry.get('seq')}: signing-policy change not signed by a key already in force")
    return keys, problems


def keys_in_force(ledger: LedgerState, seq: int | None = None) -> list[str]:
    """The public keys of the policy in force before ledger entry ``seq`` (all policies when None)."""
    return sorted(_walk_policies(ledger, seq)[0])


def policy_problems(ledger: LedgerState) -> list[str]:
    return _walk_policies(ledger, None)[1]


def load_public_pem(path: Path) -> str:
    """The PEM public key in a file holding a public or a private Ed25519 key."""
    from sufia.store.errors import StoreError
    from sufia.store.signing import public_pem

    data = Path(path).read_bytes()
    try:
        key = serialization.load_pem_public_key(data)
    except ValueError:
        try:
            key = serialization.load_pem_private_key(data, password=None).public_key()
        except (ValueError, TypeError) as exc:
            raise StoreError(f"{path} holds no PEM Ed25519 key: {exc}") from None
    if not isinstance(key, Ed25519PublicKey):
        raise StoreError(f"{path} is not an Ed25519 key")
    return public_pem(key)


def authorized_policy(ledger: LedgerState, new_key: str, signer: Ed25519PrivateKey | None) -> dict[str, Any]:
    """A policy entry adding ``new_key``; after the first policy it must be signed by a key in force."""
    from sufia.errors import UsageError
    from sufia.store.signing import SIGNING_KEY_ENV, public_pem

    keys = set(keys_in_force(ledger))
    if signer is None:
        raise UsageError(f"set {SIGNING_KEY_ENV} to a signing key: the ledger head is signed with it after the change")
    if not keys:  # the store becomes signed: by the new key and the one signing the head
        return policy_entry([new_key, public_pem(signer.public_key())], "sufia store ledger trust")
    if public_pem(signer.public_key()).strip() not in keys:
        raise UsageError(f"the store already has a signing policy: set {SIGNING_KEY_ENV} to one of its keys "
                         f"({', '.join(map(key_fingerprint, sorted(keys)))}) to add another")
    entry = policy_entry(sorted(keys | {new_key.strip()}), "sufia store ledger trust")
    entry["authorization"] = {"public_key": public_pem(signer.public_key()),
                              "signature": base64.b64encode(signer.sign(canonical(_policy_content(entry)))).decode()}
    return entry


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
        return "unsigned", policy_problems(ledger) + (
            [f"ledger head is not signed ({HEAD_FILE} missing) though the store's signing policy requires it"] if keys else [])
    try:
        document = json.loads(path.read_text())
        public = serialization.load_pem_public_key(document["public_key"].encode())
        assert isinstance(public, Ed25519PublicKey)
        public.verify(base64.b64decode(document["signature"]), canonical({"seq": document["seq"], "head": document["head"]}))
    except (OSError, ValueError, KeyError, AssertionError, InvalidSignature) as exc:
        return "invalid", [f"ledger head signature in {path} does not verify ({type(exc).__name__})"]
    problems = policy_problems(ledger)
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
