"""The typer application: every command, registered by its noun's module (``register(app)``)."""

from __future__ import annotations

import importlib

import typer

app = typer.Typer(
    rich_markup_mode=None,  # plain click help: rich help formatting imports markdown and pygments (~250 ms)
    name="sufia",
    help="Record, replay, report and audit language-guided surgical robot trials (SuFIA on a simulated dVRK).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

# Modules that add commands; each exposes register(app: typer.Typer).
COMMAND_MODULES = ("sim", "trial", "trial_run", "store_cmd", "replay_cmd", "report_cmd", "audit_cmd", "bags", "models_cmd",
                   "plugins_cmd", "layout_cmd", "perception_cmd", "sweep_cmd")

for _name in COMMAND_MODULES:
    importlib.import_module(f"sufia.cli.{_name}").register(app)
