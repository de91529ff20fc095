"""One registry shape for every plugin kind: discovered from entry points, listed by one call,
loaded only when chosen, and a name declared twice is the same clear error for every kind.

A third party is imitated exactly: a distribution's metadata (a ``.dist-info`` directory with an
``entry_points.txt``) written to a directory that goes on the path."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sufia.errors import UsageError
from sufia.llm.providers import PROVIDERS
from sufia.perception.base import PERCEPTION
from sufia.plugins import DuplicatePlugin, PluginUnavailable
from sufia.tasks.base import TASKS, get_task, task_names

PLUGINS = Path(__file__).resolve().parent / "plugins"
REGISTRIES = {"sufia.tasks": TASKS, "sufia.perception": PERCEPTION, "sufia.providers": PROVIDERS}
# A built-in plugin of each kind, and another class to declare under the same name.
CLASHES = {
    "sufia.tasks": ("needle_lift", "sufia.tasks.needle_handover:NeedleHandover"),
    "sufia.perception": ("color", "sufia.perception.sim_segmentation:SimSegmentationPerception"),
    "sufia.providers": ("openai", "sufia.llm.anthropic_backend:AnthropicBackend"),
}


def write_distribution(root: Path, name: str, entry_points: dict[str, dict[str, str]]) -> Path:
    """The metadata pip would install for distribution ``name`` declaring ``entry_points``."""
    info = root / f"{name.replace('-', '_')}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    sections = [f"[{group}]\n" + "".join(f"{k} = {v}\n" for k, v in points.items()) for group, points in entry_points.items()]
    (info / "entry_points.txt").write_text("\n".join(sections))
    return root


def sufia(*args: str, pythonpath: list[Path] = (), store: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    if pythonpath:
        env["PYTHONPATH"] = os.pathsep.join(map(str, pythonpath))
    if store is not None:
        env["SUFIA_STORE"] = str(store)
    return subprocess.run([sys.executable, "-m", "sufia.cli", *args], capture_output=True, text=True, env=env, timeout=300)


def test_each_kind_is_listed_by_one_call_with_who_declares_it():
    done = sufia("plugins", "--format", "json")
    assert done.returncode == 0, done.stderr
    rows = json.loads(done.stdout)["plugins"]
    by_kind = {kind: {r["name"] for r in rows if r["kind"] == kind} for kind in ("task", "perception", "provider")}
    assert by_kind["task"] == {"needle_lift", "needle_handover", "vessel_dilation", "shunt_insertion"} == set(task_names())
    assert by_kind["perception"] == {"sim-segmentation", "color", "learned"}
    assert by_kind["provider"] == {"openai", "anthropic", "scripted", "recorded"}
    assert all(r["origin"].startswith("distribution sufia ") for r in rows)
    unknown = sufia("plugins", "--kind", "robot")
    assert unknown.returncode == 2 and "plugin kind 'robot'" in unknown.stderr and "task, perception, provider" in unknown.stderr


def test_listing_imports_no_plugin_and_choosing_imports_only_that_one():
    script = (
        "import sys\n"
        "from sufia.cli.plugins_cmd import list_plugins\n"
        "list_plugins()\n"
        "plugins = ['sufia.tasks.needle_lift', 'sufia.tasks.vessel_dilation', 'sufia.perception.color',\n"
        "           'sufia.llm.anthropic_backend', 'sufia.planner.reference']\n"
        "print([m for m in plugins if m in sys.modules])\n"
        "from sufia.tasks.base import get_task\n"
        "get_task('needle_lift')\n"
        "print([m for m in plugins if m in sys.modules])\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["[]", "['sufia.tasks.needle_lift']"]


@pytest.mark.parametrize("group", sorted(CLASHES))
def test_a_name_declared_by_two_distributions_is_one_error_naming_both(group, tmp_path, monkeypatch):
    name, other = CLASHES[group]
    monkeypatch.syspath_prepend(str(write_distribution(tmp_path, "sufia-rival", {group: {name: other}})))
    registry = REGISTRIES[group]
    with pytest.raises(DuplicatePlugin) as raised:
        registry.names()
    message = str(raised.value)
    assert f"{registry.kind} {name!r} is declared twice" in message
    assert "distribution sufia 0.1.0" in message and "distribution sufia-rival 0.1" in message and other in message
    with pytest.raises(DuplicatePlugin):
        registry.load(name)


@pytest.mark.parametrize("group", sorted(CLASHES))
def test_a_register_call_clashing_with_an_entry_point_is_the_same_error(group):
    name, other = CLASHES[group]
    registry = REGISTRIES[group]
    with pytest.raises(DuplicatePlugin, match=rf"{registry.kind} {name!r} is declared twice: .*distribution sufia .*register\(\) call"):
        registry.register(name, other)
    assert name in registry.names()  # nothing was replaced


def test_the_duplicate_reaches_the_cli_as_one_line_and_exit_code_2(tmp_path):
    root = write_distribution(tmp_path, "sufia-rival", {"sufia.tasks": {"needle_lift": "sufia.tasks.needle_handover:NeedleHandover"}})
    done = sufia("trial", "run", "--task", "needle_lift", pythonpath=[root], store=tmp_path / "store")
    assert done.returncode == 2
    assert "task 'needle_lift' is declared twice" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "store" / "trials").exists() or not list((tmp_path / "store" / "trials").iterdir())


def test_a_plugin_that_does_not_load_or_is_misnamed_is_named(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(PLUGINS))
    monkeypatch.syspath_prepend(str(write_distribution(tmp_path, "sufia-broken", {"sufia.tasks": {
        "missing_module": "sufia_no_such_module:Task",
        "misnamed": "throwaway_block:ThrowawayBlockLift",
        "not_a_task": "throwaway_block:BLOCK",
    }})))
    assert {"missing_module", "misnamed", "not_a_task"} <= set(task_names())  # listing loads nothing
    with pytest.raises(PluginUnavailable, match="task 'missing_module' is not available: No module named 'sufia_no_such_module'"):
        get_task("missing_module")
    with pytest.raises(PluginUnavailable, match="task 'misnamed' loads throwaway_block.ThrowawayBlockLift, whose name is 'throwaway_block_lift'"):
        get_task("misnamed")
    with pytest.raises(PluginUnavailable, match="task 'not_a_task' loads 'block', which is not a Task subclass"):
        get_task("not_a_task")


def test_tags_filter_the_task_list():
    assert task_names(tag="needle") == ["needle_handover", "needle_lift"]
    assert task_names(tag="two-arm") == ["needle_handover"]
    done = sufia("sim", "tasks", "--tag", "deformable", "--format", "json")
    assert done.returncode == 0, done.stderr
    (row,) = json.loads(done.stdout)["tasks"]
    assert row["name"] == "vessel_dilation" and row["instruction"] == get_task("vessel_dilation").instruction


def test_the_register_call_declares_a_plugin_loaded_when_chosen(monkeypatch):
    monkeypatch.syspath_prepend(str(PLUGINS))
    TASKS.register("throwaway_block_lift", "throwaway_block:ThrowawayBlockLift")
    try:
        assert "throwaway_block_lift" in task_names(tag="test")
        assert "throwaway_block" in sys.modules  # reading the tags loaded it
        task = get_task("throwaway_block_lift")
        assert task.instruction == "Pick up the block and lift it." and task.arms == ("PSM1",)
        with pytest.raises(UsageError, match="must be 'module:attribute'"):
            TASKS.register("nameless", "throwaway_block")
    finally:
        TASKS.unregister("throwaway_block_lift")
    assert "throwaway_block_lift" not in task_names()


def test_the_scan_is_kept_while_the_path_holds_the_same_directories_and_redone_when_one_is_added(tmp_path, monkeypatch):
    import importlib.metadata

    TASKS.entries()
    scans = []
    real = importlib.metadata.entry_points
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda **kw: scans.append(kw) or real(**kw))
    # A directory on the path again, after its first place (a script that puts its own directory first does
    # it again in each pool worker that re-runs it): it finds nothing new, so no scan.
    monkeypatch.setattr(sys, "path", [sys.path[0], *sys.path, sys.path[-1]])
    assert "needle_lift" in TASKS.entries() and scans == []
    write_distribution(tmp_path, "extra-tasks", {"sufia.tasks": {"extra_lift": "extra_tasks:ExtraLift"}})
    monkeypatch.setattr(sys, "path", [str(tmp_path), *sys.path])
    assert "extra_lift" in TASKS.entries() and len(scans) == 1
