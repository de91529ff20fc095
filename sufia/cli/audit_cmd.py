"""``sufia audit``: review one trial, annotate it, verify its integrity.

``sufia audit ID ...`` reviews a trial, while ``sufia audit verify ID`` and ``sufia audit annotate ID``
are subcommands: :class:`AuditGroup` sends a first token that is no subcommand name to ``review``.
"""

from __future__ import annotations

from pathlib import Path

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
    rich_markup_mode=None,  # plain click help: rich help formatting imports markdown and pygments (~250 ms)
    cls=AuditGroup, no_args_is_help=True, add_completion=False,
    help="Review a trial (sufia audit ID --out FILE.html|.md), annotate it, verify its integrity.",
)



@audit_app.command(REVIEW)
def review(
    trial_id: str = typer.Argument(..., help="Trial id."),
    store: Path | None = STORE_OPTION,
    out: Path | None = typer.Option(None, "--out", help="FILE.html (self-contained) or FILE.md (+ FILE_frames/)."),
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
    store: Path | None = STORE_OPTION,
    output_format: OutputFormat = typer.Option(OutputFormat.table, "--format"),
) -> None:
    """Append a reviewer entry (append-only, hash-chained; a later entry supersedes, never erases)."""
    from sufia.reports.annotations import AnnotationLog

    opened = open_store(store)
    opened.get(trial_id)  # unknown id -> clear error before anything is written
    opened.require_writable(f"annotate trial {trial_id}")
    entry = AnnotationLog(opened.path).append(trial_id, reviewer, verdict, reason)
    if output_format is OutputFormat.json:
        print_json(entry.model_dump())
    else:
        console.print(f"annotation {entry.seq} on {trial_id}: {entry.verdict} by {entry.reviewer} ({entry.sha256[:16]})")


@audit_app.command("verify")
def verify(
    trial_id: str | None = typer.Argument(None, help="Trial id (or --all)."),
    all_trials: bool = typer.Option(False, "--all", help="Verify every trial: every file, index row and ledger entry."),
    store: Path | None = STORE_OPTION,
    output_format: OutputFormat = typer.Option(OutputFormat.table, "--format"),
) -> None:
    """Check trial files against the store ledger, their own seal and name, and the index rows re-derived
    from them (and signatures under the store's signing policy); exit 1 on any difference."""
    from sufia.store.verification import verify_store

    if (trial_id is None) == (not all_trials):
        raise UsageError("give a trial id or --all (not both)")
    opened = open_store(store)
    if not all_trials:
        opened.trial_file(trial_id)  # a malformed id is a usage error
    result = verify_store(opened, None if trial_id is None else [trial_id])  # None: --all
    ledger = result.ledger
    failed = [tid for tid, report in result.trials.items() if not report.ok]
    if output_format is OutputFormat.json:
        print_json(result.as_dict())
    else:
        state = "OK" if ledger["ok"] else "BROKEN"
        console.print(f"ledger: {state} ({ledger['entries']} entries, head {ledger['head']}, {ledger['signature']})", soft_wrap=True,
                      highlight=False, style=None if ledger["ok"] else "bold red")
        for problem in ledger["problems"]:
            console.print(f"ledger: {problem}", highlight=False, soft_wrap=True)
        for tid, report in result.trials.items():
            notes = [n for n in (report.ledger if report.ledger == "legacy: not in a ledger" else "",
                                 f"signature {report.signature}" if report.signature != "absent" else "") if n]
            if report.ok:
                console.print(f"{tid}: OK" + (f" ({'; '.join(notes)})" if notes else ""), highlight=False)
                continue
            console.print(f"{tid}: MISMATCH", style="bold red")
            for d in report.differences:  # one line per difference, naming the trial: greppable
                console.print(f"{tid}: {d.what}: recorded {d.recorded!r}, found {d.found!r}", highlight=False, soft_wrap=True)
    if failed or not ledger["ok"]:
        what = [f"{len(failed)} of {len(result.trials)} trial(s): {', '.join(failed)}"] if failed else []
        raise CheckFailed("integrity check failed for " + "; ".join(what + ([] if ledger["ok"] else ["the ledger"])))


def register(app: typer.Typer) -> None:
    app.add_typer(audit_app, name="audit")
