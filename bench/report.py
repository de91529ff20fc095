"""Benchmark of reports and audits over a real store: prints JSON (medians of repeated runs).

    python bench/report.py [--trials 400] [--repeat 5]

Records N known trials (the test suite's Table I / pair / variant specs, repeated with new ids)
through the real recorder into a temporary store, then times: the Table I report (json), the html
report (with plots and failed-trial thumbnails), one audit (build + html), and verify_trial.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from report_trials import pair_specs, record_trial, table1_specs, table2_specs

from sufia.reports.audit import build_audit
from sufia.reports.render_audit import render_audit_html
from sufia.reports.render_html import render_html
from sufia.reports.report import report_from_store
from sufia.store.store import Store
from sufia.store.verification import verify_trial


def timed(function, repeat: int) -> float:
    samples = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--trials", type=int, default=400)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    base = table1_specs() + pair_specs() + table2_specs()
    with tempfile.TemporaryDirectory() as tmp:
        store = Store.open(Path(tmp) / "store", create=True)
        start = time.perf_counter()
        for i in range(args.trials):
            spec = base[i % len(base)]
            parent = f"{spec.parent_id}-r{i // len(base)}" if spec.parent_id else None
            record_trial(store, dataclasses.replace(spec, id=f"{spec.id}-r{i // len(base)}", parent_id=parent))
        record_s = time.perf_counter() - start
        trial_id = store.trials(outcome="failure")[0].id
        results = {
            "trials": args.trials,
            "record_all_s": round(record_s, 3),
            "report_table1_median_s": timed(lambda: report_from_store(store).as_json(), args.repeat),
            "report_html_median_s": timed(lambda: render_html(report_from_store(store), store), args.repeat),
            "audit_html_median_s": timed(lambda: render_audit_html(build_audit(store, trial_id)), args.repeat),
            "verify_trial_median_s": timed(lambda: verify_trial(store, trial_id), args.repeat),
        }
    print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in results.items()}, indent=2))


if __name__ == "__main__":
    main()
