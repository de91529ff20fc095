"""``sufia plugins``: every plugin of every kind (tasks, perception modules, LLM providers), with
the distribution that declares it. Reads only metadata: no plugin is imported."""

from __future__ import annotations

from typing import TYPE_CHECKING

import typer

from sufia.cli.common import FORMAT_OPTION, OutputFormat, console, print_json
from sufia.errors import UnknownName

if TYPE_CHECKING:
    from sufia.plugins import PluginRegistry


def plugin_kinds() -> dict[str, PluginRegistry]:
    """Each plugin kind's registry, by the name the CLI uses for it."""
    from sufia.llm.providers import PROVIDERS
    from sufia.perception.base import PERCEPTION
    from sufia.tasks.base import TASKS

    return {"task": TASKS, "perception": PERCEPTION, "provider": PROVIDERS}


def list_plugins(kind: str | None = None) -> list[dict]:
    kinds = plugin_kinds()
    if kind is not None and kind not in kinds:
        raise UnknownName("plugin kind", kind, list(kinds))
    rows = []
    for name, registry in kinds.items():
        if kind is not None and name != kind:
            continue
        for entry in sorted(registry.entries().values(), key=lambda e: e.name):
            rows.append({"kind": name, "name": entry.name, "target": entry.target, "origin": entry.origin})
    return rows


def register(app: typer.Typer) -> None:
    @app.command("plugins")
    def plugins(
        kind: str | None = typer.Option(None, "--kind", help="Only this kind: task, perception or provider."),
        format: OutputFormat = FORMAT_OPTION,
    ) -> None:
        """List the installed tasks, perception modules and LLM providers (entry points)."""
        rows = list_plugins(kind)
        if format is OutputFormat.json:
            print_json({"plugins": rows})
            return
        from rich.table import Table

        table = Table("kind", "name", "target", "declared by")
        for row in rows:
            table.add_row(row["kind"], row["name"], row["target"], row["origin"])
        console.print(table)
