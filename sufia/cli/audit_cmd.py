"""``sufia audit``: review one trial, annotate it, verify its integrity.

``sufia audit ID ...`` reviews a trial, while ``sufia audit verify ID`` and ``sufia audit annotate ID``
are subcommands: :class:`AuditGroup` sends a first token that is no subcommand name to ``review``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from typer.core import TyperGroup

from sufia.cli.common import STORE_OPTION, OutputFormat, console, err_console, open_store, print_json
from sufia.errors import CheckFailed, UsageError

REVIEW = "review"


class AuditGroup(TyperGroup):
    """A group whose first argument may be a trial id (-> ``review ID``) or a subcommand name."""

    def parse_args(self, ctx, args: list[str]) -> list[str]:
        if args and args[0] not in self.commands and args[0] not in ("--help", "-h"):
            named = [i for i, token in enumerate(args) if token in self.commands]
            if args[0].startswith("-") and named:
                # options first (`audit --store DIR verify ID`): the group has none, they belong to the subcommand
                args = [args[named[0]], *args[: named[0]], *args[named[0] + 1:]]
            else:
                args = [REVIEW, *args]
        return super().parse_args(ctx, args)


audit_app = typer.Typer(
    cls=AuditGroup, no_args_is_help=True, add_completion=False,
    help="Review a trial (sufia audit ID --out FILE.html|.md), annotate it, verify its integrity.",
)



@audit_app.command(REVIEW)
def review(
    trial_id: str = typer.Argument(..., help="Trial id."),
    store: Optional[Path] = STORE_OPTION,
    out: Optional[Path] = typer.Option(None, "--out", help="FILE.html (self-contained) or FILE.md (+ FILE_frames/)."),
) -> None:
    """A complete review of one trial: identity, criteria, timeline, key frames, outcome, annotations, integrity."""
    from sufia.reports.audit import build_audit
    from sufia.reports.render_audit import render_audit_markdown, write_audit

    document = build_audit(open_store(store), trial_id)
    if out is None:
        text, _ = render_audit_markdown(document, f"{trial_id}_frames")
        typer.echo(text, nl=False)
        return
    for path in write_audit(document, out):
        err_console.print(f"wrote {path}")


@audit_app.command("annotate")
def annotate(
    trial_id: str = typer.Argument(..., help="Trial id."),
    reviewer: str = typer.Option(..., "--reviewer", help="Who is reviewing."),
    verdict: str = typer.Option(..., "--verdict", help="planning, execution, excluded or confirmed."),
    reason: str = typer.Option(..., "--reason", help="Why."),
    store: Optional[Path] = STORE_OPTION,
    output_format: OutputFormat = typer.Option(OutputFormat.table, "--format"),
) -> None:
    """Append a reviewer entry (append-only, hash-chained; a later entry supersedes, never erases)."""
    from sufia.reports.annotations import AnnotationLog

    opened = open_store(store)
    opened.get(trial_id)  # unknown id -> clear error before anything is written
    entry = AnnotationLog(opened.path).append(trial_id, reviewer, verdict, reason)
    if output_format is OutputFormat.json:
        print_json(entry.model_dump())
    else:
        console.print(f"annotation {entry.seq} on {trial_id}: {entry.verdict} by {entry.reviewer} ({entry.sha256[:16]})")


def _problems(result: dict) -> list[str]:
    """The mismatches an IntegrityReport lists, as lines of text."""
    lines = []
    for key in ("problems", "differences", "mismatches", "errors", "changes"):
        value = result.get(key)
        if isinstance(value, list):
            for item in value:
                if isinstance(item, dict) and {"what", "recorded", "found"} <= set(item):
                    lines.append(f"{item['what']}: recorded {item['recorded']!r}, found {item['found']!r}")
                elif isinstance(item, dict):
                    lines.append(", ".join(f"{k}={v}" for k, v in item.items()))
                else:
                    lines.append(str(item))
        elif isinstance(value, dict):
            lines += [f"{k}: {v}" for k, v in value.items()]
    if result.get("error"):
        lines.append(str(result["error"]))
    return lines


@audit_app.command("verify")
def verify(
    trial_id: Optional[str] = typer.Argument(None, help="Trial id (or --all)."),
    all_trials: bool = typer.Option(False, "--all", help="Verify every trial of the store."),
    store: Optional[Path] = STORE_OPTION,
    output_format: OutputFormat = typer.Option(OutputFormat.table, "--format"),
) -> None:
    """Recompute file hash, hash chain (and signature) of a trial and compare with its index row; exit 1 on mismatch."""
    from sufia.reports.audit import run_verify

    if (trial_id is None) == (not all_trials):
        raise UsageError("give a trial id or --all (not both)")
    opened = open_store(store)
    ids = [s.id for s in opened.trials()] if all_trials else [trial_id]
    if not all_trials:
        opened.get(trial_id)
    results = {tid: run_verify(opened, tid) for tid in ids}
    failed = [tid for tid, result in results.items() if result.get("ok") is not True]
    if output_format is OutputFormat.json:
        print_json({"ok": not failed, "trials": results})
    else:
        for tid, result in results.items():
            if result.get("ok") is True:
                signature = result.get("signature")
                console.print(f"{tid}: OK" + (f" (signature {signature})" if signature and signature != "absent" else ""))
            else:
                console.print(f"{tid}: MISMATCH", style="bold red")
                for line in _problems(result) or ["(no detail given)"]:
                    console.print(f"  {line}", highlight=False)
    if failed:
        raise CheckFailed(f"integrity check failed for {len(failed)} of {len(ids)} trial(s): {', '.join(failed)}")


def register(app: typer.Typer) -> None:
    app.add_typer(audit_app, name="audit")
