"""Matplotlib figures for the html report, returned as inline SVG text.

SVG output is made deterministic (fixed hash salt, no date metadata) so the same report
renders to the same bytes.
"""

from __future__ import annotations

import io
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.ticker import FuncFormatter, MaxNLocator

from sufia.reports.failure import ClassifiedTrial
from sufia.reports.tables import Table, model_label


def _svg(figure) -> str:
    buffer = io.StringIO()
    with plt.rc_context({"svg.hashsalt": "sufia-report", "svg.fonttype": "none"}):
        figure.savefig(buffer, format="svg", metadata={"Date": None}, bbox_inches="tight")
    plt.close(figure)
    text = buffer.getvalue()
    return text[text.index("<svg"):]  # drop the XML prolog and doctype: it is inlined in html


def success_rate_plot(table: Table, label_keys: tuple[str, ...]) -> str | None:
    """Horizontal bars of success rate with their 95 % Wilson intervals, one per table row."""
    rows = [r for r in table.rows if r.get("n")]
    if not rows:
        return None
    labels = [" / ".join(str(r[k]) for k in label_keys if k in r) for r in rows]
    rates = [100 * r["success_rate"] for r in rows]
    lower = [100 * (r["success_rate"] - r["ci_low"]) for r in rows]
    upper = [100 * (r["ci_high"] - r["success_rate"]) for r in rows]
    figure, axis = plt.subplots(figsize=(7, 0.5 + 0.45 * len(rows)))
    positions = range(len(rows))
    axis.barh(positions, rates, color="#6c8ebf", xerr=[lower, upper], capsize=4, ecolor="#222222")
    axis.set_yticks(list(positions), labels)
    axis.invert_yaxis()
    axis.set_xlim(0, 100)
    axis.set_xlabel("success rate (%) with 95 % Wilson interval")
    axis.set_title(table.title, fontsize=10)
    return _svg(figure)


def latency_plot(trials: list[ClassifiedTrial]) -> str | None:
    """Distribution of LLM latency per call (per trial mean) and wall time, per model."""
    latency: dict[str, list[float]] = defaultdict(list)
    wall: dict[str, list[float]] = defaultdict(list)
    for trial in (t for t in trials if t.counted):
        label = model_label(trial.summary)
        wall[label].append(trial.summary.wall_time_s)
        if trial.summary.llm_calls:
            latency[label].append(trial.summary.llm_latency_s / trial.summary.llm_calls)
    if not wall:
        return None
    figure, (left, right) = plt.subplots(1, 2, figsize=(9, 0.8 + 0.5 * len(wall)), sharey=True)
    names = sorted(wall)  # one row per model on both panels (shared y axis)
    for axis, data, title in ((left, latency, "LLM latency per call (s)"), (right, wall, "wall time per trial (s)")):
        axis.boxplot([data.get(n, []) for n in names], orientation="horizontal", tick_labels=names)
        axis.xaxis.set_major_locator(MaxNLocator(5))
        axis.xaxis.set_major_formatter(FuncFormatter(lambda value, _pos: f"{value:.3g}"))
        axis.set_title(title, fontsize=10)
    return _svg(figure)


def comparison_plot(table: Table) -> str | None:
    """Success rate of side A and side B per task (paired), with 95 % Wilson intervals."""
    rows = [r for r in table.rows if r.get("pairs")]
    if not rows:
        return None
    a_label, b_label = table.columns[2].label, table.columns[3].label
    figure, axis = plt.subplots(figsize=(7, 0.6 + 0.7 * len(rows)))
    height = 0.38
    for offset, key, ci, label, colour in ((-height / 2, "a_rate", "a_ci", a_label, "#6c8ebf"),
                                          (height / 2, "b_rate", "b_ci", b_label, "#d79b00")):
        rates = [100 * r[key] for r in rows]
        errors = [[100 * (r[key] - r[ci][0]) for r in rows], [100 * (r[ci][1] - r[key]) for r in rows]]
        axis.barh([i + offset for i in range(len(rows))], rates, height=height, xerr=errors, capsize=3,
                  color=colour, ecolor="#222222", label=label)
    axis.set_yticks(range(len(rows)), [r["task"] for r in rows])
    axis.invert_yaxis()
    axis.set_xlim(0, 100)
    axis.set_xlabel("success rate on the paired scenarios (%) with 95 % Wilson interval")
    axis.legend(fontsize=8, loc="lower right")
    axis.set_title(table.title, fontsize=10)
    return _svg(figure)
