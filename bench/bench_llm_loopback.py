"""Client-side cost of one chat completion: the OpenAI-compatible backend against the loopback
server of the tests (no model, so this is SDK + HTTP + parsing overhead only).

Prints one JSON object:  python bench/bench_llm_loopback.py [--requests 50]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from chat_server import FIXTURES, ChatServer, Reply

from sufia.llm.base import RetryPolicy
from sufia.llm.registry import make_backend
from sufia.records import ChatMessage


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--requests", type=int, default=50)
    count = parser.parse_args().requests
    conversation = json.loads((FIXTURES / "needle_lift_gpt4.json").read_text())
    answer = conversation["messages"][3]["content"]
    messages = [ChatMessage(role="system", content="x" * 8000), ChatMessage(role="user", content="Pick up the needle.")]
    latencies, totals = [], []
    with ChatServer([Reply(answer)] * count) as server:
        with make_backend("mixtral", base_url=server.base_url, retry=RetryPolicy(max_attempts=1, timeout_s=10)) as backend:
            for _ in range(count):
                started = time.perf_counter()
                reply = backend.complete(messages, {})
                totals.append(time.perf_counter() - started)
                latencies.append(reply.latency_s)
    print(json.dumps({
        "benchmark": "llm_loopback",
        "requests": count,
        "median_request_ms": round(statistics.median(latencies) * 1e3, 3),
        "median_complete_ms": round(statistics.median(totals) * 1e3, 3),
        "first_complete_ms": round(totals[0] * 1e3, 3),
    }, indent=2))


if __name__ == "__main__":
    main()
