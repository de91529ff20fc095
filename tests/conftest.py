import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

_SHARED_SCOPES = ("module", "package", "session")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Under pytest-xdist (--dist loadgroup): the tests of a module that use one of its own module- or
    session-scoped fixtures (recorded trials, a server) run on one worker, so that the fixture is built
    once, not once per worker. Without -n this changes nothing."""
    for item in items:
        module = item.module.__name__ if isinstance(item, pytest.Function) and item.module else None
        fixture_defs = getattr(item, "_fixtureinfo", None)
        if module is None or fixture_defs is None:
            continue
        shared = any(
            definition.scope in _SHARED_SCOPES and getattr(definition.func, "__module__", None) == module
            for definitions in fixture_defs.name2fixturedefs.values() for definition in definitions)
        if shared and not any(item.iter_markers("xdist_group")):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))


@pytest.fixture
def fresh_cli_consoles(monkeypatch):
    """The CLI's consoles (sufia/cli/output.py) made anew inside this test, and the old ones put back after:
    rich fixes a console's width from COLUMNS when it is made, so one that an earlier in-process test on
    this worker made would print this test's output at that test's width."""
    from sufia.cli import output

    for lazy in (output.console, output.err_console):
        monkeypatch.setattr(lazy, "_real", None)
