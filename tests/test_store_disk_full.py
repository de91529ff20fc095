"""A disk that fills up under a batch: one line naming the path, the finished trials' JSON, the trial
in progress kept as incomplete, and a store that still lists, verifies and reindexes.

The store lives on a real 2 MiB tmpfs (2.5 MiB for two workers, whose two trials in flight and the
index's sweep columns need ~1.3 MiB before the first finishes) mounted in a private mount namespace (a reference trial with
its viewer channels is about 0.5 MB, and the index grows with each); a 768 KiB filler file is
removed afterwards to free space."""

from __future__ import annotations

import json
import sys

import pytest
from mounts import command_lines, mount_namespace_reason, results, run_in_namespace

REASON = mount_namespace_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=f"needs a small tmpfs: {REASON}")


@pytest.mark.parametrize("workers, disk_kib, filler_kib, trials", [("1", 2048, 768, "4"), ("2", 2560, 768, "8")])
def test_a_full_disk_keeps_what_was_recorded(tmp_path, workers, disk_kib, filler_kib, trials):
    disk, out = tmp_path / "disk", tmp_path / "out"
    disk.mkdir(), out.mkdir()
    store = disk / "store"
    full = {"run": ["trial", "run", "--trials", trials, "--workers", workers, "--format", "json"],
            "ls_full": ["trial", "ls", "--format", "json"],
            "reindex_full": ["store", "reindex", "--format", "json"]}
    freed = {"reindex": ["store", "reindex", "--format", "json"],
             "ls": ["trial", "ls", "--format", "json"],
             "verify": ["audit", "verify", "--all"]}
    script = "\n".join([
        "set -e",
        f"mount -t tmpfs -o size={disk_kib}k tmpfs {disk}",
        f"head -c {filler_kib * 1024} /dev/zero > {disk}/filler",
        "set +e",
        command_lines(full, str(out), sys.executable),
        f"df -k {disk} > {out}/df.txt",
        f"rm {disk}/filler",
        command_lines(freed, str(out), sys.executable),
    ])
    done = run_in_namespace(script, env={"SUFIA_STORE": str(store), "MUJOCO_GL": "egl", "COLUMNS": "200"})
    assert done.returncode == 0, done.stderr
    ran = results(out, [*full, *freed])

    code, stdout, stderr = ran["run"]
    assert code == 1, (stdout, stderr)
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and str(disk) in lines[0] and ("No space left on device" in lines[0] or "disk is full" in lines[0]), stderr
    finished = json.loads(stdout)["trials"]
    assert 1 <= len(finished) < int(trials) and all(t["outcome"] == "success" for t in finished)
    assert json.loads(ran["ls_full"][1])["trials"], ran["ls_full"]  # reading works on the full disk

    code, stdout, stderr = ran["reindex_full"]  # the index cannot grow: one line, and what was indexed
    assert "Traceback" not in stderr, stderr
    if code != 0:
        assert code == 1 and len(stderr.strip().splitlines()) == 1 and "index.sqlite" in stderr, stderr
        assert "error" in json.loads(stdout)

    code, stdout, stderr = ran["reindex"]  # space freed: the store is whole again
    assert code == 0, (stdout, stderr)
    rebuilt = json.loads(stdout)
    in_progress = rebuilt["incomplete"] + list(rebuilt["corrupt"])
    assert 1 <= len(in_progress) <= int(workers), rebuilt  # the trial(s) the disk stopped
    listed = {t["id"]: t for t in json.loads(ran["ls"][1])["trials"]}
    assert {t["id"] for t in finished} <= set(listed)
    verify_out = ran["verify"][1]
    for trial in finished:
        assert f"{trial['id']}: OK" in verify_out, verify_out
    assert "ledger: OK" in verify_out
