"""``sufia models``: the model registry in effect (built-in entries merged with the user file)."""

from __future__ import annotations

import os
from pathlib import Path

import typer

from sufia.cli.common import OutputFormat, console, print_json


def list_models(user_file: Path | None = None) -> list[dict]:
    """One JSON-able row per registry entry; ``key_set`` says whether its key variable is set."""
    from sufia.llm.registry import load_registry  # records and pydantic: not for every CLI start

    rows = []
    for name, spec in sorted(load_registry(user_file).items()):
        rows.append(
            {
                "name": name,
                "provider": spec.provider,
                "model_id": spec.model_id,
                "base_url": spec.base_url,
                "api_key_env": spec.api_key_env,
                "key_set": bool(os.environ.get(spec.api_key_env, "").strip()) if spec.api_key_env else None,
                "parameters": spec.request_parameters(),
                "scripted": spec.provider == "scripted",
                "description": spec.description,
                "source": spec.source,
            }
        )
    return rows


def register(app: typer.Typer) -> None:
    @app.command("models")
    def models(
        registry: Path | None = typer.Option(None, "--registry", help="User registry file (default: $SUFIA_MODELS or ~/.config/sufia/models.toml)."),
        format: OutputFormat = typer.Option(OutputFormat.table, "--format", help="table or json."),
    ) -> None:
        """List the models --model accepts: provider, endpoint, key variable, default parameters."""
        from sufia.llm.registry import user_models_file

        user_file = registry if registry is not None else user_models_file()
        rows = list_models(user_file)
        if format is OutputFormat.json:
            print_json({"models": rows, "user_file": str(user_file) if user_file else None})
            return
        from rich.table import Table

        table = Table("name", "provider", "model id", "endpoint", "key", "description")
        for row in rows:
            key = "-" if row["api_key_env"] is None else f"{row['api_key_env']} ({'set' if row['key_set'] else 'not set'})"
            table.add_row(row["name"], row["provider"], row["model_id"], row["base_url"] or "-", key, row["description"])
        console.print(table)
