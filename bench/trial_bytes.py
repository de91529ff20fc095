"""sha256 of whole trial files recorded with every wall clock and id frozen: prints JSON.

A trial file holds wall-clock things (trial id, start time, latencies, wall stamps) besides what
the simulation produced. With those pinned (time.perf_counter / time.monotonic return a constant,
datetime.now a fixed instant, random ids fixed) two recordings of the same seed are the same bytes,
so a speed change can be checked to leave every byte of a trial as it was: run this on the old
commit and the new one and compare the digests.

    python bench/trial_bytes.py [--tasks needle_lift ...] [--seeds 0 1 2] [--video-rate 2]
"""

from __future__ import annotations

import argparse
import datetime as _datetime
import hashlib
import json
import secrets
import sys
import tempfile
import time
from pathlib import Path

_FROZEN = _datetime.datetime(2026, 1, 1, tzinfo=_datetime.UTC)


class _FrozenDatetime(_datetime.datetime):
    @classmethod
    def now(cls, tz=None):
        return _FROZEN if tz is not None else _FROZEN.replace(tzinfo=None)


def freeze() -> None:
    """Pin the wall clocks and random ids a trial file records (before sufia is imported)."""
    time.perf_counter = lambda: 1000.0  # type: ignore[assignment]
    time.monotonic = lambda: 1000.0  # type: ignore[assignment]
    secrets.token_hex = lambda nbytes=None: "00" * (nbytes or 4)  # type: ignore[assignment]
    _datetime.datetime = _FrozenDatetime  # type: ignore[misc]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="*", default=None)
    parser.add_argument("--seeds", nargs="*", type=int, default=[0, 1])
    parser.add_argument("--video-rate", type=float, default=None, help="default: the recording default")
    args = parser.parse_args()
    freeze()
    from sufia.runner import TrialSpec, run_trial
    from sufia.store.store import Store
    from sufia.tasks.base import task_names

    digests: dict[str, dict[str, str]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.tasks or task_names():
            digests[name] = {}
            for seed in args.seeds:
                store = Store.open(Path(tmp) / f"{name}-{seed}", create=True)  # one store a trial: ids may repeat
                extra = {} if args.video_rate is None else {"video_rate_hz": args.video_rate}
                summary = run_trial(TrialSpec(task=name, seed=seed, **extra), store)
                data = store.trial_file(summary.id).read_bytes()
                store.close()
                digests[name][str(seed)] = f"{summary.outcome} {len(data)} {hashlib.sha256(data).hexdigest()}"
    json.dump({"benchmark": "trial_bytes", "digests": digests}, sys.stdout, indent=2)
    print()


if __name__ == "__main__":
    main()
