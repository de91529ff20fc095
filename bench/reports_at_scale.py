"""Benchmark of `trial ls`, `report` and `report --compare` over an index of synthetic trials: prints JSON.

    python bench/reports_at_scale.py [--quick] [--rows 100000] [--repeat 3] [--skip-postgres] [--skip-sqlite]
                                     [--baseline-python /usr/bin/python3]

The index is filled through the real index code (Index.put_trials, which derives the report columns
as for a recorded trial) with bench/sweep.py's synthetic trials: 4 tasks x 5 models x 5 variants x
2 perception modules, half of them replays of the other half under another model. Then, in this
process, on SQLite and on a PostgreSQL server started in a temporary directory:
``trial ls`` (store/listing.py, as `trial ls --format json`), Table I (report_from_store(...).tables, what the table, md, csv and
latex formats print), the model comparison (--by model), the paired comparison (--compare gpt-4
mixtral) and the JSON document (as_json, which lists every trial). Each figure is the median of
``--repeat`` runs after one warm-up run (imports, the task registry); wall and CPU seconds of this
process (on PostgreSQL the server's CPU is not in it), and the load average (1, 5, 15 min) before the
cases and after them. The machine is shared: quote medians and ratios. With ``--baseline-python``, each
database's index is filled twice, once by each interpreter's code (in a worker process of each), and every
case is timed in turns, old then new, ``--repeat`` times after a warm-up each: old and new meet the same load.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from sweep import synthetic_trials

from sufia.store.store import Store


def timed(function, repeat: int) -> dict[str, float]:
    function()  # warm-up: imports and first-use caches are start-up cost, not query cost
    wall, cpu = [], []
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        function()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return {"wall_s": round(statistics.median(wall), 3), "cpu_s": round(statistics.median(cpu), 3)}


def listing_json(store_path: Path, index_url: str | None) -> list[str]:
    """The listing's JSON objects, reading the index the way the CLI does (``$SUFIA_INDEX_URL``)."""
    from sufia.store.layout import INDEX_URL_ENV
    from sufia.store.listing import json_objects

    saved = os.environ.pop(INDEX_URL_ENV, None)
    if index_url:
        os.environ[INDEX_URL_ENV] = index_url
    try:
        return json_objects(store_path, {})
    finally:
        os.environ.pop(INDEX_URL_ENV, None)
        if saved is not None:
            os.environ[INDEX_URL_ENV] = saved


def cases_of(store, index_url: str | None) -> dict:
    from sufia.reports.report import report_from_store

    return {
        # What `sufia trial ls --format json` runs (store/listing.py); whole processes: bench/ls.py.
        "trial_ls_json": lambda: listing_json(store.path, index_url),
        "report_table1": lambda: report_from_store(store).tables,
        "report_by_model": lambda: report_from_store(store, by="model").tables,
        "report_compare": lambda: report_from_store(store, compare=("gpt-4", "mixtral")).tables,
        "report_json": lambda: report_from_store(store).as_json(),
    }


def query_times(rows: int, index_url: str | None, repeat: int) -> dict:
    from sufia.reports.report import report_from_store

    with tempfile.TemporaryDirectory() as tmp:
        store = Store.open(Path(tmp) / "store", create=True, index_url=index_url)
        start = time.perf_counter()
        store.index.put_trials(synthetic_trials(rows))
        fill = time.perf_counter() - start
        out: dict = {"fill_s": round(fill, 2), "load_average_before": [round(x, 2) for x in os.getloadavg()]}
        for name, function in cases_of(store, index_url).items():
            out[name] = timed(function, repeat)
        table = report_from_store(store).tables[0]
        compare = report_from_store(store, compare=("gpt-4", "mixtral")).tables[0]
        out["table1_rows"], out["compare_pairs"] = len(table.rows), compare.rows[-1]["pairs"]
        out["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
        store.close()
    return out


def worker(index_url: str, rows: int) -> None:
    """--worker: fill an index, then time the case named on each stdin line once, one JSON line per answer
    (--baseline-python runs this under another interpreter: the code that interpreter imports)."""
    with tempfile.TemporaryDirectory() as tmp:
        store = Store.open(Path(tmp) / "store", create=True, index_url=index_url or None)
        store.index.put_trials(synthetic_trials(rows))
        cases = cases_of(store, index_url or None)
        print(json.dumps({"ready": True}), flush=True)
        for line in sys.stdin:
            start, start_cpu = time.perf_counter(), time.process_time()
            cases[line.strip()]()
            print(json.dumps({"wall_s": time.perf_counter() - start, "cpu_s": time.process_time() - start_cpu}), flush=True)
        store.close()


def interleaved_times(baseline_python: str, rows: int, index_urls: tuple[str, str], repeat: int) -> dict:
    """Each case timed under the baseline interpreter and this one, taking turns (one warm-up each), so that
    both meet the same load: medians, and new/old ratios of the medians."""
    import subprocess

    workers = {}
    for name, python, url in (("old", baseline_python, index_urls[0]), ("new", sys.executable, index_urls[1])):
        workers[name] = subprocess.Popen([python, __file__, "--worker", url, "--rows", str(rows)], cwd=tempfile.gettempdir(),
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert json.loads(workers[name].stdout.readline())["ready"]  # filled one after the other, not at once

    def run(name: str, case: str) -> dict:
        workers[name].stdin.write(case + "\n")
        workers[name].stdin.flush()
        return json.loads(workers[name].stdout.readline())

    out: dict = {"load_average_before": [round(x, 2) for x in os.getloadavg()]}
    for case in ("trial_ls_json", "report_table1", "report_by_model", "report_compare", "report_json"):
        times: dict = {"old": [], "new": []}
        for name in times:
            run(name, case)  # warm-up
        for _ in range(repeat):
            for name in times:
                times[name].append(run(name, case))
        medians = {name: {key: round(statistics.median(t[key] for t in found), 3) for key in ("wall_s", "cpu_s")}
                   for name, found in times.items()}
        out[case] = {**medians, "new/old_wall": round(medians["new"]["wall_s"] / medians["old"]["wall_s"], 2),
                     "new/old_cpu": round(medians["new"]["cpu_s"] / medians["old"]["cpu_s"], 2)}
    out["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    for process in workers.values():
        process.stdin.close()
        process.wait(timeout=120)
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="10,000 rows, 1 repeat")
    parser.add_argument("--rows", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--skip-postgres", action="store_true")
    parser.add_argument("--skip-sqlite", action="store_true")
    parser.add_argument("--baseline-python", help="also time every case under this interpreter (another tree's code, e.g. "
                        "main's), taking turns with this one case by case: old, new and new/old in one run")
    parser.add_argument("--worker", metavar="INDEX_URL", help=argparse.SUPPRESS)
    args = parser.parse_args()
    rows, repeat = (10_000, 1) if args.quick else (args.rows, args.repeat)
    if args.worker is not None:
        worker(args.worker, rows)
        return
    results: dict = {"rows": rows, "repeat": repeat, "note": "medians on a shared machine: compare ratios, not absolutes"}
    if not args.skip_sqlite:
        results["sqlite"] = (interleaved_times(args.baseline_python, rows, ("", ""), repeat) if args.baseline_python
                             else query_times(rows, None, repeat))
    if not args.skip_postgres:
        from postgres_server import PostgresServer

        with PostgresServer() as server:
            results["postgresql"] = (
                interleaved_times(args.baseline_python, rows, (server.new_database(), server.new_database()), repeat)
                if args.baseline_python else query_times(rows, server.new_database(), repeat))
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
