"""Entry point of the ``sufia`` command. The commands are typer's (cli/app.py); the few that must answer
at once (`sufia --help`, `sufia trial ls`) are answered by cli/fast_path.py before typer is imported."""

from __future__ import annotations

import sys
from typing import Any, NoReturn

from sufia.cli.output import err_console
from sufia.errors import SufiaError


def __getattr__(name: str) -> Any:
    if name == "app":  # sufia.cli.main.app, as before the typer application moved to cli/app.py
        from sufia.cli.app import app

        return app
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def main() -> None:
    """Run the CLI; SufiaError becomes a one-line message on stderr and its exit code."""
    from sufia.cli.fast_path import fast_command

    try:
        answer = fast_command(sys.argv[1:])
        if answer is not None:
            returned = answer()
        else:
            from sufia.cli.app import app

            # Without standalone mode click *returns* the code of a typer.Exit instead of raising it.
            returned = app(standalone_mode=False)
    except SufiaError as exc:
        err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)  # one line, never wrapped
        sys.exit(exc.exit_code)
    except OSError as exc:  # the disk or the file system failed outside the store's own handling
        where = f" {exc.filename}" if exc.filename else ""
        err_console.print(f"[bold red]error:[/] I/O error{where}: {exc.strerror or exc}", highlight=False)
        sys.exit(1)
    except KeyboardInterrupt:  # Ctrl-C outside a trial; a trial records it itself
        _interrupted()
    except Exception as exc:  # typer's Exit and Abort, and click usage errors in non-standalone mode
        # Only raised once typer is loaded (a fast-path command never raises them).
        import typer

        if isinstance(exc, typer.Exit):
            _exit(exc.exit_code)
        if isinstance(exc, typer.Abort):
            _interrupted()
        # typer 0.29 vendors its own click (typer._click), so match the interface, not the class.
        show, exit_code = getattr(exc, "show", None), getattr(exc, "exit_code", None)
        if callable(show) and isinstance(exit_code, int):
            show()
            sys.exit(exit_code)
        raise
    _exit(returned if isinstance(returned, int) else 0)


def _interrupted() -> NoReturn:
    err_console.print("interrupted")
    _exit(130)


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
