"""One self-contained html file: tables, inline SVG plots and PNG thumbnails (base64)."""

from __future__ import annotations

from importlib import resources

import jinja2
import markupsafe

from sufia.errors import SufiaError
from sufia.reports.plots import comparison_plot, latency_plot, success_rate_plot
from sufia.reports.report import Report
from sufia.reports.tables import model_label, trials_table
from sufia.reports.thumbnails import THUMBNAIL_SIZE, last_frame, png_data_uri
from sufia.text_safety import neutralise_controls

MAX_THUMBNAILS = 24
FAILED = ("planning", "execution", "handed_back")


def _inert(value):
    """Control characters shown as escapes; markup the report made itself (Markup) stays markup."""
    if isinstance(value, markupsafe.Markup):
        return markupsafe.Markup(neutralise_controls(str(value)))
    return neutralise_controls(value) if isinstance(value, str) else value


def template_environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.PackageLoader("sufia.reports", "templates"),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        # Recorded text comes from the LLM and its code: escape sequences are shown, never obeyed.
        finalize=_inert,
    )


def stylesheet() -> str:
    return resources.files("sufia.reports").joinpath("templates/base.css").read_text(encoding="utf-8")


def failed_thumbnails(report: Report, store, limit: int = MAX_THUMBNAILS) -> tuple[list[dict], list[str]]:
    """Last recorded frame of each failed trial; trials without frames are skipped and counted."""
    thumbnails: list[dict] = []
    notes: list[str] = []
    failed = [t for t in report.trials if t.final in FAILED]
    without_frames = unreadable = 0
    for trial in failed:
        if len(thumbnails) >= limit:
            notes.append(f"Only the first {limit} of {len(failed)} failed trials are shown.")
            break
        try:
            frame = last_frame(store.read_trial(trial.summary.id)) if store is not None else None
        except SufiaError:
            unreadable += 1
            continue
        if frame is None:
            without_frames += 1
            continue
        height, width = frame.frame.rgb.shape[:2]
        scale = min(THUMBNAIL_SIZE[0] / width, THUMBNAIL_SIZE[1] / height, 1.0)
        thumbnails.append({
            "id": trial.summary.id, "task": trial.summary.task, "model": model_label(trial.summary),
            "classification": trial.final, "reason": trial.summary.reason,
            "uri": png_data_uri(frame.frame.rgb),
            "width": max(1, round(width * scale)), "height": max(1, round(height * scale)),
        })
    if without_frames:
        notes.append(f"{without_frames} failed trial(s) have no recorded camera frames.")
    if unreadable:
        notes.append(f"{unreadable} failed trial(s) could not be read from the store.")
    return thumbnails, notes


def render_html(report: Report, store=None) -> str:
    main = report.tables[0]
    if main.name == "compare":
        rate_plot = comparison_plot(main)
    else:
        rate_plot = success_rate_plot(main, ("task", "model") if main.name == "by_task" else ("row",))
    plots = [p for p in (rate_plot, latency_plot(report.trials)) if p]
    thumbnails, thumbnail_notes = failed_thumbnails(report, store)
    template = template_environment().get_template("report.html.j2")
    return template.render(
        css=stylesheet(), filters=report.filters, n_trials=report.n_trials, compare=report.compare,
        tables=report.tables, plots=plots, thumbnails=thumbnails, thumbnail_notes=thumbnail_notes,
        rule=report.rule.strip(), trials=trials_table(report.trials), ledger_line=report.ledger_line(),
    )
