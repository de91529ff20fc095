"""Benchmark of the store ledger and store-wide verification; prints one JSON document.

    python bench/ledger.py [--quick]

Figures (medians of this one run): one ledger append (flock + O_APPEND write + fsync) on an empty
ledger and on one of N entries (the append reads only the tail, so the two should match); reading
and checking a ledger of N entries; the finish-time cost the ledger adds to a synthetic trial
(record with and without the append, as a ratio); `verify_store` per trial of a synthetic store.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from sufia.store.ledger import Ledger
from sufia.store.store import Store
from sufia.store.synthetic import StreamConfig, record_trial
from sufia.store.verification import verify_store


def timed(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return out


def entry(i: int) -> dict:
    return {"kind": "trial", "trial_id": f"t{i}", "file": f"trials/t{i}.mcap", "file_sha256": "0" * 64,
            "chain_algorithm": "sha256-chain-v2", "chain_head": "1" * 64, "message_count": 1000,
            "attachments": {"scene.xml": "2" * 64, "prompt_template": "3" * 64}}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    n_entries = 1_000 if args.quick else 10_000
    repeats = 20 if args.quick else 50
    n_trials = 5 if args.quick else 20
    config = StreamConfig(duration_s=1.0, frame_rate_hz=1.0, resolution=128)
    result: dict = {"entries": n_entries}
    with tempfile.TemporaryDirectory() as tmp:
        small, large = Ledger(Path(tmp) / "a"), Ledger(Path(tmp) / "b")
        (Path(tmp) / "a").mkdir(), (Path(tmp) / "b").mkdir()
        counter = iter(range(10**9))
        result["append_empty_ms"] = statistics.median(timed(lambda: small.append(entry(next(counter))), repeats)) * 1e3
        for i in range(n_entries):  # a long ledger, appended the normal way (fsync each)
            large.append(entry(i))
        result["append_at_n_ms"] = statistics.median(timed(lambda: large.append(entry(next(counter))), repeats)) * 1e3
        result["read_and_check_n_ms"] = statistics.median(timed(large.read, 5)) * 1e3

        with Store.open(Path(tmp) / "store", create=True) as store:
            original = store.ledger_append
            with_ledger, without = [], []
            for _ in range(n_trials):  # interleaved, so load on the machine hits both alike
                with_ledger += timed(lambda: record_trial(store, None, config), 1)
                store.ledger_append = lambda e: e  # the same trial without the ledger append
                without += timed(lambda: record_trial(store, None, config), 1)
                store.ledger_append = original
            result["record_trial_ms"] = statistics.median(with_ledger) * 1e3
            result["record_with_ledger_ratio"] = statistics.median(with_ledger) / statistics.median(without)
            start = time.perf_counter()
            verified = verify_store(store)
            elapsed = time.perf_counter() - start
            result["verify_store_trials"] = len(verified.trials)  # half of them not in the ledger: reported
            result["verify_store_per_trial_ms"] = elapsed / len(verified.trials) * 1e3
    print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in result.items()}))


if __name__ == "__main__":
    main()
