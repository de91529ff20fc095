"""What an adversary does to a store, scripted on real files: rewrite an MCAP trial file (editing
attachments or dropping messages) and recompute its hash chain, seal and metadata so that the file
is consistent with itself; and run the CLI as a user does."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from sufia.store.chain import HashChain
from sufia.store.file_seal import CHAIN_V2, attachment_digest, seal


def sufia(*args: str, store: Path, env: dict | None = None, timeout: int = 300) -> subprocess.CompletedProcess:
    environment = {**os.environ, "SUFIA_STORE": str(store), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
                   "COLUMNS": "200"}
    environment.pop("SUFIA_SIGNING_KEY", None)
    environment.update(env or {})
    return subprocess.run([sys.executable, "-m", "sufia.cli", *map(str, args)], capture_output=True, text=True,
                          env=environment, timeout=timeout)


def rewrite_consistently(path: Path, keep_message: Callable[[str, int], bool] = lambda topic, index: True,
                         edit_attachment: Callable[[str, bytes], bytes] = lambda name, data: data) -> int:
    """Rewrite a trial file through mcap, recomputing the chain, seal and sufia.integrity metadata
    exactly as the recorder does, so that the file verifies against itself. Returns messages dropped."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        messages = list(reader.iter_messages(log_time_order=False))
        attachments = list(reader.iter_attachments())
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    integrity = metadata["sufia.integrity"]
    trial_id = integrity["trial_id"]
    chain = HashChain(trial_id)
    digests = []
    out = path.with_suffix(".rewrite")
    dropped = 0
    with open(out, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="sufia", library="sufia-store/1")
        for a in attachments:
            data = edit_attachment(a.name, bytes(a.data))
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, data)
            digests.append(attachment_digest(a.name, a.media_type, data))
        ids: dict[int, int] = {}
        schemas: dict[int, int] = {}
        for index, (schema, channel, message) in enumerate(messages):
            if not keep_message(channel.topic, index):
                dropped += 1
                continue
            if channel.id not in ids:
                if schema.id not in schemas:
                    schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, schemas[schema.id],
                                                          channel.metadata)
            writer.add_message(ids[channel.id], message.log_time, message.data, message.publish_time, message.sequence)
            chain.update(channel.topic, message.log_time, message.data)
        writer.add_metadata("sufia.integrity", {
            "algorithm": CHAIN_V2, "chain_head": seal(trial_id, chain.head, chain.count, digests),
            "message_chain_head": chain.head, "message_count": str(chain.count), "trial_id": trial_id,
            "attachments": json.dumps({d.name: d.sha256 for d in digests}, sort_keys=True)})
        writer.finish()
    out.replace(path)
    return dropped


def lines_naming(output: str, trial_id: str) -> list[str]:
    return [line for line in output.splitlines() if line.startswith(f"{trial_id}: ") and "OK" not in line.split(":")[1]]
