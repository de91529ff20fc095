"""`sufia store ...`: maintenance of a trial store (rebuilding the index, the ledger and its signing policy)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from sufia.cli.common import FORMAT_OPTION, STORE_OPTION, OutputFormat, console, err_console, open_store, print_json
from sufia.errors import CheckFailed

store_app = typer.Typer(rich_markup_mode=None, name="store", help="Maintain a trial store (MCAP files + SQLite index + ledger).", no_args_is_help=True)
ledger_app = typer.Typer(rich_markup_mode=None, name="ledger", help="The store's append-only ledger of finished trials.", no_args_is_help=True)


@store_app.command("reindex")
def reindex(store: Path | None = STORE_OPTION, format: OutputFormat = FORMAT_OPTION) -> None:
    """Rebuild the index from the trial files alone; trials whose file vanished are marked missing.

    The ledger is never rewritten: files that disagree with it are listed as tampered (exit 1)."""
    from sufia.store.errors import StoreIOError

    with open_store(store) as opened:
        opened.require_writable("rebuild its index")  # even where a files-only copy is indexed in memory
        try:
            report = opened.reindex()
        except StoreIOError as exc:  # a full disk: say what was indexed, then the one-line error
            if getattr(exc, "report", None) is not None:
                _print_reindex(exc.report, opened.path, format)
            raise
    _print_reindex(report, opened.path, format)
    if report.tampered:
        raise CheckFailed(f"{len(report.tampered)} trial file(s) disagree with the ledger or their name: "
                          f"{', '.join(sorted(report.tampered))}; run `sufia audit verify --all`")


def _print_reindex(report, path: Path, format: OutputFormat) -> None:
    if format == OutputFormat.json:
        print_json(report.as_dict())
        return
    console.print(f"indexed {len(report.indexed)} complete trial(s) in {path}")
    for trial_id in report.incomplete:
        console.print(f"[yellow]incomplete[/]: {trial_id}")
    for trial_id in report.missing:
        console.print(f"[red]missing file[/]: {trial_id}")
    for name, reason in report.corrupt.items():
        console.print(f"[red]corrupt[/]: {name}: {reason}")
    for name, reason in report.tampered.items():
        console.print(f"[red]tampered[/]: {name}: {reason}", highlight=False)


@ledger_app.command("head")
def head(store: Path | None = STORE_OPTION, format: OutputFormat = FORMAT_OPTION) -> None:
    """The ledger head (commits to every entry), its entry count and head signature."""
    from sufia.store.verification import ledger_status

    opened = open_store(store)
    status = ledger_status(opened, opened.ledger.read())
    if format == OutputFormat.json:
        print_json(status)
    else:
        console.print(f"{status['head']}  {status['entries']} entries  {status['signature']}", highlight=False)
        for problem in status["problems"]:
            console.print(f"ledger: {problem}", style="bold red", highlight=False)
    if not status["ok"]:
        raise CheckFailed(f"the ledger of store {opened.path} does not hold together")


@ledger_app.command("export")
def export(
    out: Path | None = typer.Option(None, "--out", help="Write the export here (default: stdout)."),
    store: Path | None = STORE_OPTION,
) -> None:
    """Every ledger entry, its head and the signed head as one JSON document, to anchor elsewhere."""
    from sufia.store.signing_policy import HEAD_FILE
    from sufia.store.verification import ledger_status

    opened = open_store(store)
    state = opened.ledger.read()
    head_file = opened.path / HEAD_FILE
    document = {"store": str(opened.path), "ledger": ledger_status(opened, state),
                "signed_head": json.loads(head_file.read_text()) if head_file.is_file() else None,
                "entries": state.entries}
    if out is None:
        print_json(document)
    else:
        out.write_text(json.dumps(document, indent=2) + "\n")
        err_console.print(f"wrote {out}: {len(state.entries)} entries, head {state.head}")


@ledger_app.command("trust")
def trust(
    public_key: Path = typer.Argument(..., exists=True, dir_okay=False, help="PEM Ed25519 public (or private) key."),
    store: Path | None = STORE_OPTION,
) -> None:
    """Add a key to the store's signing policy. Once the store has a policy, SUFIA_SIGNING_KEY must hold
    a key already in it: the new policy entry is signed by that key."""
    from sufia.store import signing, signing_policy

    opened = open_store(store)
    opened.require_writable("change its signing policy")
    pem = signing_policy.load_public_pem(public_key)
    entry = signing_policy.authorized_policy(opened.ledger.read(), pem, signing.configured_key())
    written = opened.ledger_append(entry)
    console.print(f"ledger entry {written['seq']}: store {opened.path} is signed; keys "
                  f"{', '.join(map(signing_policy.key_fingerprint, written['public_keys']))}", highlight=False)


@store_app.command("repair")
def repair(trial_id: str = typer.Argument(..., help="Trial id of an incomplete trial (recorder killed)."),
           store: Path | None = STORE_OPTION, format: OutputFormat = FORMAT_OPTION) -> None:
    """Rewrite an incomplete trial file as a complete MCAP (summary, indexes) with every message that survived."""
    from sufia.store.repair import repair_trial

    with open_store(store) as opened:
        report = repair_trial(opened, trial_id)
    if format == OutputFormat.json:
        print_json(report.as_dict())
        return
    console.print(f"repaired {trial_id}: {report.messages} messages and {report.attachments} attachments kept "
                  f"(reading stopped: {report.stopped}); original kept as {report.backup}")


def register(app: typer.Typer) -> None:
    store_app.add_typer(ledger_app, name="ledger")
    app.add_typer(store_app, name="store")
