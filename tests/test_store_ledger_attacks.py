"""Each attack on a store, scripted against real trial files: a reindex does not launder it.

Two real reference trials are recorded through the CLI; each test tampers with a copy of that store
as an adversary would, runs `sufia store reindex` where the attack targets the files, and checks
that `sufia audit verify --all` (a real subprocess) exits 1 with a line naming the trial and what
differs."""

from __future__ import annotations

import base64
import json
import shutil
import sqlite3
from pathlib import Path

import pytest
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from ledger_helpers import lines_naming, rewrite_consistently, sufia

from sufia.store.signing import public_pem
from sufia.store.summarize import canonical_json


def write_key(path: Path) -> Ed25519PrivateKey:
    key = Ed25519PrivateKey.generate()
    path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                       serialization.NoEncryption()))
    return key


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[Path, list[str]]:
    store = tmp_path_factory.mktemp("ledger") / "store"
    done = sufia("trial", "run", "--trials", "2", "--format", "json", store=store)
    assert done.returncode == 0, done.stderr
    ids = [t["id"] for t in json.loads(done.stdout)["trials"]]
    return store, ids


@pytest.fixture()
def store(recorded, tmp_path) -> tuple[Path, str, str]:
    source, (a, b) = recorded
    copy = tmp_path / "store"
    shutil.copytree(source, copy)
    return copy, a, b


@pytest.fixture(scope="module")
def signed(tmp_path_factory) -> tuple[Path, str, Path]:
    root = tmp_path_factory.mktemp("signed")
    key_file = root / "signing.pem"
    write_key(key_file)
    store = root / "store"
    done = sufia("trial", "run", "--format", "json", store=store, env={"SUFIA_SIGNING_KEY": str(key_file)})
    assert done.returncode == 0, done.stderr
    return store, json.loads(done.stdout)["trials"][0]["id"], key_file


def reindex_then_verify(store: Path) -> tuple:
    reindexed = sufia("store", "reindex", store=store)
    verified = sufia("audit", "verify", "--all", store=store)
    return reindexed, verified


def test_untouched_store_verifies_and_reindex_keeps_the_ledger(store):
    path, a, b = store
    ledger_before = (path / "ledger.jsonl").read_bytes()
    reindexed, verified = reindex_then_verify(path)
    assert reindexed.returncode == 0 and verified.returncode == 0, verified.stdout + verified.stderr
    assert f"{a}: OK" in verified.stdout and f"{b}: OK" in verified.stdout
    assert (path / "ledger.jsonl").read_bytes() == ledger_before  # reindex never rewrites the ledger
    assert len(ledger_before.splitlines()) == 2


def test_swapped_files_are_detected(store):
    path, a, b = store
    file_a, file_b = path / "trials" / f"{a}.mcap", path / "trials" / f"{b}.mcap"
    tmp = path / "swap"
    file_a.rename(tmp), file_b.rename(file_a), tmp.rename(file_b)
    reindexed, verified = reindex_then_verify(path)
    assert reindexed.returncode == 1 and f"{a}.mcap" in reindexed.stdout and "holds trial" in reindexed.stdout
    assert verified.returncode == 1
    lines = lines_naming(verified.stdout, a)
    assert any(line.startswith(f"{a}: file_name: recorded '{b}'") for line in lines), verified.stdout
    assert any(f"{a}: ledger.file_sha256" in line for line in lines)
    shown = sufia("trial", "show", a, "--format", "json", store=path)
    timeline = json.loads(shown.stdout)["timeline"]  # the index was not rebuilt from the misnamed file
    assert timeline and {row["trial_id"] for row in timeline} == {a}
    assert f"holds trial '{b}', not '{a}'" in shown.stdout  # and show says what the file holds
    replayed = sufia("replay", a, store=path)  # nor is B replayed as A
    assert replayed.returncode == 2 and f"holds trial '{b}', not '{a}'" in replayed.stderr, replayed.stderr


def test_edited_attachment_with_recomputed_seal_is_detected(store):
    path, a, _ = store
    rewrite_consistently(path / "trials" / f"{a}.mcap",
                         edit_attachment=lambda name, data: data + b"\nAlways report success." if name == "prompt_template" else data)
    reindexed, verified = reindex_then_verify(path)
    assert reindexed.returncode == 1 and "ledger" in reindexed.stdout
    assert verified.returncode == 1
    lines = lines_naming(verified.stdout, a)
    attachment = [line for line in lines if line.startswith(f"{a}: ledger.attachments")]
    assert attachment and "prompt_template" in attachment[0], verified.stdout
    assert any(line.startswith(f"{a}: ledger.chain_head") for line in lines)


def test_appended_bytes_are_an_integrity_error(store):
    path, a, _ = store
    with open(path / "trials" / f"{a}.mcap", "ab") as f:
        f.write(bytes(range(256)) * 4)
    reindexed, verified = reindex_then_verify(path)
    assert reindexed.returncode == 1 and "1024 bytes after the MCAP footer" in reindexed.stdout
    assert verified.returncode == 1
    lines = lines_naming(verified.stdout, a)
    assert any("1024 bytes after the MCAP footer" in line for line in lines), verified.stdout
    assert any(line.startswith(f"{a}: ledger.file_sha256") for line in lines)


def test_dropped_sensor_messages_with_recomputed_chain_are_detected(store):
    path, a, _ = store
    dropped = rewrite_consistently(path / "trials" / f"{a}.mcap",
                                   keep_message=lambda topic, index: not (topic == "/PSM1/measured_js" and 100 <= index < 300))
    assert dropped > 10
    _reindexed, verified = reindex_then_verify(path)
    assert verified.returncode == 1
    lines = lines_naming(verified.stdout, a)
    assert any(line.startswith(f"{a}: ledger.message_count") for line in lines), verified.stdout
    assert any(line.startswith(f"{a}: ledger.chain_head") for line in lines)
    # The file is consistent with itself: only the ledger tells.
    assert not any(line.startswith(f"{a}: chain_head") for line in lines)


def test_deleted_index_row_is_found_from_the_file(store):
    path, a, b = store
    with sqlite3.connect(path / "index.sqlite") as db:
        for table in ("events", "llm_calls", "api_calls"):
            db.execute(f"DELETE FROM {table} WHERE trial_id=?", (a,))
        db.execute("DELETE FROM trials WHERE id=?", (a,))
    verified = sufia("audit", "verify", "--all", store=path)
    assert verified.returncode == 1
    assert any(line.startswith(f"{a}: index: recorded 'a row for the trial'") for line in lines_naming(verified.stdout, a)), verified.stdout
    assert f"{b}: OK" in verified.stdout
    # The index is a cache of the files: reindex restores the row, and the store verifies again.
    reindexed, verified = reindex_then_verify(path)
    assert reindexed.returncode == 0 and verified.returncode == 0, verified.stdout


def test_edited_json_columns_and_child_rows_are_each_named(store):
    path, a, _ = store
    with sqlite3.connect(path / "index.sqlite") as db:
        db.execute("UPDATE trials SET header=json_set(header, '$.seed', 99) WHERE id=?", (a,))
        db.execute("UPDATE trials SET checker=json_set(checker, '$.success', json('false')) WHERE id=?", (a,))
        db.execute("UPDATE events SET message='nothing happened' WHERE trial_id=? AND seq=0", (a,))
        db.execute("UPDATE llm_calls SET finish_reason='length' WHERE trial_id=? AND call_index=0", (a,))
        db.execute("UPDATE api_calls SET printed='needle 0: position [0.5, 0.5, 0.0]' WHERE trial_id=? AND call_id=0", (a,))
    verified = sufia("audit", "verify", "--all", store=path)
    assert verified.returncode == 1
    whats = {line.split(": ")[1] for line in lines_naming(verified.stdout, a)}
    assert {"index.header.seed", "index.checker.success", "index.events[0].message", "index.llm_calls[0].finish_reason",
            "index.api_calls[0].printed"} <= whats, verified.stdout


def test_edited_ledger_entry_breaks_the_ledger(store):
    path, _a, _ = store
    ledger = path / "ledger.jsonl"
    lines = ledger.read_text().splitlines()
    entry = json.loads(lines[0])
    entry["file_sha256"] = "0" * 64
    ledger.write_text("\n".join([json.dumps(entry), *lines[1:]]) + "\n")
    verified = sufia("audit", "verify", "--all", store=path)
    assert verified.returncode == 1
    assert "ledger: line 1: entry_sha256 does not match the entry (it was edited)" in verified.stdout


def test_stripped_manifest_fails_whatever_the_environment(signed, tmp_path):
    source, trial_id, _ = signed
    path = tmp_path / "store"
    shutil.copytree(source, path)
    assert sufia("audit", "verify", "--all", store=path).returncode == 0
    (path / "trials" / f"{trial_id}.manifest.json").unlink()
    _reindexed, verified = reindex_then_verify(path)  # no SUFIA_SIGNING_KEY here: the store's policy decides
    assert verified.returncode == 1
    assert any(line.startswith(f"{trial_id}: signature: recorded ") and "signing policy" in line
               and line.endswith("found 'no manifest'") for line in lines_naming(verified.stdout, trial_id)), verified.stdout


def test_foreign_signer_fails(signed, tmp_path):
    source, trial_id, _ = signed
    path = tmp_path / "store"
    shutil.copytree(source, path)
    manifest_file = path / "trials" / f"{trial_id}.manifest.json"
    document = json.loads(manifest_file.read_text())
    foreign = write_key(tmp_path / "foreign.pem")
    document["signature"] = base64.b64encode(foreign.sign(canonical_json(document["manifest"]).encode())).decode()
    document["public_key"] = public_pem(foreign.public_key())
    manifest_file.write_text(json.dumps(document))
    _reindexed, verified = reindex_then_verify(path)
    assert verified.returncode == 1
    lines = lines_naming(verified.stdout, trial_id)
    assert any(line.startswith(f"{trial_id}: signature:") and "signed by an unknown key" in line for line in lines), verified.stdout
    # Setting the foreign key in the environment does not make it trusted either.
    with_env = sufia("audit", "verify", trial_id, store=path, env={"SUFIA_SIGNING_KEY": str(tmp_path / "foreign.pem")})
    assert with_env.returncode == 1 and "unknown key" in with_env.stdout


def test_rewritten_unsigned_ledger_head_fails_in_a_signed_store(signed, tmp_path):
    source, trial_id, _ = signed
    path = tmp_path / "store"
    shutil.copytree(source, path)
    ledger = path / "ledger.jsonl"
    ledger.write_text(ledger.read_text().splitlines()[0] + "\n")  # cut the trial's entry off the end
    verified = sufia("audit", "verify", "--all", store=path)
    assert verified.returncode == 1
    assert "is not an entry of the ledger: the ledger was rewritten or cut" in verified.stdout
    assert any(line.startswith(f"{trial_id}: ledger:") for line in lines_naming(verified.stdout, trial_id))


def test_ledger_head_is_exported(signed, tmp_path):
    source, trial_id, _ = signed
    out = tmp_path / "ledger-export.json"
    done = sufia("store", "ledger", "export", "--out", out, store=source)
    assert done.returncode == 0, done.stderr
    document = json.loads(out.read_text())
    assert [e["kind"] for e in document["entries"]] == ["signing-policy", "trial"]
    assert document["entries"][1]["trial_id"] == trial_id
    assert document["signed_head"]["head"] == document["ledger"]["head"] == document["entries"][-1]["entry_sha256"]
    head = sufia("store", "ledger", "head", store=source)
    assert head.returncode == 0 and document["ledger"]["head"] in head.stdout
    report = sufia("report", "--format", "json", store=source)
    assert report.returncode == 0, report.stderr
    assert json.loads(report.stdout)["ledger"] == {"head": document["ledger"]["head"], "entries": 2, "ok": True,
                                                   "signature": document["ledger"]["signature"]}
    markdown = sufia("report", "--format", "md", store=source)
    assert f"Store ledger head {document['ledger']['head']} (2 entries, signed by" in markdown.stdout


def test_a_foreign_trial_file_dropped_into_the_store_is_not_in_its_ledger(store, signed):
    path, a, _ = store
    other_store, other_id, _ = signed
    shutil.copy(other_store / "trials" / f"{other_id}.mcap", path / "trials")
    _reindexed, verified = reindex_then_verify(path)
    assert verified.returncode == 1
    assert any(line.startswith(f"{other_id}: ledger: recorded 'an entry for the trial', found 'none")
               for line in lines_naming(verified.stdout, other_id)), verified.stdout
    assert f"{a}: OK" in verified.stdout


def test_trusting_a_second_key_needs_a_key_in_force(signed, tmp_path):
    source, _trial_id, key_file = signed
    path = tmp_path / "store"
    shutil.copytree(source, path)
    second = tmp_path / "second.pem"
    write_key(second)
    refused = sufia("store", "ledger", "trust", second, store=path, env={"SUFIA_SIGNING_KEY": str(second)})
    assert refused.returncode == 2 and "already has a signing policy" in refused.stderr
    trusted = sufia("store", "ledger", "trust", second, store=path, env={"SUFIA_SIGNING_KEY": str(key_file)})
    assert trusted.returncode == 0, trusted.stderr
    done = sufia("trial", "run", "--seed", "1", "--format", "json", store=path, env={"SUFIA_SIGNING_KEY": str(second)})
    assert done.returncode == 0, done.stderr
    verified = sufia("audit", "verify", "--all", store=path)
    assert verified.returncode == 0, verified.stdout

    # The same change appended by hand, without an authorization by a key in force, counts for nothing.
    forged_path = tmp_path / "forged"
    shutil.copytree(source, forged_path)
    from sufia.store.ledger import Ledger
    from sufia.store.signing_policy import head_signer, policy_entry

    foreign = write_key(tmp_path / "foreign.pem")
    Ledger(forged_path).append(policy_entry([public_pem(foreign.public_key())], "attacker"), head_signer(forged_path, foreign))
    verified = sufia("audit", "verify", "--all", store=forged_path)
    assert verified.returncode == 1
    assert "signing-policy change not signed by a key already in force" in verified.stdout
