"""verify_trial re-derives what the index, the file's metadata and the signed manifest claim."""

from __future__ import annotations

import json
import sqlite3

import pytest
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from mcap.reader import make_reader
from mcap.writer import Writer

from sufia.store.signing import SIGNING_KEY_ENV, manifest_path
from sufia.store.store import Store
from sufia.store.synthetic import StreamConfig, record_trial
from sufia.store.verification import verify_trial

SMALL = StreamConfig(duration_s=0.5, frame_rate_hz=2.0, resolution=64)


@pytest.fixture()
def store(tmp_path):
    with Store.open(tmp_path / "store", create=True) as s:
        yield s


def whats(report):
    return {d.what for d in report.differences}


def rewrite_with_changed_printed_text(path):
    """A valid MCAP file with one API result's printed text altered, everything else copied."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = list(reader.iter_messages(log_time_order=False))
        attachments = list(reader.iter_attachments())
        metadata = list(reader.iter_metadata())
    out = path.with_suffix(".tmp")
    with open(out, "wb") as f:
        writer = Writer(f)
        writer.start(profile="sufia", library="sufia-store/1")
        for a in attachments:
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        ids = {}
        changed = False
        for schema, channel, message in messages:
            if channel.id not in ids:
                schema_id = writer.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, schema_id, channel.metadata)
            data = message.data
            if channel.topic == "/sufia/api/result" and not changed:
                document = json.loads(data)
                document["printed"] = "needle 0: position [0.5, 0.5, 0.0]"
                data, changed = json.dumps(document).encode(), True
            writer.add_message(ids[channel.id], message.log_time, data, message.publish_time, message.sequence)
        for m in metadata:
            writer.add_metadata(m.name, m.metadata)
        writer.finish()
    assert changed and summary is not None
    out.replace(path)


def test_untouched_trial_verifies(store):
    _summary, _ = record_trial(store, "clean", SMALL)
    report = verify_trial(store, "clean")
    assert report.ok, report.as_dict()
    assert {"file_sha256", "chain_head", "index.outcome", "index.planning_steps"} <= set(report.checked)
    assert report.signature == "absent"


def test_rewritten_file_is_caught_by_sha_and_chain(store):
    summary, _ = record_trial(store, "rewritten", SMALL)
    rewrite_with_changed_printed_text(store.path / summary.file)
    report = verify_trial(store, "rewritten")
    assert not report.ok
    assert {"file_sha256", "chain_head", "index.chain_head"} <= whats(report)
    chain = next(d for d in report.differences if d.what == "chain_head")
    assert chain.recorded == store.index_row("rewritten")["chain_head"] != chain.found


def test_edited_index_row_is_named_field_by_field(store):
    record_trial(store, "edited", SMALL, success=False)
    with sqlite3.connect(store.path / "index.sqlite") as db:
        db.execute("UPDATE trials SET outcome='success', success=1, llm_calls=9 WHERE id='edited'")
    report = verify_trial(store, "edited")
    assert whats(report) == {"index.outcome", "index.success", "index.llm_calls"}
    outcome = next(d for d in report.differences if d.what == "index.outcome")
    assert (outcome.recorded, outcome.found) == ("success", "failure")


def test_missing_file_is_reported(store):
    summary, _ = record_trial(store, "gone", SMALL)
    (store.path / summary.file).unlink()
    report = verify_trial(store, "gone")
    assert not report.ok and whats(report) == {"file"}


def test_signed_manifest_verifies_and_catches_tampering(store, tmp_path, monkeypatch):
    key = Ed25519PrivateKey.generate()
    key_file = tmp_path / "signing.pem"
    key_file.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
    monkeypatch.setenv(SIGNING_KEY_ENV, str(key_file))
    record_trial(store, "signed", SMALL)
    assert manifest_path(store, "signed").is_file()
    report = verify_trial(store, "signed")
    assert report.ok and report.signature == "valid"

    with sqlite3.connect(store.path / "index.sqlite") as db:
        db.execute("UPDATE trials SET reason='fine' WHERE id='signed'")
    assert whats(verify_trial(store, "signed")) == {"index.reason", "manifest.index_row_sha256"}
    with sqlite3.connect(store.path / "index.sqlite") as db:
        db.execute("UPDATE trials SET reason='needle lifted 25 mm' WHERE id='signed'")

    document = json.loads(manifest_path(store, "signed").read_text())
    document["manifest"]["file_sha256"] = "0" * 64
    manifest_path(store, "signed").write_text(json.dumps(document))
    report = verify_trial(store, "signed")
    assert report.signature == "invalid" and {"signature", "manifest.file_sha256"} <= whats(report)

    monkeypatch.delenv(SIGNING_KEY_ENV)
    record_trial(store, "unsigned", SMALL)
    monkeypatch.setenv(SIGNING_KEY_ENV, str(key_file))
    assert "signature" in whats(verify_trial(store, "unsigned"))  # a key is configured but the trial has no manifest


def test_signer_is_trusted_by_the_store_policy_not_the_environment(store, tmp_path, monkeypatch):
    key_file = tmp_path / "k.pem"
    key_file.write_bytes(Ed25519PrivateKey.generate().private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))
    monkeypatch.setenv(SIGNING_KEY_ENV, str(key_file))
    record_trial(store, "s", SMALL)
    monkeypatch.delenv(SIGNING_KEY_ENV)
    report = verify_trial(store, "s")  # the first signed trial recorded the key in the ledger's signing policy
    assert report.ok and report.signature == "valid", report.as_dict()
    assert [e["kind"] for e in store.ledger.read().entries] == ["signing-policy", "trial"]
