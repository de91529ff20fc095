"""Helpers shared by the vessel_dilation and shunt_insertion tests."""

from __future__ import annotations

import subprocess
import sys

TRAJECTORY_DIGEST = """
import hashlib, sys
from sufia.records import ListSink, SimCheckpoint
from sufia.tasks.base import get_task
task = get_task(sys.argv[1])
ws = task.build(task.sample_scenario(int(sys.argv[2])))
ws.sink = ListSink()
task.expert(ws)
digest = hashlib.sha256()
for record in ws.sink.records:
    if isinstance(record, SimCheckpoint):
        digest.update(record.sha256.encode())
digest.update(ws.checkpoint().sha256.encode())
print(digest.hexdigest())
"""


def trajectory_digest(task_name: str, seed: int) -> str:
    """sha256 over every state checkpoint of an expert run, computed in a fresh process."""
    out = subprocess.run([sys.executable, "-c", TRAJECTORY_DIGEST, task_name, str(seed)], capture_output=True, text=True, check=True)
    return out.stdout.strip()
