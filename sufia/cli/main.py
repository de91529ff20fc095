"""Entry point of the ``sufia`` command. Each noun lives in its own module with ``register(app)``."""

from __future__ import annotations

import importlib
import sys
from typing import NoReturn

import typer

from sufia.cli.common import err_console
from sufia.errors import SufiaError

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


def main() -> None:
    """Run the CLI; SufiaError becomes a one-line message on stderr and its exit code."""
    try:
        # Without standalone mode click *returns* the code of a typer.Exit instead of raising it.
        returned = app(standalone_mode=False)
    except SufiaError as exc:
        err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)  # one line, never wrapped
        sys.exit(exc.exit_code)
    except typer.Exit as exc:
        _exit(exc.exit_code)
    except OSError as exc:  # the disk or the file system failed outside the store's own handling
        where = f" {exc.filename}" if exc.filename else ""
        err_console.print(f"[bold red]error:[/] I/O error{where}: {exc.strerror or exc}", highlight=False)
        sys.exit(1)
    except (typer.Abort, KeyboardInterrupt):  # Ctrl-C outside a trial; a trial records it itself
        err_console.print("interrupted")
        _exit(130)
    except Exception as exc:  # click usage errors arrive here in non-standalone mode
        # typer 0.29 vendors its own click (typer._click), so match the interface, not the class.
        show, exit_code = getattr(exc, "show", None), getattr(exc, "exit_code", None)
        if callable(show) and isinstance(exit_code, int):
            show()
            sys.exit(exit_code)
        raise
    _exit(returned if isinstance(returned, int) else 0)


def _exit(code: int) -> NoReturn:
    """Exit with ``code``, also after a Ctrl-C that the command handled.

    In CPython 3.11 ``exec``/``eval`` of source text run through ``PyRun_StringFlags``, and a
    KeyboardInterrupt raised inside one (libraries generate code so at run time: dataclasses,
    namedtuples, rosbags' serializers) sets the interpreter's "unhandled KeyboardInterrupt" flag
    even when our code then catches it; at exit the interpreter kills itself with SIGINT (a parent
    sees -2, not the documented 130). Every such evaluation first clears the flag
    (pythonrun.c, run_eval_code_obj), so evaluate a no-op before exiting.
    """
    if code == 130:
        import ctypes

        ctypes.pythonapi.PyRun_SimpleString(b"pass")
    sys.exit(code)
