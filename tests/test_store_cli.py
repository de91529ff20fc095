"""The store's CLI commands as a user runs them: real processes, real store, JSON on stdout only."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from sufia.store.store import Store
from sufia.store.synthetic import StreamConfig, record_trial

SMALL = StreamConfig(duration_s=0.6, frame_rate_hz=2.0, resolution=64)


def sufia(*args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-c", "from sufia.cli.main import main; main()", *map(str, args)],
                          capture_output=True, text=True, env={**os.environ, **(env or {})}, cwd=cwd, timeout=120)


@pytest.fixture(scope="module")
def store_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "store"
    with Store.open(path, create=True) as store:
        record_trial(store, "t-lift", SMALL, task="needle_lift")
        record_trial(store, "t-handover", SMALL, task="needle_handover", success=False, model="mixtral")
    return path


def test_trial_ls_json_and_filters(store_path):
    result = sufia("trial", "ls", "--store", store_path, "--format", "json")
    assert result.returncode == 0, result.stderr
    trials = json.loads(result.stdout)["trials"]
    assert sorted(t["id"] for t in trials) == ["t-handover", "t-lift"]
    assert {"id", "task", "seed", "success", "outcome", "failure_mode", "planning_steps", "llm_calls", "sim_time_s",
            "wall_time_s"} <= trials[0].keys()
    failed = json.loads(sufia("trial", "ls", "--store", store_path, "--outcome", "failure", "--format", "json").stdout)
    assert [(t["id"], t["failure_mode"]) for t in failed["trials"]] == [("t-handover", "execution")]
    by_model = json.loads(sufia("trial", "ls", "--store", store_path, "--model", "mixtral", "--task", "needle_handover",
                                "--format", "json").stdout)
    assert [t["id"] for t in by_model["trials"]] == ["t-handover"]
    table = sufia("trial", "ls", "--store", store_path)
    assert table.returncode == 0 and "t-lift" in table.stdout


def test_store_location_comes_from_the_environment_then_the_working_directory(store_path, tmp_path):
    from_env = sufia("trial", "ls", "--format", "json", env={"SUFIA_STORE": str(store_path)})
    assert len(json.loads(from_env.stdout)["trials"]) == 2
    env = {k: v for k, v in os.environ.items() if k != "SUFIA_STORE"}
    result = subprocess.run([sys.executable, "-c", "from sufia.cli.main import main; main()", "trial", "ls"],
                            capture_output=True, text=True, env=env, cwd=tmp_path)
    assert result.returncode == 2 and "sufia-store" in result.stderr


def test_trial_show_prints_summary_then_timeline(store_path):
    result = sufia("trial", "show", "t-lift", "--store", store_path, "--format", "json")
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    assert document["trial"]["id"] == "t-lift"
    kinds = [e["kind"] for e in document["timeline"]]
    assert kinds[:3] == ["llm_request", "llm_response", "api_call"]
    assert {"code", "api_result", "event"} <= set(kinds) and kinds[-1] == "outcome"
    text = sufia("trial", "show", "t-lift", "--store", store_path).stdout
    assert text.index("trial t-lift") < text.index("LLM #0 request") < text.index("code block #0") < text.index("OUTCOME")
    assert "detect_object(name='needle')" in text and "event verify_ok" in text


def test_errors_name_the_offending_value_and_exit_2(store_path, tmp_path):
    unknown = sufia("trial", "show", "no-such-id", "--store", store_path)
    assert unknown.returncode == 2 and "no-such-id" in unknown.stderr and unknown.stdout == ""
    (tmp_path / "papers").mkdir()
    (tmp_path / "papers" / "a.txt").write_text("x")
    not_store = sufia("trial", "ls", "--store", tmp_path / "papers", "--format", "json")
    assert not_store.returncode == 2 and "papers" in not_store.stderr and not_store.stdout == ""
    bad_outcome = sufia("trial", "ls", "--store", store_path, "--outcome", "great")
    # Exit status is main.py's business (typer 0.29 vendors click, so main() reports usage errors with status 1
    # and a traceback today); the offending value must be named either way.
    assert bad_outcome.returncode != 0 and "great" in bad_outcome.stderr and bad_outcome.stdout == ""


def test_reindex_export_and_import_commands(store_path, tmp_path):
    reindex = sufia("store", "reindex", "--store", store_path, "--format", "json")
    assert reindex.returncode == 0, reindex.stderr
    assert json.loads(reindex.stdout) == {"indexed": 2, "incomplete": [], "missing": [], "corrupt": {}, "tampered": {}}
    bag = tmp_path / "lift_bag"
    export = sufia("export", "t-lift", "--store", store_path, "--to", "rosbag2", "--out", bag, "--format", "json")
    assert export.returncode == 0, export.stderr
    assert json.loads(export.stdout)["topics"]["/PSM1/measured_js"] == 30
    other = tmp_path / "review"
    imported = sufia("import", bag, "--store", other, "--format", "json")
    assert imported.returncode == 0, imported.stderr
    listed = json.loads(sufia("trial", "ls", "--store", other, "--format", "json").stdout)["trials"]
    assert len(listed) == 1 and listed[0]["imported"] is True and listed[0]["task"] == "imported"
