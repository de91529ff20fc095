"""Benchmark of `sufia trial ls` at scale, as whole processes: prints JSON (one run on a shared machine:
quote medians and ratios, not absolute times).

    python bench/ls.py [--quick] [--rows 10000 100000] [--repeat 5] [--skip-postgres]

For each row count, an index is filled with synthetic trials (bench/sweep.py's mix: 4 tasks × 5
models, half of them replays) through the real index code (Index.put_trials), with a third of the
trial files present (the rest list as 'missing'). Then whole `sufia trial ls` processes, piped to
/dev/null, with --format json and as the plain table, each the median of --repeat runs, wall and CPU
(user+sys of the child); also one filtered listing and, as the start-up floor, `sufia trial ls --help`
and a bare `python -c pass`. With PostgreSQL (tests/postgres_server.py, a server in a temporary
directory), the same listings with $SUFIA_INDEX_URL pointing at it.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from sweep import synthetic_trials

from sufia.store.store import Store

SUFIA = [sys.executable, "-m", "sufia.cli"]


def run_timed(command: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Wall and CPU seconds (user+sys) of one child process, its stdout to /dev/null."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(command, stdout=subprocess.DEVNULL, check=True, env=env)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def median_process(command: list[str], repeat: int, env: dict[str, str]) -> dict[str, float]:
    samples = [run_timed(command, env) for _ in range(repeat)]
    return {"wall_s": round(statistics.median(s[0] for s in samples), 3),
            "cpu_s": round(statistics.median(s[1] for s in samples), 3)}


def fill(path: Path, rows: int, index_url: str | None) -> float:
    start = time.perf_counter()
    with Store.open(path, create=True, index_url=index_url) as store:
        store.index.put_trials(synthetic_trials(rows))
        for i in range(0, rows, 3):
            (store.trials_dir / f"t{i:07d}.mcap").touch()
    return round(time.perf_counter() - start, 2)


def listings(path: Path, repeat: int, env: dict[str, str]) -> dict[str, dict[str, float]]:
    ls = [*SUFIA, "trial", "ls", "--store", str(path)]
    return {"json": median_process([*ls, "--format", "json"], repeat, env),
            "table": median_process(ls, repeat, env),
            "filtered_json": median_process([*ls, "--task", "needle_lift", "--model", "gpt-4", "--format", "json"], repeat, env)}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="10,000 rows, 3 runs each, SQLite only")
    parser.add_argument("--rows", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--skip-postgres", action="store_true")
    args = parser.parse_args()
    rows_list, repeat = ([10_000], 3) if args.quick else (args.rows, args.repeat)
    env = {k: v for k, v in os.environ.items() if k != "SUFIA_INDEX_URL"}
    results: dict = {"note": f"whole processes, median of {repeat}, one run on a shared machine: compare ratios",
                     "floor": {"python_pass": median_process([sys.executable, "-c", "pass"], repeat, env),
                               "trial_ls_help": median_process([*SUFIA, "trial", "ls", "--help"], repeat, env)},
                     "sqlite": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for rows in rows_list:
            path = Path(tmp) / f"sqlite-{rows}"
            results["sqlite"][rows] = {"fill_s": fill(path, rows, None), **listings(path, repeat, env)}
        if not (args.quick or args.skip_postgres):
            from postgres_server import PostgresServer

            results["postgresql"] = {}
            with PostgresServer() as server:
                for rows in rows_list:
                    url = server.new_database()
                    path = Path(tmp) / f"pg-{rows}"
                    results["postgresql"][rows] = {"fill_s": fill(path, rows, url),
                                                   **listings(path, repeat, {**env, "SUFIA_INDEX_URL": url})}
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
